"""loki-gym: LOKI skill discovery on the Franka kitchen, and the skills as a Gymnasium env."""

from __future__ import annotations

import contextlib
import io
import warnings

# gymnasium-robotics prints a notice about its Adroit envs to stderr on import; it has
# nothing to do with the kitchen, so it is kept out of every `loki` command's output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

# FrankaKitchen-v1 returns its goal dict by reference, and Gymnasium's passive checker warns
# about it on every new env; loki-gym copies every observation it keeps.
warnings.filterwarnings("ignore", message=r".*share an object.*", category=UserWarning)

__version__ = "0.1.0"

import gymnasium as _gym  # noqa: E402

_gym.register(id="LokiKitchenSkills-v0", entry_point="loki_gym.envs.skill_env:SkillEnv")
