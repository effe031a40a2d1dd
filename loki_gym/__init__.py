"""loki-gym: LOKI skill discovery on the Franka kitchen, and the skills as a Gymnasium env."""

from __future__ import annotations

import contextlib
import io

# gymnasium-robotics prints a notice about its Adroit envs to stderr on import; it has
# nothing to do with the kitchen, so it is kept out of every `loki` command's output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

__version__ = "0.1.0"
