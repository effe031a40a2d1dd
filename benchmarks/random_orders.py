"""Compositions a user will try: random orders of four subtasks that no demonstration had.

    python benchmarks/random_orders.py [--library PATH] [--references PATH] [--orders 20] [--no-experts]
        [--episodes 20] [--perturb-start 8] [--draw-seed 2026] [--out out/random_orders]

Every order of four distinct subtasks the scripted experts can do and that is not one of the
library's own tasks is equally likely; `--orders` of them are drawn with `--draw-seed`,
never picked. Each is composed from the library's named skills in SkillEnv from perturbed
starts (seeds from 1,000,000 up, disjoint from the demonstration seeds), and the experts play
it from the very same starts, as the ceiling (`loki_gym.composition`). Success is judged
strictly (`loki_gym.success`: each subtask within the threshold when its own skill ends, in
order, still at the end); the kitchen's own count is printed beside it. With `--references`
(the `references/` folder of the library's discovery output) the paper's execution (the
library's skills with the paper's one-step policy, no approach) and flat BC (told the
library's task that begins most like the order) play the same orders and starts. Prints
each order's all-four success for all of them, the skills' ratio to the experts, a summary,
and writes the record `random_orders.json` (`benchmarks/results_page.py` reads it).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, shown_path, write_record  # noqa: E402

#: Column heads and names of the references.
COLUMNS = {"paper": "paper", "flat_bc": "flat BC"}
NAMES = {"paper": "the paper's execution (one-step policy, no approach)", "flat_bc": "flat BC (nearest task)"}


def main() -> None:
    from loki_gym.commands.options import add_backend, backend_from_options
    from loki_gym.composition import REFERENCE_PLAYERS, random_orders
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.players import worker_pool
    from loki_gym.protocol import PROTOCOL
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument(
        "--references",
        help="the discovery output's references/ folder: also play the paper's execution and flat BC",
    )
    parser.add_argument("--orders", type=int, default=20, help="orders drawn (default 20)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per order (default 20)")
    parser.add_argument("--perturb-start", type=int, default=PROTOCOL.perturb_start)
    parser.add_argument(
        "--draw-seed", type=int, default=PROTOCOL.order_draw_seed, help="seed of the draw of orders"
    )
    parser.add_argument("--out", default="out/random_orders", help="folder for the record random_orders.json")
    parser.add_argument(
        "--no-experts",
        action="store_true",
        help="skills only: the experts' ceiling depends on the starts, not the library",
    )
    add_backend(parser)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    library = SkillLibrary.load(args.library)
    start = time.perf_counter()
    with worker_pool(backend=backend_from_options(args)) as pool:
        result = random_orders(
            library,
            args.orders,
            args.episodes,
            dataclasses.replace(PROTOCOL, perturb_start=args.perturb_start, order_draw_seed=args.draw_seed),
            references=args.references,
            pool=pool,
            experts=not args.no_experts,
        )
    seconds = time.perf_counter() - start
    first, last = result["seeds"]
    print(
        f"library {library.path}: {args.orders} of {result['pool']} unseen orders (draw seed "
        f"{args.draw_seed}), {args.episodes} episodes each, seeds {first}-{last}"
    )
    refs = [who for who in REFERENCE_PLAYERS if result["orders"] and who in result["orders"][0]]
    heads = "".join(f"{COLUMNS[who]:>8s}" for who in refs)
    print(
        f"\n{'order':60s} {'skills':>7s} {'experts':>8s} {'ratio':>6s}{heads} {'kitchen':>8s}  skills p1..p4"
    )
    for row in result["orders"]:
        s_all, e_all = row["skills_all"], row.get("experts_all")
        ratio = "-" if not e_all else f"{s_all / e_all:.2f}"
        others = "".join(f"{100 * row[f'{who}_all']:7.0f}%" for who in refs)
        levels = " ".join(f"{100 * np.mean(np.array(row['skills']) >= k):.0f}" for k in range(1, 5))
        name = ", ".join(row["order"])
        kitchen = 100 * row["skills_kitchen_all"]
        experts = "-" if e_all is None else f"{100 * e_all:.0f}%"
        shares = f"{100 * s_all:6.0f}% {experts:>8s} {ratio:>6s}{others} {kitchen:7.0f}%"
        print(f"{name:60s} {shares}  {levels}")
    m = result["summary"]
    ratio = "-" if m["ratio"] is None else f"{m['ratio']:.2f}"
    ceiling = (
        "experts not played"
        if m["experts_mean"] is None
        else f"experts mean {100 * m['experts_mean']:.1f}%; ratio of the means {ratio}"
    )
    print(
        f"\nlearned skills: {m['passed']} of {m['orders']} orders at or above {m['pass_mark']:.0%}, mean "
        f"{100 * m['mean']:.1f}% (the kitchen's own count {100 * m['kitchen_mean']:.1f}%); {ceiling}"
    )
    for who in refs:
        print(f"{NAMES[who]}: mean {100 * m[f'{who}_mean']:.1f}%")
    path = write_record(
        Path(args.out) / "random_orders.json",
        "random_orders",
        {"library": shown_path(library.path)} | result,
        seconds,
    )
    print(f"wrote {path} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
