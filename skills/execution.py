"""How a skill runs: the option's executor, written once.

Skill k of a library is an option: an initiation set (where the demonstrations started
it), a policy pi(a | s, k), a termination beta(s, k) and an effect check. Started at
observation s_0, `SkillRun` first brings the arm to the most typical start of the initiation
set, then acts with pi until the skill ends, at the first step at which

1. at least `min_steps` policy steps have run,
2. the world dimensions k moves have moved, since s_0, by at least `min_effect` of their
   mean move over k's training segments (when the library knows them), and
3. beta(s_t, k) exceeds `threshold`

(`TerminationConfig` holds the three numbers; conditions 1 and 2 are cheap and gate beta's
network), or after `max_steps` policy steps. `SkillEnv` runs every skill this way, and the
offline termination score replays recorded trajectories through the same class
(`first_stop`), so the score measures the rule the env runs.

What moves the arm before the policy is a list of `Mover`s, each acting until it is done,
the last one the joint-space `Approach`, which ends the approach once the arm has settled
at the start or its `max_steps` (every mover's steps counted) have passed. A scene can put
movers of its own before it (`movers=`); a new one is a class with a `begin` method.

    run = SkillRun(library, skill, observation, approach=Approach(), max_steps=200)
    while not run.ended:
        observation = env_step(run.action(observation))
        run.advance(observation)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from skills.initiation import approach_action

if TYPE_CHECKING:
    from skills.library import SkillLibrary


class Move(Protocol):
    """One mover's work towards a skill's start, begun at one observation."""

    def action(self, observation: np.ndarray) -> np.ndarray | None:
        """The low-level action for the raw `observation`, or None once this move is done."""


class Mover(Protocol):
    """What moves the arm before a skill's policy acts, towards `run.goal`."""

    def begin(self, run: SkillRun, observation: np.ndarray) -> Move:
        """This mover's move for `run`, begun at the raw `observation`."""


@dataclass(frozen=True)
class Approach:
    """How a skill started outside its initiation set first reaches it.

    Behaviour cloning knows only the states it was shown: a skill composed in a new order
    starts where no demonstration started it, and even a hand-over a few hundredths of a
    radian off the demonstrated starts can tip a grasp. Before every skill, the arm moves in
    joint space straight to the skill's most typical demonstrated start (of the demonstrated
    context nearest where it is): at least one step, however near it already is; once there,
    it holds still for `settle` steps, so that the policy starts from an arm at rest, not
    one still swinging from a long move."""

    speed: float = 0.5
    """Largest action (of the env's [-1, 1]) per joint and step while approaching."""
    tolerance: float = 0.03
    """The approach ends when every joint is this near the goal after a step ..."""
    settle: int = 10
    """Low-level steps the arm then holds at the goal ..."""
    max_steps: int = 100
    """... or the approach ends after this many low-level steps, the movers' before it
    included: the one budget of everything that moves the arm before the policy (the position
    servo's steady-state error under gravity can exceed `tolerance`; the arm then holds still
    at the goal until this)."""

    def __post_init__(self) -> None:
        if not (0 < self.speed <= 1 and self.tolerance > 0 and self.settle >= 0 and self.max_steps >= 1):
            raise ValueError(
                f"Approach needs 0 < speed <= 1, tolerance > 0, settle >= 0 and max_steps >= 1, got {self}"
            )

    def begin(self, run: SkillRun, observation: np.ndarray) -> Move:
        return _JointSpaceMove(run, self.speed)


@dataclass
class _JointSpaceMove:
    """Joint-space steps straight to the goal; the run decides when the approach is over."""

    run: SkillRun
    speed: float

    def action(self, observation: np.ndarray) -> np.ndarray:
        return approach_action(observation, self.run.goal, self.run.library.action_positions, self.speed)


