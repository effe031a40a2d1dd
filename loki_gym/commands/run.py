"""`loki run`: the whole method end to end, from demonstrations to a report."""

from __future__ import annotations

import argparse
import time

from loki_gym.commands import options
from loki_gym.protocol import PROTOCOL

HELP = "the whole method end to end: data, skills, policies, evaluation, report (20-40 min)"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "run",
        help=HELP,
        description="Generate (or reuse) demonstrations, discover skills, train beta and the policies, "
        "evaluate on held-out data and in closed loop, and write a report, results.json, figures and a "
        "rerun recording. Finished stages are reused when their inputs are unchanged. 20 to 40 minutes "
        "on 2 cores; --quick about 3.",
    )
    options.add_dataset(parser)
    parser.add_argument(
        "--out",
        type=options.out_path,
        default="out/run",
        help="output folder: new, empty or an earlier run's (default out/run)",
    )
    options.add_seed(parser, "seeds the split, every model and the evaluation (default 0)", most=None)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a small run (6 episodes per task, short training): about 3 minutes",
    )
    parser.add_argument(
        "--episodes", type=options.count(1), default=10, help="closed-loop episodes per task (default 10)"
    )
    parser.add_argument(
        "--composition-episodes",
        type=options.count(1),
        default=PROTOCOL.run_composition_episodes,
        help="episodes per hand-over cell and per random unseen order "
        f"(default {PROTOCOL.run_composition_episodes})",
    )
    parser.add_argument(
        "--orders", type=options.count(1), default=20, help="random unseen orders drawn (default 20)"
    )
    options.add_backend(parser)
    options.add_quiet(parser)
    return parser


def main(args: argparse.Namespace) -> None:
    start = time.perf_counter()
    from loki_gym.run import RunConfig, run

    with options.settings(args):
        config = RunConfig(
            dataset_id=args.dataset_id,
            out=args.out,
            seed=args.seed,
            quick=args.quick,
            episodes=args.episodes,
            composition_episodes=args.composition_episodes,
            orders=args.orders,
            backend=args.backend,
        )
    results = run(config, progress=not args.quiet)
    print(
        f"done in {time.perf_counter() - start:.0f} s: report {results['outputs']['report']}, "
        f"results {results['outputs']['results']}, recording {results['outputs']['recording']}"
    )
