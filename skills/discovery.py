"""LOKI skill discovery, stages 1 and 2 end to end, as one estimator.

    discovery = SkillDiscovery(macro=EVQVAESegmenter(encoder_features=range(18)))
    discovery.fit(observations, actions, tasks)
    result = discovery.segment(obs, act, task)      # any trajectory, given its weak label

`fit` runs macro-segmentation, trains the sequential VAE inside the macro segments, refines
the candidate splits (by what each stretch of behaviour moves, `refinement="effect"`, or by
the paper's K-means merging, `refinement="kmeans"`), assigns skill ids by task-skill
alignment, picks a canonical skill sequence per task and force-aligns every trajectory to it.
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
from skills.effects import EffectGroup, allowed_splits, displacement, effect_groups, gaps, noise_threshold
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
    refinement : how candidate splits are refined. "kmeans": the paper's iterative K-means
        merging (`refine_clusters`, `refine_rounds`, `min_skill_length`). "effect": split
        only between *effect groups* (`skills.effects`: stretches in which the same world
        dimensions move), at the candidate split (error peak or macro boundary) with the
        highest error in each gap, and the forced alignment never cuts inside a group; needs
        `effect_features`. A deviation, see docs/method.md.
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
    effect_features : raw observation dimensions of the world (not the robot): what the
        "effect" refinement segments by, and, with `effect_weight` > 0, whose smoothed absolute
        change is appended to each step's description (which part of the world the step
        moves). None: neither (the paper's form).
    effect_weight : weight of that appended effect description (0: not appended).
    effect_smooth : width, in steps, of the moving average of the absolute changes.
    effect_lag : steps over which the effect refinement measures the world's displacement.
    effect_name_weight : with the effect refinement and `n_skills`, weight of what a segment
        moved (its unit effect profile) against its embedding when skills are named.
    split_features : with the effect refinement, raw observation dimensions whose
        standardised values decide where, between two effect groups, one skill ends and the
        next begins (for a robot: its joint positions, where the hand is). None: the whole
        per-step description.
    action_snap : with the effect refinement, each such split then moves to the largest
        change of action within this many steps before it (the command changes before the
        hand's position shows it). 0: off.
    random_state : seed handed to both stages and to K-means.
    """

    def __init__(
        self,
        *,
        macro: EVQVAESegmenter | None = None,
        micro: SequenceVAESegmenter | None = None,
        n_intrinsic: int = 3,
        refinement: str = "kmeans",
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
        effect_weight: float = 0.0,
        effect_smooth: int = 31,
        effect_lag: int = 5,
        effect_name_weight: float = 10.0,
        split_features: Sequence[int] | None = None,
        action_snap: int = 0,
        progress: bool = False,
    ):
        self.macro = macro
        self.micro = micro
        self.n_intrinsic = n_intrinsic
        self.refinement = refinement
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
        self.effect_lag = effect_lag
        self.effect_name_weight = effect_name_weight
        self.split_features = split_features
        self.action_snap = action_snap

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
        if self.refinement not in ("kmeans", "effect"):
            raise ValueError(f"refinement must be 'kmeans' or 'effect', got {self.refinement!r}")
        if self.refinement == "effect" and self.effect_features is None:
            raise ValueError("refinement='effect' needs effect_features (the world's observation dimensions)")
        self.macro_.progress = self.micro_.progress = self.progress
        self.macro_.fit(observations, actions, tasks)
        macro = [self.macro_.segment(o, a) for o, a in zip(observations, actions, strict=True)]
        self.micro_.fit(
            observations, actions, tasks, [m.boundaries for m in macro], scaler=self.macro_.scaler_
        )
        codes, err, cand = [], [], []
        for o, a in tqdm(
            list(zip(observations, actions, strict=True)), desc="signals", disable=not self.progress
        ):
            e, z = self.micro_.signals(o, a)
            err.append(e)
            cand.append(self.micro_.candidates(o, a, e))
            codes.append(z)
        self.train_signals_ = {"error": err, "candidates": cand, "macro": macro}
        return self._fit_structure(observations, actions, codes, tasks)

    def _fit_structure(
        self,
        observations: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        codes: Sequence[np.ndarray],
        tasks: Sequence[Hashable],
    ) -> SkillDiscovery:
        """Refinement, task-skill alignment and forced alignment, on the fitted stages' signals."""
        err, cand, macro = (self.train_signals_[k] for k in ("error", "candidates", "macro"))
        emb = list(codes)
        self.code_scale_ = np.concatenate(emb).std(axis=0) + 1e-6
        if self.context_features is not None:
            self.context_idx_ = self.macro_.scaler_.kept_index(self.context_features)
        if self.effect_features is not None:
            self.effect_idx_ = self.macro_.scaler_.kept_index(self.effect_features)
            self.effect_scale_ = np.concatenate([self._effect(o) for o in observations]).std(axis=0) + 1e-6
        if self.context_features is not None or self.effect_weight > 0:
            emb = [self._step_features(o, e) for o, e in zip(observations, emb, strict=True)]
        if self.refinement == "effect":
            world = [self._displacement(o) for o in observations]
            self.effect_threshold_ = noise_threshold([w.sum(axis=1) for w in world], self.random_state)
            if self.split_features is not None:
                self.split_idx_ = self.macro_.scaler_.kept_index(self.split_features)
            effects = [
                self._effect_track(self._groups(w), o, a, e)
                for w, o, a, e in zip(world, observations, actions, emb, strict=True)
            ]
            refined = [_split_gaps(x.groups, e) for x, e in zip(effects, err, strict=True)]
        else:
            refined = refine(
                emb,
                cand,
                [m.boundaries for m in macro],
                self.refine_clusters,
                self.refine_rounds,
                self.random_state,
                self.min_skill_length,
            )
            effects = [None] * len(emb)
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
        self.phase_centroids_ = None
        self.gap_centroids_ = None
        if self.refinement == "effect" and self.n_skills is not None:
            # Name first: every effect group is one skill, so each task has as many positions
            # as its trajectories most often have groups; naming the positions settles the
            # ids before the alignment places the splits.
            for t in self.tasks_:
                counts = Counter(len(x.groups) for x, ti in zip(effects, tasks, strict=True) if ti == t)
                self.canonical_sequences_[t] = tuple(range(counts.most_common(1)[0][0]))
            self._name_slots(emb, refined, tasks, effects)
        self._estimate_gap_centroids(refined, tasks, effects)
        aligned = self._align_rounds(emb, tasks, bonuses, effects)
        if self.refinement == "kmeans" and self.n_skills is not None:
            self._name_slots(emb, aligned, tasks, effects)
            aligned = self._align_rounds(emb, tasks, bonuses, effects)
        self.boundaries_ = [self._snap(b, x) for b, x in zip(aligned, effects, strict=True)]
        self.skills_ = [list(self.canonical_sequences_[t]) for t in tasks]
        self.segment_embeddings_ = [
            segment_embeddings(e, b) for e, b in zip(emb, self.boundaries_, strict=True)
        ]
        self.n_skills_ = len(self.centroids_)
        return self

    def _align_rounds(self, emb, tasks, bonuses, effects) -> list[list[int]]:
        """Force-align every trajectory to its task's sequence, re-estimating the centroids.

        The last alignment uses the final centroids, so the training boundaries are the ones
        `segment` gives on the same trajectory (beta and pi learn from these).
        """
        for _ in range(self.align_rounds):
            aligned = self._align_all(emb, tasks, bonuses, effects)
            self.centroids_ = self._reestimate(emb, aligned, tasks)
            if self.phases_per_skill > 1:
                self.phase_centroids_ = self._reestimate(emb, aligned, tasks, self.phases_per_skill)
            self._estimate_gap_centroids(aligned, tasks, effects)
        return self._align_all(emb, tasks, bonuses, effects)

    def _align_all(self, emb, tasks, bonuses, effects) -> list[list[int]]:
        """One alignment of every trajectory with the current centroids; sets `_typical_cost`
        from them, the split bonus's scale that `segment` uses too."""
        self._typical_cost = self._median_cost(emb)
        scale = self.split_bonus * self._typical_cost
        return [
            self._align_one(e, self.canonical_sequences_[t], scale * b, x)
            for e, t, b, x in zip(emb, tasks, bonuses, effects, strict=True)
        ]

    def _align_one(
        self,
        emb: np.ndarray,
        sequence: Sequence[int],
        bonus: np.ndarray,
        effect: _Effect | None,
    ) -> list[int]:
        """Forced alignment of one trajectory to `sequence`.

        With effect groups, one per skill of the sequence, each split falls in the gap
        between two groups, where the withdrawal of one skill best gives way to the approach
        of the next (`_split_between`). Otherwise dynamic programming (`force_align`), never
        cutting inside a group; with phases, each skill is P centroids in a row.
        """
        if effect is not None and len(effect.groups) == len(sequence) and self.gap_centroids_ is not None:
            return self._split_between(effect, sequence)
        allowed = None if effect is None else allowed_splits(effect.groups, len(emb))
        phases = self.phases_per_skill
        if phases == 1 or getattr(self, "phase_centroids_", None) is None:
            return force_align(emb, sequence, self.centroids_, bonus, self.min_segment, allowed)
        expanded = [k * phases + p for k in sequence for p in range(phases)]
        starts_skill = [p == 0 for _ in sequence for p in range(phases)]
        sub = force_align(
            emb,
            expanded,
            self.phase_centroids_,
            None,
            max(1, self.min_segment // phases),
            allowed,
            starts_skill,
        )
        return sub[phases - 1 :: phases]

    def _split_between(self, effect: _Effect, sequence: Sequence[int]) -> list[int]:
        """One split per gap between effect groups, at the least two-centroid cost.

        In the gap after skill j's group, steps before the split are scored against the
        centroid of skill j's withdrawal and steps after it against skill j+1's approach
        (both in the `split_features` description).
        """
        bounds = []
        for j, (lo, hi) in enumerate(gaps(effect.groups)):
            x = effect.where[lo:hi]
            if len(x) < 2:
                bounds.append(hi)
                continue
            before = ((x - self.gap_centroids_[sequence[j], 1]) ** 2).sum(axis=1)
            after = ((x - self.gap_centroids_[sequence[j + 1], 0]) ** 2).sum(axis=1)
            cost = np.r_[0.0, np.cumsum(before)] + np.r_[np.cumsum(after[::-1])[::-1], 0.0]
            bounds.append(lo + 1 + int(np.argmin(cost[1:-1])))
        return bounds

    def _estimate_gap_centroids(self, aligned, tasks, effects) -> None:
        """Centroids of every skill's approach (before its group) and withdrawal (after it)."""
        if self.refinement != "effect":
            return
        d = effects[0].where.shape[1]
        sums = np.zeros((len(self.centroids_), 2, d))
        counts = np.zeros((len(self.centroids_), 2))
        for b, t, x in zip(aligned, tasks, effects, strict=True):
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
        out = np.broadcast_to(np.concatenate([x.where for x in effects]).mean(axis=0), sums.shape).copy()
        used = counts > 0
        out[used] = sums[used] / counts[used][:, None]
        self.gap_centroids_ = out

    def _name_slots(self, emb, aligned, tasks, effects) -> None:
        """Name skills by clustering the segments of all tasks together.

        Each position of each task's canonical sequence becomes one point, the mean of its
        segments; K-means with K = `n_skills` over those points names the skills. A skill is
        shared when it stands in the sequences of two tasks or more. With effect groups, a
        point also holds what its group moved (the unit profile, weighted by
        `effect_name_weight`): the same element moved means the same skill.
        """
        # A segment is described by its second half: the work on the object, not the approach,
        # which depends on where the previous subtask left the arm.
        seg = [
            np.stack([e[(a + b) // 2 : b].mean(axis=0) for a, b in edges(bounds, len(e))])
            for e, bounds in zip(emb, aligned, strict=True)
        ]
        if self.refinement == "effect":
            seg = [
                np.hstack([s, self.effect_name_weight * _unit_profiles(x.groups, len(s))])
                for s, x in zip(seg, effects, strict=True)
            ]
        # One point per (task, position): the mean over that task's trajectories.
        slots = [(task, j) for task in self.tasks_ for j in range(len(self.canonical_sequences_[task]))]
        points = np.stack(
            [
                np.mean([s[j] for s, t in zip(seg, tasks, strict=True) if t == task and len(s) > j], axis=0)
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
        self.centroids_ = km.cluster_centers_[:, : emb[0].shape[1]]
        self.phase_centroids_ = None  # the ids changed: phases are estimated again

    def _step_features(self, obs: np.ndarray, code: np.ndarray) -> np.ndarray:
        """(T, d) per-step description: the code, plus the context if asked for."""
        if self.context_features is None and self.effect_weight <= 0:
            return code
        parts = [code / self.code_scale_]
        scaler = self.macro_.scaler_
        if self.context_features is not None:
            where = scaler.states(obs)[:-1][:, self.context_idx_]
            moving = uniform_filter1d(scaler.deltas(obs)[:, self.context_idx_], self.context_smooth, axis=0)
            w = self.context_weight
            parts += [w * where, w * moving / (moving.std(axis=0) + 1e-6)]
        if self.effect_weight > 0:
            parts.append(self.effect_weight * self._effect(obs) / self.effect_scale_)
        return np.hstack(parts)

    def _effect(self, obs: np.ndarray) -> np.ndarray:
        """(T, e) smoothed absolute change of the effect dimensions."""
        moved = np.abs(self.macro_.scaler_.deltas(obs)[:, self.effect_idx_])
        return uniform_filter1d(moved, self.effect_smooth, axis=0)

    def _displacement(self, obs: np.ndarray) -> np.ndarray:
        """(T, e) displacement of the (normalised) effect dimensions over `effect_lag` steps."""
        return displacement(self.macro_.scaler_.states(obs)[:, self.effect_idx_], self.effect_lag)

    def _groups(self, disp: np.ndarray) -> list[EffectGroup]:
        return effect_groups(disp, self.effect_threshold_)

    def _effect_track(self, groups, obs: np.ndarray, act: np.ndarray, emb: np.ndarray) -> _Effect:
        change = np.linalg.norm(np.diff(self.macro_.scaler_.actions(act), axis=0), axis=1)
        return _Effect(groups, self._split_description(obs, emb), np.r_[0.0, change])

    def _snap(self, bounds: list[int], effect: _Effect | None) -> list[int]:
        """Move each split between two effect groups to the largest change of action in the
        `action_snap` steps before it, staying in its gap: the demonstrator changes its
        command first, and the hand, by whose position the split was placed, follows."""
        if effect is None or not self.action_snap:
            return bounds
        out = []
        for b in bounds:
            lo = max([g.end for g in effect.groups if g.end <= b], default=0)
            start = max(lo + 1, b - self.action_snap)
            out.append(start + int(np.argmax(effect.action_change[start : b + 1])) if b >= start else b)
        return out

    def _split_description(self, obs: np.ndarray, emb: np.ndarray) -> np.ndarray:
        """(T, d) what the split between two effect groups is decided on."""
        if self.split_features is None:
            return emb
        return self.macro_.scaler_.states(obs)[:-1][:, self.split_idx_]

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
        effect = None
        if self.refinement == "effect":
            effect = self._effect_track(self._groups(self._displacement(obs)), obs, act, emb)
        bounds = self._snap(self._align_one(emb, sequence, bonus, effect), effect)
        return Segmentation(bounds, list(sequence), segment_embeddings(emb, bounds), cand, macro, error)


@dataclass(frozen=True)
class _Effect:
    """A trajectory's effect groups and the per-step description its splits are decided on."""

    groups: list[EffectGroup]
    where: np.ndarray
    action_change: np.ndarray
    """(T,) norm of the change of the (normalised) action into each step."""


def _split_gaps(groups: Sequence[EffectGroup], error: np.ndarray, margin: int = 5) -> list[int]:
    """One split in each gap between effect groups: where the error is highest.

    The first and last `margin` steps of a gap are left out (the error rises as a window
    reaches into a group); a gap too short for that is split at its middle.
    """
    splits = []
    for lo, hi in gaps(groups):
        if hi - lo > 2 * margin + 1:
            splits.append(lo + margin + int(np.argmax(error[lo + margin : hi - margin])))
        else:
            splits.append((lo + hi) // 2)
    return splits


def _unit_profiles(groups: Sequence[EffectGroup], n_segments: int) -> np.ndarray:
    """(n_segments, e) unit-norm effect profile of each segment's group (zeros if none)."""
    d = len(groups[0].profile) if groups else 0
    out = np.zeros((n_segments, d))
    if len(groups) == n_segments:
        for j, g in enumerate(groups):
            out[j] = g.profile / (np.linalg.norm(g.profile) or 1.0)
    return out
