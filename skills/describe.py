"""How each step is described to refinement and alignment.

The sequence-VAE code says how the robot moves. With `position_features` (a deviation from the
paper, whose description is the code alone) each step also carries where those dimensions
are and which way they go: the standardised values and their smoothed changes. For a robot
arm, its joint positions: what tells one subtask's reach from another's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.ndimage import uniform_filter1d

from skills.features import TransitionScaler

#: Width, in steps, of the moving average of the positions' changes.
MOTION_SMOOTH = 5


class StepDescription:
    """Per-step description: the code, standardised and with the positions, or the code alone."""

    def __init__(self, position_features: Sequence[int] | None = None):
        self.position_features = position_features

    def fit(self, codes: Sequence[np.ndarray], scaler: TransitionScaler) -> StepDescription:
        """codes: (T_i, latent) per training trajectory; `scaler` maps raw dimensions."""
        self.scaler_ = scaler
        self.code_dim_ = codes[0].shape[1]
        self.code_scale_ = np.concatenate(codes).std(axis=0) + 1e-6
        if self.position_features is not None:
            self.position_idx_ = scaler.kept_index(self.position_features)
        return self

    def code(self, description: np.ndarray) -> np.ndarray:
        """(n, latent) the code part of descriptions (n, d): where they came from in `transform`."""
        return description[:, : self.code_dim_]

    def transform(self, observations: np.ndarray, code: np.ndarray) -> np.ndarray:
        """(T, d) description of a trajectory's steps from its raw observations (T+1, D)."""
        if self.position_features is None:
            return code
        where = self.scaler_.states(observations)[:-1][:, self.position_idx_]
        moving = uniform_filter1d(
            self.scaler_.deltas(observations)[:, self.position_idx_], MOTION_SMOOTH, axis=0
        )
        return np.hstack([code / self.code_scale_, where, moving / (moving.std(axis=0) + 1e-6)])
