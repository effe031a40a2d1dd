"""Scores of a segmentation against ground truth (evaluation only; discovery never calls this)."""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment


@dataclass(frozen=True)
class BoundaryScore:
    precision: float
    recall: float
    f1: float
    tolerance: int


def boundary_scores(
    pred: Sequence[Sequence[int]], true: Sequence[Sequence[int]], tolerance: int
) -> BoundaryScore:
    """Precision, recall and F1 of predicted boundaries, each true one matched at most once
    by a prediction within `tolerance` steps (closest pairs first), pooled over trajectories."""
    tp = n_pred = n_true = 0
    for p, t in zip(pred, true, strict=True):
        n_pred += len(p)
        n_true += len(t)
        pairs = sorted(
            (abs(a - b), i, j) for i, a in enumerate(p) for j, b in enumerate(t) if abs(a - b) <= tolerance
        )
        used_p, used_t = set(), set()
        for _, i, j in pairs:
            if i not in used_p and j not in used_t:
                used_p.add(i)
                used_t.add(j)
        tp += len(used_p)
    precision = tp / n_pred if n_pred else 0.0
    recall = tp / n_true if n_true else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return BoundaryScore(precision, recall, f1, tolerance)


def hungarian_accuracy(pred: Sequence[np.ndarray], true: Sequence[np.ndarray]) -> tuple[float, dict]:
    """Per-step accuracy after the one-to-one matching of predicted ids to true labels that
    maximises agreement. Returns the accuracy and the matching {pred id: true label}."""
    p = np.concatenate(pred)
    t = np.concatenate(true)
    p_ids, p_inv = np.unique(p, return_inverse=True)
    t_ids, t_inv = np.unique(t, return_inverse=True)
    confusion = np.zeros((len(p_ids), len(t_ids)), dtype=int)
    np.add.at(confusion, (p_inv, t_inv), 1)
    rows, cols = linear_sum_assignment(-confusion)
    matched = confusion[rows, cols].sum()
    return float(matched / len(p)), {
        p_ids[r].item(): t_ids[c].item() for r, c in zip(rows, cols, strict=True)
    }


def canonical_correct(
    canonical: Mapping[Hashable, Sequence[int]], true_orders: Mapping[Hashable, Sequence[str]]
) -> dict[Hashable, bool]:
    """Whether each task's canonical sequence is its true subtask order under one consistent
    naming: the same id always stands for the same subtask and different ids for different ones."""
    id_to_name: dict[int, str] = {}
    name_to_id: dict[str, int] = {}
    votes: dict[int, dict[str, int]] = {}
    for task, seq in canonical.items():
        order = true_orders[task]
        if len(seq) == len(order):
            for i, name in zip(seq, order, strict=True):
                votes.setdefault(int(i), {}).setdefault(name, 0)
                votes[int(i)][name] += 1
    for i, names in votes.items():
        id_to_name[i] = max(names, key=names.get)
    for i, name in id_to_name.items():
        name_to_id.setdefault(name, i)
    out = {}
    for task, seq in canonical.items():
        order = true_orders[task]
        out[task] = len(seq) == len(order) and all(
            id_to_name.get(int(i)) == name and name_to_id.get(name) == int(i)
            for i, name in zip(seq, order, strict=True)
        )
    return out
