"""SkillEnv: the kitchen with discovered skills as actions.

    env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=["microwave", "kettle"])
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.skill_id("microwave"))

One `step(k)` runs skill k as an option (`skills.execution.SkillRun`, the executor the
offline termination score runs too): when the arm is far from every position the
demonstrations started k from (a composition whose hand-over no demonstration showed), it
first moves to the nearest of them (`Approach`); then the library's policy pi(a | s, k) acts
in FrankaKitchen-v1 until beta ends the skill (once the objects k moves have moved), the
kitchen episode ends, or `max_skill_steps` policy steps pass. The
observation is the kitchen's 59-D `observation` followed by a 7-D mask of the subtasks still
to do (in `SUBTASKS` order), so a high-level policy knows its goal. The reward is the number
of the episode's subtasks completed during the step (the kitchen's own sparse reward: a
subtask counts the first moment its object passes the threshold). The episode terminates
when a skill ends with every subtask of the task within the threshold (a skill is never cut
short because its object passed the threshold on the way); `info["within_threshold"]` says
which are, what `loki_gym.success` judges success by.

The task can change per episode: `tasks_to_complete="random"` draws four distinct subtasks
at every reset (from the reset seed: the same seed, the same task and the same start), and
`reset(options={"tasks_to_complete": [...]})` sets one episode's task on any SkillEnv; the
episode's task is in `info["tasks_to_complete"]`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from loki_gym.checks import check_counts
from loki_gym.kitchen import (
    ENV_ID,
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
from skills.execution import Approach, SkillRun
from skills.library import SkillLibrary

if TYPE_CHECKING:
    import rerun as rr

#: The library made by `loki discover` from the project's own MKSH/MBTH/MSSH demonstrations.
DEFAULT_LIBRARY = Path(__file__).resolve().parent.parent / "library" / "default"

#: SkillEnv's default approach.
DEFAULT_APPROACH = Approach()

#: `tasks_to_complete` that draws a new task at every reset, and how many subtasks it draws.
RANDOM_TASK = "random"
RANDOM_TASK_SIZE = 4


class SkillEnv(gym.Env):
    """Temporally-abstract FrankaKitchen-v1 whose actions are skill ids.

    Parameters
    ----------
    library : a skill-library folder or a loaded `SkillLibrary` (default: the shipped one).
    tasks_to_complete : subtask names, in order, one of the task codes (MKSH, MBTH, MSSH), or
        "random": four distinct subtasks drawn at every reset from its seed.
    max_kitchen_steps : low-level kitchen step limit of an episode (approaches included).
        Not `max_episode_steps`: `gym.make` takes that name for itself and wraps the env in a
        `TimeLimit` counting skills.
    max_skill_steps : low-level steps after which a skill ends even if beta never fired.
    perturb_start : random low-level actions, drawn from the reset seed, before the first skill.
    approach : how a skill started far from where it was demonstrated first gets there
        (`Approach`), or None to run every skill from wherever the arm is.
    render_mode : None or "rgb_array" (passed to the kitchen).
    rerun : None, a `rerun.RecordingStream` (set up as you like: `rr.script_setup`, a
        viewer, a server), a path ending in `.rrd` (written there when the env closes) or
        "viewer" (spawns one): the 3D kitchen every low-level step, skill spans, beta, events.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(
        self,
        library: str | os.PathLike | SkillLibrary | None = None,
        tasks_to_complete: Sequence[str] | str = "MKSH",
        max_kitchen_steps: int = EPISODE_STEPS,
        max_skill_steps: int = 300,
        perturb_start: int = 0,
        approach: Approach | None = DEFAULT_APPROACH,
        render_mode: str | None = None,
        rerun: str | os.PathLike | rr.RecordingStream | None = None,
    ):
        if isinstance(library, SkillLibrary):
            self.library = library
        else:
            self.library = SkillLibrary.load(library if library is not None else DEFAULT_LIBRARY)
        self.random_task = isinstance(tasks_to_complete, str) and tasks_to_complete == RANDOM_TASK
        self._fixed_task = () if self.random_task else parse_task(tasks_to_complete)
        self.tasks_to_complete: tuple[str, ...] = self._fixed_task
        """The current episode's subtasks (with "random", empty until the first reset)."""
        check_counts(
            "low-level steps",
            max_kitchen_steps=(max_kitchen_steps, 1),
            max_skill_steps=(max_skill_steps, 1),
        )
        # the random actions count towards the episode's steps: at least one is left for skills
        check_counts("low-level steps", perturb_start=(perturb_start, 0, max_kitchen_steps - 1))
        positions = self.library.action_positions
        read = max(self.library.scaler.keep_.max(), max(positions.dims) if positions is not None else 0)
        if self.library.env_id != ENV_ID or read >= OBS_DIM:
            raise ValueError(
                f"library {self.library.path} was made for {self.library.env_id!r} with observation indices "
                f"up to {read}; SkillEnv runs {ENV_ID} ({OBS_DIM}-D observations)"
            )
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        if approach is not None and not isinstance(approach, Approach):
            raise ValueError(f"approach must be an Approach or None, got {approach!r}")
        self.approach = approach
        self.max_skill_steps = int(max_skill_steps)
        self.perturb_start = int(perturb_start)
        self.render_mode = render_mode
        # The task can change at every reset, so reward and termination are counted here and
        # the kitchen tracks no subtask (checking all seven cost it about 1.5% of each step).
        self.kitchen = make_kitchen(int(max_kitchen_steps), render_mode=render_mode, tasks_to_complete=[])
        self.action_space = spaces.Discrete(self.library.n_skills)
        inner = self.kitchen.observation_space["observation"]
        low = np.concatenate([inner.low, np.zeros(len(SUBTASKS))]).astype(np.float64)
        high = np.concatenate([inner.high, np.ones(len(SUBTASKS))]).astype(np.float64)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._kitchen_obs = np.zeros(OBS_DIM)
        self._episode_over: bool | None = None  # None: never reset
        self._done: list[str] = []
        self._recorder = None
        self._clock = 0  # low-level steps since the recording began (its "step" timeline)
        if rerun is not None:
            from loki_gym.viz.recorder import KitchenRecorder

            self._recorder = KitchenRecorder.open(
                rerun,
                skill_names=self.library.skill_names,
                threshold=self.library.termination.config.threshold,
            )

    # -- what the env holds -------------------------------------------------------------------

    @property
    def skill_names(self) -> list[str]:
        return list(self.library.skill_names)

    @property
    def canonical_sequences(self) -> dict[str, list[int]]:
        return {t: list(s) for t, s in self.library.canonical_sequences.items()}

    @property
    def library_path(self) -> Path | None:
        return self.library.path

    def skill_id(self, name: str) -> int:
        return self.library.skill_id(name)

    # -- Gymnasium API --------------------------------------------------------------------------

    def _observation(self) -> np.ndarray:
        return with_task_mask(self._kitchen_obs, self.tasks_to_complete, self._done)

    def _completed_now(self) -> list[str]:
        return newly_completed(self.kitchen.unwrapped.data.qpos, self.tasks_to_complete, self._done)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; `options={"tasks_to_complete": ...}` sets this episode's task."""
        super().reset(seed=seed)
        task = self._episode_task(options)
        obs, _ = self.kitchen.reset(seed=seed)
        self._kitchen_obs = np.array(obs["observation"], dtype=np.float64)
        self._done = []
        self._steps = 0
        self._episode_over = False
        for _ in range(self.perturb_start):
            obs, _, _, _, _ = self.kitchen.step(random_start_action(self.np_random))
            self._steps += 1
        self._kitchen_obs = np.array(obs["observation"], dtype=np.float64)
        # Drawn after the start's random actions, so a seed starts every env the same way.
        self.tasks_to_complete = task if task is not None else self._draw_task()
        self._done += self._completed_now()
        if self._recorder is not None:
            self._recorder.flush()
            self._clock += self._steps + 1
            unwrapped = self.kitchen.unwrapped
            self._recorder.start_episode(unwrapped.model, unwrapped.data, seed, step=self._clock)
        info = {
            "tasks_to_complete": list(self.tasks_to_complete),
            "completed": list(self._done),
            "within_threshold": self._within(),
            "low_level_steps": self._steps,
        }
        return self._observation(), info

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
        skill = self._check_action(action)
        if self._episode_over is None:
            raise ResetNeeded("step() before reset(): call reset() to start an episode")
        if self._episode_over:
            raise ResetNeeded("the episode is over (terminated or truncated); call reset() first")
        self._reward, self._during = 0.0, []
        recorder = self._recorder
        if recorder is not None:
            recorder.skill_started(self._clock, skill, self.library.skill_names[skill])
        run = SkillRun(self.library, skill, self._kitchen_obs, self.approach, self.max_skill_steps)
        while not run.ended:
            approaching = run.approaching
            truncated, new = self._advance(run.action(self._kitchen_obs))
            if truncated:
                run.interrupt()
            else:
                run.advance(self._kitchen_obs, compute_beta=recorder is not None)
            self._record(skill, float("nan") if approaching else run.beta, new)
        if recorder is not None:
            recorder.flush()
        now = self._within()
        terminated = len(now) == len(self.tasks_to_complete)
        self._episode_over = terminated or truncated
        info = {
            "tasks_to_complete": list(self.tasks_to_complete),
            "skill": skill,
            "skill_name": self.library.skill_names[skill],
            "low_level_steps": run.approach_steps + run.steps,
            "approach_steps": run.approach_steps,
            "ended_by": run.ended_by,
            "beta": run.beta,
            "completed_during_skill": list(self._during),
            "completed": list(self._done),
            "within_threshold": now,
            "episode_low_level_steps": self._steps,
        }
        return self._observation(), self._reward, terminated, truncated, info

    def _within(self) -> list[str]:
        """The task's subtasks within the kitchen's threshold now."""
        return within(self.kitchen.unwrapped.data.qpos, self.tasks_to_complete)

    def _advance(self, action: np.ndarray) -> tuple[bool, list[str]]:
        """One low-level kitchen step; (truncated, subtasks it completed by the kitchen's count).
        The reward is the kitchen's: one for each of the task's subtasks done."""
        obs, _, _, truncated, _ = self.kitchen.step(action)
        self._kitchen_obs = np.array(obs["observation"], dtype=np.float64)
        self._steps += 1
        new = self._completed_now()
        self._reward += float(len(new))
        self._during += new
        self._done += new
        return bool(truncated), new

    def _record(self, skill: int, beta: float, new: list[str]) -> None:
        if self._recorder is not None:
            self._clock += 1
            self._recorder.step(self._clock, self.kitchen.unwrapped.data, skill, beta)
            if new:
                self._recorder.completed(self._clock, new)

    def _check_action(self, action) -> int:
        value = np.asarray(action)
        if value.shape not in ((), (1,)) or not np.issubdtype(value.dtype, np.integer):
            raise ValueError(
                f"action must be one integer skill id in 0..{self.library.n_skills - 1}, got {action!r}"
            )
        skill = int(value.reshape(()))
        if not self.action_space.contains(skill):
            names = ", ".join(f"{i}: {n}" for i, n in enumerate(self.library.skill_names))
            raise ValueError(f"skill id {skill} is out of range; this library has {names}")
        return skill

    def render(self):
        return self.kitchen.render()

    def close(self):
        try:
            if self._recorder is not None:
                recorder, self._recorder = self._recorder, None
                recorder.close()
        finally:
            self.kitchen.close()
            super().close()
