"""Chaining subtask experts into a task, and running one demonstration episode in the kitchen.

A task is any ordered list of the seven subtasks. `run_episode` plays the experts one after
another (each handing over through the start posture or straight on), with per-subtask variation drawn
from the episode's seed, and records everything a Minari episode needs plus the ground truth.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import ModuleType

import gymnasium as gym
import numpy as np

from loki_gym.checks import check_amounts, check_counts
from loki_gym.defaults import EPISODE_STEPS, EXPERT_ACTION_NOISE
from loki_gym.experts import (
    base,
    bottom_burner,
    hinge_cabinet,
    kettle,
    light_switch,
    microwave,
    slide_cabinet,
    top_burner,
)
from loki_gym.kitchen import completed, parse_task, random_start_action, task_label
from loki_gym.motion.scene import Plan, Scene, Style
from loki_gym.recording_styles import REST, recording_style

EXPERTS: dict[str, ModuleType] = {
    m.NAME: m
    for m in (microwave, kettle, light_switch, hinge_cabinet, slide_cabinet, bottom_burner, top_burner)
}
#: Raised whenever an expert's behaviour changes: a dataset's description names the revision
#: that recorded it, so `loki run` does not reuse demonstrations older experts made.
EXPERTS_REVISION = 2
#: Orders the experts cannot do, and why: (earlier subtask, later subtask) -> reason.
BLOCKED_ORDERS: dict[tuple[str, str], str] = {
    (
        "hinge cabinet",
        "slide cabinet",
    ): "the open hinge door stands where the hand pushes the slide cabinet from",
}


def check_feasible(subtasks: Sequence[str]) -> None:
    """Raise ValueError if the experts cannot do `subtasks` in this order, saying why."""
    for (first, later), reason in BLOCKED_ORDERS.items():
        if first in subtasks and later in subtasks and subtasks.index(first) < subtasks.index(later):
            raise ValueError(
                f"the scripted experts cannot do {first!r} before {later!r}: {reason}; put {later!r} first"
            )


@dataclass(frozen=True)
class DemoConfig:
    """How demonstrations vary and are perturbed."""

    perturb_start: int = 0
    """Random actions (uniform in +-0.4) before the expert takes over; recorded, subtask_index -1."""
    action_noise: float = EXPERT_ACTION_NOISE
    """Std of Gaussian noise on the arm part of every recorded and executed action."""
    perturb_actions: float = 0.0
    """Std of extra noise on the *executed* action only; the recorded action stays clean."""
    max_steps: int = EPISODE_STEPS
    """Hard cap on an episode's length."""
    handover: str = REST.name
    """The recording style's name (`loki_gym.recording_styles`): what the experts do after
    every subtask."""

    def __post_init__(self) -> None:
        try:
            recording_style(self.handover)
        except ValueError as error:
            raise ValueError(f"handover: {error}") from None
        check_counts("steps", max_steps=(self.max_steps, 1))
        check_counts("random actions", perturb_start=(self.perturb_start, 0, self.max_steps - 1))
        check_amounts(action_noise=(self.action_noise, 0.0), perturb_actions=(self.perturb_actions, 0.0))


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


def run_episode(
    env: gym.Env,
    subtasks: Sequence[str],
    seed: int,
    config: DemoConfig | None = None,
    on_step: Callable[[int], None] | None = None,
    start_actions: Sequence[np.ndarray] = (),
) -> Episode:
    """Play the experts for `subtasks` in order in `env` (reset with `seed`), recording it all.

    Variation (tempo, offsets, pauses, posture, noise) is drawn from a generator seeded with
    `seed`, so the same seed gives the same episode. `start_actions` are played first, like
    a perturbed start (to start the experts exactly where another player of the same seed
    starts). The episode succeeds when every subtask was completed in the given order and is
    still completed at the end.
    """
    config = config or DemoConfig()
    subtasks = parse_task(list(subtasks))
    check_feasible(subtasks)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    unwrapped = env.unwrapped
    scene = Scene(unwrapped.model, unwrapped.data)
    episode = Episode(seed=seed, subtasks=tuple(subtasks))
    recording = _Recording(env, episode, config, rng, on_step, _copy_observation(obs))
    episode.subtask_index.append(-1 if config.perturb_start or len(start_actions) else 0)
    noise = config.action_noise * rng.uniform(0.5, 1.5)
    for action in start_actions:
        if not recording.step(np.asarray(action, dtype=np.float64), -1):
            break
    for _ in range(config.perturb_start):
        if episode.truncated or not recording.step(random_start_action(rng), -1):
            break
    for index, name in enumerate(subtasks):
        if episode.truncated:
            break
        episode.subtask_index[-1] = index  # the observation the expert first acts on
        style = Style.sample(rng)
        after = recording_style(config.handover).after_subtask(base, scene, style, rng)
        plan: Plan = itertools.chain(EXPERTS[name].plan(scene, style), after)
        for target in plan:
            action = scene.ctrl.action(target, recording.obs["observation"])
            action[:7] += rng.normal(0.0, noise, size=7)
            if not recording.step(np.clip(action, -1.0, 1.0), index):
                break
    episode.success = _in_order(episode) and all(completed(unwrapped.data.qpos, n) for n in subtasks)
    return episode


class _Recording:
    """One episode being recorded: each step sent to the env (with the executed actions'
    extra noise) and written down, the subtasks' completions noted."""

    def __init__(self, env: gym.Env, episode: Episode, config: DemoConfig, rng, on_step, obs: dict):
        self.env, self.episode, self.config, self.rng, self.on_step = env, episode, config, rng, on_step
        self.obs = obs
        episode.observations.append(obs)

    def step(self, recorded: np.ndarray, index: int) -> bool:
        """Send `recorded` (what the expert of subtask `index` asked for); False once the
        episode is over."""
        config, episode = self.config, self.episode
        executed = recorded
        if config.perturb_actions:
            executed = recorded.copy()
            executed[:7] += self.rng.normal(0.0, config.perturb_actions, size=7)
        executed = np.clip(executed, -1.0, 1.0)
        obs, reward, _, truncated, info = self.env.step(executed)
        self.obs = obs = _copy_observation(obs)
        episode.actions.append(np.asarray(recorded, dtype=np.float64))
        episode.executed.append(np.asarray(executed, dtype=np.float64))
        episode.rewards.append(float(reward))
        episode.observations.append(obs)
        episode.subtask_index.append(index)
        episode.env_completions.append(list(info["episode_task_completions"]))
        t = len(episode.actions)
        for name in episode.subtasks:
            if name not in episode.completion_steps and completed(self.env.unwrapped.data.qpos, name):
                episode.completion_steps[name] = t
        if self.on_step is not None:
            self.on_step(t)
        episode.truncated = bool(truncated) or t >= config.max_steps
        return not episode.truncated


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
