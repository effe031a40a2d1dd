"""The `loki` command (also `python -m loki_gym`): one subcommand per stage of the pipeline,
each in its own module of `loki_gym.commands`.

Exit status: 0 on success; 1 when a command fails, with a one-line message (the traceback
with `--debug` or `LOKI_DEBUG=1`); 2 for a usage error, found before any work starts; 130
or 143 when stopped by Ctrl-C or SIGTERM. Only the subcommand that runs imports the
simulator and torch, so `loki --help` answers at once.
"""

from __future__ import annotations

import argparse
import os
import sys

from loki_gym import __version__
from loki_gym.backends import BackendError
from loki_gym.commands import COMMANDS
from loki_gym.commands.options import CommandError, UsageError, backend_from_options, settings
from loki_gym.commands.recording import check_rerun
from loki_gym.stopping import clean_stop
from loki_gym.worker import import_robotics_quietly
from loki_gym.writing import remove_empty


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="loki",
        description="LOKI skill discovery on the Franka kitchen: demonstrations in, named skills out, "
        "run as the actions of a Gymnasium env.",
        epilog="Exit status: 0 success, 1 the command failed (LOKI_DEBUG=1 or --debug for the "
        "traceback), 2 usage error.",
    )
    parser.add_argument("--version", action="version", version=f"loki-gym {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback when a command fails")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        subparser = command.add_parser(sub)
        # a usage error found after parsing prints the usage too, as argparse's own do
        subparser.set_defaults(func=command.main, usage=subparser.format_usage)
    return parser


def _usage_error(args: argparse.Namespace, error: UsageError) -> int:
    """Report a usage error as argparse does (the usage, then one line) and return 2."""
    sys.stderr.write(args.usage())
    print(f"loki {args.command}: error: {error}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    debug = args.debug or os.environ.get("LOKI_DEBUG", "") not in ("", "0")
    try:
        check_rerun(args)
        if hasattr(args, "backend"):
            with settings(args):
                args.backend = backend_from_options(args)
    except UsageError as error:
        return _usage_error(args, error)
    import_robotics_quietly()
    from gymnasium.error import Error as GymnasiumError

    from loki_gym.data.generate import GenerationError

    try:
        with clean_stop(f"loki {args.command}"):
            args.func(args)
    except UsageError as error:
        if debug:
            raise
        return _usage_error(args, error)
    except (
        CommandError,
        ValueError,
        OSError,
        FloatingPointError,
        GenerationError,
        GymnasiumError,
        BackendError,
    ) as error:
        if debug:
            raise
        print(f"loki {args.command}: error: {error}", file=sys.stderr)
        return 1
    finally:
        remove_empty(getattr(args, "made_folders", []))  # a recording that was not written
    return 0


if __name__ == "__main__":
    sys.exit(main())
