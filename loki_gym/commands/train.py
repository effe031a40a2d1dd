"""`loki train`: one high-level policy (DQN over the skills) for every task of four.

Every setting of `loki_gym.high_level.train.TrainConfig` is an option of the same name, so
the dataclass is both the settings and the command line."""

from __future__ import annotations

import argparse
import dataclasses

from loki_gym.commands import options

HELP = "a high-level policy: DQN over the library's skills, for any task of four (about 20 min)"


def add_parser(sub) -> argparse.ArgumentParser:
    from loki_gym.high_level.config import TrainConfig

    parser = sub.add_parser(
        "train",
        help=HELP,
        description="Train one DQN over SkillEnv's skills for every task of four subtasks: training "
        "tasks drawn at random, ten held out and evaluated on seeds disjoint from training. Writes "
        "the policy (for `loki play --policy`), the learning curve and its rerun recording.",
    )
    docs = options.field_docs(TrainConfig)
    for field in dataclasses.fields(TrainConfig):
        flag = "--" + field.name.replace("_", "-")
        kind = {"int": int, "float": float, "str | None": str, "tuple[int, ...]": int}[field.type]
        value = field.default
        shown = " ".join(map(str, value)) if isinstance(value, tuple) else value
        default = "" if value is None else f"(default {shown})"
        helptext = " ".join(part for part in (docs.get(field.name, ""), default) if part)
        extra = {"nargs": "+", "metavar": "UNITS"} if field.type == "tuple[int, ...]" else {}
        parser.add_argument(flag, type=kind, default=field.default, help=helptext, **extra)
    parser.add_argument(
        "--out",
        type=options.out_path,
        default="out/high_level",
        help="output folder (default out/high_level)",
    )
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.high_level.train import TrainConfig, train

    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)}
    with options.settings(args):
        config = TrainConfig(**values | {"net_arch": tuple(values["net_arch"])})
    result = train(config, args.out)
    print(
        f"held-out tasks: all four {result['final']['all']:.0%}, subtasks {result['final']['subtasks']:.2f} "
        f"after {config.skill_steps} skill steps in {result['seconds']:.0f} s; wrote {args.out}"
    )
