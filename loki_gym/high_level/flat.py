"""The flat reference: the same kitchen, tasks and reward, but raw joint actions, no skills.

`KitchenTaskEnv` is what a learner without skills faces: FrankaKitchen-v1's 9-D actions,
SkillEnv's observation (the kitchen's 59-D observation and the mask of the subtasks left),
its perturbed start (the same random actions for the same seed), its sparse reward (one per
subtask of the task done) and its end (all done, or `max_kitchen_steps` low-level steps).

    env = TaskSampler(KitchenTaskEnv(perturb_start=8), train_tasks)
    model = PPO("MlpPolicy", env).learn(low_level_steps)
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from loki_gym.kitchen import (
    OBS_DIM,
    SUBTASKS,
    make_kitchen,
    newly_completed,
    parse_task,
    random_start_action,
    with_task_mask,
)


class KitchenTaskEnv(gym.Env):
    """FrankaKitchen-v1 with SkillEnv's observation, start, reward and end; actions are raw."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        tasks_to_complete: Sequence[str] | str = "MKSH",
        perturb_start: int = 8,
        max_kitchen_steps: int = 800,
    ):
        self.tasks_to_complete = parse_task(tasks_to_complete)
        self._default_task = self.tasks_to_complete
        self.perturb_start = int(perturb_start)
        self.kitchen = make_kitchen(int(max_kitchen_steps), tasks_to_complete=[])  # counted here
        self.action_space = self.kitchen.action_space
        inner = self.kitchen.observation_space["observation"]
        low = np.concatenate([inner.low, np.zeros(len(SUBTASKS))])
        high = np.concatenate([inner.high, np.ones(len(SUBTASKS))])
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._obs = np.zeros(OBS_DIM)
        self._done: list[str] = []

    def _observation(self) -> np.ndarray:
        return with_task_mask(self._obs, self.tasks_to_complete, self._done)

    def _completed_now(self) -> list[str]:
        return newly_completed(self.kitchen.unwrapped.data.qpos, self.tasks_to_complete, self._done)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        task = (options or {}).get("tasks_to_complete")
        self.tasks_to_complete = self._default_task if task is None else parse_task(task)
        obs, _ = self.kitchen.reset(seed=seed)
        for _ in range(self.perturb_start):
            obs, *_ = self.kitchen.step(random_start_action(self.np_random))
        self._obs = np.array(obs["observation"], dtype=np.float64)
        self._done = self._completed_now()
        info = {"tasks_to_complete": list(self.tasks_to_complete), "completed": list(self._done)}
        return self._observation(), info

    def step(self, action):
        obs, _, _, truncated, _ = self.kitchen.step(np.asarray(action, dtype=np.float64))
        self._obs = np.array(obs["observation"], dtype=np.float64)
        new = self._completed_now()
        self._done += new
        terminated = all(n in self._done for n in self.tasks_to_complete)
        info = {"tasks_to_complete": list(self.tasks_to_complete), "completed": list(self._done)}
        return self._observation(), float(len(new)), terminated, bool(truncated), info

    def close(self):
        self.kitchen.close()
        super().close()
