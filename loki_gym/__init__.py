"""loki-gym: LOKI skill discovery on the Franka kitchen, and the skills as a Gymnasium env.

Importing registers `LokiKitchenSkills-v0`. On a Linux machine with no display, where the
user has not set `MUJOCO_GL`, it also picks MuJoCo's offscreen backend (EGL, else OSMesa)
before MuJoCo loads, so that rendering works headless as it does on a desktop; nothing else
of the process (output, warnings, threads) is changed.
"""

from __future__ import annotations

import ctypes.util as _ctypes_util
import os as _os
import sys as _sys

from loki_gym.display import has_display as _has_display


def _headless_backend() -> str | None:
    """The offscreen OpenGL backend to use: None where there is a display, the user chose one,
    or neither EGL nor OSMesa is installed (MuJoCo then reports what is missing)."""
    if "MUJOCO_GL" in _os.environ or _has_display():
        return None
    for backend, library in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if _ctypes_util.find_library(library):
            return backend
    return None


if (_backend := _headless_backend()) is not None:
    if "mujoco" in _sys.modules:  # too late for MuJoCo to read it: say so rather than fail later
        import warnings as _warnings

        _warnings.warn(
            f"mujoco was imported before loki_gym on a machine without a display; set MUJOCO_GL={_backend} "
            "(or import loki_gym first) for rendering to work",
            stacklevel=2,
        )
    else:
        _os.environ["MUJOCO_GL"] = _backend
        if _backend == "osmesa":
            _os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import gymnasium as _gym  # noqa: E402 - after the backend is chosen

__version__ = "0.1.0"

_gym.register(id="LokiKitchenSkills-v0", entry_point="loki_gym.envs:make_skill_env")
