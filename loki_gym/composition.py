"""How well a skill library composes: the hand-over matrix and random unseen orders.

Both play the library's named skills in `SkillEnv` from perturbed starts (random actions
drawn from the reset seed; seeds from `EVAL_SEED_BASE` up, disjoint from every
demonstration) and the scripted experts from the very same starts, as the ceiling.

- Hand-over matrix: cell (A, B) plays skill A then skill B (row "start": B alone); B's
  success counts over the episodes in which A completed its subtask. Pairs the experts
  cannot do in that order are left out.
- Random unseen orders: every order of four distinct subtasks the experts can do and that
  is none of the library's tasks is equally likely; `n_orders` are drawn with `draw_seed`,
  never picked, and scored by all-four success. Given the discovery output's references,
  the same orders and starts are also played by the paper's execution (the library's skills
  with the paper's one-step policy, no approach) and by flat BC (conditioned on the library's
  task that begins most like the order), as references.

    from loki_gym.composition import handover_matrix, random_orders
    matrix = handover_matrix(library, episodes=20)
    orders = random_orders(library, n_orders=20, episodes=20, references="out/discovery/references")
"""

from __future__ import annotations

import itertools
import os
import statistics
from collections.abc import Callable, Sequence
from functools import partial

import gymnasium as gym
import numpy as np

from loki_gym.data.generate import evaluation_seeds
from loki_gym.envs.programs import play
from loki_gym.envs.skill_env import DEFAULT_APPROACH
from loki_gym.evaluate import flat_bc_episode
from loki_gym.experts.task import DemoConfig, check_feasible, run_episode
from loki_gym.kitchen import SUBTASKS, completed, make_kitchen, parse_task, perturbed_start
from loki_gym.worker import spawn_pool

#: The hand-over matrix's column for a skill played first.
START = "start"
#: Seed of the draw of random orders.
DRAW_SEED = 2026
#: The experts as the ceiling: SkillEnv's perturbed start, then no noise of their own.
CLEAN = DemoConfig(perturb_start=0, perturb_actions=0.0)
#: Who plays random orders beside the experts: the library's skills, then, with references,
#: the paper's execution and flat BC.
PLAYERS = ("skills", "paper", "flat_bc")
#: Low-level steps of one flat-BC episode (SkillEnv's default `max_kitchen_steps`).
FLAT_BC_STEPS = 800


def handover_cells(names: Sequence[str]) -> list[tuple[str, str]]:
    """(A, B) for every skill B from the start and after every other skill A the experts can
    do before it."""
    out = []
    for b in names:
        out.append((START, b))
        for a in names:
            if a != b and _feasible([a, b]):
                out.append((a, b))
    return out


def unseen_orders(
    names: Sequence[str], seen: Sequence[Sequence[str]], length: int = 4
) -> list[tuple[str, ...]]:
    """Every order of `length` of `names` the experts can do, less the `seen` ones."""
    seen = {tuple(s) for s in seen}
    return [o for o in itertools.permutations(names, length) if _feasible(o) and o not in seen]


def draw_orders(pool: Sequence[tuple[str, ...]], n: int, seed: int = DRAW_SEED) -> list[tuple[str, ...]]:
    """`n` orders of `pool` drawn uniformly without replacement, in the pool's order."""
    if not 1 <= n <= len(pool):
        raise ValueError(f"n_orders must be between 1 and {len(pool)} (the unseen orders), got {n}")
    rng = np.random.default_rng(seed)
    return [pool[i] for i in sorted(rng.choice(len(pool), n, replace=False))]


def expert_runs(order: Sequence[str], seeds: Sequence[int], perturb: int) -> list[dict]:
    """The experts on `order` from each seed's start: which subtasks were done at the end
    and when each was first completed."""
    env = make_kitchen()
    out = []
    for seed in seeds:
        episode = run_episode(env, order, seed, CLEAN, start_actions=perturbed_start(seed, perturb))
        done = [n for n in order if completed(env.unwrapped.data.qpos, n)]
        out.append({"completed": done, "first": order[0] in episode.completion_steps})
    env.close()
    return out


