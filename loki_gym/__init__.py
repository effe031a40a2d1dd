"""loki-gym: LOKI skill discovery on the Franka kitchen, and the skills as a Gymnasium env.

Importing registers `LokiKitchenSkills-v0` and nothing else: no output is silenced, no
warnings filter or thread count is changed for the process.
"""

from __future__ import annotations

import gymnasium as _gym

__version__ = "0.1.0"

_gym.register(id="LokiKitchenSkills-v0", entry_point="loki_gym.envs.skill_env:SkillEnv")
