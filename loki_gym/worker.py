"""The worker processes loki-gym starts itself: env factories and process pools.

gymnasium-robotics prints a notice about its Adroit envs to stderr when first imported. In
a process of the user's, loki-gym leaves that alone; in the worker processes it spawns to
play episodes in parallel (`loki_gym.envs.programs.play_many`, `spawn_pool`) the notice
would repeat once a worker, so a worker imports it silently first. This module imports
nothing of the kitchen, so unpickling a factory in a fresh worker prints nothing.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor


def _import_quietly() -> None:
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics  # noqa: F401


def spawn_pool(n_workers: int) -> ProcessPoolExecutor:
    """`n_workers` fresh (spawned) processes, gymnasium-robotics imported quietly in each."""
    return ProcessPoolExecutor(
        n_workers, mp_context=multiprocessing.get_context("spawn"), initializer=_import_quietly
    )


class QuietFactory:
    """`make()` after importing gymnasium-robotics with its stderr notice kept out."""

    def __init__(self, make: Callable):
        self.make = make

    def __call__(self):
        _import_quietly()
        return self.make()
