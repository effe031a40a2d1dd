"""Initiation sets: where each skill was started in the demonstrations.

An option is (I, pi, beta) (Sutton, Precup & Singh, 1999). Discovery and stage 3 give pi
and beta; the initiation set I of skill k is kept here as the robot's positions at the
starts of k's training segments. Behaviour cloning only knows the states it was shown, so a
skill composed after a skill it never followed starts from a position no demonstration
started it from; `approach_action` first brings the robot to the nearest demonstrated start.

    starts = InitiationSets.from_segments(observations, boundaries, skills, n_skills, dims)
    goal = starts.nearest(obs[dims], k)
    action = approach_action(obs, goal, action_positions, speed=0.5)

Only the denser half of a skill's starts are approach goals (`GOAL_NEIGHBOURS`): the rest
stay in the set, but a start few demonstrations began near is one the policy was hardly
shown, and heading for it can leave the skill a few centimetres off its object.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.neighbors import NearestNeighbors

from skills.align import edges
from skills.features import ActionPositions

#: A start's density is its mean distance to this many other starts of its skill; the half
#: with the shorter distances are approach goals (a skill with fewer starts keeps them all).
GOAL_NEIGHBOURS = 10


@dataclass
class InitiationSets:
    """Demonstrated start positions of every skill."""

    positions: np.ndarray
    """(n, P) the robot's positions at the first step of each training segment."""
    skills: np.ndarray
    """(n,) the skill of each row."""
    n_skills: int
    usable: np.ndarray | None = None
    """(n,) whether an approach may head for the row (None: every row). Rows in the sparser
    half of their skill's starts (`dense_starts`), or that a skill was found not to work
    from (`loki_gym.verify`), stay in the set for `distance`."""

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.skills = np.asarray(self.skills, dtype=np.int64)
        usable = np.ones(len(self.skills), dtype=bool) if self.usable is None else self.usable
        self.usable = np.asarray(usable, dtype=bool)
        if self.usable.shape != self.skills.shape:
            raise ValueError(f"usable must hold one flag per start, got {self.usable.shape}")
        if self.positions.ndim != 2 or self.skills.shape != (len(self.positions),):
            raise ValueError(
                f"initiation positions must be (n, P) with one skill id per row, got "
                f"{self.positions.shape} positions and {self.skills.shape} skills"
            )
        if not np.isfinite(self.positions).all():
            raise ValueError("initiation positions hold NaN or inf")
        missing = sorted(set(range(self.n_skills)) - set(self.skills.tolist()))
        if missing or (len(self.skills) and not 0 <= self.skills.min() <= self.skills.max() < self.n_skills):
            raise ValueError(
                f"every skill 0..{self.n_skills - 1} needs at least one start and no other id may "
                f"appear; skills without a start: {missing}"
            )
        self._rows = [self.positions[self.skills == k] for k in range(self.n_skills)]
        self._goals = []
        for k in range(self.n_skills):
            mine = self.skills == k
            self._goals.append(
                self.positions[mine & self.usable] if (mine & self.usable).any() else self._rows[k]
            )

    @classmethod
    def from_segments(
        cls,
        observations: Sequence[np.ndarray],
        boundaries: Sequence[Sequence[int]],
        skills: Sequence[Sequence[int]],
        n_skills: int,
        dims: Sequence[int],
    ) -> InitiationSets:
        """The `dims` of each raw observation sequence at the first step of each segment."""
        rows, ids = [], []
        for obs, bounds, ks in zip(observations, boundaries, skills, strict=True):
            if len(bounds) + 1 != len(ks):
                raise ValueError(f"{len(bounds)} boundaries need {len(bounds) + 1} skills, got {len(ks)}")
            for (t, _), k in zip(edges(bounds, len(obs)), ks, strict=True):
                rows.append(np.asarray(obs[t])[list(dims)])
                ids.append(int(k))
        positions, ids = np.array(rows), np.array(ids)
        usable = np.ones(len(ids), dtype=bool)
        for k in range(n_skills):
            mine = np.flatnonzero(ids == k)
            usable[mine] = dense_starts(positions[mine])
        return cls(positions, ids, n_skills, usable)

    def _check(self, skill: int) -> np.ndarray:
        if not 0 <= int(skill) < self.n_skills:
            raise ValueError(
                f"skill {skill} is not in these initiation sets; valid ids are 0..{self.n_skills - 1}"
            )
        return self._rows[int(skill)]

    def distance(self, position: np.ndarray, skill: int) -> float:
        """Euclidean distance from `position` (P,) to the nearest demonstrated start of `skill`."""
        rows = self._check(skill)
        return float(np.sqrt(((rows - np.asarray(position)) ** 2).sum(axis=1).min()))

    def nearest(self, position: np.ndarray, skill: int) -> np.ndarray:
        """The usable demonstrated start of `skill` nearest to `position` (P,)."""
        self._check(skill)
        rows = self._goals[int(skill)]
        return rows[int(((rows - np.asarray(position)) ** 2).sum(axis=1).argmin())].copy()

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"positions": self.positions, "skills": self.skills}
        if not self.usable.all():
            arrays["usable"] = self.usable
        return arrays

    @classmethod
    def from_arrays(cls, arrays, n_skills: int) -> InitiationSets:
        usable = np.asarray(arrays["usable"]) if "usable" in arrays else None
        return cls(np.asarray(arrays["positions"]), np.asarray(arrays["skills"]), n_skills, usable)


def dense_starts(positions: np.ndarray, neighbours: int = GOAL_NEIGHBOURS) -> np.ndarray:
    """(n,) True for the denser half of one skill's starts (n, P): those whose mean distance
    to their `neighbours` nearest other starts is at most the median. With at most
    `neighbours` starts, every one."""
    if len(positions) <= neighbours:
        return np.ones(len(positions), dtype=bool)
    distances, _ = NearestNeighbors(n_neighbors=neighbours + 1).fit(positions).kneighbors(positions)
    spread = distances[:, 1:].mean(axis=1)  # column 0 is the start itself
    return spread <= np.median(spread)


def approach_action(
    observation: np.ndarray, goal: np.ndarray, positions: ActionPositions, speed: float = 0.5
) -> np.ndarray:
    """The action moving every position target straight towards `goal` (P,), each by at most
    `speed` action units a step (the env's actions are clipped to [-1, 1])."""
    current = np.asarray(observation, dtype=np.float64)[list(positions.dims)]
    return np.clip((np.asarray(goal) - current) / positions.scale, -speed, speed)
