"""Gymnasium envs of loki-gym; `import loki_gym` registers them."""

from loki_gym.envs.skill_env import Approach, SkillEnv

__all__ = ["Approach", "SkillEnv"]
