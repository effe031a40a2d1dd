"""`loki generate`: the scripted experts -> a Minari dataset."""

from __future__ import annotations

import argparse
import time

from loki_gym.commands import options
from loki_gym.commands.options import CommandError
from loki_gym.defaults import (
    DEFAULT_TASKS,
    EPISODES_PER_TASK,
    EXPERT_ACTION_NOISE,
    PERTURB_ACTIONS,
    PERTURB_START,
    TASK_CODES,
)
from loki_gym.recording_styles import REST, STYLES

HELP = "scripted demonstrations -> a Minari dataset (~5 min for the default 150)"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "generate",
        help=HELP,
        description="Run the scripted experts in FrankaKitchen-v1 and write a Minari dataset "
        "(MINARI_DATASETS_PATH chooses where). About 2 s per episode on 2 cores.",
    )
    parser.add_argument(
        "--task",
        action="append",
        metavar="T",
        type=options.task,
        help=f"a code ({', '.join(TASK_CODES)}) or a comma-separated subtask order; repeat for more "
        f"(default: {' '.join(DEFAULT_TASKS)})",
    )
    parser.add_argument(
        "--episodes",
        type=options.count(1),
        default=EPISODES_PER_TASK,
        help=f"episodes per task (default {EPISODES_PER_TASK})",
    )
    options.add_seed(parser, "base seed of the episodes' resets (default 0)", most=None)
    options.add_dataset(parser)
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace the dataset if it exists (a folder there that is not one of ours, too, unless it is "
        "a system folder, inside a dot-folder of home or holds a source checkout)",
    )
    _add_demonstration_options(parser)
    parser.add_argument("--keep-failures", action="store_true", help="keep failed episodes, marked failed")
    options.add_backend(parser)
    options.add_quiet(parser)
    return parser


def _add_demonstration_options(parser: argparse.ArgumentParser) -> None:
    """How each demonstration is perturbed and recorded."""
    parser.add_argument(
        "--perturb-start",
        type=options.perturb_start,
        default=PERTURB_START,
        metavar="N",
        help=f"N random actions before the expert starts (default {PERTURB_START})",
    )
    parser.add_argument(
        "--perturb-actions",
        type=options.number(0),
        default=PERTURB_ACTIONS,
        metavar="SIGMA",
        help="noise on the action sent to the env (`actions`); the expert's own is kept as the "
        f"label, infos['expert_action'] (default {PERTURB_ACTIONS})",
    )
    parser.add_argument(
        "--action-noise",
        type=options.number(0),
        default=EXPERT_ACTION_NOISE,
        metavar="SIGMA",
        help=f"noise on the expert's own actions, label and sent alike (default {EXPERT_ACTION_NOISE})",
    )
    styles = "; ".join(f"{name}: {style.description}" for name, style in STYLES.items())
    parser.add_argument(
        "--handover",
        choices=list(STYLES),
        default=REST.name,
        help=f"how one subtask hands over to the next, the recording style (default {REST.name}, what "
        f"the shipped skills learn from). {styles}",
    )


def main(args: argparse.Namespace) -> None:
    from loki_gym.data.generate import GenerateConfig, generate
    from loki_gym.data.load import dataset_path
    from loki_gym.experts.task import DemoConfig

    with options.settings(args):
        config = GenerateConfig(
            tasks=tuple(args.task) if args.task else DEFAULT_TASKS,
            episodes=args.episodes,
            seed=args.seed,
            dataset_id=args.dataset_id,
            keep_failures=args.keep_failures,
            demo=DemoConfig(
                perturb_start=args.perturb_start,
                perturb_actions=args.perturb_actions,
                action_noise=args.action_noise,
                handover=args.handover,
            ),
        )
    existing = dataset_path(args.dataset_id)
    if (existing / "data").exists() and not args.force:
        raise CommandError(
            f"dataset {args.dataset_id!r} exists at {existing}; give another --dataset-id, or --force "
            "to replace it (a `loki run` made from it will notice and start again)"
        )
    start = time.perf_counter()
    summary = generate(config, progress=not args.quiet, backend=args.backend, force=args.force)
    for line in summary.lines():
        print(line)
    print(
        f"done in {time.perf_counter() - start:.0f} s; open it with minari.load_dataset({args.dataset_id!r})"
    )
