"""What `loki play` and `loki compose` share: the options of a SkillEnv and its episodes,
and how an episode is printed."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from loki_gym.commands import options, recording
from loki_gym.protocol import PROTOCOL


def add_episode_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--library",
        type=options.in_path,
        help="skill-library folder (default: the one shipped with loki-gym)",
    )
    parser.add_argument("--episodes", type=options.count(1), default=1, help="episodes to play (default 1)")
    options.add_seed(parser, "reset seed of the first episode (default 0)")
    parser.add_argument(
        "--perturb-start",
        type=options.perturb_start,
        default=PROTOCOL.perturb_start,
        metavar="N",
        help=f"random actions first (default {PROTOCOL.perturb_start})",
    )
    parser.add_argument(
        "--no-approach",
        action="store_true",
        help="run each skill from wherever the arm is (no approach to its demonstrated starts)",
    )
    recording.add_rerun(parser, "record the episodes to this .rrd file")


def load_library(args: argparse.Namespace):
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from skills.library import SkillLibrary

    return SkillLibrary.load(args.library or DEFAULT_LIBRARY)


def make_env(args: argparse.Namespace, library, task: str):
    """`LokiKitchenSkills-v0` on `task` with the command's library, start and recording."""
    import gymnasium as gym

    import loki_gym  # noqa: F401 - registers the env

    kwargs = {"library": library, "perturb_start": args.perturb_start}
    if args.no_approach:
        kwargs["approach"] = None
    target = recording.recording(args)
    if target is not None:
        kwargs["rerun"] = target
    env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=task, **kwargs)
    print(f"library {env.unwrapped.library_path}")
    return env


def play_episodes(env, args: argparse.Namespace, episode: Callable[[int], object]) -> None:
    """Play `args.episodes` episodes, `episode(seed)` each, printing every skill and the
    strict count beside the kitchen's; then close the env and the recording."""
    u = env.unwrapped
    wins = kitchen_wins = 0
    for seed in range(args.seed, args.seed + args.episodes):
        result = episode(seed)
        wins += result.success
        kitchen_wins += result.kitchen_success
        for s in result.skills:
            own = "its subtask done" if s["name"] in s["within"] else "its subtask not done"
            approach = f" ({s['approach_steps']} approaching)" if s.get("approach_steps") else ""
            print(f"  {s['name']:18s} {s['steps']:4d} steps{approach}, ended by {s['ended_by']:11s} {own}")
        n = len(u.tasks_to_complete)
        print(
            f"episode seed {seed}: done {len(result.completed)} of {n} "
            f"({', '.join(result.completed) or 'none'}), the kitchen counts {len(result.kitchen_completed)}; "
            f"{result.low_level_steps} low-level steps{' - success' if result.success else ''}"
        )
    if args.episodes > 1:
        print(f"success {wins}/{args.episodes} (the kitchen counts {kitchen_wins}/{args.episodes})")
    env.close()
    if args.save:
        print(f"rerun recording: {args.save} (open it with: rerun {args.save})")
    recording.teardown(args)
