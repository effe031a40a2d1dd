"""Semi-MDP discounting for stable-baselines3's off-policy learners over SkillEnv.

A SkillEnv step runs a whole skill, `info["low_level_steps"]` = k kitchen steps long, so the
value one skill step later is worth gamma^k, gamma being the discount of one kitchen step:
a long skill costs more discount than a short one, as in the options framework. SB3's DQN
reads a per-transition discount from its replay samples when the buffer gives one.

    model = DQN("MlpPolicy", env, replay_buffer_class=SemiMDPReplayBuffer,
                replay_buffer_kwargs={"gamma": 0.995})
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples


class SemiMDPReplayBuffer(ReplayBuffer):
    """`ReplayBuffer` whose samples carry `discounts` = gamma ** k per transition, k from the
    transition's `info["low_level_steps"]` (a transition without it counts as one step)."""

    def __init__(self, *args, gamma: float = 0.99, **kwargs):
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"gamma (the discount of one low-level step) must be in (0, 1], got {gamma}")
        super().__init__(*args, **kwargs)
        self.gamma = float(gamma)
        self.durations = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        self.durations[self.pos] = [max(1, int(info.get("low_level_steps", 1))) for info in infos]
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        # SB3 seeds the global generator (set_random_seed) and its own buffers draw from it.
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))  # noqa: NPY002
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices, :]
        else:
            next_obs = self.next_observations[batch_inds, env_indices, :]
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(next_obs, env),
            dones.reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
        )
        discounts = (self.gamma ** self.durations[batch_inds, env_indices]).reshape(-1, 1)
        return ReplayBufferSamples(*map(self.to_torch, data), discounts=self.to_torch(discounts))
