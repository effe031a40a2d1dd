"""What a worker process loki-gym starts does first: import gymnasium-robotics quietly.

gymnasium-robotics prints a notice about its Adroit envs to stderr when first imported. In
a process of the user's, loki-gym leaves that alone; in the worker processes it starts to
play episodes in parallel (`loki_gym.envs.programs.play_many`, `loki_gym.backends`) the
notice would repeat once a worker, so a worker imports it silently first. This module
imports nothing of the kitchen, so unpickling a factory in a fresh worker prints nothing.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable


def import_quietly() -> None:
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics  # noqa: F401


class QuietFactory:
    """`make()` after importing gymnasium-robotics with its stderr notice kept out."""

    def __init__(self, make: Callable):
        self.make = make

    def __call__(self):
        import_quietly()
        return self.make()
