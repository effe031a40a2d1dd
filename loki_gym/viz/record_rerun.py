"""`RecordRerun`: a wrapper that records a SkillEnv's episodes to rerun.

    env = RecordRerun(SkillEnv(library, trace=True), "episodes.rrd")
    env = gym.make("LokiKitchenSkills-v0", rerun="episodes.rrd")      # the same, made for you

Every low-level step of every skill (from the env's `info["low_level"]`, `SkillEnv(trace=True)`)
becomes the 3D kitchen at that step, the running skill's span on a timeline, beta beside its
threshold, and an event where a subtask is completed; one "step" timeline runs through all the
episodes. As Gymnasium's `RecordVideo`, it does one thing and leaves the env as it was.
"""

from __future__ import annotations

import os

import gymnasium as gym
import mujoco
import rerun as rr

from loki_gym.viz.recorder import KitchenRecorder


class RecordRerun(gym.Wrapper):
    """Records the episodes of a `SkillEnv(trace=True)` to `target`: a `rerun.RecordingStream`
    (set up as you like: `rr.script_setup`, a viewer, a server), a path ending in `.rrd`
    (written there when the env closes) or "viewer" (spawns one)."""

    def __init__(self, env: gym.Env, target: str | os.PathLike | rr.RecordingStream):
        super().__init__(env)
        skill_env = env.unwrapped
        if not getattr(skill_env, "trace", False):
            raise ValueError(
                "RecordRerun draws every low-level step from info['low_level']: make the env with "
                "trace=True (SkillEnv(..., trace=True)), or gym.make('LokiKitchenSkills-v0', rerun=...)"
            )
        self._recorder = KitchenRecorder.open(
            target,
            skill_names=skill_env.library.skill_names,
            threshold=skill_env.library.termination.config.threshold,
        )
        kitchen = skill_env.kitchen.unwrapped
        self._model = kitchen.model
        self._replay = mujoco.MjData(kitchen.model)  # each traced step's pose, for the recorder
        self._clock = 0  # low-level steps since the recording began (its "step" timeline)

    @property
    def spec(self):
        """The wrapped env's spec: `gym.make(..., rerun=...)` makes this wrapper itself (its
        spec's kwargs hold `rerun`), and a spec cannot copy a `rerun.RecordingStream`."""
        return self.env.spec

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._recorder.flush()
        self._clock += info["low_level_steps"] + 1
        kitchen = self.env.unwrapped.kitchen.unwrapped
        self._recorder.start_episode(kitchen.model, kitchen.data, seed, step=self._clock)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        trace = info["low_level"]
        self._recorder.skill_started(self._clock, info["skill"], info["skill_name"])
        for qpos, beta, completed in zip(trace["qpos"], trace["beta"], trace["completed"], strict=True):
            self._clock += 1
            self._replay.qpos[:] = qpos
            mujoco.mj_kinematics(self._model, self._replay)
            self._recorder.step(self._clock, self._replay, info["skill"], beta)
            if completed:
                self._recorder.completed(self._clock, completed)
        self._recorder.flush()
        return obs, reward, terminated, truncated, info

    def close(self):
        try:
            self._recorder.close()
        finally:
            super().close()
