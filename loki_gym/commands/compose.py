"""`loki compose SUBTASKS`: any order of subtasks, by name, through the library's skills."""

from __future__ import annotations

import argparse

from loki_gym.commands import episodes, options

HELP = "play an order of subtasks, named, through the library's skills"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser("compose", help=HELP, description=HELP)
    parser.add_argument(
        "subtasks", type=options.task, help='comma-separated subtask names, e.g. "kettle,microwave"'
    )
    episodes.add_episode_options(parser)
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.envs.programs import compose_program, play

    env = episodes.make_env(args, episodes.load_library(args), args.subtasks)
    program = compose_program(env.unwrapped, env.unwrapped.tasks_to_complete)
    print(f"program: {' -> '.join(env.unwrapped.skill_names[k] for k in program)}")
    episodes.play_episodes(env, args, lambda seed: play(env, program, seed=seed))
