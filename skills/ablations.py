"""Stand-ins that switch one stage of discovery off, to measure what the stage contributes.

    SkillDiscovery(macro=WithoutMacro(), ...)   # stage 2 trains on every window of a trajectory
    SkillDiscovery(micro=WithoutMicro(), ...)   # no sequence VAE: no code, no error, no candidates

Each has the interface of the stage it replaces and learns nothing.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator

from skills.macro import MacroSegments


class WithoutMacro(BaseEstimator):
    """Stage 1 off: every trajectory is one macro segment, shared by no one (zero entropy)."""

    def __init__(self, *, random_state: int = 0, progress: bool = False):
        self.random_state = random_state
        self.progress = progress

    def fit(self, observations, actions, tasks, scaler=None) -> WithoutMacro:
        self.threshold_ = np.inf
        return self

    def segment(self, obs: np.ndarray, act: np.ndarray) -> MacroSegments:
        n = len(act)
        return MacroSegments([], [False], np.zeros(n), np.zeros((n, 1)))


class WithoutMicro(BaseEstimator):
    """Stage 2 off: no per-step code (a 0-wide description), a flat error, no candidates."""

    def __init__(self, *, window: int = 15, random_state: int = 0, progress: bool = False):
        self.window = window
        self.random_state = random_state
        self.progress = progress

    def fit(self, observations, actions, tasks, macro_boundaries=None, scaler=None) -> WithoutMicro:
        return self

    def signals(self, obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(len(act)), np.zeros((len(act), 0))

    def candidates(self, obs: np.ndarray, act: np.ndarray, error: np.ndarray | None = None) -> list[int]:
        return []
