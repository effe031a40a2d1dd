"""What several commands take: argument types checked by argparse (so a bad value is a usage
error before any work), the option groups they share, and the errors a command raises."""

from __future__ import annotations

import argparse
import ast
import contextlib
import inspect
import textwrap
from collections.abc import Iterator

from loki_gym.backends import BACKENDS, Backend
from loki_gym.checks import MAX_SEED, as_option
from loki_gym.defaults import DEFAULT_DATASET_ID, EPISODE_STEPS
from loki_gym.worker import import_robotics_quietly


class CommandError(Exception):
    """A command that cannot do what was asked; its message says what to do instead."""


class UsageError(Exception):
    """Settings the command cannot take together, found before any work (exit 2)."""


@contextlib.contextmanager
def settings(args: argparse.Namespace) -> Iterator[None]:
    """Configs built in the block are the command's settings: a refusal is a usage error,
    named by the option that gave the setting."""
    try:
        yield
    except ValueError as error:
        raise UsageError(as_option(str(error), vars(args))) from None


# -- argument types -------------------------------------------------------------------------------


def count(least: int, most: int | None = None):
    """An integer >= `least` (and <= `most`, if given)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if most is not None and not least <= value <= most:
            raise argparse.ArgumentTypeError(f"must be an integer in [{least}, {most}], got {value}")
        if value < least:
            raise argparse.ArgumentTypeError(f"must be at least {least}, got {value}")
        return value

    parse.__name__ = f"integer >= {least}"
    return parse


def number(least: float, below: float | None = None):
    """A number >= `least` (and < `below`, if given)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if below is not None and not least <= value < below:
            raise argparse.ArgumentTypeError(f"must be in [{least:g}, {below:g}), got {value}")
        if value < least:
            raise argparse.ArgumentTypeError(f"must be >= {least:g}, got {value}")
        return value

    parse.__name__ = "number"
    return parse


def out_path(text: str) -> str:
    """A path to write to (an output folder or file): its name and length within the file
    system's limits and its folders free of link loops, so a bad one stops before the work."""
    from loki_gym.writing import check_path_length

    if not text:
        raise argparse.ArgumentTypeError("an empty path; give a folder or file to write")
    try:
        check_path_length(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def in_path(text: str) -> str:
    """A path to read from: not empty (an empty one would silently mean the default)."""
    if not text:
        raise argparse.ArgumentTypeError("an empty path; give a folder or file, or leave the option out")
    return text


def dataset_id(text: str) -> str:
    import_robotics_quietly()
    from loki_gym.data.load import DatasetError, check_dataset_id

    try:
        return check_dataset_id(text)
    except DatasetError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def task(text: str) -> str:
    import_robotics_quietly()
    from loki_gym.kitchen import parse_task

    try:
        parse_task(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


#: `--perturb-start`'s values: random actions within one episode.
perturb_start = count(0, EPISODE_STEPS - 1)


# -- option groups --------------------------------------------------------------------------------


def add_dataset(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--dataset-id",
        type=dataset_id,
        default=DEFAULT_DATASET_ID,
        help=f"a Minari kitchen dataset id (default {DEFAULT_DATASET_ID}); MINARI_DATASETS_PATH "
        "says where datasets live",
    )


def add_seed(parser: argparse.ArgumentParser, helptext: str, most: int | None = MAX_SEED) -> None:
    """`--seed`, bounded by `most` at parse time (None: the command's settings bound it, with
    the other settings it depends on, before any work)."""
    parser.add_argument("--seed", type=count(0, most), default=0, help=helptext)


def add_quiet(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def add_backend(parser: argparse.ArgumentParser) -> None:
    """`--backend`, `--workers` and `--address`, for every command that fans episodes out."""
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the episodes run: local processes (default) or a Ray cluster "
        '(pip install "loki-gym[ray]"); the results are the same',
    )
    parser.add_argument(
        "--workers",
        type=count(1),
        default=None,
        help="worker processes (default: one per core here; with ray, every CPU of the cluster)",
    )
    parser.add_argument(
        "--address",
        default=None,
        help="with --backend ray: an existing cluster, e.g. HOST:6379 or auto (default RAY_ADDRESS, "
        "else a Ray instance on this machine)",
    )


def backend_from_options(args: argparse.Namespace) -> Backend:
    """The `Backend` that `add_backend`'s parsed values name (ValueError if none)."""
    return Backend(args.backend, args.workers, args.address)


def field_docs(cls: type) -> dict[str, str]:
    """The docstrings written under a dataclass's fields (as tyro reads them), for `--help`."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    docs = {}
    for field, after in zip(body, body[1:], strict=False):
        if isinstance(field, ast.AnnAssign) and isinstance(field.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                docs[field.target.id] = " ".join(str(after.value.value).split())
    return docs
