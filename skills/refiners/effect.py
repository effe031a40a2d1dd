"""Refinement by effect: a skill is what it moves (a deviation from the paper, docs/method.md).

1. Effect groups (`skills.effects`): stretches in which the same world dimensions move.
2. Refined splits: one in each gap between two groups, at the highest reconstruction error.
3. Naming: each task gets as many positions as its trajectories most often have groups;
   each (task, position) is one point, its segments' mean second-half description plus
   what its group moved; K-means with K = `n_skills` names the skills (`Refiner`).
4. Alignment: a trajectory with one group per skill of its sequence is split once in each
   gap (in the `split_features` description), by `handover`: where the withdrawal of one
   skill best gives way to the approach of the next ("centroids"), where the robot comes
   closest to the posture the demonstrations start from ("rest"), or where its approach to
   the next group begins ("approach"); any other trajectory falls
   back to the dynamic-programming alignment, never cutting inside a group.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from skills.align import edges
from skills.effects import EffectGroup, allowed_splits, displacement, effect_groups, gaps, noise_threshold
from skills.features import TransitionScaler
from skills.refiners.base import Refiner, TrajectorySignals

#: Steps over which the world's displacement is measured (averages observation noise away).
EFFECT_LAG = 5
#: Weight, in naming, of what a segment moved (its unit effect profile) against its description.
EFFECT_NAME_WEIGHT = 10.0
#: Steps at either end of a gap that the refined split keeps clear of (the error rises as a
#: window reaches into a group).
GAP_MARGIN = 5
#: Where, between two effect groups, one skill hands over to the next (`EffectRefiner`).
HANDOVERS = ("centroids", "rest", "approach")


@dataclass(frozen=True)
class EffectTrack:
    """A trajectory's effect groups and what its splits are decided on."""

    groups: list[EffectGroup]
    where: np.ndarray
    """(T, s) the per-step description the split between two groups is placed by."""


