"""Which tasks a high-level policy trains on and which it is judged on.

A task is a set of four of the kitchen's seven subtasks (SkillEnv's observation carries the
mask of what is left, so the order is the policy's to choose): 35 sets. `split_tasks` holds
out a seeded draw of them, never trained on; `TaskSampler` gives every training episode one
of the others.

    train, held_out = split_tasks(n_held_out=10, seed=0)
    env = TaskSampler(gym.make("LokiKitchenSkills-v0", perturb_start=8), train)
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from loki_gym.kitchen import SUBTASKS, parse_task

#: Subtasks in a task.
TASK_SIZE = 4


def task_sets(size: int = TASK_SIZE) -> list[tuple[str, ...]]:
    """Every set of `size` distinct subtasks, each in the kitchen's subtask order."""
    return list(itertools.combinations(SUBTASKS, size))


def split_tasks(n_held_out: int, seed: int, size: int = TASK_SIZE) -> tuple[list, list]:
    """(training tasks, held-out tasks): `n_held_out` of `task_sets` drawn with `seed`."""
    tasks = task_sets(size)
    if not 1 <= n_held_out < len(tasks):
        raise ValueError(
            f"n_held_out must be between 1 and {len(tasks) - 1} (of {len(tasks)} tasks), got {n_held_out}"
        )
    held = set(np.random.default_rng(seed).choice(len(tasks), n_held_out, replace=False).tolist())
    return [t for i, t in enumerate(tasks) if i not in held], [t for i, t in enumerate(tasks) if i in held]


class TaskSampler(gym.Wrapper):
    """Each episode's task drawn from `tasks`, by a generator seeded with the reset's seed
    (the same seed, the same task), passed to the env as `reset(options=...)`."""

    def __init__(self, env: gym.Env, tasks: Sequence[Sequence[str] | str]):
        super().__init__(env)
        if not tasks:
            raise ValueError("tasks must name at least one task")
        self.tasks = [parse_task(t) for t in tasks]
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        task = self.tasks[int(self._rng.integers(len(self.tasks)))]
        return self.env.reset(seed=seed, options={"tasks_to_complete": list(task)} | (options or {}))
