"""Gymnasium envs of loki-gym; `import loki_gym` registers them."""

from __future__ import annotations

import os

import gymnasium as gym

from loki_gym.envs.kitchen_task import KitchenTaskEnv
from loki_gym.envs.skill_env import Approach, SkillEnv

__all__ = ["Approach", "KitchenTaskEnv", "SkillEnv", "make_skill_env"]


def make_skill_env(*, rerun: str | os.PathLike | None = None, **kwargs) -> gym.Env:
    """What `gym.make("LokiKitchenSkills-v0", ...)` builds: `SkillEnv(**kwargs)`, recorded to
    `rerun` (a `.rrd` path, "viewer" or a `rerun.RecordingStream`) by `RecordRerun` if given."""
    if rerun is None:
        return SkillEnv(**kwargs)
    from loki_gym.viz.record_rerun import RecordRerun

    env = SkillEnv(**(kwargs | {"trace": True}))
    try:
        return RecordRerun(env, rerun)
    except BaseException:
        env.close()
        raise


make_skill_env.metadata = SkillEnv.metadata
