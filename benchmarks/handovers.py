"""Hand-over matrix: how each skill does right after every other skill, and from the start.

    python benchmarks/handovers.py [--library PATH] [--episodes 20] [--perturb-start 8]
        [--out out/handovers]

A cell (A, B) plays skill A, then skill B, in SkillEnv from a perturbed start (random actions
drawn from the reset seed); the row "start" plays B alone. B's success is counted over the
episodes in which A completed its subtask (B done at the end). The experts play the same
pairs from the very same starts (the same seeds and start actions), as the ceiling. Pairs
the experts cannot do in that order are left out. Seeds from 1,000,000 up, disjoint from the
demonstration seeds. Prints both tables and a summary, and writes `handovers.png` (heat
maps) and `handovers.json` to `--out`.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

START = "start"


def cells(names: list[str]) -> list[tuple[str, str]]:
    """(A, B) for every skill B from the start and after every other skill A the experts can
    do before it."""
    from loki_gym.experts.task import check_feasible

    out = []
    for b in names:
        out.append((START, b))
        for a in names:
            if a == b:
                continue
            try:
                check_feasible([a, b])
            except ValueError:
                continue
            out.append((a, b))
    return out


def start_actions(seed: int, n: int) -> list[np.ndarray]:
    """The perturbed start SkillEnv plays for reset seed `seed`."""
    from loki_gym.kitchen import random_start_action

    rng = np.random.Generator(np.random.PCG64(seed))
    return [random_start_action(rng) for _ in range(n)]


def in_processes(play, cases: list, seeds: list[int], perturb: int) -> list:
    """`play(case, seeds, perturb)` for every case, in two fresh processes (the experts run
    in this process's simulator otherwise, one episode at a time)."""
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(play, cases, [seeds] * len(cases), [perturb] * len(cases)))


def expert_cell(cell: tuple[str, str], seeds: list[int], perturb: int) -> list[tuple[bool, bool]]:
    """(A done, B done at the end) of the experts for each seed."""
    from loki_gym.experts.task import DemoConfig, run_episode
    from loki_gym.kitchen import completed, make_kitchen

    a, b = cell
    order = [b] if a == START else [a, b]
    env = make_kitchen()
    out = []
    for seed in seeds:
        episode = run_episode(env, order, seed, DemoConfig(), start_actions=start_actions(seed, perturb))
        first = a == START or a in episode.completion_steps
        out.append((first, completed(env.unwrapped.data.qpos, b)))
    env.close()
    return out


def skill_cell(library, cell: tuple[str, str], seeds: list[int], perturb: int) -> list[tuple[bool, bool]]:
    """(A done by skill A, B done at the end) of the library's skills for each seed."""
    import gymnasium as gym

    from loki_gym.envs.programs import play_many

    a, b = cell
    order = [b] if a == START else [a, b]
    program = [library.skill_id(n) for n in order]
    make = partial(
        gym.make,
        "loki_gym:LokiKitchenSkills-v0",
        library=str(library.path),
        tasks_to_complete=order,
        perturb_start=perturb,
    )
    out = []
    for result in play_many(make, program, seeds):
        first = a == START or (bool(result.skills) and a in result.skills[0]["completed"])
        out.append((first, b in result.completed))
    return out


def rate(outcomes: list[tuple[bool, bool]]) -> tuple[float | None, int]:
    """B's success over the episodes where A succeeded, and how many those were."""
    given = [second for first, second in outcomes if first]
    return (float(np.mean(given)) if given else None), len(given)


def table(names: list[str], rates: dict, title: str) -> str:
    cols = [START, *names]
    width = 14
    lines = [title, f"{'skill B / after A':18s}" + "".join(f"{c[: width - 1]:>{width}s}" for c in cols)]
    for b in names:
        row = f"{b:18s}"
        for a in cols:
            value = rates.get((a, b))
            if value is None:
                row += f"{'-':>{width}s}"
            else:
                r, n = value
                row += f"{'n/a' if r is None else f'{100 * r:.0f}% ({n})':>{width}s}"
        lines.append(row)
    return "\n".join(lines)


