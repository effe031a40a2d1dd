"""Chaining subtask experts into a task, and running one demonstration episode in the kitchen.

A task is any ordered list of the seven subtasks. `run_episode` plays the experts one after
another, straight from where the previous one left the arm, with per-subtask variation drawn
from the episode's seed, and records everything a Minari episode needs plus the ground truth.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType

import gymnasium as gym
import numpy as np

from loki_gym.experts import (
    bottom_burner,
    hinge_cabinet,
    kettle,
    light_switch,
    microwave,
    slide_cabinet,
    top_burner,
)
from loki_gym.experts.base import Plan, Scene, Style

EXPERTS: dict[str, ModuleType] = {
    m.NAME: m
    for m in (microwave, kettle, light_switch, hinge_cabinet, slide_cabinet, bottom_burner, top_burner)
}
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
#: The paper's three tasks.
TASK_CODES: dict[str, tuple[str, ...]] = {
    "MKSH": ("microwave", "kettle", "light switch", "hinge cabinet"),
    "MBTH": ("microwave", "bottom burner", "top burner", "hinge cabinet"),
    "MSSH": ("microwave", "light switch", "slide cabinet", "hinge cabinet"),
}
#: Completion rule of FrankaKitchen-v1 (qpos indices, goals, threshold), restated so that
#: completions can be derived from any state without an env (and checked against the env's).
from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (  # noqa: E402
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
)

ENV_ID = "FrankaKitchen-v1"
#: Orders the experts cannot do, and why: (earlier subtask, later subtask) -> reason.
BLOCKED_ORDERS: dict[tuple[str, str], str] = {
    (
        "hinge cabinet",
        "slide cabinet",
    ): "the open hinge door stands where the hand pushes the slide cabinet from",
}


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
        if len(names) == 1 and names[0] not in EXPERTS:
            raise ValueError(
                f"unknown task {task!r}: give a code ({', '.join(TASK_CODES)}) or a comma-separated "
                f"order of subtasks from: {', '.join(SUBTASKS)}"
            )
    else:
        names = [str(n).strip() for n in task]
    if not names:
        raise ValueError("a task needs at least one subtask; valid subtasks: " + ", ".join(SUBTASKS))
    for name in names:
        if name not in EXPERTS:
            raise ValueError(
                f"unknown subtask {name!r} in task {task!r}; valid subtasks: {', '.join(SUBTASKS)}"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"task {task!r} repeats a subtask; each subtask can be done once per episode")
    return tuple(names)


def check_feasible(subtasks: Sequence[str]) -> None:
    """Raise ValueError if the experts cannot do `subtasks` in this order, saying why."""
    for (first, later), reason in BLOCKED_ORDERS.items():
        if first in subtasks and later in subtasks and subtasks.index(first) < subtasks.index(later):
            raise ValueError(
                f"the scripted experts cannot do {first!r} before {later!r}: {reason}; put {later!r} first"
            )


def task_label(subtasks: Sequence[str]) -> str:
    """The short label of a task: its code if it is one of the paper's, else the comma-joined order."""
    for code, order in TASK_CODES.items():
        if tuple(subtasks) == order:
            return code
    return ",".join(subtasks)


def completed(qpos: np.ndarray, subtask: str) -> bool:
    """Whether `subtask` counts as done in simulator state `qpos` (the env's own rule)."""
    return bool(
        np.linalg.norm(qpos[OBS_ELEMENT_INDICES[subtask]] - OBS_ELEMENT_GOALS[subtask]) < BONUS_THRESH
    )


@dataclass(frozen=True)
class DemoConfig:
    """How demonstrations vary and are perturbed."""

    perturb_start: int = 0
    """Random actions (uniform in +-0.4) before the expert takes over; recorded, subtask_index -1."""
    action_noise: float = 0.02
    """Std of Gaussian noise on the arm part of every recorded and executed action."""
    perturb_actions: float = 0.0
    """Std of extra noise on the *executed* action only; the recorded action stays clean."""
    max_steps: int = 800
    """Hard cap on an episode's length."""


