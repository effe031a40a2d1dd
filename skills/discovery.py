"""LOKI skill discovery, stages 1 and 2 end to end, as one estimator.

    discovery = SkillDiscovery(macro=EVQVAESegmenter(encoder_features=range(18)))
    discovery.fit(observations, actions, tasks)
    result = discovery.segment(obs, act, task)      # any trajectory, given its weak label

`fit` normalises the transitions once for every stage, runs macro-segmentation
(`skills.macro`), trains the sequential VAE inside the macro segments (`skills.micro`),
describes each step (`skills.describe`) and hands the signals of every trajectory to a
refiner (`skills.refiners`: the paper's K-means merging by default), which names the skills,
picks a canonical sequence per task and cuts every trajectory into it.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator, clone
from tqdm.auto import tqdm

from skills.align import segment_embeddings
from skills.describe import StepDescription
from skills.features import TransitionScaler, check_trajectories
from skills.hierarchy_training import SegmentedDemonstrations, skill_embeddings
from skills.macro import EVQVAESegmenter, MacroSegments
from skills.micro import SequenceVAESegmenter
from skills.refiners import KMeansRefiner, Refiner, TrajectorySignals
from skills.segments import Segments


@dataclass(frozen=True)
class Segmentation:
    """Discovered segments of one trajectory."""

    boundaries: list[int]
    """Steps at which a new segment starts (0 excluded)."""
    skills: list[int]
    """One skill id per segment."""
    embeddings: np.ndarray
    """(n_segments, d) mean step description of each segment."""
    candidates: list[int]
    """Candidate splits from the reconstruction error, before refinement and alignment."""
    macro: MacroSegments
    error: np.ndarray
    """(T,) smoothed reconstruction error."""
    refined: list[int] | None = None
    """A training trajectory's splits after refinement, before the alignment (None elsewhere)."""


class SkillDiscovery(BaseEstimator):
    """Stages 1 and 2 of LOKI.

    Parameters
    ----------
    macro : the stage-1 estimator (default `EVQVAESegmenter()`).
    micro : the stage-2 estimator (default `SequenceVAESegmenter()`).
    refiner : turns the signals into skills (default `KMeansRefiner()`, the paper's form).
    position_features : raw observation dimensions whose values and smoothed changes are
        added to each step's description (`skills.describe`; for a robot, its joint
        positions); None: the sequence-VAE code alone (the paper's form).
    random_state : seed of the default estimators.
    progress : progress bars while fitting.
    """

    def __init__(
        self,
        *,
        macro: EVQVAESegmenter | None = None,
        micro: SequenceVAESegmenter | None = None,
        refiner: Refiner | None = None,
        position_features: Sequence[int] | None = None,
        random_state: int = 0,
        progress: bool = False,
    ):
        self.macro = macro
        self.micro = micro
        self.refiner = refiner
        self.position_features = position_features
        self.random_state = random_state
        self.progress = progress

    def fit(
        self, observations: Sequence[np.ndarray], actions: Sequence[np.ndarray], tasks: Sequence[Hashable]
    ) -> SkillDiscovery:
        """Discover skills. observations: (T_i+1, D) arrays; actions: (T_i, A); tasks: weak labels.

        Sets `segmentations_` (one `Segmentation` per training trajectory) and
        `demonstrations_`, what stage 3 learns from; the given estimators are cloned, not fitted."""
        self.macro_ = self._own(self.macro, EVQVAESegmenter)
        self.micro_ = self._own(self.micro, SequenceVAESegmenter)
        self.refiner_ = (
            clone(self.refiner) if self.refiner is not None else KMeansRefiner(random_state=self.random_state)
        )
        check_trajectories(observations, actions, tasks, min_length=self.micro_.window)
        counts = {t: list(tasks).count(t) for t in set(tasks)}
        if min(counts.values()) < 2:
            lonely = sorted(str(t) for t, c in counts.items() if c < 2)
            raise ValueError(f"every task needs at least two trajectories to align; too few for: {lonely}")
        pairs = list(zip(observations, actions, strict=True))
        # Stage 1, then stage 2 inside its segments, on one normalisation.
        self.scaler_ = TransitionScaler().fit(observations, actions)
        self.macro_.fit(observations, actions, tasks, scaler=self.scaler_)
        macro = [self.macro_.segment(o, a) for o, a in pairs]
        self.micro_.fit(observations, actions, tasks, [m.boundaries for m in macro], scaler=self.scaler_)
        raw = [self.micro_.signals(o, a) for o, a in tqdm(pairs, desc="signals", disable=not self.progress)]
        self.description_ = StepDescription(self.position_features).fit([z for _, z in raw], self.scaler_)
        signals = [
            self._signals(o, a, m, error, code)
            for (o, a), m, (error, code) in zip(pairs, macro, raw, strict=True)
        ]
        # Refinement, task-skill alignment, canonical sequences and the forced alignment.
        self.refiner_.fit(signals, tasks, intrinsic_threshold=self.macro_.threshold_, scaler=self.scaler_)
        refiner = self.refiner_
        self.segmentations_ = [
            self._segmentation(s, bounds, task, refined)
            for s, bounds, task, refined in zip(
                signals, refiner.boundaries_, tasks, refiner.refined_boundaries_, strict=True
            )
        ]
        segments = Segments(
            [s.boundaries for s in self.segmentations_],
            [s.skills for s in self.segmentations_],
            len(refiner.centroids_),
        )
        codes = [self.description_.code(s.embeddings) for s in self.segmentations_]
        self.demonstrations_ = SegmentedDemonstrations(
            observations, actions, tasks, segments, skill_embeddings(codes, segments), self.scaler_
        )
        return self

    def _own(self, given, default: type) -> BaseEstimator:
        """A fresh copy of the `given` stage estimator (its `progress` this one's), or the default."""
        if given is None:
            return default(random_state=self.random_state, progress=self.progress)
        return clone(given).set_params(progress=self.progress)

    @property
    def canonical_sequences_(self) -> dict[Hashable, tuple[int, ...]]:
        """Each task's canonical skill sequence."""
        return self.refiner_.canonical_sequences_

    @property
    def intrinsic_skills_(self) -> list[int]:
        """The skills shared across tasks."""
        return list(self.refiner_.intrinsic_skills_)

    def _segmentation(self, signals: TrajectorySignals, bounds, task, refined=None) -> Segmentation:
        sequence = list(self.canonical_sequences_[task])
        embeddings = segment_embeddings(signals.description, bounds)
        return Segmentation(
            list(bounds), sequence, embeddings, signals.candidates, signals.macro, signals.error, refined
        )

    def _signals(self, obs, act, macro: MacroSegments, error, code) -> TrajectorySignals:
        return TrajectorySignals(
            states=self.scaler_.states(obs),
            actions=self.scaler_.actions(act),
            description=self.description_.transform(obs, code),
            error=error,
            candidates=self.micro_.candidates(obs, act, error),
            macro=macro,
        )

    def segment(self, obs: np.ndarray, act: np.ndarray, task: Hashable) -> Segmentation:
        """Segment one trajectory of a known task into that task's canonical skill sequence."""
        if task not in self.canonical_sequences_:
            raise ValueError(f"unknown task {task!r}; this model knows {self.refiner_.tasks_}")
        check_trajectories([obs], [act], min_length=self.micro_.window)
        error, code = self.micro_.signals(obs, act)
        signals = self._signals(obs, act, self.macro_.segment(obs, act), error, code)
        return self._segmentation(signals, self.refiner_.align(signals, task), task)
