"""What a stretch of behaviour does to the world: effect intervals and effect groups.

A manipulation skill is defined by the part of the world it changes. Given the (normalised)
world dimensions of a trajectory (the caller says which ones; nothing here knows which
objects they are), this module finds the *effect intervals* where the world moves above its
noise floor, and merges consecutive intervals that move the same dimensions into *effect
groups*. Splitting a trajectory between groups, never inside one, keeps each skill's phases
together (the approach, the work and the withdrawal) and separates skills that move
different things. Used by `SkillDiscovery(refinement="effect")`; see docs/method.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_closing, binary_opening
from sklearn.cluster import KMeans


@dataclass(frozen=True)
class EffectGroup:
    """Steps [start, end) during which the world moved, and how much each dimension moved."""

    start: int
    end: int
    profile: np.ndarray


def displacement(world: np.ndarray, lag: int = 5) -> np.ndarray:
    """(T, d) absolute change of each world dimension over `lag` steps, per step.

    `world` is (T+1, d). A change over several steps averages observation noise away, which a
    one-step difference would amplify. The last `lag` steps are padded with zeros.
    """
    world = np.asarray(world, dtype=float)
    out = np.zeros((len(world) - 1, world.shape[1]))
    if len(world) > lag:
        out[: len(world) - lag] = np.abs(world[lag:] - world[:-lag]) / lag
    return out


def noise_threshold(magnitudes: Sequence[np.ndarray], random_state: int = 0) -> float:
    """Level that separates resting from moving: midway (in log) between two K-means levels.

    `magnitudes` are per-step displacement sums of the training trajectories; most steps of a
    manipulation trajectory leave the world still, so the lower level is the noise floor.
    """
    x = np.concatenate([np.asarray(m, dtype=float).ravel() for m in magnitudes])
    x = np.log(x[x > 0])  # exact zeros are padding (the last `lag` steps), not the noise floor
    if len(x) < 2 or np.ptp(x) == 0:
        raise ValueError("the world dimensions never move: no effect to segment by")
    centres = KMeans(n_clusters=2, n_init=10, random_state=random_state).fit(x[:, None]).cluster_centers_
    return float(np.exp(centres.mean()))


def effect_groups(
    disp: np.ndarray,
    threshold: float,
    *,
    bridge: int = 9,
    min_length: int = 5,
    similarity: float = 0.5,
) -> list[EffectGroup]:
    """Effect groups of one trajectory from its `displacement`.

    Steps whose summed displacement exceeds `threshold` are moving; pauses shorter than
    `bridge` steps are bridged and blips shorter than `min_length` removed (binary closing
    and opening). Consecutive intervals whose profiles (total displacement per dimension)
    have cosine similarity above `similarity` move the same thing and form one group.
    """
    moving = np.asarray(disp).sum(axis=1) > threshold
    if bridge > 1:
        moving = binary_closing(moving, np.ones(bridge, dtype=bool))
    if min_length > 1:
        moving = binary_opening(moving, np.ones(min_length, dtype=bool))
    edges = np.diff(np.r_[0, moving.astype(int), 0])
    groups: list[EffectGroup] = []
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        profile = disp[a:b].sum(axis=0)
        if groups and _cosine(groups[-1].profile, profile) > similarity:
            last = groups[-1]
            groups[-1] = EffectGroup(last.start, int(b), last.profile + profile)
        else:
            groups.append(EffectGroup(int(a), int(b), profile))
    return groups


def allowed_splits(groups: Sequence[EffectGroup], n_steps: int) -> np.ndarray:
    """(n_steps,) True where a new segment may start: anywhere but inside a group."""
    allowed = np.ones(n_steps, dtype=bool)
    for g in groups:
        allowed[g.start + 1 : g.end] = False
    return allowed


def gaps(groups: Sequence[EffectGroup]) -> list[tuple[int, int]]:
    """[(end of group j, start of group j+1), ...]: where the splits between groups can fall."""
    return [(a.end, b.start) for a, b in zip(groups[:-1], groups[1:], strict=True)]


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    norm = float(np.linalg.norm(a) * np.linalg.norm(b))
    return float(a @ b) / norm if norm > 0 else 0.0
