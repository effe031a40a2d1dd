"""Closed-loop success of SkillEnv: canonical playback, the flat BC reference, given orders.

    python benchmarks/skill_env_success.py [--library PATH] [--episodes 50] [--perturb-start 8]
        [--references DIR] [--no-approach] [--orders "a,b,c,d" ...] [--out out/skill_env_success]

Every episode starts from a perturbed start (random actions drawn from the reset seed) on
seeds from 1,000,000 up, disjoint from the demonstration seeds. For each of the library's
tasks, canonical playback in SkillEnv and, with `--references`, flat BC on the same starts
(pi(a | s, task) for the same number of low-level steps); for each order given with
`--orders`, the composition of named skills (`loki_gym.evaluate.closed_loop`; random unseen
orders are `random_orders.py`'s). Success is judged strictly (`loki_gym.success`: each
subtask within the threshold when its own skill ends, in order, still at the end). Prints
all-four success, p1..p4 (share of episodes completing at least the first 1..4 subtasks so),
the kitchen's own all-four count beside, and each skill's own success (the share of its
executions that ended with the subtask it is named after within the threshold), and writes
the record `skill_env_success.json` to `--out`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, shown_path, write_record  # noqa: E402

from loki_gym.protocol import PROTOCOL  # noqa: E402


def main() -> None:
    # Imported here, not at the top: the worker processes re-import this script.
    from loki_gym import evaluate
    from loki_gym.commands.options import add_backend, backend_from_options
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY, Approach
    from loki_gym.players import worker_pool
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--perturb-start", type=int, default=PROTOCOL.perturb_start)
    parser.add_argument(
        "--references",
        metavar="DIR",
        help="a references folder (a `loki discover` output's references/) whose flat BC runs beside "
        "canonical playback on the same starts (default: none)",
    )
    parser.add_argument(
        "--no-approach",
        action="store_true",
        help="run every skill from wherever the arm is (SkillEnv(approach=None)), for the ablation",
    )
    parser.add_argument(
        "--orders", nargs="*", default=[], help="orders to compose as well (random_orders.py draws them)"
    )
    parser.add_argument("--out", default="out/skill_env_success", help="folder for the record")
    add_backend(parser)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    library = SkillLibrary.load(args.library)
    print(f"library {library.path}: skills {library.skill_names}")
    start = time.perf_counter()
    approach = None if args.no_approach else Approach()
    with worker_pool(backend=backend_from_options(args)) as pool:
        result = evaluate.closed_loop(
            library,
            args.episodes,
            dataclasses.replace(PROTOCOL, perturb_start=args.perturb_start),
            references=args.references,
            unseen=args.orders,
            approach=approach,
            pool=pool,
        )
    print(
        f"{args.episodes} episodes per row, perturbed starts ({args.perturb_start} random actions), "
        f"approach {approach}\n"
    )
    for name, row in result["rows"].items():
        if "error" in row:
            print(f"{name}: cannot compose ({row['error']})")
            continue
        levels = " ".join(f"{k} {v:4.0%}" for k, v in row.items() if k.startswith("p"))
        print(
            f"{name:60s} all {row['all']:5.1%}  {levels}  (the kitchen's own count {row['kitchen_all']:5.1%})"
        )
    print("\neach skill's own success (its named subtask within the threshold when it ended):")
    for name, s in result["skills"].items():
        print(f"  {name:18s} {s['success']:5.1%} of {s['executions']} executions")
    seconds = time.perf_counter() - start
    record = {"library": shown_path(library.path), "approach": str(approach)} | result
    path = write_record(Path(args.out) / "skill_env_success.json", "skill_env_success", record, seconds)
    print(f"\nwrote {path} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
