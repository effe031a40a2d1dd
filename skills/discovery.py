"""LOKI skill discovery, stages 1 and 2 end to end, as one estimator.

    discovery = SkillDiscovery(macro=EVQVAESegmenter(encoder_features=range(18)))
    discovery.fit(observations, actions, tasks)
    result = discovery.segment(obs, act, task)      # any trajectory, given its weak label

`fit` runs macro-segmentation, trains the sequential VAE inside the macro segments, refines
the candidate splits by K-means merging, assigns skill ids by task-skill alignment, picks a
canonical skill sequence per task and force-aligns every trajectory to it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d
from sklearn.cluster import KMeans
from tqdm.auto import tqdm

from skills.align import (
    assign_skills,
    canonical_sequence,
    collapse,
    edges,
    force_align,
    refine,
    segment_embeddings,
)
from skills.features import check_trajectories
from skills.macro import EVQVAESegmenter, MacroSegments
from skills.micro import SequenceVAESegmenter


@dataclass(frozen=True)
class Segmentation:
    """Discovered segments of one trajectory."""

    boundaries: list[int]
    """Steps at which a new segment starts (0 excluded)."""
    skills: list[int]
    """One skill id per segment."""
    embeddings: np.ndarray
    """(n_segments, latent) mean skill embedding of each segment."""
    candidates: list[int]
    """Candidate splits from the reconstruction error, before refinement and alignment."""
    macro: MacroSegments | None = None
    error: np.ndarray | None = None
    """(T,) smoothed reconstruction error."""


class SkillDiscovery:
    """Stages 1 and 2 of LOKI.

    Parameters
    ----------
    macro : the stage-1 estimator (default `EVQVAESegmenter()`).
    micro : the stage-2 estimator (default `SequenceVAESegmenter()`).
    n_intrinsic : reusable skill ids shared across tasks (the paper's set-up: 3).
    refine_clusters : K of the K-means that merges candidate splits.
    refine_rounds : most rounds of merging.
    align_rounds : rounds of forced alignment and centroid re-estimation.
    split_bonus : how much cheaper (in units of the median per-step cost) the forced alignment
        makes a split at a candidate or macro boundary.
    min_segment : shortest segment the alignment may produce.
    min_skill_length : after refinement, segments shorter than this merge into a neighbour (0: off;
        the paper has no such step).
    n_skills : if given, skills are finally named by K-means (K = n_skills) over the aligned
        segments of all tasks together, and a skill is shared when two tasks use it (a
        deviation: the paper names them from the entropy's intrinsic/extrinsic split alone).
    phases_per_skill : in the forced alignment a skill is this many centroids in a row (its
        approach, then its work, ...), so that a skill made of distinct phases is not forced
        onto one point; 1 is the paper's single prototype per skill.
    context_features : raw observation dimensions whose (standardised) values and smoothed
        changes are appended to the sequence-VAE code to describe each step in refinement and
        alignment: where the robot is and which way it moves. None: the code alone (the
        paper's form).
    context_weight : weight of that context against the (standardised) code.
    context_smooth : width, in steps, of the moving average of the changes.
    effect_features : raw observation dimensions of the world (not the robot) whose smoothed
        absolute change is appended to each step's description: which part of the world the
        step moves. A skill is defined by its effect, so this keeps one skill's phases
        together and tells apart skills with similar motions on different objects. None: off
        (the paper's form).
    effect_weight : weight of that effect description.
    effect_smooth : width, in steps, of the moving average of the absolute changes.
    random_state : seed handed to both stages and to K-means.
    """

    def __init__(
        self,
        *,
        macro: EVQVAESegmenter | None = None,
        micro: SequenceVAESegmenter | None = None,
        n_intrinsic: int = 3,
        refine_clusters: int = 4,
        refine_rounds: int = 10,
        align_rounds: int = 3,
        split_bonus: float = 0.0,
        min_segment: int = 10,
        min_skill_length: int = 40,
        random_state: int = 0,
        n_skills: int | None = None,
        phases_per_skill: int = 1,
        context_features: Sequence[int] | None = None,
        context_weight: float = 1.0,
        context_smooth: int = 5,
        effect_features: Sequence[int] | None = None,
        effect_weight: float = 1.0,
        effect_smooth: int = 31,
        progress: bool = False,
    ):
        self.macro = macro
        self.micro = micro
        self.n_intrinsic = n_intrinsic
        self.refine_clusters = refine_clusters
        self.refine_rounds = refine_rounds
        self.align_rounds = align_rounds
        self.split_bonus = split_bonus
        self.min_segment = min_segment
        self.min_skill_length = min_skill_length
        self.random_state = random_state
        self.progress = progress
        self.context_features = context_features
        self.n_skills = n_skills
        self.phases_per_skill = phases_per_skill
        self.context_weight = context_weight
        self.context_smooth = context_smooth
        self.effect_features = effect_features
        self.effect_weight = effect_weight
        self.effect_smooth = effect_smooth

    def fit(
        self, observations: Sequence[np.ndarray], actions: Sequence[np.ndarray], tasks: Sequence[Hashable]
    ) -> SkillDiscovery:
        """Discover skills. observations: (T_i+1, D) arrays; actions: (T_i, A); tasks: weak labels."""
        self.macro_ = self.macro or EVQVAESegmenter(random_state=self.random_state)
        self.micro_ = self.micro or SequenceVAESegmenter(random_state=self.random_state)
        check_trajectories(observations, actions, tasks, min_length=self.micro_.window)
        counts = {t: list(tasks).count(t) for t in set(tasks)}
        if min(counts.values()) < 2:
            lonely = sorted(str(t) for t, c in counts.items() if c < 2)
            raise ValueError(f"every task needs at least two trajectories to align; too few for: {lonely}")
        self.macro_.progress = self.micro_.progress = self.progress
        self.macro_.fit(observations, actions, tasks)
        macro = [self.macro_.segment(o, a) for o, a in zip(observations, actions, strict=True)]
        self.micro_.fit(
            observations, actions, tasks, [m.boundaries for m in macro], scaler=self.macro_.scaler_
        )
        emb, err, cand = [], [], []
        for o, a in tqdm(
            list(zip(observations, actions, strict=True)), desc="signals", disable=not self.progress
        ):
            e, z = self.micro_.signals(o, a)
            err.append(e)
            cand.append(self.micro_.candidates(o, a, e))
            emb.append(z)
        self.code_scale_ = np.concatenate(emb).std(axis=0) + 1e-6
        if self.context_features is not None:
            self.context_idx_ = self.macro_.scaler_.kept_index(self.context_features)
        if self.effect_features is not None:
            self.effect_idx_ = self.macro_.scaler_.kept_index(self.effect_features)
            self.effect_scale_ = np.concatenate([self._effect(o) for o in observations]).std(axis=0) + 1e-6
        if self.context_features is not None or self.effect_features is not None:
            emb = [self._step_features(o, e) for o, e in zip(observations, emb, strict=True)]
        refined = refine(
            emb,
            cand,
            [m.boundaries for m in macro],
            self.refine_clusters,
            self.refine_rounds,
            self.random_state,
            self.min_skill_length,
        )
        intrinsic = [self._intrinsic_flags(m.entropy, b) for m, b in zip(macro, refined, strict=True)]
        seg_emb = [segment_embeddings(e, b) for e, b in zip(emb, refined, strict=True)]
        ids, centroids = assign_skills(seg_emb, intrinsic, tasks, self.n_intrinsic, self.random_state)
        self.refined_boundaries_ = refined
        self.refined_skills_ = ids
        self.tasks_ = sorted(set(tasks), key=str)
        self.canonical_sequences_ = {
            t: canonical_sequence([collapse(ids[i]) for i, ti in enumerate(tasks) if ti == t])
            for t in self.tasks_
        }
        self.intrinsic_skills_ = sorted(
            {s for i, f in zip(ids, intrinsic, strict=True) for s, x in zip(i, f, strict=True) if x}
        )
        bonuses = [self._bonus(c, m.boundaries, len(e)) for c, m, e in zip(cand, macro, emb, strict=True)]
        self.centroids_ = centroids
        aligned = self._align_rounds(emb, tasks, bonuses)
        if self.n_skills is not None:
            aligned = self._name_jointly(emb, aligned, tasks, bonuses)
        self.boundaries_ = aligned
        self.skills_ = [list(self.canonical_sequences_[t]) for t in tasks]
        self.segment_embeddings_ = [segment_embeddings(e, b) for e, b in zip(emb, aligned, strict=True)]
        self.n_skills_ = len(self.centroids_)
        self._typical_cost = self._median_cost(emb)
        self.train_signals_ = {"error": err, "candidates": cand, "macro": macro}
        return self

    def _align_rounds(self, emb, tasks, bonuses) -> list[list[int]]:
        """Force-align every trajectory to its task's sequence, re-estimating the centroids."""
        for _ in range(self.align_rounds):
            self._typical_cost = self._median_cost(emb)
            aligned = [
                self._align_one(e, self.canonical_sequences_[t], self.split_bonus * self._typical_cost * b)
                for e, t, b in zip(emb, tasks, bonuses, strict=True)
            ]
            self.centroids_ = self._reestimate(emb, aligned, tasks)
            if self.phases_per_skill > 1:
                self.phase_centroids_ = self._reestimate(emb, aligned, tasks, self.phases_per_skill)
        return aligned

    def _align_one(self, emb: np.ndarray, sequence: Sequence[int], bonus: np.ndarray) -> list[int]:
        """Forced alignment of one trajectory; with phases, each skill is P centroids in a row."""
        phases = self.phases_per_skill
        if phases == 1 or getattr(self, "phase_centroids_", None) is None:
            return force_align(emb, sequence, self.centroids_, bonus, self.min_segment)
        expanded = [k * phases + p for k in sequence for p in range(phases)]
        sub = force_align(emb, expanded, self.phase_centroids_, None, max(1, self.min_segment // phases))
        return sub[phases - 1 :: phases]

    def _name_jointly(self, emb, aligned, tasks, bonuses) -> list[list[int]]:
        """Name skills by clustering the aligned segments of all tasks together.

        Each position of each task's canonical sequence becomes one point, the mean of its
        aligned segments; K-means with K = `n_skills` over those points names the skills. A
        skill is shared when it stands in the sequences of two tasks or more.
        """
        # A segment is described by its second half: the work on the object, not the approach,
        # which depends on where the previous subtask left the arm.
        seg = [
            np.stack([e[(a + b) // 2 : b].mean(axis=0) for a, b in edges(bounds, len(e))])
            for e, bounds in zip(emb, aligned, strict=True)
        ]
        # One point per (task, position): the mean over that task's trajectories.
        slots = [(task, j) for task in self.tasks_ for j in range(len(self.canonical_sequences_[task]))]
        points = np.stack(
            [
                np.mean([s[j] for s, t in zip(seg, tasks, strict=True) if t == task], axis=0)
                for task, j in slots
            ]
        )
        km = KMeans(n_clusters=min(self.n_skills, len(points)), n_init=50, random_state=self.random_state)
        labels = km.fit_predict(points)
        for task in self.tasks_:
            # Neighbouring positions named alike are one skill: their runs merge.
            self.canonical_sequences_[task] = collapse(
                int(lab) for (t, _), lab in zip(slots, labels, strict=True) if t == task
            )
        uses = Counter(s for seq in self.canonical_sequences_.values() for s in set(seq))
        self.intrinsic_skills_ = sorted(s for s, n in uses.items() if n >= 2)
        self.centroids_ = km.cluster_centers_
        self.phase_centroids_ = None  # the ids changed: phases are estimated again
        return self._align_rounds(emb, tasks, bonuses)

    def _step_features(self, obs: np.ndarray, code: np.ndarray) -> np.ndarray:
        """(T, d) per-step description: the code, plus the context if asked for."""
        if self.context_features is None and self.effect_features is None:
            return code
        parts = [code / self.code_scale_]
        scaler = self.macro_.scaler_
        if self.context_features is not None:
            where = scaler.states(obs)[:-1][:, self.context_idx_]
            moving = uniform_filter1d(scaler.deltas(obs)[:, self.context_idx_], self.context_smooth, axis=0)
            w = self.context_weight
            parts += [w * where, w * moving / (moving.std(axis=0) + 1e-6)]
        if self.effect_features is not None:
            parts.append(self.effect_weight * self._effect(obs) / self.effect_scale_)
        return np.hstack(parts)

    def _effect(self, obs: np.ndarray) -> np.ndarray:
        """(T, e) smoothed absolute change of the effect dimensions."""
        moved = np.abs(self.macro_.scaler_.deltas(obs)[:, self.effect_idx_])
        return uniform_filter1d(moved, self.effect_smooth, axis=0)

    def _intrinsic_flags(self, entropy: np.ndarray, boundaries: Sequence[int]) -> list[bool]:
        return [
            float(entropy[a:b].mean()) > self.macro_.threshold_ for a, b in edges(boundaries, len(entropy))
        ]

    def _bonus(self, candidates: Sequence[int], macro_bounds: Sequence[int], n: int) -> np.ndarray:
        bonus = np.zeros(n)
        for c in [*candidates, *macro_bounds]:
            bonus[max(c - 2, 0) : c + 3] = 1.0
        return bonus

    def _median_cost(self, emb: Sequence[np.ndarray]) -> float:
        x = np.concatenate(emb)
        d = ((x[:, None, :] - self.centroids_[None, :, :]) ** 2).sum(axis=2).min(axis=1)
        return float(np.median(d)) or 1.0

    def _reestimate(self, emb, aligned, tasks, phases: int = 1) -> np.ndarray:
        """Centroid of every skill (or of each of its `phases` equal parts) from the aligned segments."""
        n = len(self.centroids_) * phases
        sums = np.zeros((n, emb[0].shape[1]))
        counts = np.zeros(n)
        for e, b, t in zip(emb, aligned, tasks, strict=True):
            for (start, end), skill in zip(edges(b, len(e)), self.canonical_sequences_[t], strict=True):
                cuts = np.linspace(start, end, phases + 1).astype(int)
                for p in range(phases):
                    sums[skill * phases + p] += e[cuts[p] : cuts[p + 1]].sum(axis=0)
                    counts[skill * phases + p] += cuts[p + 1] - cuts[p]
        out = np.repeat(self.centroids_, phases, axis=0)
        used = counts > 0
        out[used] = sums[used] / counts[used, None]
        return out

    def segment(self, obs: np.ndarray, act: np.ndarray, task: Hashable) -> Segmentation:
        """Segment one trajectory of a known task into that task's canonical skill sequence."""
        if task not in self.canonical_sequences_:
            raise ValueError(f"unknown task {task!r}; this model knows {self.tasks_}")
        check_trajectories([obs], [act], min_length=self.micro_.window)
        macro = self.macro_.segment(obs, act)
        error, code = self.micro_.signals(obs, act)
        cand = self.micro_.candidates(obs, act, error)
        emb = self._step_features(obs, code)
        sequence = self.canonical_sequences_[task]
        bonus = self.split_bonus * self._typical_cost * self._bonus(cand, macro.boundaries, len(emb))
        bounds = self._align_one(emb, sequence, bonus)
        return Segmentation(bounds, list(sequence), segment_embeddings(emb, bounds), cand, macro, error)
