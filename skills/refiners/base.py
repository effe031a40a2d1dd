"""What every refiner shares: the signals it reads, and the forced alignment it ends with.

A refiner turns the signals stages 1 and 2 give for each training trajectory into the skill
structure: a canonical skill sequence per task, which skills are shared, and every training
trajectory cut into its task's sequence. `align` then cuts any new trajectory of a known
task the same way. Two implementations: `KMeansRefiner` (the paper's K-means merging and
task-skill assignment) and `EffectRefiner` (splits between what the world is moved by).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.cluster import KMeans

from skills.align import collapse, edges, force_align
from skills.features import TransitionScaler
from skills.macro import MacroSegments

#: Rounds of forced alignment and centroid re-estimation on the training trajectories.
ALIGN_ROUNDS = 3
#: Shortest segment the dynamic-programming alignment may produce (steps).
MIN_SEGMENT = 10
#: Restarts of the K-means that names the skills (few points: many restarts are cheap).
NAMING_RESTARTS = 50


@dataclass(frozen=True)
class TrajectorySignals:
    """What stages 1 and 2 say about one trajectory."""

    states: np.ndarray
    """(T+1, d) normalised observations (the pipeline's `TransitionScaler`)."""
    actions: np.ndarray
    """(T, A) normalised actions."""
    description: np.ndarray
    """(T, d') per-step description (`skills.describe.StepDescription`)."""
    error: np.ndarray
    """(T,) smoothed sequence-VAE reconstruction error."""
    candidates: list[int]
    """Splits proposed by the error's peaks."""
    macro: MacroSegments
    """Stage 1's segments and code entropy."""


class Refiner(BaseEstimator):
    """Base of the refiners: the alignment rounds, phases and joint naming they share.

    Parameters
    ----------
    n_skills : if given, skills are named by K-means (K = n_skills) over the positions of all
        tasks' canonical sequences, and a skill is shared when two tasks use it (a deviation:
        the paper names them from the entropy's intrinsic/extrinsic split alone).
    phases_per_skill : in the forced alignment a skill is this many centroids in a row (its
        approach, then its work, ...); 1 is the paper's single prototype per skill.
    random_state : seed of every K-means.
    """

    def __init__(self, *, n_skills: int | None = None, phases_per_skill: int = 1, random_state: int = 0):
        self.n_skills = n_skills
        self.phases_per_skill = phases_per_skill
        self.random_state = random_state

    # -- the interface ----------------------------------------------------------------------

    def fit(
        self,
        signals: Sequence[TrajectorySignals],
        tasks: Sequence[Hashable],
        *,
        intrinsic_threshold: float,
        scaler: TransitionScaler,
    ) -> Refiner:
        """Set `canonical_sequences_`, `intrinsic_skills_`, `centroids_`, `refined_boundaries_`
        (before alignment) and `boundaries_` (every training trajectory aligned)."""
        raise NotImplementedError

    def align(self, signals: TrajectorySignals, task: Hashable) -> list[int]:
        """Boundaries that cut a trajectory of `task` into its canonical sequence."""
        raise NotImplementedError

    # -- shared steps -------------------------------------------------------------------------

    def _start(self, tasks: Sequence[Hashable]) -> None:
        self.tasks_ = sorted(set(tasks), key=str)
        self.phase_centroids_: np.ndarray | None = None

    def _align_rounds(self, signals, tasks, tracks: Sequence | None = None) -> list[list[int]]:
        """Force-align every trajectory to its task's sequence, re-estimating the centroids;
        `tracks`: what a refiner prepared per training trajectory (`_align_one`), if anything.

        The last alignment uses the final centroids, so the training boundaries are the ones
        `align` gives on the same trajectory (beta and pi learn from these)."""
        tracks = [None] * len(signals) if tracks is None else tracks
        for _ in range(ALIGN_ROUNDS):
            aligned = self._align_all(signals, tasks, tracks)
            self._reestimate(signals, aligned, tasks, tracks)
        return self._align_all(signals, tasks, tracks)

    def _align_all(self, signals, tasks, tracks) -> list[list[int]]:
        return [self._align_one(*x) for x in zip(signals, tasks, tracks, strict=True)]

    def _align_one(self, signals: TrajectorySignals, task: Hashable, track) -> list[int]:
        """Alignment of a training trajectory, with what was prepared for it (`_align_rounds`)."""
        return self.align(signals, task)

    def _reestimate(self, signals, aligned, tasks, tracks) -> None:
        descriptions = [s.description for s in signals]
        self.centroids_ = self._centroids(descriptions, aligned, tasks)
        if self.phases_per_skill > 1:
            self.phase_centroids_ = self._centroids(descriptions, aligned, tasks, self.phases_per_skill)

    def _phase_align(
        self, description: np.ndarray, sequence: Sequence[int], allowed: np.ndarray | None = None
    ) -> list[int]:
        """Dynamic-programming alignment (`force_align`); with phases, each skill is P
        centroids in a row and only the boundaries between skills are returned."""
        phases = self.phases_per_skill
        if phases == 1 or self.phase_centroids_ is None:
            return force_align(description, sequence, self.centroids_, MIN_SEGMENT, allowed)
        expanded = [k * phases + p for k in sequence for p in range(phases)]
        starts_skill = [p == 0 for _ in sequence for p in range(phases)]
        sub = force_align(
            description,
            expanded,
            self.phase_centroids_,
            max(1, MIN_SEGMENT // phases),
            allowed,
            starts_skill,
        )
        return sub[phases - 1 :: phases]

    def _centroids(self, descriptions, aligned, tasks, phases: int = 1) -> np.ndarray:
        """Centroid of every skill (or of each of its `phases` equal parts) from the aligned segments."""
        n = len(self.centroids_) * phases
        sums = np.zeros((n, descriptions[0].shape[1]))
        counts = np.zeros(n)
        for e, b, t in zip(descriptions, aligned, tasks, strict=True):
            for (start, end), skill in zip(edges(b, len(e)), self.canonical_sequences_[t], strict=True):
                cuts = np.linspace(start, end, phases + 1).astype(int)
                for p in range(phases):
                    sums[skill * phases + p] += e[cuts[p] : cuts[p + 1]].sum(axis=0)
                    counts[skill * phases + p] += cuts[p + 1] - cuts[p]
        out = np.repeat(self.centroids_, phases, axis=0)
        used = counts > 0
        out[used] = sums[used] / counts[used, None]
        return out

    def _name_positions(self, descriptions, aligned, tasks, extra=None) -> None:
        """Name skills by clustering the segments of all tasks together.

        Each position of each task's canonical sequence becomes one point, the mean over that
        task's trajectories of its segment's second half (the work on the object, not the
        approach, which depends on where the previous skill left the robot), with the
        per-segment columns `extra` (n_segments, e) appended if given. K-means with
        K = `n_skills` names the skills; neighbouring positions named alike merge; a skill is
        shared when two tasks use it."""
        seg = [
            np.stack([e[(a + b) // 2 : b].mean(axis=0) for a, b in edges(bounds, len(e))])
            for e, bounds in zip(descriptions, aligned, strict=True)
        ]
        if extra is not None:
            seg = [np.hstack([s, x]) for s, x in zip(seg, extra, strict=True)]
        slots = [(task, j) for task in self.tasks_ for j in range(len(self.canonical_sequences_[task]))]
        points = np.stack(
            [
                np.mean([s[j] for s, t in zip(seg, tasks, strict=True) if t == task and len(s) > j], axis=0)
                for task, j in slots
            ]
        )
        km = KMeans(
            n_clusters=min(self.n_skills, len(points)), n_init=NAMING_RESTARTS, random_state=self.random_state
        )
        labels = km.fit_predict(points)
        for task in self.tasks_:
            self.canonical_sequences_[task] = collapse(
                int(lab) for (t, _), lab in zip(slots, labels, strict=True) if t == task
            )
        uses = Counter(s for seq in self.canonical_sequences_.values() for s in set(seq))
        self.intrinsic_skills_ = sorted(s for s, n in uses.items() if n >= 2)
        self.centroids_ = km.cluster_centers_[:, : descriptions[0].shape[1]]
        self.phase_centroids_ = None  # the ids changed: phases are estimated again
