"""Segments: where each trajectory's skills begin and which skill each one is.

What stages 1 and 2 hand stage 3. A trajectory of T actions has T + 1 observations; its
segments cut the actions: segment j covers actions `start .. end - 1`, so it begins at
observation `start` and ends at observation `end`, the state its last action reached.
`Segments.walk` is the one way to go through them.

    segments = Segments(boundaries=[[40, 90]], skills=[[2, 0, 1]], n_skills=3)
    for seg in segments.walk([120]):     # one trajectory of 120 actions
        states[seg.start : seg.end + 1]  # the segment's states, first and last included
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segment:
    """One segment of trajectory `trajectory`: actions `start` .. `end` - 1 by `skill`."""

    trajectory: int
    index: int
    """Its place in the trajectory (0: the first)."""
    start: int
    end: int
    skill: int
    before: int
    """The skill of the segment before it (-1: it starts the trajectory)."""
    last: bool
    """Whether it ends the trajectory."""


@dataclass(frozen=True)
class Segments:
    """Every trajectory's segment starts and skill ids."""

    boundaries: Sequence[Sequence[int]]
    """Per trajectory, where its segments after the first begin (0 excluded), increasing."""
    skills: Sequence[Sequence[int]]
    """Per trajectory, one skill id per segment (one more than its boundaries)."""
    n_skills: int

    def __post_init__(self) -> None:
        if len(self.boundaries) != len(self.skills):
            raise ValueError(
                f"{len(self.boundaries)} trajectories of boundaries but {len(self.skills)} of skills"
            )
        for bounds, ids in zip(self.boundaries, self.skills, strict=True):
            if len(bounds) + 1 != len(ids):
                raise ValueError(f"{len(bounds)} boundaries need {len(bounds) + 1} skills, got {len(ids)}")

    def __len__(self) -> int:
        return len(self.boundaries)

    def walk(self, lengths: Sequence[int]) -> Iterator[Segment]:
        """Every segment of every trajectory, in order; `lengths` are the trajectories'
        numbers of actions."""
        if len(lengths) != len(self):
            raise ValueError(f"{len(lengths)} trajectory lengths for {len(self)} trajectories")
        for i, (bounds, ids, n) in enumerate(zip(self.boundaries, self.skills, lengths, strict=True)):
            cuts = [0, *sorted(int(b) for b in bounds), int(n)]
            spans = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]
            for j, ((a, b), k) in enumerate(zip(spans, ids, strict=True)):
                before = int(ids[j - 1]) if j else -1
                yield Segment(i, j, a, b, int(k), before, j == len(spans) - 1)

    def step_skills(self, trajectory: int, n_steps: int) -> np.ndarray:
        """(n_steps,) the skill id of every action of one trajectory."""
        out = np.empty(n_steps, dtype=int)
        one = Segments([self.boundaries[trajectory]], [self.skills[trajectory]], self.n_skills)
        for seg in one.walk([n_steps]):
            out[seg.start : seg.end] = seg.skill
        return out