def heat_maps(names: list[str], skills: dict, experts: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [START, *names]
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), constrained_layout=True)
    for ax, rates, title in ((axes[0], skills, "learned skills"), (axes[1], experts, "scripted experts")):
        grid = np.full((len(names), len(cols)), np.nan)
        for i, b in enumerate(names):
            for j, a in enumerate(cols):
                r = rates.get((a, b), (None, 0))[0]
                grid[i, j] = np.nan if r is None else 100 * r
        image = ax.imshow(grid, vmin=0, vmax=100, cmap="RdYlGn")
        for i in range(len(names)):
            for j in range(len(cols)):
                if not np.isnan(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.0f}", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(cols)), cols, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        ax.set_xlabel("after skill A")
        ax.set_ylabel("skill B")
        ax.set_title(f"{title}: success of B (%)")
    fig.colorbar(image, ax=axes, shrink=0.8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def summary(rates: dict) -> str:
    measured = {c: r for c, (r, _) in rates.items() if r is not None}
    values = list(measured.values())
    if not values:
        return "no cell measurable"
    failing = sorted((r, c) for c, r in measured.items() if r < 0.9)
    return (
        f"{sum(v >= 0.9 for v in values)} of {len(values)} measurable cells at or above 90% "
        f"({len(rates) - len(values)} not measurable: A never succeeded), median "
        f"{100 * statistics.median(values):.0f}%, lowest {100 * min(values):.0f}%\n  below 90%: "
        + (", ".join(f"{b} {_after(a)} {100 * r:.0f}%" for r, (a, b) in failing) or "none")
    )


def _after(a: str) -> str:
    return "from the start" if a == START else f"after {a}"


def main() -> None:
    from loki_gym.data.generate import EVAL_SEED_BASE
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per cell (default 20)")
    parser.add_argument("--perturb-start", type=int, default=8)
    parser.add_argument("--out", default="out/handovers", help="folder for handovers.png and .json")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    library = SkillLibrary.load(args.library)
    from loki_gym.kitchen import SUBTASKS

    names = [n for n in SUBTASKS if n in library.skill_names]
    todo = cells(names)
    seeds = [EVAL_SEED_BASE + i for i in range(args.episodes)]
    print(
        f"library {library.path}: {len(todo)} cells, {args.episodes} episodes each, "
        f"seeds {seeds[0]}-{seeds[-1]}"
    )
    start = time.perf_counter()
    expert_out = dict(zip(todo, in_processes(expert_cell, todo, seeds, args.perturb_start), strict=True))
    expert_seconds = time.perf_counter() - start
    skill_out = {}
    for cell in todo:
        skill_out[cell] = skill_cell(library, cell, seeds, args.perturb_start)
    skill_seconds = time.perf_counter() - start - expert_seconds
    skills = {c: rate(o) for c, o in skill_out.items()}
    experts = {c: rate(o) for c, o in expert_out.items()}
    print()
    print(table(names, skills, "learned skills: success of B (%) where A succeeded (n)"))
    print()
    print(table(names, experts, "scripted experts, same starts: success of B (%) where A succeeded (n)"))
    print(f"\nlearned skills: {summary(skills)}")
    print(f"scripted experts: {summary(experts)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    heat_maps(names, skills, experts, out / "handovers.png")
    record = {
        "library": str(library.path),
        "episodes": args.episodes,
        "perturb_start": args.perturb_start,
        "seeds_from": seeds[0],
        "cells": [
            {"after": a, "skill": b, "skills": skills[(a, b)], "experts": experts[(a, b)]} for a, b in todo
        ],
    }
    (out / "handovers.json").write_text(json.dumps(record, indent=1))
    print(f"wrote {out / 'handovers.png'} and {out / 'handovers.json'}")
    print(f"experts {expert_seconds:.0f} s, skills {skill_seconds:.0f} s")


if __name__ == "__main__":
    main()