class EffectRefiner(Refiner):
    """Splits between effect groups, named jointly across tasks.

    Parameters
    ----------
    effect_features : raw observation dimensions of the world (not the robot): what moves.
    n_skills : how many skills to name (required: every group is a position to name).
    split_features : raw observation dimensions whose normalised values decide where, between
        two groups, one skill ends and the next begins (for a robot: its joint positions).
        None: the per-step description.
    handover : where, in a gap between two groups, one skill hands over to the next:
        "centroids", where the steps before the split best match the first skill's withdrawal
        and the steps after it the next one's approach; "rest", where `split_features` come
        nearest their mean over the trajectories' first states (for demonstrations that go
        back to a rest posture between subtasks: every skill then starts from it);
        "approach", where the distance to the next group's first state stops holding level
        and descends steadily (`approach_start`; for demonstrations that go straight on).
    phases_per_skill, random_state : see `Refiner` (phases serve the fallback alignment).
    """

    def __init__(
        self,
        *,
        effect_features: Sequence[int],
        n_skills: int,
        split_features: Sequence[int] | None = None,
        handover: Literal["centroids", "rest", "approach"] = "centroids",
        phases_per_skill: int = 1,
        random_state: int = 0,
    ):
        super().__init__(n_skills=n_skills, phases_per_skill=phases_per_skill, random_state=random_state)
        self.effect_features = effect_features
        self.split_features = split_features
        self.handover = handover

    def fit(
        self,
        signals: Sequence[TrajectorySignals],
        tasks: Sequence[Hashable],
        *,
        intrinsic_threshold: float,
        scaler: TransitionScaler,
    ) -> EffectRefiner:
        if self.handover not in HANDOVERS:
            raise ValueError(f"handover must be one of {HANDOVERS}, got {self.handover!r}")
        self._start(tasks)
        self.effect_idx_ = scaler.kept_index(self.effect_features)
        self.split_idx_ = None if self.split_features is None else scaler.kept_index(self.split_features)
        world = [displacement(s.states[:, self.effect_idx_], EFFECT_LAG) for s in signals]
        self.rest_ = np.mean([self._where(s)[0] for s in signals], axis=0)
        self.threshold_ = noise_threshold([w.sum(axis=1) for w in world], self.random_state)
        tracks = [self._track(s, w) for s, w in zip(signals, world, strict=True)]
        refined = [_split_gaps(x.groups, s.error) for x, s in zip(tracks, signals, strict=True)]
        self.refined_boundaries_ = refined
        # Every effect group is one skill: a task has as many positions as its trajectories
        # most often have groups; naming the positions settles the ids before the alignment.
        self.canonical_sequences_ = {}
        for t in self.tasks_:
            counts = Counter(len(x.groups) for x, ti in zip(tracks, tasks, strict=True) if ti == t)
            self.canonical_sequences_[t] = tuple(range(counts.most_common(1)[0][0]))
        descriptions = [s.description for s in signals]
        profiles = [
            EFFECT_NAME_WEIGHT * _unit_profiles(x.groups, len(edges(r, len(s.description))))
            for x, r, s in zip(tracks, refined, signals, strict=True)
        ]
        self._name_positions(descriptions, refined, tasks, profiles)
        self._gap_centroids(refined, tasks, tracks)
        self.boundaries_ = self._align_rounds(signals, tasks, tracks)
        return self

    def align(self, signals: TrajectorySignals, task: Hashable) -> list[int]:
        world = displacement(signals.states[:, self.effect_idx_], EFFECT_LAG)
        track = self._track(signals, world)
        return self._align_track(signals, task, track)

    def _align_one(self, signals: TrajectorySignals, task: Hashable, track: EffectTrack) -> list[int]:
        return self._align_track(signals, task, track)

    def _align_track(self, signals: TrajectorySignals, task: Hashable, track: EffectTrack) -> list[int]:
        sequence = self.canonical_sequences_[task]
        if len(track.groups) == len(sequence):
            return self._split_between(track, sequence)
        return self._phase_align(
            signals.description, sequence, allowed_splits(track.groups, len(track.where))
        )

    def _reestimate(self, signals, aligned, tasks, tracks) -> None:
        super()._reestimate(signals, aligned, tasks, tracks)
        self._gap_centroids(aligned, tasks, tracks)

    def _where(self, signals: TrajectorySignals) -> np.ndarray:
        return signals.description if self.split_idx_ is None else signals.states[:-1][:, self.split_idx_]

    def _track(self, signals: TrajectorySignals, world: np.ndarray) -> EffectTrack:
        return EffectTrack(effect_groups(world, self.threshold_), self._where(signals))

    def _split_between(self, track: EffectTrack, sequence: Sequence[int]) -> list[int]:
        """One split per gap between groups: at the step nearest the rest posture ("rest"),
        where the approach to the next group begins ("approach"), or at the least
        two-centroid cost ("centroids"): steps before the split scored against
        skill j's withdrawal centroid, steps after it against skill j+1's approach centroid."""
        bounds = []
        for j, (lo, hi) in enumerate(gaps(track.groups)):
            x = track.where[lo:hi]
            if len(x) < 2:
                bounds.append(hi)
                continue
            if self.handover == "rest":
                bounds.append(lo + int(np.argmin(((x - self.rest_) ** 2).sum(axis=1))))
                continue
            if self.handover == "approach":
                bounds.append(lo + approach_start(np.linalg.norm(x - track.where[hi], axis=1)))
                continue
            before = ((x - self.gap_centroids_[sequence[j], 1]) ** 2).sum(axis=1)
            after = ((x - self.gap_centroids_[sequence[j + 1], 0]) ** 2).sum(axis=1)
            cost = np.r_[0.0, np.cumsum(before)] + np.r_[np.cumsum(after[::-1])[::-1], 0.0]
            bounds.append(lo + 1 + int(np.argmin(cost[1:-1])))
        return bounds

    def _gap_centroids(self, aligned, tasks, tracks: Sequence[EffectTrack]) -> None:
        """Centroids of every skill's approach (before its group) and withdrawal (after it)."""
        d = tracks[0].where.shape[1]
        sums = np.zeros((len(self.centroids_), 2, d))
        counts = np.zeros((len(self.centroids_), 2))
        for b, t, x in zip(aligned, tasks, tracks, strict=True):
            spans = edges(b, len(x.where))
            sequence = self.canonical_sequences_[t]
            if not (len(x.groups) == len(spans) == len(sequence)):
                continue
            for (start, end), group, skill in zip(spans, x.groups, sequence, strict=True):
                for phase, (a, z) in enumerate(((start, group.start), (group.end, end))):
                    if z > a:
                        sums[skill, phase] += x.where[a:z].sum(axis=0)
                        counts[skill, phase] += z - a
        # A phase never seen (a skill whose group starts at step 0) keeps the overall mean.
        out = np.broadcast_to(np.concatenate([x.where for x in tracks]).mean(axis=0), sums.shape).copy()
        used = counts > 0
        out[used] = sums[used] / counts[used][:, None]
        self.gap_centroids_ = out


def approach_start(remaining: np.ndarray) -> int:
    """Where, in a gap, the approach to the next skill begins: `remaining` (n,) is the
    distance at each step to where the next skill's effect starts; the split is the step c
    that best fits it as level (a withdrawal, a pause or a detour) before c and a steady
    descent to zero from c on."""
    n = len(remaining)
    if n < 4:
        return n // 2
    best, split = np.inf, 1
    for c in range(1, n - 2):
        before, after = remaining[:c], remaining[c:]
        cost = ((before - before.mean()) ** 2).sum()
        cost += ((after - np.linspace(after[0], 0.0, len(after))) ** 2).sum()
        if cost < best:
            best, split = cost, c
    return split


def _split_gaps(groups: Sequence[EffectGroup], error: np.ndarray) -> list[int]:
    """One split in each gap between effect groups: where the error is highest, `GAP_MARGIN`
    steps clear of either group; a gap too short for that is split at its middle."""
    splits = []
    for lo, hi in gaps(groups):
        if hi - lo > 2 * GAP_MARGIN + 1:
            splits.append(lo + GAP_MARGIN + int(np.argmax(error[lo + GAP_MARGIN : hi - GAP_MARGIN])))
        else:
            splits.append((lo + hi) // 2)
    return splits


def _unit_profiles(groups: Sequence[EffectGroup], n_segments: int) -> np.ndarray:
    """(n_segments, e) unit-norm effect profile of each segment's group (zeros if the counts differ)."""
    d = len(groups[0].profile) if groups else 0
    out = np.zeros((n_segments, d))
    if len(groups) == n_segments:
        for j, g in enumerate(groups):
            out[j] = g.profile / (np.linalg.norm(g.profile) or 1.0)
    return out
