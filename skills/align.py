"""Iterative refinement, task-skill alignment, canonical sequences and forced alignment.

Everything here works on per-step skill embeddings (T, d) of each trajectory and lists of
split steps; segments are described by their start steps (0 excluded), as everywhere else.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence

import numpy as np
from sklearn.cluster import KMeans


def edges(boundaries: Sequence[int], n_steps: int) -> list[tuple[int, int]]:
    """[(start, end), ...] of the segments that `boundaries` cut a trajectory of `n_steps` into."""
    cuts = [0, *sorted(boundaries), n_steps]
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]


def step_skills(boundaries: Sequence[int], skills: Sequence[int], n_steps: int) -> np.ndarray:
    """(n_steps,) skill id of every step, from the segments' starts and their skill ids."""
    out = np.empty(n_steps, dtype=int)
    for (a, b), k in zip(edges(boundaries, n_steps), skills, strict=True):
        out[a:b] = k
    return out


def segment_embeddings(embeddings: np.ndarray, boundaries: Sequence[int]) -> np.ndarray:
    """(n_segments, d) mean per-step embedding of each segment."""
    return np.stack([embeddings[a:b].mean(axis=0) for a, b in edges(boundaries, len(embeddings))])


def refine(
    embeddings: Sequence[np.ndarray],
    candidates: Sequence[Sequence[int]],
    hard: Sequence[Sequence[int]],
    n_clusters: int,
    rounds: int = 10,
    random_state: int = 0,
    min_length: int = 0,
) -> list[list[int]]:
    """Drop candidate splits between consecutive segments that K-means puts in one cluster.

    `hard` boundaries (the macro ones) are never dropped by the clustering. Repeats until
    nothing changes or `rounds` is reached; then segments shorter than `min_length` are
    merged into a neighbour (`merge_short`). Returns the kept boundaries per trajectory.
    """
    splits = [sorted(set(c) | set(h)) for c, h in zip(candidates, hard, strict=True)]
    for _ in range(rounds):
        segs = [segment_embeddings(e, s) for e, s in zip(embeddings, splits, strict=True)]
        stacked = np.concatenate(segs)
        k = min(n_clusters, len(stacked))
        labels = KMeans(n_clusters=k, n_init=10, random_state=random_state).fit_predict(stacked)
        changed = False
        offset = 0
        new_splits = []
        for s, seg, h in zip(splits, segs, hard, strict=True):
            lab = labels[offset : offset + len(seg)]
            offset += len(seg)
            keep = [b for j, b in enumerate(s) if b in h or lab[j] != lab[j + 1]]
            changed |= keep != s
            new_splits.append(keep)
        splits = new_splits
        if not changed:
            break
    if min_length:
        splits = [merge_short(e, s, min_length) for e, s in zip(embeddings, splits, strict=True)]
    return splits


def merge_short(embeddings: np.ndarray, boundaries: Sequence[int], min_length: int) -> list[int]:
    """Merge every segment shorter than `min_length` into the neighbour it is more like.

    A skill is a purposeful stretch of behaviour, not a few steps of transition between two:
    the shortest segment goes first, into the neighbour whose mean embedding is closer.
    """
    bounds = sorted(boundaries)
    while bounds:
        spans = edges(bounds, len(embeddings))
        lengths = [b - a for a, b in spans]
        j = int(np.argmin(lengths))
        if lengths[j] >= min_length:
            break
        mean = embeddings[spans[j][0] : spans[j][1]].mean(axis=0)

        def gap(k: int, spans=spans, mean=mean) -> float:
            a, b = spans[k]
            return float(((embeddings[a:b].mean(axis=0) - mean) ** 2).sum())

        if j == 0:
            drop = 0  # merge into the next segment: remove this segment's end
        elif j == len(spans) - 1:
            drop = j - 1
        else:
            drop = j - 1 if gap(j - 1) <= gap(j + 1) else j
        del bounds[drop]
    return bounds


def collapse(ids: Sequence[int]) -> tuple[int, ...]:
    """Merge runs of the same id: (3, 3, 1, 1, 2) -> (3, 1, 2)."""
    out: list[int] = []
    for i in ids:
        if not out or out[-1] != i:
            out.append(int(i))
    return tuple(out)


def edit_distance(a: Sequence[int], b: Sequence[int]) -> int:
    """Levenshtein distance between two id sequences."""
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


def canonical_sequence(sequences: Sequence[Sequence[int]]) -> tuple[int, ...]:
    """The most frequent sequence; ties go to the one closest (edit distance) to all others."""
    counts = Counter(tuple(s) for s in sequences)
    best = max(counts.values())
    tied = [s for s, c in counts.items() if c == best]
    return min(tied, key=lambda s: (sum(edit_distance(s, o) * c for o, c in counts.items()), s))


