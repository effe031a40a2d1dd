"""How a running skill ends: the run-time rule, written once.

A skill k started at observation s_0 ends at the first step t at which

1. at least `min_steps` low-level steps have run,
2. the world dimensions k moves have moved, since s_0, by at least `min_effect` of their
   mean move over k's training segments (when the library knows them), and
3. beta(s_t, k) exceeds `threshold`

(`TerminationConfig` holds the three numbers). Conditions 1 and 2 are cheap and gate
beta's network. `SkillEnv` runs a skill with `SkillRun` step by step, and the offline
termination score replays recorded trajectories through the same class (`first_stop`), so
the score measures the rule the env runs.

    run = SkillRun(library, skill, observation)
    while True:
        observation = env_step(...)
        if run.advance(observation):
            break
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from skills.library import SkillLibrary


class SkillRun:
    """One execution of `skill` from the raw observation `start`."""

    def __init__(self, library: SkillLibrary, skill: int, start: np.ndarray):
        library._check_skill(skill)
        self.library = library
        self.skill = int(skill)
        self.start = np.array(start, dtype=np.float64)
        self.config = library.termination.config
        self.steps = 0
        self.beta = float("nan")
        """beta at the last step it was computed (NaN before the first)."""

    def may_end(self, observation: np.ndarray) -> bool:
        """Conditions 1 and 2 at the current step count: may beta end the skill here?"""
        if self.steps < self.config.min_steps:
            return False
        return self.library.effect_share(self.start, observation, self.skill) >= self.config.min_effect

    def advance(self, observation: np.ndarray, compute_beta: bool = False) -> bool:
        """Count one low-level step that led to the raw `observation`; True when the skill ends
        there. beta is computed only when the gate allows an end, or when `compute_beta`
        (a recorder plots it at every step)."""
        self.steps += 1
        gate = self.may_end(observation)
        if gate or compute_beta:
            self.beta = self.library.beta(observation, self.skill)
        return gate and self.beta > self.config.threshold


def first_stop(library: SkillLibrary, observations: np.ndarray, skill: int, start: int) -> int | None:
    """The step t > `start` at which `skill`, started at step `start` of a recorded trajectory
    of raw observations (T+1, D), ends by the run-time rule; None if it never does."""
    run = SkillRun(library, skill, observations[start])
    for t in range(start + 1, len(observations)):
        if run.advance(observations[t]):
            return t
    return None
