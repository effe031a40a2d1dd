"""The kitchen as a task: FrankaKitchen-v1 with a goal in the observation and its own reward.

`KitchenTaskEnv` is what both levels step: `SkillEnv` runs its skills in it, and a learner
without skills (the flat reference of `loki_gym.high_level`) acts in it directly with the
kitchen's 9-D joint actions. The observation is the kitchen's 59-D `observation` followed by
a 7-D mask of the subtasks still to do (in `SUBTASKS` order); the reward is the number of the
task's subtasks completed at the step (the kitchen's own sparse count: a subtask counts the
first moment its object passes the threshold); the episode terminates when every subtask of
the task has been completed, and is truncated after `max_kitchen_steps` low-level steps.

    env = KitchenTaskEnv("MKSH", perturb_start=8)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The task can change per episode: `tasks_to_complete="random"` draws four distinct subtasks
at every reset (from the reset seed, after the start's random actions: the same seed, the
same task and the same start), and `reset(options={"tasks_to_complete": [...]})` sets one
episode's task.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from loki_gym.checks import check_counts
from loki_gym.kitchen import (
    EPISODE_STEPS,
    OBS_DIM,
    SUBTASKS,
    make_kitchen,
    newly_completed,
    parse_task,
    random_start_action,
    with_task_mask,
)
from loki_gym.success import within

#: `tasks_to_complete` that draws a new task at every reset, and how many subtasks it draws.
RANDOM_TASK = "random"
RANDOM_TASK_SIZE = 4


#: Why a kitchen env refuses `copy.deepcopy`: a copy would not be the same env.
NOT_COPYABLE = (
    "a kitchen env cannot be copied faithfully (MuJoCo's simulation and the kitchen's noise "
    "generator are not copied as they run, so a copy's observations drift from the original's); "
    "make another with gym.make and the same settings, and reset both with the same seed"
)


class KitchenTaskEnv(gym.Env):
    """FrankaKitchen-v1 with the task's mask in the observation, its reward and its end.

    Parameters
    ----------
    tasks_to_complete : subtask names, in order, one of the task codes (MKSH, MBTH, MSSH), or
        "random": four distinct subtasks drawn at every reset from its seed.
    max_kitchen_steps : low-level step limit of an episode (the start's random actions included).
    perturb_start : random actions, drawn from the reset seed, before the episode's first step.
    render_mode : None or "rgb_array" (passed to the kitchen).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        tasks_to_complete: Sequence[str] | str = "MKSH",
        max_kitchen_steps: int = EPISODE_STEPS,
        perturb_start: int = 0,
        render_mode: str | None = None,
    ):
        self.random_task = isinstance(tasks_to_complete, str) and tasks_to_complete == RANDOM_TASK
        self._fixed_task = () if self.random_task else parse_task(tasks_to_complete)
        self.tasks_to_complete: tuple[str, ...] = self._fixed_task
        """The current episode's subtasks (with "random", empty until the first reset)."""
        check_counts("low-level steps", max_kitchen_steps=(max_kitchen_steps, 1))
        # the random actions count towards the episode's steps: at least one is left to act
        check_counts("low-level steps", perturb_start=(perturb_start, 0, max_kitchen_steps - 1))
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        self.perturb_start = int(perturb_start)
        self.render_mode = render_mode
        # The task can change at every reset, so reward and termination are counted here and
        # the kitchen tracks no subtask (checking all seven costs it a share of each step).
        self.kitchen = make_kitchen(int(max_kitchen_steps), render_mode=render_mode, tasks_to_complete=[])
        self.action_space = self.kitchen.action_space
        inner = self.kitchen.observation_space["observation"]
        low = np.concatenate([inner.low, np.zeros(len(SUBTASKS))]).astype(np.float64)
        high = np.concatenate([inner.high, np.ones(len(SUBTASKS))]).astype(np.float64)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._obs = np.zeros(OBS_DIM)
        self._done: list[str] = []
        self.low_level_steps = 0
        """Low-level steps of this episode so far (the start's random actions included)."""

    @property
    def completed(self) -> list[str]:
        """The task's subtasks completed so far, by the kitchen's count, in the order done."""
        return list(self._done)

    def within_threshold(self) -> list[str]:
        """The task's subtasks within the kitchen's threshold now."""
        return within(self.kitchen.unwrapped.data.qpos, self.tasks_to_complete)

    def _observation(self) -> np.ndarray:
        return with_task_mask(self._obs, self.tasks_to_complete, self._done)

    def _completed_now(self) -> list[str]:
        return newly_completed(self.kitchen.unwrapped.data.qpos, self.tasks_to_complete, self._done)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; `options={"tasks_to_complete": ...}` sets this episode's task."""
        super().reset(seed=seed)
        task = self._episode_task(options)
        obs, _ = self.kitchen.reset(seed=seed)
        self._done = []
        self.low_level_steps = 0
        for _ in range(self.perturb_start):
            obs, _, _, _, _ = self.kitchen.step(random_start_action(self.np_random))
            self.low_level_steps += 1
        self._obs = np.array(obs["observation"], dtype=np.float64)
        # Drawn after the start's random actions, so a seed starts every env the same way.
        self.tasks_to_complete = task if task is not None else self._draw_task()
        self._done += self._completed_now()
        return self._observation(), self._info([])

    def _episode_task(self, options: dict | None) -> tuple[str, ...] | None:
        """The task `options` set for this episode, or None (the env's own)."""
        if options is None:
            return None
        if not isinstance(options, dict) or set(options) - {"tasks_to_complete"}:
            raise ValueError(f"reset options may hold only 'tasks_to_complete', got {options!r}")
        if "tasks_to_complete" not in options:
            return None
        return parse_task(options["tasks_to_complete"])

    def _draw_task(self) -> tuple[str, ...]:
        if not self.random_task:
            return self._fixed_task
        picked = self.np_random.choice(len(SUBTASKS), RANDOM_TASK_SIZE, replace=False)
        return tuple(SUBTASKS[i] for i in picked)

    def step(self, action):
        obs, _, _, truncated, _ = self.kitchen.step(np.asarray(action, dtype=np.float64))
        self._obs = np.array(obs["observation"], dtype=np.float64)
        self.low_level_steps += 1
        new = self._completed_now()
        self._done += new
        terminated = len(self._done) == len(self.tasks_to_complete)
        return self._observation(), float(len(new)), terminated, bool(truncated), self._info(new)

    def _info(self, new: list[str]) -> dict:
        return {
            "tasks_to_complete": list(self.tasks_to_complete),
            "completed": list(self._done),
            "newly_completed": new,
            "low_level_steps": self.low_level_steps,
        }

    def render(self):
        if self.render_mode is None:
            raise ValueError(
                f"render() needs a render mode: make the env with render_mode in "
                f"{self.metadata['render_modes']} (it was made with None)"
            )
        return self.kitchen.render()

    def close(self):
        self.kitchen.close()
        super().close()

    def __deepcopy__(self, memo):
        raise TypeError(NOT_COPYABLE)
