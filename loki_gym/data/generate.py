"""Scripted demonstrations -> a standard Minari dataset, written atomically.

Each kept episode becomes one Minari episode with
- `seed`: the seed of its env reset (replaying its actions from that reset reproduces it);
- `success`: whether every subtask was completed in order (False only with `keep_failures`;
  a failed episode also ends truncated rather than terminated);
- `options`: the weak task label, ``{"task": "MKSH", "subtasks": "microwave,kettle,..."}``;
- `infos["subtask_index"]` (T+1 ints): ground truth, the position in the task of the subtask
  the expert was working on at each observation (-1 during a perturbed start);
- `infos["completed"]` (T+1, 7 bools, in `SUBTASKS` order): ground truth, which subtasks
  count as done at each observation, by the env's own rule;
- `actions` (T, 9): the actions sent to the env, as Minari and D4RL mean them (replayed from
  the episode's seed they reproduce its observations);
- `infos["expert_action"]` (T+1, 9): the expert's own action for the step that led to each
  observation (row 0 is zeros), the label behaviour cloning learns from; it differs from
  `actions` only with `perturb_actions` (DART), whose noise is on what was sent. The
  dataset's metadata names it (`action_labels`: "infos/expert_action"), and so does its
  description;
- metadata `handover`: the recording style's name (`loki_gym.recording_styles`: "rest",
  the arm back at the kitchen's start posture after every subtask, or "direct", straight on
  to the next object as people record), also in the description.
Discovery reads only observations, the labels and the task label (`loki_gym.data.load`);
the annotations are there for evaluation, through `loki_gym.data.truth`.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import warnings
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import minari
import numpy as np
from minari.data_collector.episode_buffer import EpisodeBuffer
from minari.dataset.minari_dataset import parse_dataset_id
from minari.namespace import create_namespace, list_local_namespaces
from tqdm.auto import tqdm

from loki_gym.backends import Backend
from loki_gym.checks import check_counts
from loki_gym.data.load import (
    ACTION_LABELS,
    EXPERT_ACTION,
    DatasetError,
    check_dataset_id,
    dataset_path,
)
from loki_gym.data.truth import completion_matrix
from loki_gym.defaults import (
    DEFAULT_DATASET_ID,
    DEFAULT_TASKS,
    EPISODES_PER_TASK,
    PERTURB_ACTIONS,
    PERTURB_START,
)
from loki_gym.experts.task import EXPERTS_REVISION, DemoConfig, Episode, check_feasible, run_episode
from loki_gym.kitchen import SUBTASKS, completed, make_kitchen, parse_task, qpos_from_observation, task_label
from loki_gym.protocol import PROTOCOL
from loki_gym.recording_styles import METADATA_KEY, RecordingStyle, recording_style
from loki_gym.writing import claim, write_folder

#: Seeds of task i, attempt j are `seed + SEED_STRIDE * i + j`; evaluation uses seeds from
#: `PROTOCOL.seeds_from` on, so it never meets a demonstration's start.
SEED_STRIDE = 1000
#: What a Minari dataset's folder holds (its marker) and what it is, for the write guards.
DATASET_FOLDER = ("data", "Minari dataset")
#: What a dataset folder this project wrote holds (Minari's own layout).
DATASET_FILES = {"data"}
#: The `author` of the datasets this project writes: the mark that makes one replaceable.
AUTHOR = "loki-gym"


def written_here(folder: Path) -> bool:
    """Whether the dataset folder `folder` was written by this project (its metadata's
    author), so that `generate` may replace it; another's dataset, D4RL's say, is kept."""
    try:
        metadata = json.loads((folder / "data" / "metadata.json").read_text())
    except (OSError, ValueError):
        return False
    author = metadata.get("author") if isinstance(metadata, dict) else None
    return author == AUTHOR or author == [AUTHOR]  # Minari keeps authors as a list


class GenerationError(RuntimeError):
    """The experts could not record the episodes asked for; nothing was written."""


@dataclass(frozen=True)
class GenerateConfig:
    """What to demonstrate and how."""

    tasks: tuple[str, ...] = DEFAULT_TASKS
    """Task codes or comma-separated subtask orders."""
    episodes: int = EPISODES_PER_TASK
    """Kept episodes per task (with `keep_failures`: attempts per task)."""
    seed: int = 0
    dataset_id: str = DEFAULT_DATASET_ID
    demo: DemoConfig = field(
        default_factory=lambda: DemoConfig(perturb_start=PERTURB_START, perturb_actions=PERTURB_ACTIONS)
    )
    """DART-style: each episode starts from 8 random actions and the executed arm actions
    carry noise of std 0.1 while the expert's clean action is recorded, so the policies see
    how the expert recovers from states off its path (clean demonstrations make skills that
    complete no task of four in closed loop)."""
    keep_failures: bool = False
    """Keep failed attempts too (marked `success: False`), to measure the experts from the data."""
    max_attempts: int = 4
    """At most this many attempts per wanted episode before giving up on a task."""

    def __post_init__(self) -> None:
        check_dataset_id(self.dataset_id)
        for subtasks in map(parse_task, self.tasks):
            check_feasible(subtasks)
        check_counts(episodes=(self.episodes, 1), max_attempts=(self.max_attempts, 1, PROTOCOL.seeds_from))
        room = PROTOCOL.seeds_from - SEED_STRIDE * (len(self.tasks) - 1)  # reset seeds the last task may take
        try:
            check_counts(episodes=(self.episodes, 1, max(1, room // self.max_attempts)))
            span = SEED_STRIDE * (len(self.tasks) - 1) + self.episodes * self.max_attempts
            check_counts(seed=(self.seed, 0, PROTOCOL.seeds_from - span))
        except ValueError as error:
            raise ValueError(
                f"{error}: every reset seed the attempts may take stays below the evaluation seeds, "
                f"{PROTOCOL.seeds_from} and up ({self.max_attempts} attempts an episode, tasks "
                f"{SEED_STRIDE} seeds apart)"
            ) from None


def style_config(style: RecordingStyle) -> GenerateConfig:
    """How the benchmarks' dataset of `style` is generated (`loki generate --handover NAME
    --episodes N --dataset-id ID`; the "rest" one is the main job's)."""
    demo = DemoConfig(perturb_start=PERTURB_START, perturb_actions=PERTURB_ACTIONS, handover=style.name)
    return GenerateConfig(episodes=style.episodes_per_task, dataset_id=style.dataset_id, demo=demo)


@dataclass
class GenerateSummary:
    """What a generation run produced."""

    dataset_id: str
    path: Path
    kept: int = 0
    discarded: int = 0
    steps: int = 0
    attempts_by_subtask: Counter = field(default_factory=Counter)
    successes_by_subtask: Counter = field(default_factory=Counter)
    kept_by_task: Counter = field(default_factory=Counter)
    buffers: list[EpisodeBuffer] = field(default_factory=list, repr=False)
    successes: list[bool] = field(default_factory=list, repr=False)

    def lines(self) -> list[str]:
        out = [
            f"dataset {self.dataset_id} at {self.path}",
            f"episodes kept {self.kept}, discarded {self.discarded} (failed a subtask), steps {self.steps}",
        ]
        out += [f"  {task}: {n} episodes" for task, n in self.kept_by_task.items()]
        out.append("per-subtask success over all attempts:")
        for name in SUBTASKS:
            n = self.attempts_by_subtask[name]
            if n:
                ok = self.successes_by_subtask[name]
                out.append(f"  {name:14s} {ok}/{n} ({100 * ok / n:.1f}%)")
        return out


def episode_buffer(episode: Episode, episode_id: int) -> EpisodeBuffer:
    """A Minari episode buffer from whole-episode arrays (no jax, no DataCollector needed)."""
    obs = episode.observations
    observations = {
        "observation": np.stack([o["observation"] for o in obs]),
        "achieved_goal": {k: np.stack([o["achieved_goal"][k] for o in obs]) for k in obs[0]["achieved_goal"]},
        "desired_goal": {k: np.stack([o["desired_goal"][k] for o in obs]) for k in obs[0]["desired_goal"]},
    }
    n = len(episode)
    terminations = np.zeros(n, dtype=bool)
    truncations = np.zeros(n, dtype=bool)
    if n:
        terminations[-1] = episode.success
        truncations[-1] = not episode.success
    labels = np.zeros((n + 1, 9))
    labels[1:] = np.asarray(episode.actions, dtype=np.float64)
    infos = {
        "subtask_index": np.asarray(episode.subtask_index, dtype=np.int64),
        "completed": completion_matrix(observations["observation"]),
        EXPERT_ACTION: labels,
    }
    return EpisodeBuffer(
        id=episode_id,
        seed=episode.seed,
        options={"task": episode.task, "subtasks": ",".join(episode.subtasks)},
        observations=observations,
        actions=np.asarray(episode.executed, dtype=np.float64).reshape(n, 9),
        rewards=list(np.asarray(episode.rewards, dtype=np.float64)),
        terminations=list(terminations),
        truncations=list(truncations),
        infos=infos,
    )


def generate(
    config: GenerateConfig | None = None,
    progress: bool = True,
    backend: Backend | None = None,
    force: bool = False,
) -> GenerateSummary:
    """Run the experts and write the dataset `config.dataset_id`, replacing an older one
    that this project wrote; any other folder there only with `force` (`check_writable`).

    Episodes are recorded by `backend`'s workers (default: one process per core here; one
    worker records in this process); the dataset is the same for any back end and number of
    workers. Nothing is written where Minari looks until the whole dataset is complete: it
    is built in a hidden folder beside the datasets and moved into place at the end.
    """
    config = config or GenerateConfig()
    final = dataset_path(config.dataset_id)
    need = config.episodes * len(config.tasks) * 2**20
    # A second writer of this id is refused at once, and a full disk before the recording.
    guard = dict(contents=DATASET_FILES, force=force, is_own=written_here)
    with claim(final, *DATASET_FOLDER, DatasetError, need=need, **guard):
        summary = _record_all(config, final, progress, backend or Backend())
        namespace = parse_dataset_id(config.dataset_id)[0]
        if namespace is not None and namespace not in list_local_namespaces():
            create_namespace(namespace)
        build = partial(_write_dataset, config, summary.buffers, summary.successes)
        write_folder(final, build, *DATASET_FOLDER, DatasetError, **guard)
    return summary


def _record_all(config: GenerateConfig, final: Path, progress: bool, backend: Backend) -> GenerateSummary:
    tasks = [parse_task(t) for t in config.tasks]
    summary = GenerateSummary(dataset_id=config.dataset_id, path=final)
    buffers, successes = summary.buffers, summary.successes
    bar = tqdm(total=config.episodes * len(tasks), desc="demonstrations", unit="ep", disable=not progress)
    try:
        with _recorders(backend, config.demo) as (record, n_workers):
            for i, subtasks in enumerate(tasks):
                first = config.seed + SEED_STRIDE * i
                seeds = iter(range(first, first + config.episodes * config.max_attempts))
                kept = 0
                while kept < config.episodes and (batch := _batch(seeds, config.episodes - kept, n_workers)):
                    # Attempts run in batches but are judged in seed order: the dataset does
                    # not depend on the number of workers.
                    for episode in record(subtasks, batch):
                        if kept == config.episodes:
                            break
                        _count(summary, episode)
                        if not (episode.success or config.keep_failures):
                            summary.discarded += 1
                            continue
                        buffers.append(episode_buffer(episode, len(buffers)))
                        successes.append(episode.success)
                        kept += 1
                        summary.kept_by_task[episode.task] += 1
                        summary.steps += len(episode)
                        bar.update(1)
                        bar.set_postfix(discarded=summary.discarded)
                if kept < config.episodes:
                    raise GenerationError(
                        f"task {task_label(subtasks)}: only {kept} of {config.episodes} episodes "
                        f"succeeded in {config.episodes * config.max_attempts} attempts; nothing was written"
                    )
    finally:
        bar.close()
    summary.kept = len(buffers)
    return summary


def _batch(seeds: Iterator[int], wanted: int, n_workers: int) -> list[int]:
    """The next attempts' seeds: as many as still wanted, rounded up to fill every worker."""
    return list(itertools.islice(seeds, n_workers * -(-wanted // n_workers)))


_worker_env = None


def _record_one(job: tuple[list[str], int, DemoConfig]) -> Episode:
    """One demonstration in a worker process, in the env that worker keeps."""
    global _worker_env
    subtasks, seed, demo = job
    if _worker_env is None:
        _worker_env = make_kitchen(max_steps=demo.max_steps)
    return run_episode(_worker_env, subtasks, seed, demo)


@contextmanager
def _recorders(
    backend: Backend, demo: DemoConfig
) -> Iterator[tuple[Callable[[list[str], list[int]], Iterator[Episode]], int]]:
    """(a function recording one episode per seed, yielded in seed order as each is done so
    the progress bar moves with them; how many run at once): in this process for one local
    worker, else in `backend`'s pool (each worker with its own kitchen)."""
    if backend.name == "local" and backend.workers == 1:
        env = make_kitchen(max_steps=demo.max_steps)
        try:
            yield (lambda subtasks, seeds: (run_episode(env, subtasks, s, demo) for s in seeds)), 1
        finally:
            env.close()
        return
    with backend.pool() as pool:
        yield (
            (lambda subtasks, seeds: pool.map(_record_one, [(subtasks, s, demo) for s in seeds])),
            pool.workers,
        )


def _count(summary: GenerateSummary, episode: Episode) -> None:
    final = episode.observations[-1]["observation"]
    qpos = qpos_from_observation(final[None])[0]
    previous = -1
    for name in episode.subtasks:
        summary.attempts_by_subtask[name] += 1
        step = episode.completion_steps.get(name)
        if step is not None and step > previous and completed(qpos, name):
            summary.successes_by_subtask[name] += 1
            previous = step
        else:
            break  # later subtasks of a failed chain are not attempted from a fair state


@contextmanager
def _datasets_path(path: Path) -> Iterator[None]:
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            del os.environ["MINARI_DATASETS_PATH"]
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _write_dataset(
    config: GenerateConfig, buffers: Sequence[EpisodeBuffer], successes: Sequence[bool], folder: Path
) -> None:
    """Write the dataset's files into the new `folder` (Minari writes under a datasets
    folder of its own, made inside `folder` and emptied into it)."""
    root = folder / ".minari"
    env = make_kitchen(max_steps=config.demo.max_steps)
    try:
        with _datasets_path(root), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*(author_email|eval_env).*")
            dataset = minari.create_dataset_from_buffers(
                dataset_id=config.dataset_id,
                buffer=list(buffers),
                env=env,
                algorithm_name="loki-gym scripted experts",
                author=AUTHOR,
                code_permalink="https://github.com/loki-gym/loki-gym",
                description=describe(config),
                requirements=["gymnasium-robotics==1.4.2", "mujoco>=3.3,<3.12"],
            )
            dataset.storage.update_episode_metadata(
                [{"success": bool(ok)} for ok in successes], range(len(buffers))
            )
            dataset.storage.update_metadata(
                {ACTION_LABELS: f"infos/{EXPERT_ACTION}", METADATA_KEY: config.demo.handover}
            )
    finally:
        env.close()
    for part in (root / config.dataset_id).iterdir():
        part.rename(folder / part.name)
    shutil.rmtree(root)


def describe(config: GenerateConfig) -> str:
    """The dataset's description: what it holds and how it was made (`loki run` reuses a
    dataset only if its description is what its config would write)."""
    tasks = ", ".join(task_label(parse_task(t)) for t in config.tasks)
    demo = config.demo
    return (
        f"Scripted FrankaKitchen-v1 demonstrations by loki-gym's experts (revision {EXPERTS_REVISION}): "
        f"{config.episodes} per task of {tasks}; "
        f"seed {config.seed}; perturb_start {demo.perturb_start}; action_noise {demo.action_noise}; "
        f"perturb_actions {demo.perturb_actions}. "
        f"{recording_style(demo.handover).description} "
        "`actions` are the actions sent to the env; the expert's own action for each step (the "
        f"behaviour-cloning label) is in infos['{EXPERT_ACTION}'] (row t+1 for action t). "
        "Weak task label in each episode's options; "
        "ground truth in infos['subtask_index'] and infos['completed']."
    )