def skill_runs(
    library, order: Sequence[str], seeds: Sequence[int], perturb: int, approach=DEFAULT_APPROACH
) -> list[dict]:
    """The library's skills named `order`, one after another, from each seed's start."""
    env = gym.make(
        "loki_gym:LokiKitchenSkills-v0",
        library=library,
        tasks_to_complete=list(order),
        perturb_start=perturb,
        approach=approach,
    )
    program = [library.skill_id(n) for n in order]
    out = []
    for seed in seeds:
        result = play(env, program, seed=seed)
        first = bool(result.skills) and order[0] in result.skills[0]["completed"]
        out.append({"completed": list(result.completed), "first": first})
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


def flat_bc_runs(
    library,
    references,
    order: Sequence[str],
    seeds: Sequence[int],
    perturb: int,
    max_steps: int = FLAT_BC_STEPS,
) -> list[dict]:
    """Flat BC conditioned on `nearest_task`, from each seed's start, for `order`."""
    env = make_kitchen(max_steps, tasks_to_complete=list(order), terminate_on_tasks_completed=True)
    task = nearest_task(library.tasks, order)
    out = [
        {"completed": flat_bc_episode(library, references, env, task, seed, perturb, order)} for seed in seeds
    ]
    env.close()
    return out


_loaded: dict[tuple[str, str], object] = {}


def _runs_in_worker(
    player: str,
    library_path: str,
    references_path: str | None,
    order: Sequence[str],
    seeds: Sequence[int],
    perturb: int,
    max_steps: int = FLAT_BC_STEPS,
) -> list[dict]:
    """One of `PLAYERS` on `order` in a worker process, the files loaded once per worker
    (`max_steps`: flat BC's episode length)."""
    from skills.library import SkillLibrary
    from skills.references import PolicyReferences

    def load(kind, path, make):
        if (kind, path) not in _loaded:
            _loaded[kind, path] = make()
        return _loaded[kind, path]

    library = load("library", library_path, lambda: SkillLibrary.load(library_path))
    if player == "skills":
        return skill_runs(library, order, seeds, perturb)
    references = load("references", references_path, lambda: PolicyReferences.load(references_path))
    if player == "paper":  # one library object, so its run-time folding is done once
        paper = load(
            "paper", f"{library_path} with {references_path}", lambda: references.paper_library(library)
        )
        return skill_runs(paper, order, seeds, perturb, approach=None)
    return flat_bc_runs(library, references, order, seeds, perturb, max_steps)


def handover_matrix(
    library,
    episodes: int,
    perturb: int = 8,
    on_episode: Callable[[], None] | None = None,
    n_cells: int | None = None,
) -> dict:
    """Success of every skill B after every skill A (and from the start), skills and experts;
    with `n_cells`, of that many cells drawn at random (`DRAW_SEED`), for a quick look.

    Returns {"cells": [[A, B], ...], "skills"/"experts": [[rate or None, n], ...] in the
    cells' order, "seeds": [first, last], "summary": {"skills": ..., "experts": ...}}."""
    names = [n for n in SUBTASKS if n in library.skill_names]
    cells = handover_cells(names)
    if n_cells is not None and n_cells < len(cells):
        cells = draw_orders(cells, n_cells)
    seeds = evaluation_seeds(episodes)
    orders = [[b] if a == START else [a, b] for a, b in cells]
    runs = _play(library, orders, seeds, perturb, on_episode)
    experts, skills = runs["experts"], runs["skills"]
    result = {"cells": [list(c) for c in cells], "seeds": [seeds[0], seeds[-1]], "perturb_start": perturb}
    for who, runs in (("skills", skills), ("experts", experts)):
        result[who] = [_handover_rate(a, b, r) for (a, b), r in zip(cells, runs, strict=True)]
    result["summary"] = {who: handover_summary(result[who]) for who in ("skills", "experts")}
    return result


def handover_summary(rates: Sequence[Sequence]) -> dict:
    """Cells at or above 90% of the measurable ones (A succeeded at least once), median, lowest."""
    values = [r for r, _ in rates if r is not None]
    return {
        "cells": len(rates),
        "measurable": len(values),
        "at_least_90": sum(v >= 0.9 for v in values),
        "median": statistics.median(values) if values else None,
        "lowest": min(values) if values else None,
    }


