"""Initiation sets: where each skill was started in the demonstrations.

An option is (I, pi, beta) (Sutton, Precup & Singh, 1999). Discovery and stage 3 give pi
and beta; the initiation set I of skill k is kept here as the robot's positions at the
starts of k's training segments. Behaviour cloning only knows the states it was shown, so a
skill composed after a skill it never followed starts from a position no demonstration
started it from; `approach_action` first brings the robot to the skill's approach goal.

    starts = InitiationSets.from_segments(observations, segments, dims)
    goal = starts.goal(k)
    action = approach_action(obs, goal, action_positions, speed=0.5)

The approach goal is the skill's most typical start (`typical_start`): the one with the
most other starts near it (`GOAL_NEIGHBOURS`), where the policy was shown the most. Heading
for the nearest start instead lets where the arm happens to be pick a start at the edge of
the demonstrations, from which the policy can miss its object by a few centimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.neighbors import NearestNeighbors

from skills.features import ActionPositions
from skills.segments import Segments

#: How typical a start is: its mean distance to this many other starts of its skill (fewer
#: when the skill has fewer).
GOAL_NEIGHBOURS = 10
#: The most starts a saved set may hold (one per demonstrated segment), so that a tampered
#: file cannot make loading search for ever.
MAX_SAVED_STARTS = 100_000


@dataclass
class InitiationSets:
    """Demonstrated start positions of every skill."""

    positions: np.ndarray
    """(n, P) the robot's positions at the first step of each training segment."""
    skills: np.ndarray
    """(n,) the skill of each row."""
    n_skills: int
    usable: np.ndarray | None = None
    """(n,) whether an approach may head for the row (None: every row). Rows a skill was
    found not to work from (by a verification in the simulator) stay in the set for `distance` and count
    towards how typical the others are."""
    predecessors: np.ndarray | None = None
    """(n,) the skill that ran before each start in its demonstration, -1 at a trajectory's
    start (None: one predecessor for all). Each predecessor has its own typical start."""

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
        if self.predecessors is not None:
            self.predecessors = before = np.asarray(self.predecessors, dtype=np.int64)
            if before.shape != self.skills.shape:
                raise ValueError(f"predecessors must hold one skill id per start, got {before.shape}")
            if len(before) and not -1 <= before.min() <= before.max() < self.n_skills:
                raise ValueError(
                    f"predecessors must be skill ids 0..{self.n_skills - 1} or -1 (a trajectory's start), "
                    f"got {sorted(set(before.tolist()))}"
                )
        before = np.full(len(self.skills), -1) if self.predecessors is None else self.predecessors
        self._rows = [self.positions[self.skills == k] for k in range(self.n_skills)]
        self._goals = []
        for k in range(self.n_skills):
            goals = []
            for c in np.unique(before[self.skills == k]):
                mine = (self.skills == k) & (before == c)
                allowed = self.usable[mine] if self.usable[mine].any() else np.ones(mine.sum(), dtype=bool)
                goals.append(self.positions[mine][typical_start(self.positions[mine], allowed)])
            self._goals.append(np.array(goals))

    @classmethod
    def from_segments(
        cls, observations: Sequence[np.ndarray], segments: Segments, dims: Sequence[int]
    ) -> InitiationSets:
        """The `dims` of each raw observation sequence (T_i + 1, D) at the first step of each
        segment, and the skill before it."""
        rows, ids, before = [], [], []
        for seg in segments.walk([len(obs) - 1 for obs in observations]):
            rows.append(np.asarray(observations[seg.trajectory][seg.start])[list(dims)])
            ids.append(seg.skill)
            before.append(seg.before)
        return cls(np.array(rows), np.array(ids), segments.n_skills, predecessors=np.array(before))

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

    def goal(self, skill: int, position: np.ndarray | None = None) -> np.ndarray:
        """Where an approach brings the robot before `skill` (P,): the most typical usable
        start (every start when none is usable) after the demonstrated predecessor whose
        typical start is nearest `position` (None: of the first). Demonstrations recorded
        straight on start a skill wherever the skill before it left the arm; heading for the
        nearest such start keeps the approach short and the start one the policy knows."""
        self._check(skill)
        goals = self._goals[int(skill)]
        if position is None or len(goals) == 1:
            return goals[0].copy()
        return goals[((goals - np.asarray(position)) ** 2).sum(axis=1).argmin()].copy()

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"positions": self.positions, "skills": self.skills}
        if not self.usable.all():
            arrays["usable"] = self.usable
        if self.predecessors is not None:
            arrays["contexts"] = self.predecessors  # the file's key
        return arrays

    @classmethod
    def from_arrays(cls, arrays, n_skills: int) -> InitiationSets:
        """The sets from `to_arrays`' arrays; a file of more than `MAX_SAVED_STARTS` rows is
        refused before the typical starts are searched for."""
        rows = np.shape(arrays["positions"])[0] if np.ndim(arrays["positions"]) else 0
        if rows > MAX_SAVED_STARTS:
            raise ValueError(f"{rows} starts, more than the {MAX_SAVED_STARTS} an initiation file may hold")
        usable = np.asarray(arrays["usable"]) if "usable" in arrays else None
        before = np.asarray(arrays["contexts"]) if "contexts" in arrays else None
        return cls(np.asarray(arrays["positions"]), np.asarray(arrays["skills"]), n_skills, usable, before)


def typical_start(positions: np.ndarray, allowed: np.ndarray, neighbours: int = GOAL_NEIGHBOURS) -> int:
    """Row of one skill's starts (n, P) with the smallest mean distance to its `neighbours`
    nearest other starts (all of them count), among the `allowed` rows (n,)."""
    if len(positions) == 1:
        return 0
    k = min(neighbours, len(positions) - 1)
    distances, _ = NearestNeighbors(n_neighbors=k + 1).fit(positions).kneighbors(positions)
    spread = distances[:, 1:].mean(axis=1)  # column 0 is the start itself
    return int(np.flatnonzero(allowed)[spread[allowed].argmin()])


def approach_action(
    observation: np.ndarray, goal: np.ndarray, positions: ActionPositions, speed: float = 0.5
) -> np.ndarray:
    """The action moving every position target straight towards `goal` (P,), each by at most
    `speed` action units a step (the env's actions are clipped to [-1, 1])."""
    current = np.asarray(observation, dtype=np.float64)[list(positions.dims)]
    return np.clip((np.asarray(goal) - current) / positions.scale, -speed, speed)
