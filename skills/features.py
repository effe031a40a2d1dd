"""Turning raw trajectories into the normalised transition features every stage learns from.

Arrays in, arrays out. A trajectory is `observations` of shape (T+1, D) and `actions` of
shape (T, A); a transition is (s_t, a_t, s_{t+1}).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def check_trajectories(
    observations: Sequence[np.ndarray],
    actions: Sequence[np.ndarray],
    tasks: Sequence | None = None,
    min_length: int = 1,
) -> None:
    """Raise ValueError naming the first trajectory whose arrays are unusable."""
    if len(observations) != len(actions):
        raise ValueError(f"got {len(observations)} observation arrays but {len(actions)} action arrays")
    if tasks is not None and len(tasks) != len(observations):
        raise ValueError(f"got {len(tasks)} task labels for {len(observations)} trajectories")
    if not observations:
        raise ValueError("no trajectories given")
    dims = None
    for i, (obs, act) in enumerate(zip(observations, actions, strict=True)):
        obs, act = np.asarray(obs), np.asarray(act)
        if obs.ndim != 2 or act.ndim != 2:
            raise ValueError(
                f"trajectory {i}: observations must be (T+1, D) and actions (T, A), got "
                f"{obs.shape} and {act.shape}"
            )
        if len(obs) != len(act) + 1:
            raise ValueError(
                f"trajectory {i}: {len(obs)} observations for {len(act)} actions; expected T+1 for T"
            )
        if dims is None:
            dims = (obs.shape[1], act.shape[1])
        elif (obs.shape[1], act.shape[1]) != dims:
            raise ValueError(
                f"trajectory {i}: dimensions {(obs.shape[1], act.shape[1])} differ from "
                f"trajectory 0's {dims} (observation, action)"
            )
        for name, values in (("observations", obs), ("actions", act)):
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if len(bad):
                raise ValueError(f"trajectory {i} (0-based): {name} hold NaN or inf from step {bad[0]}")
        if len(act) < min_length:
            raise ValueError(
                f"trajectory {i}: {len(act)} steps, shorter than the {min_length} this stage needs"
            )


@dataclass
class TransitionScaler:
    """Drops near-constant observation dimensions and z-scores the rest, fitted on training data.

    Dimensions with std below `min_std` (unused objects, pure sensor noise) are dropped: z-scoring
    them would amplify noise. State changes are scaled by their own std, since raw s_{t+1}
    is dominated by s_t.
    """

    min_std: float = 0.01

    def fit(self, observations: Sequence[np.ndarray], actions: Sequence[np.ndarray]) -> TransitionScaler:
        obs = np.concatenate(observations)
        act = np.concatenate(actions)
        deltas = np.concatenate([np.diff(o, axis=0) for o in observations])
        std = obs.std(axis=0)
        self.keep_ = np.flatnonzero(std >= self.min_std)
        if len(self.keep_) == 0:
            raise ValueError(f"every observation dimension has std below min_std={self.min_std}")
        self.obs_mean_ = obs.mean(axis=0)[self.keep_]
        self.obs_std_ = std[self.keep_]
        self.delta_std_ = np.maximum(deltas.std(axis=0)[self.keep_], 1e-6)
        self.act_mean_ = act.mean(axis=0)
        self.act_std_ = np.maximum(act.std(axis=0), 1e-6)
        return self

    def states(self, observations: np.ndarray) -> np.ndarray:
        """(T+1, d) normalised kept observation dimensions."""
        return (np.asarray(observations)[:, self.keep_] - self.obs_mean_) / self.obs_std_

    def deltas(self, observations: np.ndarray) -> np.ndarray:
        """(T, d) state changes s_{t+1} - s_t over their std."""
        return np.diff(np.asarray(observations)[:, self.keep_], axis=0) / self.delta_std_

    def actions(self, actions: np.ndarray) -> np.ndarray:
        return (np.asarray(actions) - self.act_mean_) / self.act_std_

    def kept_index(self, features: Sequence[int] | None) -> np.ndarray:
        """Positions, among the kept dimensions, of the raw observation dimensions `features`."""
        if features is None:
            return np.arange(len(self.keep_))
        wanted = set(int(f) for f in features)
        return np.array([i for i, k in enumerate(self.keep_) if int(k) in wanted], dtype=int)

    def to_dict(self) -> dict:
        return {
            k: np.asarray(getattr(self, k)).tolist()
            for k in ("keep_", "obs_mean_", "obs_std_", "delta_std_", "act_mean_", "act_std_")
        } | {"min_std": self.min_std}

    @classmethod
    def from_dict(cls, d: dict) -> TransitionScaler:
        """A fitted scaler from `to_dict`'s values, refused (ValueError) unless they are finite,
        the stds positive, and the state and action arrays of matching lengths."""
        scaler = cls(min_std=float(d["min_std"]))
        for k in ("obs_mean_", "obs_std_", "delta_std_", "act_mean_", "act_std_"):
            values = np.asarray(d[k], dtype=np.float64)
            if values.ndim != 1 or not np.isfinite(values).all():
                raise ValueError(f"normalisation {k} must be a list of finite numbers")
            if k.endswith("std_") and (values <= 0).any():
                raise ValueError(f"normalisation {k} must be positive")
            setattr(scaler, k, values)
        keep = np.asarray(d["keep_"])
        if keep.ndim != 1 or not np.issubdtype(keep.dtype, np.integer) or (keep < 0).any():
            raise ValueError("normalisation keep_ must be a list of observation indices (integers >= 0)")
        scaler.keep_ = keep.astype(int)
        n = len(scaler.keep_)
        if {len(scaler.obs_mean_), len(scaler.obs_std_), len(scaler.delta_std_)} != {n} or len(
            scaler.act_mean_
        ) != len(scaler.act_std_):
            raise ValueError("normalisation arrays have mismatched lengths")
        return scaler


@dataclass(frozen=True)
class ActionPositions:
    """Actions that move position targets: the env sets target = obs[dims] + scale * action.

    Position-controlled robots commanded by increments (joint-velocity actions integrated
    into position targets) have this form. Knowing it lets an action-chunking policy predict
    each chunk as targets relative to the chunk's first state, which can be ensembled over
    time as absolute targets (`skills.policy.ChunkedActor`) instead of as increments that
    assume the arm went where an older prediction meant it to.
    """

    dims: tuple[int, ...]
    """Observation dimensions the actions increment, one per action dimension, in order."""
    scale: float
    """Change of the target per unit of action."""

    def __post_init__(self) -> None:
        if not self.dims or self.scale <= 0:
            raise ValueError(
                f"ActionPositions needs dims and a positive scale, got {self.dims}, {self.scale}"
            )

    def normalised(self, observations: np.ndarray, scaler: TransitionScaler) -> np.ndarray:
        """(n, A) positions in the scaler's normalised action units: normalised action + this
        is the normalised target, up to a constant."""
        obs = np.atleast_2d(np.asarray(observations, dtype=np.float64))
        self.check(scaler)
        return obs[:, list(self.dims)] / self.scale / scaler.act_std_

    def check(self, scaler: TransitionScaler) -> None:
        """Raise unless there is one position per action of `scaler`."""
        if len(self.dims) != len(scaler.act_std_):
            raise ValueError(f"ActionPositions has {len(self.dims)} dims for {len(scaler.act_std_)} actions")

    def to_dict(self) -> dict:
        return {"dims": [int(d) for d in self.dims], "scale": float(self.scale)}

    @classmethod
    def from_dict(cls, d: dict) -> ActionPositions:
        dims, scale = d["dims"], float(d["scale"])
        if not all(isinstance(x, int) and x >= 0 for x in dims) or not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"action_positions needs dims >= 0 and a finite positive scale, got {d}")
        return cls(dims=tuple(dims), scale=scale)
