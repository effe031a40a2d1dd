"""Segmentation baselines measured in the same harness as LOKI.

- `PeltBaseline`: ruptures Pelt (RBF cost) on the standardised raw observations.
- `FixedChunkBaseline`: OPAL-style fixed-length chunks of H steps, clustered by K-means on
  their mean features; consecutive chunks of one cluster merge into a segment.
- The plain VQ-VAE baseline is `EVQVAESegmenter(enforce=False)`: stage 1 without task
  enforcement.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.cluster import KMeans

from skills.align import collapse
from skills.features import TransitionScaler, check_trajectories


class PeltBaseline(BaseEstimator):
    """Change points of the standardised kept observation dimensions (no learning)."""

    def __init__(self, *, penalty: float = 10.0, min_size: int = 10, jump: int = 5):
        self.penalty = penalty
        self.min_size = min_size
        self.jump = jump

    def fit(
        self,
        observations: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        tasks: Sequence[Hashable] | None = None,
    ) -> PeltBaseline:
        check_trajectories(observations, actions, tasks)
        self.scaler_ = TransitionScaler().fit(observations, actions)
        return self

    def segment(self, obs: np.ndarray, act: np.ndarray) -> list[int]:
        import ruptures as rpt

        x = self.scaler_.states(obs)[:-1]
        if len(x) < 2 * self.min_size:
            return []
        bkps = rpt.Pelt(model="rbf", min_size=self.min_size, jump=self.jump).fit(x).predict(pen=self.penalty)
        return [int(b) for b in bkps[:-1]]


class FixedChunkBaseline(BaseEstimator):
    """Chunks of `horizon` steps (OPAL's fixed horizon), K-means on chunk features."""

    def __init__(self, *, horizon: int = 10, n_clusters: int = 7, random_state: int = 0):
        self.horizon = horizon
        self.n_clusters = n_clusters
        self.random_state = random_state

    def _chunks(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        s = self.scaler_.states(obs)[:-1]
        a = self.scaler_.actions(act)
        x = np.concatenate([s, a], axis=1)
        n = len(x) // self.horizon * self.horizon
        chunks = x[:n].reshape(-1, self.horizon, x.shape[1]).mean(axis=1)
        if n < len(x):
            chunks = np.vstack([chunks, x[n:].mean(axis=0)])
        return chunks

    def fit(
        self,
        observations: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        tasks: Sequence[Hashable] | None = None,
    ) -> FixedChunkBaseline:
        check_trajectories(observations, actions, tasks, min_length=self.horizon)
        self.scaler_ = TransitionScaler().fit(observations, actions)
        x = np.concatenate([self._chunks(o, a) for o, a in zip(observations, actions, strict=True)])
        self.kmeans_ = KMeans(n_clusters=self.n_clusters, n_init=10, random_state=self.random_state).fit(x)
        return self

    def segment(self, obs: np.ndarray, act: np.ndarray) -> tuple[list[int], list[int]]:
        """Boundaries and one cluster id per segment."""
        labels = self.kmeans_.predict(self._chunks(obs, act))
        bounds = [i * self.horizon for i in range(1, len(labels)) if labels[i] != labels[i - 1]]
        return bounds, list(collapse(labels))
