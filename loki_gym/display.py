"""Whether this machine shows windows: what picks MuJoCo's offscreen backend and refuses a
rerun viewer where nothing could show it. Imports nothing heavy (`import loki_gym` asks it)."""

from __future__ import annotations

import os
import sys


def has_display() -> bool:
    """False on Linux without DISPLAY or WAYLAND_DISPLAY (a server, a container, CI)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
