"""Env factories for the worker processes loki-gym starts itself.

gymnasium-robotics prints a notice about its Adroit envs to stderr when first imported. In
a process of the user's, loki-gym leaves that alone; in the worker processes it spawns to
play episodes in parallel (`loki_gym.envs.programs.play_many`) the notice would repeat once
a worker, so a worker imports it silently before it makes its env. This module imports
nothing of the kitchen, so unpickling a factory in a fresh worker prints nothing.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Callable


class QuietFactory:
    """`make()` after importing gymnasium-robotics with its stderr notice kept out."""

    def __init__(self, make: Callable):
        self.make = make

    def __call__(self):
        with contextlib.redirect_stderr(io.StringIO()):
            import gymnasium_robotics  # noqa: F401
        return self.make()
