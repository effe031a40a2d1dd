"""`loki discover`: stages 1-3 on a dataset -> a skill library and its references."""

from __future__ import annotations

import argparse
import time

from loki_gym.commands import options
from loki_gym.defaults import TEST_FRACTION

HELP = "stages 1-3: demonstrations -> a skill library (8-14 min on 2 cores)"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "discover",
        help=HELP,
        description="Fit LOKI's skill discovery and stage 3 (termination, policies) on a kitchen "
        "dataset (a held-out share of each task is only segmented, not fitted) and write an output "
        "folder: library/ (the skill library SkillEnv runs), references/ (LOKI-E, flat BC, the "
        "paper's policy), segments.json and signals.npz (every episode's segments and discovery signals).",
    )
    options.add_dataset(parser)
    parser.add_argument(
        "--out",
        type=options.out_path,
        default="out/discovery",
        help="output folder: new, empty or an earlier output, which it replaces (default out/discovery)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace --out even if it is not a discovery output (never the working directory)",
    )
    options.add_seed(parser, "seeds the split and every model (default 0)")
    parser.add_argument(
        "--test-fraction",
        type=options.number(0, below=1),
        default=TEST_FRACTION,
        help=f"share of each task's episodes held out from fitting (default {TEST_FRACTION}; 0 fits on all)",
    )
    parser.add_argument(
        "--train-per-task",
        type=options.count(1),
        default=None,
        metavar="N",
        help="fit on at most N of each task's training episodes, the first by episode id (default: all)",
    )
    options.add_quiet(parser)
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.kitchen_discovery import DiscoverConfig, discover

    start = time.perf_counter()
    with options.settings(args):
        config = DiscoverConfig(
            dataset_id=args.dataset_id,
            seed=args.seed,
            test_fraction=args.test_fraction,
            train_per_task=args.train_per_task,
        )
    model, segments, library = discover(config, args.out, progress=not args.quiet, force=args.force)
    n_test = sum(v["split"] == "test" for v in segments.values())
    print(
        f"discovered {library.n_skills} skills ({len(model.intrinsic_skills_)} shared across tasks) "
        f"from {len(segments) - n_test} episodes; {n_test} held out"
    )
    for k, name in enumerate(library.skill_names):
        print(f"  skill {k}: {name}")
    for task, seq in library.canonical_sequences.items():
        print(f"  {task}: {' -> '.join(library.skill_names[k] for k in seq)}")
    print(f"wrote {args.out} in {time.perf_counter() - start:.0f} s: the skill library is {library.path}")