@dataclass
class Episode:
    """One recorded demonstration: arrays shaped the way Minari stores them."""

    seed: int
    subtasks: tuple[str, ...]
    observations: list[dict] = field(default_factory=list)
    """T+1 observation dicts as the env returned them."""
    actions: list[np.ndarray] = field(default_factory=list)
    """T recorded (expert) actions."""
    executed: list[np.ndarray] = field(default_factory=list)
    """T actions actually sent to the env (differ only with `perturb_actions`)."""
    rewards: list[float] = field(default_factory=list)
    subtask_index: list[int] = field(default_factory=list)
    """T+1 ints: position in `subtasks` of the expert acting at each observation, -1 before."""
    completion_steps: dict[str, int] = field(default_factory=dict)
    """Step (index into observations) at which each subtask was first completed."""
    env_completions: list[list[str]] = field(default_factory=list)
    """Copy of the env's `episode_task_completions` after every step (for checking)."""
    success: bool = False
    truncated: bool = False

    @property
    def task(self) -> str:
        return task_label(self.subtasks)

    def __len__(self) -> int:
        return len(self.actions)


def make_kitchen(max_steps: int = 800, **kwargs) -> gym.Env:
    """FrankaKitchen-v1 tracking all seven subtasks, not stopping when they are done."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return gym.make(
        ENV_ID,
        tasks_to_complete=list(SUBTASKS),
        terminate_on_tasks_completed=False,
        max_episode_steps=max_steps,
        disable_env_checker=True,  # it would only warn that the kitchen reuses its arrays
        **kwargs,
    )


def run_episode(
    env: gym.Env,
    subtasks: Sequence[str],
    seed: int,
    config: DemoConfig | None = None,
    on_step: Callable[[int], None] | None = None,
) -> Episode:
    """Play the experts for `subtasks` in order in `env` (reset with `seed`), recording it all.

    Variation (tempo, offsets, pauses, posture, noise) is drawn from a generator seeded with
    `seed`, so the same seed gives the same episode. The episode succeeds when every subtask
    was completed in the given order and is still completed at the end.
    """
    config = config or DemoConfig()
    subtasks = parse_task(list(subtasks))
    check_feasible(subtasks)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    obs = _copy_observation(obs)
    unwrapped = env.unwrapped
    scene = Scene(unwrapped.model, unwrapped.data)
    episode = Episode(seed=seed, subtasks=tuple(subtasks))
    episode.observations.append(obs)
    episode.subtask_index.append(-1 if config.perturb_start else 0)
    noise = config.action_noise * rng.uniform(0.5, 1.5)

    def step(recorded: np.ndarray, index: int) -> bool:
        nonlocal obs
        executed = recorded
        if config.perturb_actions:
            executed = recorded.copy()
            executed[:7] += rng.normal(0.0, config.perturb_actions, size=7)
        executed = np.clip(executed, -1.0, 1.0)
        obs, reward, _, truncated, info = env.step(executed)
        obs = _copy_observation(obs)
        episode.actions.append(np.asarray(recorded, dtype=np.float64))
        episode.executed.append(np.asarray(executed, dtype=np.float64))
        episode.rewards.append(float(reward))
        episode.observations.append(obs)
        episode.subtask_index.append(index)
        episode.env_completions.append(list(info["episode_task_completions"]))
        t = len(episode.actions)
        for name in subtasks:
            if name not in episode.completion_steps and completed(unwrapped.data.qpos, name):
                episode.completion_steps[name] = t
        if on_step is not None:
            on_step(t)
        episode.truncated = bool(truncated) or t >= config.max_steps
        return not episode.truncated

    for _ in range(config.perturb_start):
        if not step(np.concatenate([rng.uniform(-0.4, 0.4, size=7), rng.uniform(-1, 1, size=2)]), -1):
            break
    for index, name in enumerate(subtasks):
        if episode.truncated:
            break
        episode.subtask_index[-1] = index  # the observation the expert first acts on
        plan: Plan = EXPERTS[name].plan(scene, Style.sample(rng))
        last = index == len(subtasks) - 1
        for target in plan:
            if last and target.withdraw and completed(unwrapped.data.qpos, name):
                break  # nothing follows: the demonstration ends once the hand has let go
            action = scene.ctrl.action(target, obs["observation"])
            action[:7] += rng.normal(0.0, noise, size=7)
            if not step(np.clip(action, -1.0, 1.0), index):
                break
    episode.success = _in_order(episode) and all(completed(unwrapped.data.qpos, n) for n in subtasks)
    return episode


def _copy_observation(obs: dict) -> dict:
    """The kitchen returns its goal dict by reference; keep a copy of what is recorded."""
    return {
        "observation": obs["observation"].copy(),
        "achieved_goal": {k: np.array(v) for k, v in obs["achieved_goal"].items()},
        "desired_goal": {k: np.array(v) for k, v in obs["desired_goal"].items()},
    }


def _in_order(episode: Episode) -> bool:
    steps = [episode.completion_steps.get(n) for n in episode.subtasks]
    return None not in steps and steps == sorted(steps)
