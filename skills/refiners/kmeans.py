"""The paper's refinement: K-means merging of candidate splits, then task-skill assignment.

1. Candidate splits (error peaks) and macro boundaries cut every trajectory; K-means over the
   mean descriptions of all segments drops a candidate split between two segments of one
   cluster, until nothing changes (macro boundaries are never dropped). Segments shorter than
   `min_skill_length` then merge into the more similar neighbour (a deviation: the paper has
   no length rule; 0 turns it off).
2. Task-skill assignment: segments whose mean entropy is above stage 1's threshold are
   intrinsic and clustered across tasks into `n_intrinsic` shared ids; each task's other
   segments get ids of its own.
3. Canonical sequence per task: its trajectories' most frequent id sequence.
4. Forced alignment of every trajectory to its task's sequence (`Refiner`), with joint naming
   and a second alignment when `n_skills` is given.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

from skills.align import assign_skills, canonical_sequence, collapse, edges, refine, segment_embeddings
from skills.features import TransitionScaler
from skills.refiners.base import Refiner, TrajectorySignals

#: Most rounds of K-means merging.
MERGE_ROUNDS = 10


class KMeansRefiner(Refiner):
    """The paper's refinement and task-skill alignment.

    Parameters
    ----------
    n_intrinsic : reusable skill ids shared across tasks (the paper's set-up: 3).
    refine_clusters : K of the K-means that merges candidate splits.
    min_skill_length : after merging, segments shorter than this merge into a neighbour (0: off).
    n_skills, phases_per_skill, random_state : see `Refiner`.
    """

    def __init__(
        self,
        *,
        n_intrinsic: int = 3,
        refine_clusters: int = 4,
        min_skill_length: int = 40,
        n_skills: int | None = None,
        phases_per_skill: int = 1,
        random_state: int = 0,
    ):
        super().__init__(n_skills=n_skills, phases_per_skill=phases_per_skill, random_state=random_state)
        self.n_intrinsic = n_intrinsic
        self.refine_clusters = refine_clusters
        self.min_skill_length = min_skill_length

    def fit(
        self,
        signals: Sequence[TrajectorySignals],
        tasks: Sequence[Hashable],
        *,
        intrinsic_threshold: float,
        scaler: TransitionScaler,
    ) -> KMeansRefiner:
        self._start(tasks)
        descriptions = [s.description for s in signals]
        refined = refine(
            descriptions,
            [s.candidates for s in signals],
            [s.macro.boundaries for s in signals],
            self.refine_clusters,
            MERGE_ROUNDS,
            self.random_state,
            self.min_skill_length,
        )
        intrinsic = [
            [
                float(s.macro.entropy[a:b].mean()) > intrinsic_threshold
                for a, b in edges(r, len(s.macro.entropy))
            ]
            for s, r in zip(signals, refined, strict=True)
        ]
        seg = [segment_embeddings(e, b) for e, b in zip(descriptions, refined, strict=True)]
        ids, self.centroids_ = assign_skills(seg, intrinsic, tasks, self.n_intrinsic, self.random_state)
        self.refined_boundaries_ = refined
        self.canonical_sequences_ = {
            t: canonical_sequence([collapse(ids[i]) for i, ti in enumerate(tasks) if ti == t])
            for t in self.tasks_
        }
        self.intrinsic_skills_ = sorted(
            {s for i, f in zip(ids, intrinsic, strict=True) for s, x in zip(i, f, strict=True) if x}
        )
        aligned = self._align_rounds(signals, tasks)
        if self.n_skills is not None:
            self._name_positions(descriptions, aligned, tasks)
            aligned = self._align_rounds(signals, tasks)
        self.boundaries_ = aligned
        return self

    def align(self, signals: TrajectorySignals, task: Hashable) -> list[int]:
        return self._phase_align(signals.description, self.canonical_sequences_[task])