class SkillRun:
    """One execution of `skill` from the raw observation `start`.

    `approach` (None: none) brings the arm to the skill's most typical demonstrated start first,
    after the `movers` (each until it is done; every step within `approach.max_steps`);
    `max_steps` (None: no cap) ends the skill after that many policy steps."""

    def __init__(
        self,
        library: SkillLibrary,
        skill: int,
        start: np.ndarray,
        approach: Approach | None = None,
        max_steps: int | None = None,
        movers: Sequence[Mover] = (),
    ):
        library._check_skill(skill)
        self.library = library
        self.skill = int(skill)
        self.start = np.array(start, dtype=np.float64)
        self._beta = library.beta_for(self.skill)
        self._effect_share = library.effect_share_for(self.skill, self.start)
        self.config = library.termination.config
        self.max_steps = max_steps
        self.approach = approach
        self.goal = None if approach is None else library.approach_goal(skill, self.start)
        self.movers = (*movers, approach) if approach is not None else ()
        self._moves: list[Move] | None = None
        self.approach_steps = 0
        self.settled_steps = 0
        """Approach steps that ended within `Approach.tolerance` of the goal."""
        self.steps = 0
        """Policy steps run so far."""
        self.beta = float("nan")
        """beta at the last step it was computed (NaN before the first)."""
        self.ended_by: str | None = None
        """None while running, then "beta", "cap" or "episode end" (`interrupt`)."""
        self._control = None

    @property
    def approaching(self) -> bool:
        return self.goal is not None

    @property
    def ended(self) -> bool:
        return self.ended_by is not None

    def action(self, observation: np.ndarray) -> np.ndarray:
        """The next low-level action for the raw `observation`."""
        if self.approaching:
            if self._moves is None:
                self._moves = [mover.begin(self, observation) for mover in self.movers]
            while (action := self._moves[0].action(observation)) is None:
                self._moves.pop(0)  # the approach itself never is done: the run ends it
            return action
        if self._control is None:  # the policy's chunks are ensembled from its first step on
            self._control = self.library.actor(self.skill)
        action = self._control(observation)
        if not np.isfinite(action).all():
            raise FloatingPointError(
                f"skill {self.skill}: its policy gave a non-finite action {action} at step {self.steps}; "
                "the library's weights are broken: remake it, or check the observation for NaN"
            )
        return action

    def advance(self, observation: np.ndarray, compute_beta: bool = False) -> bool:
        """Count the low-level step that led to the raw `observation`; True when the skill
        ends there. beta is computed only when the gate allows an end, at the cap, or when
        `compute_beta` (a recorder plots it at every policy step)."""
        if self.approaching:
            self.approach_steps += 1
            dims = list(self.library.action_positions.dims)
            reached = np.abs(self.goal - np.asarray(observation)[dims]).max() < self.approach.tolerance
            self.settled_steps += int(reached)
            settled = reached and self.settled_steps > self.approach.settle
            if settled or self.approach_steps >= self.approach.max_steps:
                self.goal = None
            return False
        self.steps += 1
        gate = self.may_end(observation)
        if gate or compute_beta:
            self.beta = self._beta(observation)
            self._check_beta()
        if gate and self.beta > self.config.threshold:
            self.ended_by = "beta"
        elif self.max_steps is not None and self.steps >= self.max_steps:
            self.ended_by = "cap"
            self.beta = self._beta(observation)  # its last word, even if ungated
            self._check_beta()
        return self.ended

    def _check_beta(self) -> None:
        if not np.isfinite(self.beta):
            raise FloatingPointError(
                f"skill {self.skill}: beta is {self.beta} at step {self.steps}, so the skill could never "
                "end; the library's termination weights are broken: remake it"
            )

    def interrupt(self) -> None:
        """The episode ended at the step just taken: count it and end the skill there."""
        if self.approaching:
            self.approach_steps += 1
        else:
            self.steps += 1
        self.ended_by = "episode end"

    def may_end(self, observation: np.ndarray) -> bool:
        """Conditions 1 and 2 at the current step count: may beta end the skill here?"""
        if self.steps < self.config.min_steps:
            return False
        return self._effect_share(observation) >= self.config.min_effect


def first_stop(library: SkillLibrary, observations: np.ndarray, skill: int, start: int) -> int | None:
    """The step t > `start` at which `skill`, started at step `start` of a recorded trajectory
    of raw observations (T+1, D), ends by the run-time rule; None if it never does."""
    run = SkillRun(library, skill, observations[start])
    for t in range(start + 1, len(observations)):
        if run.advance(observations[t]):
            return t
    return None
