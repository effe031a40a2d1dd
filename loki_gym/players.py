"""Who plays closed-loop episodes, and one pool of worker processes in which they all play.

A player runs one order of subtasks from each seed's perturbed start (SkillEnv's: random
actions drawn from the reset seed) and says what was done:

- "skills": the library's skills named after the order, one after another, in SkillEnv;
- "canonical": a library task's own canonical sequence (the order is the task's code);
- "paper": the library's skills with the paper's one-step policy and no approach;
- "flat_bc": flat BC conditioned on the library task that begins most like the order;
- "experts": the scripted experts, the ceiling;
- "random_skills": skills picked uniformly at random, as many decisions as a policy gets.

A player is a module-level function `player(files, order, seeds, setting)`; one named here is
given by its name, any other (`loki_gym.high_level.policy.high_level_runs`) as itself.
`fan_out` spreads a player's orders and seeds over a pool (`worker_pool`); a worker loads
each file once, whatever it plays next, so one pool serves a whole evaluation and its
processes (each importing torch and MuJoCo) start once.

    with worker_pool() as pool:
        runs = fan_out(pool, "skills", library.path, [["kettle", "microwave"]], seeds=[1_000_000])
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from functools import partial

import gymnasium as gym
import numpy as np

from loki_gym.backends import Backend, pool_workers
from loki_gym.envs.programs import play, play_policy
from loki_gym.envs.skill_env import DEFAULT_APPROACH, Approach
from loki_gym.experts.task import DemoConfig, run_episode
from loki_gym.kitchen import EPISODE_STEPS, make_kitchen, parse_task, perturbed_start, qpos_from_observation
from loki_gym.protocol import PROTOCOL, EvaluationProtocol
from loki_gym.success import strictly_done, within
from skills.library import SkillLibrary
from skills.references import PolicyReferences

#: Decisions a high-level player gets per episode (a task of four needs four).
MAX_SKILLS = 8
#: The experts as the ceiling: SkillEnv's perturbed start, then no noise of their own.
CLEAN = DemoConfig(perturb_start=0, perturb_actions=0.0)


@dataclass(frozen=True)
class Setting:
    """What every episode of one measurement shares: the protocol (its perturbed start) and
    how the skills approach their starts (None: from wherever the arm is)."""

    protocol: EvaluationProtocol = PROTOCOL
    approach: Approach | None = DEFAULT_APPROACH

    @property
    def perturb_start(self) -> int:
        return self.protocol.perturb_start


def expert_runs(order: Sequence[str], seeds: Sequence[int], perturb_start: int) -> list[dict]:
    """The experts on `order` from each seed's start: the subtasks done strictly (each within
    the threshold when its expert handed over, in order, still at the end), the kitchen's
    count, and whether the first expert left its subtask done."""
    env = make_kitchen()
    out = []
    for seed in seeds:
        episode = run_episode(env, order, seed, CLEAN, start_actions=perturbed_start(seed, perturb_start))
        ends = expert_ends(episode)
        at_end = within(env.unwrapped.data.qpos, order)
        out.append(
            {
                "completed": strictly_done(order, ends, at_end),
                "kitchen": [n for n in order if n in episode.completion_steps],
                "first": bool(ends) and order[0] in ends[0][1],
            }
        )
    env.close()
    return out


def expert_ends(episode) -> list[tuple[str, list[str]]]:
    """(subtask, subtasks within the threshold) at the last step of each expert that acted."""
    index = np.asarray(episode.subtask_index)
    ends = []
    for i, name in enumerate(episode.subtasks):
        steps = np.flatnonzero(index == i)
        if len(steps):
            qpos = qpos_from_observation(episode.observations[steps[-1]]["observation"])[0]
            ends.append((name, within(qpos, episode.subtasks)))
    return ends


def skill_runs(
    library,
    order: Sequence[str],
    seeds: Sequence[int],
    perturb_start: int,
    approach: Approach | None = DEFAULT_APPROACH,
    program: Sequence[int] | None = None,
) -> list[dict]:
    """`program` (default: the library's skills named `order`) in SkillEnv from each seed's
    start, `order` being the subtasks to complete; per episode also each executed skill's
    name and whether the subtask it is named after was completed while it ran."""
    env = gym.make(
        "loki_gym:LokiKitchenSkills-v0",
        library=library,
        tasks_to_complete=list(order),
        perturb_start=perturb_start,
        approach=approach,
    )
    program = [library.skill_id(n) for n in order] if program is None else list(program)
    out = []
    for seed in seeds:
        result = play(env, program, seed=seed)
        first = bool(result.skills) and order[0] in result.skills[0]["within"]
        skills = [[s["name"], s["name"] in s["within"]] for s in result.skills]
        out.append(
            {
                "completed": result.completed,
                "kitchen": result.kitchen_completed,
                "first": first,
                "skills": skills,
            }
        )
    env.close()
    return out


def chooser_runs(
    library,
    choose,
    order: Sequence[str],
    seeds: Sequence[int],
    perturb_start: int,
    max_skills: int = MAX_SKILLS,
) -> list[dict]:
    """The skills `choose(observation, rng)` picks (at most `max_skills`), from each seed's
    start, the task being `order`'s subtasks; `rng` is seeded with the episode's seed."""
    env = gym.make(
        "loki_gym:LokiKitchenSkills-v0",
        library=library,
        tasks_to_complete=list(order),
        perturb_start=perturb_start,
    )
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        result = play_policy(env, lambda obs, rng=rng: choose(obs, rng), seed=seed, max_skills=max_skills)
        out.append(
            {
                "completed": result.completed,
                "kitchen": result.kitchen_completed,
                "skills": [s["name"] for s in result.skills],
            }
        )
    env.close()
    return out


def nearest_task(tasks: Sequence[str], order: Sequence[str]) -> str:
    """The task whose subtasks begin like `order` for longest (then: shares most of them;
    then: the first), flat BC's best guess at a task it was never given."""

    def likeness(task: str) -> tuple[int, int]:
        subtasks = parse_task(task)
        pairs = zip(subtasks, order, strict=False)
        prefix = next((i for i, (a, b) in enumerate(pairs) if a != b), min(len(subtasks), len(order)))
        return prefix, len(set(subtasks) & set(order))

    return max(tasks, key=likeness)


def flat_bc_episode(
    library, references, env: gym.Env, task: str, seed: int, perturb_start: int, order: Sequence[str]
) -> dict:
    """What flat BC conditioned on `task` (from `references`) does of `order` in `env` (a
    kitchen) from SkillEnv's perturbed start for `seed`: with no skills to end, a subtask is
    done strictly when it was first completed after the previous one and is still done at
    the end; "kitchen" is the kitchen's count."""
    obs, _ = env.reset(seed=seed)
    for action in perturbed_start(seed, perturb_start):
        obs, *_ = env.step(action)
    control = references.flat_bc_actor(library, task)  # chunked and ensembled, as the skills run
    first: list[str] = []  # in the order they were first completed
    for _ in range(EPISODE_STEPS - perturb_start):
        obs, _, _, truncated, _ = env.step(control(obs["observation"]))
        now = within(env.unwrapped.data.qpos, order)
        first += [n for n in now if n not in first]
        if len(now) == len(order) or truncated:
            break
    at_end = within(env.unwrapped.data.qpos, order)
    ends = [(n, [n]) for n in first]
    return {"completed": strictly_done(order, ends, at_end), "kitchen": [n for n in order if n in first]}


def flat_bc_runs(
    library, references, order: Sequence[str], seeds: Sequence[int], perturb_start: int
) -> list[dict]:
    """Flat BC conditioned on `nearest_task`, from each seed's start, for `order`."""
    env = make_kitchen(EPISODE_STEPS, tasks_to_complete=[])
    task = nearest_task(library.tasks, order)
    out = [flat_bc_episode(library, references, env, task, seed, perturb_start, order) for seed in seeds]
    env.close()
    return out


_loaded: dict[tuple[str, str], object] = {}

#: What a player plays: `player(files, order, seeds, setting) -> one record per seed`.
Player = Callable[["WorkerFiles", Sequence[str] | str, Sequence[int], Setting], list[dict]]


def play_in_worker(
    player: str | Player,
    library_path: str | None,
    references_path: str | None,
    order: Sequence[str] | str,
    seeds: Sequence[int],
    setting: Setting = Setting(),
) -> list[dict]:
    """`player` (one of `PLAYERS` or a player function) on `order` from each of `seeds`, the
    files loaded once per process; `references_path` is the references folder ("paper",
    "flat_bc") or another player's file (a high-level policy's folder)."""
    play = PLAYER_RUNS[player] if isinstance(player, str) else player
    return play(WorkerFiles(library_path, references_path), order, seeds, setting)


class WorkerFiles:
    """The files a player reads, each loaded once per worker process (`_loaded`)."""

    def __init__(self, library_path: str | None, references_path: str | None):
        self.library_path, self.references_path = library_path, references_path

    @staticmethod
    def once(kind: str, path: str, make: Callable[[], object]):
        """`make()` the first time this process asks for (`kind`, `path`), then the same object."""
        if (kind, path) not in _loaded:
            _loaded[kind, path] = make()
        return _loaded[kind, path]

    def library(self) -> SkillLibrary:
        return self.once("library", self.library_path, lambda: SkillLibrary.load(self.library_path))

    def references(self) -> PolicyReferences:
        path = self.references_path
        return self.once("references", path, lambda: PolicyReferences.load(path))

    def paper_library(self) -> SkillLibrary:
        """The library with the paper's policy: one object, so its run-time folding is done once."""
        key = f"{self.library_path} with {self.references_path}"
        return self.once("paper", key, lambda: self.references().paper_library(self.library()))


def _experts(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    return expert_runs(order, seeds, setting.perturb_start)


def _skills(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    return skill_runs(files.library(), order, seeds, setting.perturb_start, setting.approach)


def _canonical(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    library = files.library()
    program = library.canonical_sequences[order]
    return skill_runs(library, parse_task(order), seeds, setting.perturb_start, setting.approach, program)


def _paper(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    return skill_runs(files.paper_library(), order, seeds, setting.perturb_start, approach=None)


def _flat_bc(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    return flat_bc_runs(files.library(), files.references(), order, seeds, setting.perturb_start)


def _random_skills(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    library = files.library()
    n = library.n_skills
    return chooser_runs(library, lambda _, rng: int(rng.integers(n)), order, seeds, setting.perturb_start)


#: The players named by a string, by their names.
PLAYER_RUNS: dict[str, Player] = {
    "skills": _skills,
    "canonical": _canonical,
    "paper": _paper,
    "flat_bc": _flat_bc,
    "experts": _experts,
    "random_skills": _random_skills,
}
PLAYERS = tuple(PLAYER_RUNS)


@contextlib.contextmanager
def worker_pool(pool: Executor | None = None, backend: Backend | None = None) -> Iterator[Executor]:
    """`pool` if given, else a pool of `backend`'s workers (default: one local process per
    core), shut down on exit."""
    if pool is not None:
        yield pool
        return
    with (backend or Backend()).pool() as own:
        yield own


def fan_out(
    pool: Executor,
    player: str | Player,
    library_path,
    orders: Sequence[Sequence[str] | str],
    seeds: Sequence[int],
    setting: Setting = Setting(),
    references=None,
    on_episode: Callable[[], None] | None = None,
) -> list[list[dict]]:
    """`player`'s runs of every order from every seed, per order in the seeds' order.

    Each order's seeds are cut into one chunk per worker, so that a few orders still keep
    every worker busy; `on_episode` is called once per episode as the chunks come back."""
    if isinstance(player, str) and player not in PLAYERS:
        raise ValueError(f"player must be one of {PLAYERS} or a player function, got {player!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        return [[] for _ in orders]
    chunks = [list(c) for c in np.array_split(seeds, min(len(seeds), pool_workers(pool)))]
    jobs = [(i, chunk) for i in range(len(orders)) for chunk in chunks]
    work = partial(
        play_in_worker,
        player,
        None if library_path is None else str(library_path),
        None if references is None else str(references),
        setting=setting,
    )
    out: list[list[dict]] = [[] for _ in orders]
    done = pool.map(work, [orders[i] for i, _ in jobs], [[int(s) for s in chunk] for _, chunk in jobs])
    for (i, _), runs in zip(jobs, done, strict=True):
        out[i] += runs
        for _ in range(len(runs) if on_episode else 0):
            on_episode()
    return out
