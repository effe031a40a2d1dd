"""Compositions a user will try: random orders of four subtasks that no demonstration had.

    python benchmarks/random_orders.py [--library PATH] [--orders 20] [--episodes 20]
        [--perturb-start 8] [--draw-seed 2026] [--out out/random_orders]

Every order of four distinct subtasks the scripted experts can do and that is not one of the
library's own tasks is equally likely; `--orders` of them are drawn with `--draw-seed`,
never picked. Each is composed from the library's named skills in SkillEnv from perturbed
starts (seeds from 1,000,000 up, disjoint from the demonstration seeds), and the experts play
it from the very same starts, as the ceiling. Prints each order's all-four success for both
and their ratio, a summary, and writes `random_orders.json` to `--out`.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402
from handovers import in_processes, start_actions  # noqa: E402


def unseen_orders(names: list[str], seen: list[tuple[str, ...]]) -> list[tuple[str, ...]]:
    """Every order of four of `names` the experts can do, less the `seen` ones."""
    from loki_gym.experts.task import check_feasible

    out = []
    for order in itertools.permutations(names, 4):
        try:
            check_feasible(order)
        except ValueError:
            continue
        if order not in seen:
            out.append(order)
    return out


def expert_order(order: tuple[str, ...], seeds: list[int], perturb: int) -> list[int]:
    """Subtasks the experts complete in `order`, per seed, from SkillEnv's starts."""
    from loki_gym.experts.task import DemoConfig, run_episode
    from loki_gym.kitchen import completed, make_kitchen

    env = make_kitchen()
    out = []
    for seed in seeds:
        run_episode(env, order, seed, DemoConfig(), start_actions=start_actions(seed, perturb))
        out.append(sum(completed(env.unwrapped.data.qpos, n) for n in order))
    env.close()
    return out


def skill_order(library, order: tuple[str, ...], seeds: list[int], perturb: int) -> list[int]:
    """Subtasks the composed skills complete in `order`, per seed."""
    import gymnasium as gym

    from loki_gym.envs.programs import play_many

    make = partial(
        gym.make,
        "loki_gym:LokiKitchenSkills-v0",
        library=str(library.path),
        tasks_to_complete=list(order),
        perturb_start=perturb,
    )
    program = [library.skill_id(n) for n in order]
    return [len(r.completed) for r in play_many(make, program, seeds)]


def main() -> None:
    from loki_gym.data.generate import EVAL_SEED_BASE
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.kitchen import SUBTASKS, parse_task
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--orders", type=int, default=20, help="orders drawn (default 20)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per order (default 20)")
    parser.add_argument("--perturb-start", type=int, default=8)
    parser.add_argument("--draw-seed", type=int, default=2026, help="seed of the draw of orders")
    parser.add_argument("--out", default="out/random_orders", help="folder for random_orders.json")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    library = SkillLibrary.load(args.library)
    names = [n for n in SUBTASKS if n in library.skill_names]
    seen = [parse_task(t) for t in library.tasks]
    pool_of_orders = unseen_orders(names, seen)
    rng = np.random.default_rng(args.draw_seed)
    picked = [pool_of_orders[i] for i in sorted(rng.choice(len(pool_of_orders), args.orders, replace=False))]
    seeds = [EVAL_SEED_BASE + i for i in range(args.episodes)]
    print(
        f"library {library.path}: {args.orders} of {len(pool_of_orders)} unseen orders (draw seed "
        f"{args.draw_seed}), {args.episodes} episodes each, seeds {seeds[0]}-{seeds[-1]}"
    )
    start = time.perf_counter()
    experts = in_processes(expert_order, picked, seeds, args.perturb_start)
    expert_seconds = time.perf_counter() - start
    skills = [skill_order(library, order, seeds, args.perturb_start) for order in picked]
    skill_seconds = time.perf_counter() - start - expert_seconds
    rows = []
    print(f"\n{'order':60s} {'skills':>7s} {'experts':>8s} {'ratio':>6s}  skills p1..p4")
    for order, s, e in zip(picked, skills, experts, strict=True):
        s_all, e_all = float(np.mean(np.array(s) == 4)), float(np.mean(np.array(e) == 4))
        ratio = s_all / e_all if e_all else None
        levels = " ".join(f"{100 * np.mean(np.array(s) >= k):.0f}" for k in range(1, 5))
        shown = "-" if ratio is None else f"{ratio:.2f}"
        print(f"{', '.join(order):60s} {100 * s_all:6.0f}% {100 * e_all:7.0f}% {shown:>6s}  {levels}")
        rows.append(
            {"order": list(order), "skills": s, "experts": e, "skills_all": s_all, "experts_all": e_all}
        )
    s_rates = np.array([r["skills_all"] for r in rows])
    e_rates = np.array([r["experts_all"] for r in rows])
    print(
        f"\nlearned skills: {int((s_rates >= 0.8).sum())} of {len(rows)} orders at or above 80%, mean "
        f"{100 * s_rates.mean():.1f}%; experts mean {100 * e_rates.mean():.1f}%; ratio of the means "
        f"{s_rates.mean() / e_rates.mean():.2f}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "library": str(library.path),
        "draw_seed": args.draw_seed,
        "episodes": args.episodes,
        "perturb_start": args.perturb_start,
        "seeds_from": seeds[0],
        "orders": rows,
    }
    (out / "random_orders.json").write_text(json.dumps(record, indent=1))
    print(f"wrote {out / 'random_orders.json'}; experts {expert_seconds:.0f} s, skills {skill_seconds:.0f} s")


if __name__ == "__main__":
    main()