def random_orders(
    library,
    n_orders: int,
    episodes: int,
    perturb: int = 8,
    draw_seed: int = DRAW_SEED,
    on_episode: Callable[[], None] | None = None,
    references: str | os.PathLike | None = None,
) -> dict:
    """All-four success of `n_orders` random unseen orders, skills and experts on the same
    starts (a library of fewer than four skills: orders of all of them, as many as there are),
    and with `references` (the discovery output's folder) the paper's execution and flat BC.
    Returns {"orders": [{"order", "skills", "experts", ... (subtasks done per episode),
    "skills_all", "experts_all", ... (share of episodes with all done)}], "pool": how many
    unseen orders there were, "summary": {...}}."""
    names = [n for n in SUBTASKS if n in library.skill_names]
    pool = unseen_orders(names, [parse_task(t) for t in library.tasks], min(4, len(names)))
    picked = draw_orders(pool, min(n_orders, len(pool)), draw_seed) if pool else []
    seeds = evaluation_seeds(episodes)
    orders = [list(o) for o in picked]
    runs = _play(library, orders, seeds, perturb, on_episode, references)
    rows = []
    for i, order in enumerate(picked):
        counts = {who: [len(r["completed"]) for r in played[i]] for who, played in runs.items()}
        rows.append(
            {"order": list(order)} | counts | {f"{who}_all": _all_done(order, c) for who, c in counts.items()}
        )
    return {
        "orders": rows,
        "pool": len(pool),
        "draw_seed": draw_seed,
        "seeds": [seeds[0], seeds[-1]],
        "perturb_start": perturb,
        "summary": orders_summary(rows),
    }


def orders_summary(rows: Sequence[dict]) -> dict:
    """Orders at or above 80% all-four, the mean all-four success and its ratio to the
    experts', and the references' means (`paper_mean`, `flat_bc_mean`) where they played."""
    if not rows:
        return {"orders": 0, "at_least_80": 0, "mean": None, "experts_mean": None, "ratio": None}
    skills = np.array([_all_done(r["order"], r["skills"]) for r in rows])
    experts = np.array([_all_done(r["order"], r["experts"]) for r in rows])
    out = {
        "orders": len(rows),
        "at_least_80": int((skills >= 0.8).sum()),
        "mean": float(skills.mean()),
        "experts_mean": float(experts.mean()),
        "ratio": float(skills.mean() / experts.mean()) if experts.mean() else None,
    }
    for who in PLAYERS[1:]:
        if who in rows[0]:
            out[f"{who}_mean"] = float(np.mean([_all_done(r["order"], r[who]) for r in rows]))
    return out


def _all_done(order: Sequence[str], counts: Sequence[int]) -> float:
    """Share of episodes that completed every subtask of `order` (`counts`: subtasks done)."""
    return float(np.mean(np.asarray(counts) == len(order)))


def _handover_rate(a: str, b: str, runs: Sequence[dict]) -> list:
    """[B's success over the episodes where A succeeded (None: never), how many those were]."""
    given = [b in r["completed"] for r in runs if a == START or r["first"]]
    return [float(np.mean(given)) if given else None, len(given)]


def _feasible(order: Sequence[str]) -> bool:
    try:
        check_feasible(order)
    except ValueError:
        return False
    return True


def _play(
    library,
    orders: list,
    seeds: list[int],
    perturb: int,
    on_episode: Callable | None = None,
    references: str | os.PathLike | None = None,
) -> dict[str, list]:
    """{"experts": `expert_runs`, "skills": `skill_runs`, and with `references` "paper" and
    "flat_bc"} for every order, in one pool of two fresh processes; `on_episode` is called
    once per skill episode as each order's results come back."""
    n = len(orders)
    players = PLAYERS if references is not None else PLAYERS[:1]
    refs = None if references is None else str(references)
    with spawn_pool(2) as pool:
        runs = {"experts": list(pool.map(expert_runs, orders, [seeds] * n, [perturb] * n))}
        for player in players:
            work = partial(_runs_in_worker, player, str(library.path), refs)
            runs[player] = []
            for result in pool.map(work, orders, [seeds] * n, [perturb] * n):
                runs[player].append(result)
                for _ in range(len(seeds) if on_episode and player == "skills" else 0):
                    on_episode()
    return runs
