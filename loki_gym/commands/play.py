"""`loki play TASK`: canonical playback of a library task, or a high-level policy's choices."""

from __future__ import annotations

import argparse

from loki_gym.commands import episodes, options
from loki_gym.commands.options import CommandError

HELP = "canonical playback of a task's skill sequence in SkillEnv"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser("play", help=HELP, description=HELP)
    parser.add_argument(
        "task",
        help="a task the library was made from (MKSH, MBTH, MSSH for the shipped one); with "
        '--policy, any task: a code or comma-separated subtasks, e.g. "kettle,microwave"',
    )
    parser.add_argument(
        "--policy",
        type=options.in_path,
        metavar="DIR",
        help="a high-level policy folder (`loki train`): it picks the skills",
    )
    episodes.add_episode_options(parser)
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.envs.programs import canonical_program, play, play_policy

    library = episodes.load_library(args)
    if args.policy:
        from loki_gym.high_level.policy import HighLevelPolicy

        policy = HighLevelPolicy.load(args.policy)
        policy.check_library(library)
        env = episodes.make_env(args, library, args.task)
        max_skills = int(policy.settings.get("config", {}).get("max_skills", 8))
        print(f"high-level policy {args.policy}: up to {max_skills} skills an episode")
        episodes.play_episodes(env, args, lambda seed: play_policy(env, policy.act, seed, max_skills))
        return
    if args.task not in library.canonical_sequences:
        raise CommandError(
            f"the library has canonical sequences for {', '.join(library.canonical_sequences)}, not "
            f"{args.task!r}; `loki compose` plays any order of subtasks"
        )
    env = episodes.make_env(args, library, args.task)
    program = canonical_program(env.unwrapped, args.task)
    print(f"program: {' -> '.join(env.unwrapped.skill_names[k] for k in program)}")
    episodes.play_episodes(env, args, lambda seed: play(env, program, seed=seed))
