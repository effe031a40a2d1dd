"""What a worker process loki-gym starts does first: import gymnasium-robotics quietly, and
end with its parent.

gymnasium-robotics prints a notice about its Adroit envs to stderr when first imported. In
a process of the user's, loki-gym leaves that alone; in the worker processes it starts to
play episodes in parallel (`loki_gym.players`, `loki_gym.backends`) the
notice would repeat once a worker, so a worker imports it silently first. This module
imports nothing of the kitchen, so unpickling a factory in a fresh worker prints nothing.
A worker also ends within a second of its parent's death (`skills.parallel.exit_with_parent`),
so killing a command with SIGKILL leaves no process behind.
"""

from __future__ import annotations

import contextlib
import io


def import_robotics_quietly() -> None:
    """Import gymnasium-robotics with its notice kept out of stderr."""
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics  # noqa: F401


def start_worker() -> None:
    """A worker's initializer: end with the parent, import gymnasium-robotics quietly."""
    from skills.parallel import exit_with_parent

    exit_with_parent()
    import_robotics_quietly()
