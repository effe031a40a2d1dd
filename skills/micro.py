"""Stage 2, micro-segmentation: a sequential VAE on fixed windows, and its error spikes.

`SequenceVAESegmenter.fit` trains on windows of W transitions that lie inside one macro
segment. Along any trajectory it then gives, per step, the reconstruction error of the
window centred there (high where a window straddles two skills) and the window's posterior
mean (a per-step skill embedding). Candidate splits are the significant peaks of the
smoothed error (the paper finds them on its second derivative; on these signals the error's
own peaks are the ones that mark splits, docs/method.md).
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks
from sklearn.base import BaseEstimator
from tqdm.auto import tqdm

from skills.features import TransitionScaler, check_trajectories
from skills.nets import SequenceVAE, gaussian_kl, minibatches, training_device


class SequenceVAESegmenter(BaseEstimator):
    """Sequential VAE over windows of `window` transitions.

    Parameters
    ----------
    window : W, transitions per window.
    latent_dim, hidden : network sizes.
    epochs, batch_size, lr : training.
    kl_weight : alpha_KL.
    free_bits : KL below this many nats per window is not penalised (keeps the latent used).
    smooth : std (steps) of the Gaussian smoothing of the error signal.
    prominence : a peak must stand this many robust standard deviations above its surroundings.
    min_distance : closest two candidate splits may be.
    random_state : seed.
    """

    def __init__(
        self,
        *,
        window: int = 15,
        latent_dim: int = 16,
        hidden: int = 64,
        epochs: int = 20,
        batch_size: int = 512,
        lr: float = 1e-3,
        kl_weight: float = 0.1,
        free_bits: float = 1.0,
        smooth: float = 2.0,
        prominence: float = 1.0,
        min_distance: int = 10,
        random_state: int = 0,
        progress: bool = False,
    ):
        self.window = window
        self.latent_dim = latent_dim
        self.hidden = hidden
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.kl_weight = kl_weight
        self.free_bits = free_bits
        self.smooth = smooth
        self.prominence = prominence
        self.min_distance = min_distance
        self.random_state = random_state
        self.progress = progress

    def _steps(self, obs: np.ndarray, act: np.ndarray):
        s = self.scaler_.states(obs)
        d = self.scaler_.deltas(obs)
        a = self.scaler_.actions(act)
        steps = np.concatenate([s[:-1], a, d], axis=1)
        # Targets: the actions and next states (as the paper), plus the state changes.
        return steps, s[:-1], np.concatenate([a, s[1:], d], axis=1)

    def _windows(self, arr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        idx = starts[:, None] + np.arange(self.window)[None, :]
        return arr[idx]

    def fit(
        self,
        observations: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        tasks: Sequence[Hashable],
        macro_boundaries: Sequence[Sequence[int]] | None = None,
        scaler: TransitionScaler | None = None,
    ) -> SequenceVAESegmenter:
        """Train on every window that fits inside one macro segment of a trajectory."""
        check_trajectories(observations, actions, tasks, min_length=self.window)
        self.scaler_ = scaler or TransitionScaler().fit(observations, actions)
        self.tasks_ = sorted(set(tasks), key=str)
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        device = training_device()
        steps_t, targets_t, firsts_t, onehot = (
            x.to(device) for x in self._training_windows(observations, actions, tasks, macro_boundaries)
        )
        model = SequenceVAE(
            steps_t.shape[2],
            firsts_t.shape[1],
            targets_t.shape[2],
            len(self.tasks_),
            self.latent_dim,
            self.hidden,
        ).to(device)
        optimiser = torch.optim.Adam(model.parameters(), lr=self.lr)
        n = len(steps_t)
        self.history_ = []
        for _ in tqdm(range(self.epochs), desc="stage 2 sequence VAE", disable=not self.progress):
            totals = np.zeros(2)
            for b in minibatches(n, self.batch_size, rng, device):
                mu, logvar = model.encode(steps_t[b])
                z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
                recon = model.decode(z, self.window)
                l_rec = (recon - targets_t[b]).pow(2).sum(dim=(1, 2)).mean()
                kl = gaussian_kl(mu, logvar, *model.prior_params(firsts_t[b], onehot[b]))
                l_kl = kl.clamp(min=self.free_bits).mean()
                loss = l_rec + self.kl_weight * l_kl
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                totals += np.array([l_rec.item(), kl.mean().item()]) * len(b)
            self.history_.append(dict(zip(("loss/recon", "loss/kl"), (totals / n).tolist(), strict=True)))
        self.model_ = model.cpu()
        return self

    def _training_windows(self, observations, actions, tasks, macro_boundaries) -> tuple[torch.Tensor, ...]:
        """(window steps, window targets, first states, one-hot tasks) of every window that
        fits inside one macro segment."""
        steps, firsts, targets, task_idx = [], [], [], []
        for i, (obs, act, task) in enumerate(zip(observations, actions, tasks, strict=True)):
            st, s, tg = self._steps(obs, act)
            edges = [0, *(macro_boundaries[i] if macro_boundaries else []), len(act)]
            starts = np.concatenate(
                [np.arange(a, b - self.window + 1) for a, b in zip(edges[:-1], edges[1:], strict=True)]
                + [np.zeros(0, dtype=int)]
            ).astype(int)
            if len(starts) == 0:
                continue
            steps.append(self._windows(st, starts))
            targets.append(self._windows(tg, starts))
            firsts.append(s[starts])
            task_idx.append(np.full(len(starts), self.tasks_.index(task)))
        steps_t = torch.tensor(np.concatenate(steps), dtype=torch.float32)
        targets_t = torch.tensor(np.concatenate(targets), dtype=torch.float32)
        firsts_t = torch.tensor(np.concatenate(firsts), dtype=torch.float32)
        onehot = torch.eye(len(self.tasks_))[torch.tensor(np.concatenate(task_idx))]
        return steps_t, targets_t, firsts_t, onehot

    # -- signals along a trajectory -------------------------------------------------------------
    def _centred(self, obs: np.ndarray, act: np.ndarray):
        st, _, tg = self._steps(np.asarray(obs), np.asarray(act))
        n = len(act)
        if n < self.window:
            raise ValueError(f"trajectory of {n} steps is shorter than the window ({self.window})")
        starts = np.arange(n - self.window + 1)
        with torch.no_grad():
            mu, _ = self.model_.encode(torch.tensor(self._windows(st, starts), dtype=torch.float32))
            recon = self.model_.decode(mu, self.window).numpy()
        err = ((recon - self._windows(tg, starts)) ** 2).sum(axis=(1, 2))
        centre = np.clip(np.arange(n) - self.window // 2, 0, n - self.window)
        return err[centre], mu.numpy()[centre]

    def signals(self, obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both per-step signals from one pass over the windows: `step_error`, `embeddings`."""
        err, mu = self._centred(obs, act)
        return (gaussian_filter1d(err, self.smooth) if self.smooth > 0 else err), mu

    def step_error(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(T,) smoothed reconstruction error of the window centred at each step."""
        return self.signals(obs, act)[0]

    def embeddings(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(T, latent) posterior mean of the window centred at each step."""
        return self._centred(obs, act)[1]

    def candidates(self, obs: np.ndarray, act: np.ndarray, error: np.ndarray | None = None) -> list[int]:
        """Candidate split steps: significant peaks of the error signal."""
        signal = self.step_error(obs, act) if error is None else error
        scale = 1.4826 * np.median(np.abs(signal - np.median(signal))) or float(signal.std()) or 1.0
        peaks, _ = find_peaks(signal, prominence=self.prominence * scale, distance=self.min_distance)
        return [int(p) for p in peaks if 0 < p < len(signal)]
