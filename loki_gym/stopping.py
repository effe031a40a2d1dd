"""A command stopped by Ctrl-C or `kill` ends in one line, after its clean-up has run.

SIGTERM is turned into the same interruption as Ctrl-C while the command runs, so the
`finally` blocks that remove temporary folders and staging files run for both; the
command then says it stopped and exits 130 (SIGINT) or 143 (SIGTERM), as shells expect.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread is, like Ctrl-C's KeyboardInterrupt."""


def _terminate(signum, frame) -> None:
    raise Terminated


@contextmanager
def clean_stop(prog: str) -> Iterator[None]:
    """Run the block with SIGTERM raising `Terminated`; an interruption ends the process
    with one line on stderr (finished outputs are kept, unfinished ones are not)."""
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    except KeyboardInterrupt as stop:
        name, code = ("SIGTERM", 143) if isinstance(stop, Terminated) else ("Ctrl-C", 130)
        print(
            f"{prog}: stopped by {name}; finished outputs are kept, unfinished ones are not", file=sys.stderr
        )
        raise SystemExit(code) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
