"""SkillEnv: the kitchen with discovered skills as actions.

    env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=["microwave", "kettle"])
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.unwrapped.skill_id("microwave"))

One `step(k)` runs skill k as an option (`skills.execution.SkillRun`, the executor the
offline termination score runs too) in the flat kitchen task env (`KitchenTaskEnv`, which a
learner without skills steps directly): the arm first moves to the most typical start the
demonstrations gave k (of the demonstrated context nearest where it is) and settles there
(`Approach`), its hand carried in a straight line first (`HandTransit`); then the library's
policy pi(a | s, k) acts until beta ends the skill (once the objects k moves have moved),
the kitchen episode ends, or `max_skill_steps` policy steps pass. The observation is the
task env's: the kitchen's 59-D `observation` followed by a 7-D mask of the subtasks still to
do (in `SUBTASKS` order), so a high-level policy knows its goal. The reward is the number of
the episode's subtasks completed during the step (the kitchen's own sparse reward: a subtask
counts the first moment its object passes the threshold). The episode terminates when a
skill ends with every subtask of the task within the threshold (a skill is never cut short
because its object passed the threshold on the way); `info["within_threshold"]` says which
are, what `loki_gym.success` judges success by.

The task can change per episode: `tasks_to_complete="random"` draws four distinct subtasks
at every reset (from the reset seed: the same seed, the same task and the same start), and
`reset(options={"tasks_to_complete": [...]})` sets one episode's task on any SkillEnv; the
episode's task is in `info["tasks_to_complete"]`.

With `trace=True` every step's info also holds what happened at each of its low-level steps
(`info["low_level"]`: the kitchen's joint positions, beta, the subtasks completed), which
`loki_gym.viz.record_rerun.RecordRerun` draws in rerun.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from loki_gym.checks import check_counts
from loki_gym.envs.hand_transit import StraightHandMove
from loki_gym.envs.kitchen_task import NOT_COPYABLE, KitchenTaskEnv
from loki_gym.kitchen import ENV_ID, EPISODE_STEPS, OBS_DIM
from loki_gym.motion.scene import Scene
from skills.execution import Approach, SkillRun
from skills.library import SkillLibrary

#: The library made by `loki discover` from the project's own MKSH/MBTH/MSSH demonstrations.
DEFAULT_LIBRARY = Path(__file__).resolve().parent.parent / "library" / "default"

#: SkillEnv's default approach.
DEFAULT_APPROACH = Approach()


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
    perturb_start : random low-level actions, drawn from the reset seed, before the first skill;
        0 (the kitchen's own start) unless asked: the figures use `PROTOCOL.perturb_start`.
    approach : how a skill first gets to where it was demonstrated to start (`Approach`,
        the hand carried by `HandTransit` first), or None to run every skill from wherever
        the arm is.
    render_mode : None or "rgb_array" (passed to the kitchen).
    trace : also return every low-level step of a skill in `info["low_level"]` (beta is then
        computed at every policy step, not only where the skill may end): what
        `loki_gym.viz.record_rerun.RecordRerun` draws.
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
        trace: bool = False,
    ):
        if isinstance(library, SkillLibrary):
            self.library = library
        else:
            self.library = SkillLibrary.load(library if library is not None else DEFAULT_LIBRARY)
        check_counts("low-level steps", max_skill_steps=(max_skill_steps, 1))
        positions = self.library.action_positions
        read = max(self.library.scaler.keep_.max(), max(positions.dims) if positions is not None else 0)
        if self.library.env_id != ENV_ID or read >= OBS_DIM:
            raise ValueError(
                f"library {self.library.path} was made for {self.library.env_id!r} with observation indices "
                f"up to {read}; SkillEnv runs {ENV_ID} ({OBS_DIM}-D observations)"
            )
        if approach is not None and not isinstance(approach, Approach):
            raise ValueError(f"approach must be an Approach or None, got {approach!r}")
        self.approach = approach
        self.max_skill_steps = int(max_skill_steps)
        self.trace = bool(trace)
        self.task_env = KitchenTaskEnv(tasks_to_complete, max_kitchen_steps, perturb_start, render_mode)
        """The flat kitchen task env the skills act in."""
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(self.library.n_skills)
        self.observation_space = self.task_env.observation_space
        self._kitchen_obs = np.zeros(OBS_DIM)
        self._episode_over: bool | None = None  # None: never reset
        self._scene: Scene | None = None  # the kitchen's kinematics, for `HandTransit`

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

    @property
    def tasks_to_complete(self) -> tuple[str, ...]:
        """The current episode's subtasks (with "random", empty until the first reset)."""
        return self.task_env.tasks_to_complete

    @property
    def random_task(self) -> bool:
        return self.task_env.random_task

    @property
    def perturb_start(self) -> int:
        return self.task_env.perturb_start

    @property
    def kitchen(self) -> gym.Env:
        """The FrankaKitchen-v1 env under the task env."""
        return self.task_env.kitchen

    def skill_id(self, name: str) -> int:
        return self.library.skill_id(name)

    # -- Gymnasium API --------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; `options={"tasks_to_complete": ...}` sets this episode's task."""
        super().reset(seed=seed)
        obs, task_info = self.task_env.reset(seed=seed, options=options)
        self._kitchen_obs = obs[:OBS_DIM]
        self._episode_over = False
        info = {
            "tasks_to_complete": task_info["tasks_to_complete"],
            "completed": task_info["completed"],
            "within_threshold": self.task_env.within_threshold(),
            "low_level_steps": task_info["low_level_steps"],
        }
        return obs, info

    def step(self, action):
        skill = self._check_action(action)
        if self._episode_over is None:
            raise ResetNeeded("step() before reset(): call reset() to start an episode")
        if self._episode_over:
            raise ResetNeeded("the episode is over (terminated or truncated); call reset() first")
        reward, during = 0.0, []
        trace = LowLevelTrace() if self.trace else None
        movers = self._movers()
        run = SkillRun(self.library, skill, self._kitchen_obs, self.approach, self.max_skill_steps, movers)
        while not run.ended:
            approaching = run.approaching
            action = run.action(self._kitchen_obs)
            # The task env's own end (its subtasks done, by the kitchen's count) does not cut
            # the skill short; the episode's end is judged when the skill ends.
            obs, r, _, truncated, task_info = self.task_env.step(action)
            self._kitchen_obs = obs[:OBS_DIM]
            reward += r
            during += task_info["newly_completed"]
            if truncated:
                run.interrupt()
            else:
                run.advance(self._kitchen_obs, compute_beta=trace is not None)
            if trace is not None:
                qpos = self.kitchen.unwrapped.data.qpos
                trace.add(qpos, float("nan") if approaching else run.beta, task_info["newly_completed"])
        now = self.task_env.within_threshold()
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
            "completed_during_skill": during,
            "completed": self.task_env.completed,
            "within_threshold": now,
            "episode_low_level_steps": self.task_env.low_level_steps,
        }
        if trace is not None:
            info["low_level"] = trace.arrays()
        return obs, reward, terminated, truncated, info

    def _movers(self) -> tuple[StraightHandMove, ...]:
        """What moves the arm before the joint-space approach: the straight hand move."""
        if self.approach is None:
            return ()
        model, data = self.kitchen.unwrapped.model, self.kitchen.unwrapped.data
        if self._scene is None or self._scene.data is not data:
            self._scene = Scene(model, data)
        return (StraightHandMove(self._scene),)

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
        return self.task_env.render()

    def close(self):
        self.task_env.close()
        super().close()

    def __deepcopy__(self, memo):
        raise TypeError(NOT_COPYABLE)


class LowLevelTrace:
    """What happened at each low-level step of one skill step (`SkillEnv(trace=True)`)."""

    def __init__(self) -> None:
        self.qpos: list[np.ndarray] = []
        self.beta: list[float] = []
        self.completed: list[list[str]] = []

    def add(self, qpos: np.ndarray, beta: float, completed: list[str]) -> None:
        self.qpos.append(np.array(qpos))
        self.beta.append(beta)
        self.completed.append(list(completed))

    def arrays(self) -> dict:
        """`qpos` (n, nq) the kitchen's joint positions after each step, `beta` (n,) beta there
        (NaN while the skill approaches its start), `completed` the subtasks each step completed."""
        return {"qpos": np.stack(self.qpos), "beta": np.asarray(self.beta), "completed": self.completed}
