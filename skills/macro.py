"""Stage 1, macro-segmentation: the enforced VQ-VAE and change points of its code entropy.

`EVQVAESegmenter.fit` learns, from transitions and weak task labels, a codebook whose codes
belong to tasks; the chosen code of a transition is the nearest code *of its task*. Motions
that only one task contains end up close to that task's code (low entropy of the code
distribution); motions several tasks share sit between codes (high entropy). Pelt with an
RBF cost cuts the entropy curve into macro segments, each marked intrinsic (shared, high
entropy) or extrinsic (task-specific, low entropy).

Deviations from the paper (docs/method.md): each pairwise term of the divergence loss is
capped at `divergence_margin`, entropy distances are scaled by their training median, the
encoder may read a subset of observation dimensions (``encoder_features``), and the decoder
also sees s_t.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass

import numpy as np
import ruptures as rpt
import torch
from scipy.ndimage import uniform_filter1d
from scipy.spatial.distance import pdist
from sklearn.base import BaseEstimator
from sklearn.cluster import KMeans
from tqdm.auto import tqdm

from skills.features import TransitionScaler, check_trajectories
from skills.nets import EVQVAE, minibatches, training_device

#: The parts of stage 1's loss, as its `history_` names them (per epoch, mean over steps).
LOSSES = ("loss/recon", "loss/codebook", "loss/commit", "loss/divergence")


@dataclass(frozen=True)
class MacroSegments:
    """Macro segmentation of one trajectory."""

    boundaries: list[int]
    """Steps at which a new macro segment starts (0 excluded)."""
    intrinsic: list[bool]
    """One flag per segment: shared across tasks (high entropy) or task-specific."""
    entropy: np.ndarray
    """(T,) entropy of the code distribution per transition (smoothed)."""
    log_probs: np.ndarray
    """(T, K) log p_t(k) per code."""


class EVQVAESegmenter(BaseEstimator):
    """Enforced VQ-VAE on transitions (s_t, a_t, s_{t+1}) with weak task labels.

    Parameters
    ----------
    codes_per_task : codebook vectors reserved for each task.
    latent_dim, hidden : sizes of the networks.
    epochs, batch_size, lr : training.
    commitment : beta, weight of the commitment loss.
    divergence : gamma, weight of the divergence loss.
    divergence_margin : each pairwise squared code distance counts up to this much (the
        paper's unbounded negative sum drives the codes apart for ever).
    enforce : quantise to the nearest code of the transition's task (EVQ-VAE); False gives a
        plain VQ-VAE (nearest of all codes), the baseline.
    encoder_features : raw observation dimensions the encoder reads (None: all kept ones).
    penalty, min_size, smooth : Pelt penalty, shortest macro segment, moving-average width
        applied to the entropy before Pelt.
    random_state : seed for torch and K-means.
    """

    def __init__(
        self,
        *,
        codes_per_task: int = 1,
        latent_dim: int = 8,
        hidden: int = 128,
        epochs: int = 20,
        batch_size: int = 512,
        lr: float = 1e-3,
        commitment: float = 1.0,
        divergence: float = 1.0,
        divergence_margin: float = 4.0,
        enforce: bool = True,
        encoder_features: Sequence[int] | None = None,
        penalty: float = 3.0,
        min_size: int = 10,
        smooth: int = 5,
        random_state: int = 0,
        progress: bool = False,
    ):
        self.codes_per_task = codes_per_task
        self.latent_dim = latent_dim
        self.hidden = hidden
        self.epochs = epochs
        self.batch_size = batch_size
        self.lr = lr
        self.commitment = commitment
        self.divergence = divergence
        self.divergence_margin = divergence_margin
        self.enforce = enforce
        self.encoder_features = encoder_features
        self.penalty = penalty
        self.min_size = min_size
        self.smooth = smooth
        self.random_state = random_state
        self.progress = progress

    # -- features -------------------------------------------------------------------------
    def _inputs(self, obs: np.ndarray, act: np.ndarray):
        s = self.scaler_.states(obs)
        d = self.scaler_.deltas(obs)
        a = self.scaler_.actions(act)
        enc = np.concatenate([s[:-1, self.enc_idx_], a, d[:, self.enc_idx_]], axis=1)
        target = np.concatenate([a, d], axis=1)
        return enc, s[:-1], target

    # -- fitting ----------------------------------------------------------------------------
    def fit(
        self,
        observations: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        tasks: Sequence[Hashable],
        scaler: TransitionScaler | None = None,
    ) -> EVQVAESegmenter:
        """Learn the codebook and the intrinsic/extrinsic entropy threshold.

        observations : list of arrays of shape (T_i + 1, D); actions : list of (T_i, A);
        tasks : one weak label per trajectory; scaler : a fitted normalisation to share with
        the other stages (default: one fitted here).
        """
        check_trajectories(observations, actions, tasks, min_length=2)
        self.tasks_ = sorted(set(tasks), key=str)
        if len(self.tasks_) < 2:
            raise ValueError(f"the EVQ-VAE needs at least two tasks to contrast, got {self.tasks_}")
        self.scaler_ = scaler or TransitionScaler().fit(observations, actions)
        self.enc_idx_ = self.scaler_.kept_index(self.encoder_features)
        if len(self.enc_idx_) == 0:
            raise ValueError(f"encoder_features {self.encoder_features} keeps no usable dimension")
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        enc, state, target, task_idx = self._training_steps(observations, actions, tasks)
        n_tasks = len(self.tasks_)
        n_codes = n_tasks * self.codes_per_task
        self.code_task_ = np.repeat(np.arange(n_tasks), self.codes_per_task)
        # Without enforcement every task may use every code.
        allowed_by_task = torch.tensor(
            self.code_task_[None, :] == np.arange(n_tasks)[:, None]
            if self.enforce
            else np.ones((n_tasks, n_codes), dtype=bool)
        )
        device = training_device()
        self.model_ = EVQVAE(
            enc.shape[1], state.shape[1], target.shape[1], n_tasks, n_codes, self.latent_dim, self.hidden
        ).to(device)
        steps = tuple(x.to(device) for x in (enc, state, target, task_idx, allowed_by_task))
        self._train(*steps, rng)
        self._calibrate(steps[0], steps[3], steps[4], observations, actions)
        return self

    def _training_steps(self, observations, actions, tasks) -> tuple[torch.Tensor, ...]:
        """(encoder input, state, reconstruction target, task index) of every step."""
        parts = [self._inputs(o, a) for o, a in zip(observations, actions, strict=True)]
        enc = torch.tensor(np.concatenate([p[0] for p in parts]), dtype=torch.float32)
        state = torch.tensor(np.concatenate([p[1] for p in parts]), dtype=torch.float32)
        target = torch.tensor(np.concatenate([p[2] for p in parts]), dtype=torch.float32)
        task_idx = torch.tensor(
            np.concatenate([[self.tasks_.index(t)] * len(p[0]) for t, p in zip(tasks, parts, strict=True)])
        )
        return enc, state, target, task_idx

    def _train(self, enc, state, target, task_idx, allowed_by_task, rng: np.random.Generator) -> None:
        """The codebook and the networks by minibatch descent; the loss parts per epoch in `history_`."""
        onehot = torch.eye(len(self.tasks_)).to(enc.device)
        optimiser = torch.optim.Adam(self.model_.parameters(), lr=self.lr)
        n = len(enc)
        self.history_ = []
        for _ in tqdm(range(self.epochs), desc="stage 1 EVQ-VAE", disable=not self.progress):
            totals = np.zeros(4)
            for b in minibatches(n, self.batch_size, rng, enc.device):
                loss, parts = self._losses(
                    enc[b], state[b], target[b], allowed_by_task[task_idx[b]], onehot[task_idx[b]]
                )
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                totals += np.array([part.item() for part in parts]) * len(b)
            self.history_.append(dict(zip(LOSSES, (totals / n).tolist(), strict=True)))

    def _calibrate(self, enc, task_idx, allowed_by_task, observations, actions) -> None:
        """The softmax temperature and the intrinsic/extrinsic entropy threshold."""
        with torch.no_grad():
            z_e = self.model_.encoder(enc)
            _, idx = self.model_.quantise(z_e, allowed_by_task[task_idx])
            d_assigned = self.model_.distances(z_e).gather(1, idx[:, None]).squeeze(1)
        self.model_ = self.model_.cpu()
        # Distances scaled by their median to the assigned code: with the paper's temperature
        # of 1 the softmax is flat or saturated depending on the latent's scale.
        self.tau_ = float(max(d_assigned.median().item(), 1e-6))
        entropies = np.concatenate([self.entropy(o, a) for o, a in zip(observations, actions, strict=True)])
        self.threshold_ = _lowest_level_threshold(
            entropies, n_levels=len(self.tasks_), seed=self.random_state
        )

    def _losses(self, enc, state, target, allowed, task) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """A minibatch's loss and its `LOSSES` parts: reconstruction through the quantised
        code (straight-through gradient), codebook, commitment and the codes' divergence."""
        z_e = self.model_.encoder(enc)
        z_q, _ = self.model_.quantise(z_e, allowed)
        z_st = z_e + (z_q - z_e).detach()  # straight-through gradient
        recon = self.model_.decode(z_st, task, state)
        l_rec = (recon - target).pow(2).sum(dim=1).mean()
        l_code = (z_e.detach() - z_q).pow(2).sum(dim=1).mean()
        l_commit = (z_e - z_q.detach()).pow(2).sum(dim=1).mean()
        l_div = self._divergence_loss()
        loss = l_rec + l_code + self.commitment * l_commit + self.divergence * l_div
        return loss, (l_rec, l_code, l_commit, l_div)

    def _divergence_loss(self) -> torch.Tensor:
        codes = self.model_.codebook
        return -torch.pdist(codes).pow(2).clamp(max=self.divergence_margin).sum()

    # -- using it ---------------------------------------------------------------------------
    def code_log_probs(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(T, K) log p_t(k) = log softmax(-||z_e(x_t) - e_k||^2 / tau)."""
        enc, _, _ = self._inputs(np.asarray(obs), np.asarray(act))
        with torch.no_grad():
            d = self.model_.distances(self.model_.encoder(torch.tensor(enc, dtype=torch.float32)))
            return torch.log_softmax(-d / self.tau_, dim=1).numpy()

    def entropy(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """(T,) smoothed entropy of the code distribution along a trajectory."""
        return self._entropy(self.code_log_probs(obs, act))

    def _entropy(self, logp: np.ndarray) -> np.ndarray:
        h = -(np.exp(logp) * logp).sum(axis=1)
        return uniform_filter1d(h, size=self.smooth, mode="nearest") if self.smooth > 1 else h

    def segment(self, obs: np.ndarray, act: np.ndarray) -> MacroSegments:
        """Macro segments of one trajectory (no task label needed)."""
        check_trajectories([obs], [act], min_length=2)
        logp = self.code_log_probs(obs, act)
        h = self._entropy(logp)
        bounds = change_points(h, self.penalty, self.min_size)
        cuts = [0, *bounds, len(h)]
        means = [float(h[a:b].mean()) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        return MacroSegments(bounds, [m > self.threshold_ for m in means], h, logp)


def change_points(signal: np.ndarray, penalty: float, min_size: int) -> list[int]:
    """Pelt (RBF cost) change points of a 1-D signal, as segment starts (0 and len excluded).

    ruptures' C Pelt for kernel costs (`KernelCPD`), with `Pelt(model="rbf")`'s bandwidth
    (1 / the median squared distance between steps): much faster than the pure-Python
    `Pelt`, whose only other difference is that it clips the scaled distances to [0.01, 100]."""
    x = np.asarray(signal, dtype=float).reshape(-1, 1)
    if len(x) < 2 * min_size:
        return []
    x = x / (x.std() or 1.0)
    median = float(np.median(pdist(x, metric="sqeuclidean")))
    gamma = 1.0 / median if median > 0 else 1.0
    cpd = rpt.KernelCPD(kernel="rbf", min_size=min_size, jump=1, params={"gamma": gamma})
    return [int(b) for b in cpd.fit(x).predict(pen=penalty)[:-1]]


def _lowest_level_threshold(
    values: np.ndarray, n_levels: int, seed: int = 0, max_points: int = 20000
) -> float:
    """Entropy above which a stretch counts as shared across tasks.

    A motion that m of the M tasks contain sits between m codes, so per-step entropies form
    up to M levels (about log m). Task-specific motion is the lowest level: the threshold is
    the midpoint between the lowest and the next 1-D K-means centre of the entropies.
    """
    values = np.asarray(values, dtype=float)
    if len(values) > max_points:
        values = np.random.default_rng(seed).choice(values, max_points, replace=False)
    k = min(n_levels, len(np.unique(values)))
    if k < 2:
        return float(values.mean()) if len(values) else 0.0
    fit = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(values.reshape(-1, 1))
    centres = np.sort(fit.cluster_centers_.ravel())
    return float(0.5 * (centres[0] + centres[1]))
