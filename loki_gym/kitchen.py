"""Every fact about FrankaKitchen-v1 that loki-gym uses, in one place.

The env (gymnasium-robotics 1.4.2): 9-D joint-velocity actions in [-1, 1] (7 arm joints and
2 fingers), scaled by 2 * dt (dt = 0.08 s) and added to the observed joint positions as the
position servos' targets; a 59-D `observation`: robot joint positions (9) and velocities (9),
object joint positions (21) and velocities (20). Seven subtasks, each done when its object
joints are within `BONUS_THRESH` of their goal (the env's own rule, restated here so that
completions can be derived from any state without an env).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
)

from loki_gym.defaults import EPISODE_STEPS, TASK_CODES
from skills.features import ActionPositions

ENV_ID = "FrankaKitchen-v1"
#: Length of the kitchen's `observation` vector.
OBS_DIM = 59
#: Robot joint positions (arm and fingers): where the robot is.
ROBOT_POSITIONS = tuple(range(9))
#: Robot joint positions and velocities: the robot's own readings.
ROBOT_FEATURES = tuple(range(18))
#: Object joint positions: the world a skill acts on.
OBJECT_POSITIONS = tuple(range(18, 39))
#: Simulator qpos: robot (9) then objects (21); object qpos k is observation k + 9 + 9.
N_QPOS, N_ROBOT, N_OBJECTS = 30, 9, 21
#: The actions increment the 9 joint position targets by 2 * dt * action.
KITCHEN_ACTIONS = ActionPositions(dims=ROBOT_POSITIONS, scale=0.16)
#: Scale of the random joint velocities of a perturbed start.
PERTURB_SCALE = 0.4

#: The seven subtasks, in the order FrankaKitchen-v1 lists its goals.
SUBTASKS: tuple[str, ...] = (
    "bottom burner",
    "top burner",
    "light switch",
    "slide cabinet",
    "hinge cabinet",
    "microwave",
    "kettle",
)


def make_kitchen(max_steps: int = EPISODE_STEPS, **kwargs) -> gym.Env:
    """FrankaKitchen-v1 tracking all seven subtasks, not stopping when they are done (keyword
    arguments override, e.g. `tasks_to_complete`)."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    settings = {"tasks_to_complete": list(SUBTASKS), "terminate_on_tasks_completed": False} | kwargs
    return gym.make(
        ENV_ID,
        max_episode_steps=max_steps,
        disable_env_checker=True,  # it would only warn that the kitchen reuses its arrays
        **settings,
    )


def random_start_action(rng: np.random.Generator) -> np.ndarray:
    """One action of a perturbed start: random joint velocities and finger commands."""
    return np.concatenate([rng.uniform(-PERTURB_SCALE, PERTURB_SCALE, 7), rng.uniform(-1, 1, 2)])


def perturbed_start(seed: int, n: int) -> list[np.ndarray]:
    """The `n` start actions `SkillEnv` plays after `reset(seed=seed)` (its `np_random`
    is this generator), so other players (experts, flat BC) can start exactly there."""
    rng = np.random.Generator(np.random.PCG64(seed))
    return [random_start_action(rng) for _ in range(n)]


def completed(qpos: np.ndarray, subtask: str) -> bool:
    """Whether `subtask` counts as done in simulator state `qpos` (the env's own rule)."""
    return bool(
        np.linalg.norm(qpos[OBS_ELEMENT_INDICES[subtask]] - OBS_ELEMENT_GOALS[subtask]) < BONUS_THRESH
    )


def newly_completed(qpos: np.ndarray, task: Sequence[str], done: Sequence[str]) -> list[str]:
    """The subtasks of `task`, not in `done`, that count as done in `qpos` (task order)."""
    return [n for n in task if n not in done and completed(qpos, n)]


def with_task_mask(observation: np.ndarray, task: Sequence[str], done: Sequence[str]) -> np.ndarray:
    """The kitchen's observation followed by the mask of the subtasks still to do, in
    `SUBTASKS` order: what SkillEnv (and the flat reference) observe."""
    todo = [float(n in task and n not in done) for n in SUBTASKS]
    return np.concatenate([observation, todo])


def qpos_from_observation(observation: np.ndarray) -> np.ndarray:
    """(T, 30) simulator qpos (robot and objects) read back from (T, 59) observations."""
    observation = np.atleast_2d(observation)
    qpos = np.empty((len(observation), N_QPOS))
    qpos[:, :N_ROBOT] = observation[:, :N_ROBOT]
    first = OBJECT_POSITIONS[0]
    qpos[:, N_ROBOT:] = observation[:, first : first + N_OBJECTS]
    return qpos


def parse_task(task: str | Sequence[str]) -> tuple[str, ...]:
    """A task code (MKSH, MBTH, MSSH), a comma-separated subtask order, or a list of names.

    Raises:
        ValueError: naming the unknown part and listing what is valid.
    """
    if isinstance(task, str):
        code = task.strip()
        if code.upper() in TASK_CODES:
            return TASK_CODES[code.upper()]
        names = [part.strip() for part in code.split(",") if part.strip()]
        if len(names) == 1 and names[0] not in SUBTASKS:
            raise ValueError(
                f"unknown task {task!r}: give a code ({', '.join(TASK_CODES)}) or a comma-separated "
                f"order of subtasks from: {', '.join(SUBTASKS)}"
            )
    elif isinstance(task, Sequence) and all(isinstance(n, str) for n in task):
        names = [n.strip() for n in task]
    else:
        raise ValueError(
            f"a task is a code ({', '.join(TASK_CODES)}), a comma-separated order or a list of "
            f"subtask names; got {task!r}"
        )
    if not names:
        raise ValueError("a task needs at least one subtask; valid subtasks: " + ", ".join(SUBTASKS))
    for name in names:
        if name not in SUBTASKS:
            raise ValueError(
                f"unknown subtask {name!r} in task {task!r}; valid subtasks: {', '.join(SUBTASKS)}"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"task {task!r} repeats a subtask; each subtask can be done once per episode")
    return tuple(names)


def task_label(subtasks: Sequence[str]) -> str:
    """The short label of a task: its code if it is one of the paper's, else the comma-joined order."""
    for code, order in TASK_CODES.items():
        if tuple(subtasks) == order:
            return code
    return ",".join(subtasks)


__all__ = [
    "BONUS_THRESH",
    "ENV_ID",
    "EPISODE_STEPS",
    "KITCHEN_ACTIONS",
    "OBJECT_POSITIONS",
    "OBS_DIM",
    "OBS_ELEMENT_GOALS",
    "OBS_ELEMENT_INDICES",
    "PERTURB_SCALE",
    "ROBOT_FEATURES",
    "ROBOT_POSITIONS",
    "SUBTASKS",
    "TASK_CODES",
    "completed",
    "make_kitchen",
    "parse_task",
    "qpos_from_observation",
    "random_start_action",
    "task_label",
]
