"""Semi-MDP discounting for stable-baselines3's off-policy learners over SkillEnv.

A SkillEnv step runs a whole skill, `info["low_level_steps"]` = k kitchen steps long, so the
value one skill step later is worth gamma^k, gamma being the discount of one kitchen step:
a long skill costs more discount than a short one, as in the options framework. SB3's DQN
reads a per-transition discount from its replay samples when the buffer gives one; its PPO
computes returns in its rollout buffer, which gets the durations from a callback.

    model = DQN("MlpPolicy", env, replay_buffer_class=SemiMDPReplayBuffer,
                replay_buffer_kwargs={"gamma": 0.995})
    model = PPO("MlpPolicy", env, gamma=0.995, rollout_buffer_class=SemiMDPRolloutBuffer)
    model.learn(steps, callback=RecordDurations())
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import ReplayBufferSamples


def durations(infos: list[dict[str, Any]]) -> np.ndarray:
    """Each skill step's k from its `info["low_level_steps"]` (a step without it counts as one)."""
    return np.array([max(1, int(info.get("low_level_steps", 1))) for info in infos], dtype=np.float32)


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
        self.durations[self.pos] = durations(infos)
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


class SemiMDPRolloutBuffer(RolloutBuffer):
    """`RolloutBuffer` whose returns and GAE advantages discount each step by gamma ** k, k
    its `durations` entry, which `RecordDurations` fills from the step's infos (SB3's
    on-policy loop hands the buffer no infos)."""

    def reset(self) -> None:  # SB3's __init__ calls it too
        super().reset()
        self.durations = np.ones((self.buffer_size, self.n_envs), dtype=np.float32)

    def compute_returns_and_advantage(self, last_values: th.Tensor, dones: np.ndarray) -> None:
        last_values = last_values.clone().cpu().numpy().flatten()
        last_gae_lam = 0.0
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                next_non_terminal, next_values = 1.0 - dones.astype(np.float32), last_values
            else:
                next_non_terminal, next_values = 1.0 - self.episode_starts[step + 1], self.values[step + 1]
            discount = self.gamma ** self.durations[step]
            delta = self.rewards[step] + discount * next_values * next_non_terminal - self.values[step]
            last_gae_lam = delta + discount * self.gae_lambda * next_non_terminal * last_gae_lam
            self.advantages[step] = last_gae_lam
        self.returns = self.advantages + self.values


class RecordDurations(BaseCallback):
    """Writes each skill step's duration into PPO's `SemiMDPRolloutBuffer`, and makes the value
    bootstrapped at a time limit gamma ** k of the terminal state's (SB3 adds gamma of it)."""

    def _on_step(self) -> bool:
        buffer, infos = self.model.rollout_buffer, self.locals["infos"]
        k = durations(infos)
        buffer.durations[buffer.pos] = k
        gamma = self.model.gamma
        for idx, done in enumerate(self.locals["dones"]):
            info = infos[idx]
            if done and info.get("terminal_observation") is not None and info.get("TimeLimit.truncated"):
                terminal = self.model.policy.obs_to_tensor(info["terminal_observation"])[0]
                with th.no_grad():
                    value = float(self.model.policy.predict_values(terminal)[0])
                self.locals["rewards"][idx] += (gamma ** k[idx] - gamma) * value
        return True