def force_align(
    embeddings: np.ndarray,
    sequence: Sequence[int],
    centroids: np.ndarray,
    min_length: int = 5,
    allowed: np.ndarray | None = None,
    constrained: Sequence[bool] | None = None,
) -> list[int]:
    """Boundaries that cut `embeddings` (T, d) into len(sequence) segments, in that order.

    Left-to-right dynamic programming: the cost of a step in segment j is its squared distance
    to the centroid of skill sequence[j]. Every segment is at least `min_length` steps long. With
    `allowed` (T,) a segment j with `constrained[j]` (default: every one) may start only where
    `allowed` is True; if no such cut exists the constraint is dropped.
    """
    n, k = len(embeddings), len(sequence)
    if k == 1:
        return []
    if n < k * min_length:
        min_length = max(1, n // k)
    cost = ((embeddings[:, None, :] - centroids[list(sequence)][None, :, :]) ** 2).sum(axis=2)  # (T, k)
    penalties: list[np.ndarray | None] = [None] * k
    if allowed is not None:
        forbidden = np.r_[np.where(np.asarray(allowed, dtype=bool), 0.0, np.inf), np.inf]
        rules = [True] * k if constrained is None else list(constrained)
        penalties = [forbidden if rule else None for rule in rules]
    bounds = _dp(cost, min_length, penalties)
    if bounds is None:  # every cut is forbidden somewhere: drop the constraint
        bounds = _dp(cost, min_length, [None] * k)
    return bounds or []


def _dp(cost: np.ndarray, min_length: int, penalties: Sequence[np.ndarray | None]) -> list[int] | None:
    """The dynamic programme of `force_align`; None if every cut is forbidden by `penalties`."""
    n, k = cost.shape
    cum = np.vstack([np.zeros(k), np.cumsum(cost, axis=0)])  # prefix sums per skill
    inf = np.inf
    # best[j][t]: least cost of steps [0, t) split into segments 0..j, segment j ending at t.
    best = np.full((k, n + 1), inf)
    back = np.zeros((k, n + 1), dtype=int)
    for t in range(min_length, n + 1):
        best[0, t] = cum[t, 0]
    for j in range(1, k):
        for t in range((j + 1) * min_length, n + 1):
            starts = np.arange(j * min_length, t - min_length + 1)
            total = best[j - 1, starts] + (cum[t, j] - cum[starts, j])
            if penalties[j] is not None:
                total = total + penalties[j][starts]
            i = int(np.argmin(total))
            best[j, t], back[j, t] = total[i], starts[i]
    if not np.isfinite(best[k - 1, n]):
        return None
    bounds = []
    t = n
    for j in range(k - 1, 0, -1):
        t = int(back[j, t])
        bounds.append(t)
    return sorted(bounds)


def assign_skills(
    seg_embeddings: Sequence[np.ndarray],
    intrinsic: Sequence[Sequence[bool]],
    tasks: Sequence[Hashable],
    n_intrinsic: int,
    random_state: int = 0,
) -> tuple[list[list[int]], np.ndarray]:
    """Task-skill alignment: skill ids per segment, and the centroid of each id.

    Intrinsic segments of all tasks are clustered together into `n_intrinsic` reusable ids.
    Each task's extrinsic segments get ids of their own (not shared with any other task): as
    many as that task's trajectories most often have extrinsic segments, by K-means within it.
    """
    ids: list[list[int]] = [[-1] * len(e) for e in seg_embeddings]
    centroids: list[np.ndarray] = []
    intr = [(i, j) for i, flags in enumerate(intrinsic) for j, f in enumerate(flags) if f]
    if intr:
        x = np.stack([seg_embeddings[i][j] for i, j in intr])
        k = min(n_intrinsic, len(x))
        km = KMeans(n_clusters=k, n_init=10, random_state=random_state).fit(x)
        for (i, j), lab in zip(intr, km.labels_, strict=True):
            ids[i][j] = int(lab)
        centroids += list(km.cluster_centers_)
    for task in sorted(set(tasks), key=str):
        members = [i for i, t in enumerate(tasks) if t == task]
        extr = [(i, j) for i in members for j, f in enumerate(intrinsic[i]) if not f]
        if not extr:
            continue
        counts = Counter(sum(not f for f in intrinsic[i]) for i in members)
        k = min(max(counts.most_common(1)[0][0], 1), len(extr))
        x = np.stack([seg_embeddings[i][j] for i, j in extr])
        km = KMeans(n_clusters=k, n_init=10, random_state=random_state).fit(x)
        base = len(centroids)
        # Number a task's extrinsic ids in the order they first appear, for readable output.
        order = sorted(
            range(k),
            key=lambda c: np.mean([j for (i, j), lab in zip(extr, km.labels_, strict=True) if lab == c]),
        )
        remap = {c: base + r for r, c in enumerate(order)}
        for (i, j), lab in zip(extr, km.labels_, strict=True):
            ids[i][j] = remap[int(lab)]
        centroids += [km.cluster_centers_[c] for c in order]
    return ids, np.stack(centroids)
