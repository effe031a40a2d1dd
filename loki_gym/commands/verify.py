"""`loki verify LIBRARY OUT`: a copy of a library whose starts were each tried in closed loop."""

from __future__ import annotations

import argparse

from loki_gym.commands import options

HELP = "try each skill's demonstrated starts in closed loop; keep those that work (a library copy)"


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser("verify", help=HELP, description=HELP)
    parser.add_argument("library", type=options.in_path, help="skill-library folder to verify")
    parser.add_argument(
        "out", type=options.out_path, help="folder for the verified copy (new, empty or a library)"
    )
    parser.add_argument(
        "--episodes", type=options.count(1), default=6, help="runs per group of starts (default 6)"
    )
    return parser


def main(args: argparse.Namespace) -> None:
    from loki_gym.verify import verify_initiation
    from loki_gym.writing import claim
    from skills.library import LIBRARY_FILES, MANIFEST, LibraryError, SkillLibrary

    # the output is checked, and held against a second writer, before the closed-loop runs
    with claim(args.out, MANIFEST, "skill library", LibraryError, LIBRARY_FILES) as out:
        verified = verify_initiation(SkillLibrary.load(args.library), args.episodes)
        print(f"wrote {verified.save(out)}")
