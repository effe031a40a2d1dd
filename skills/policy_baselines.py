"""Policy baselines of the paper's Table I: fixed-horizon latent primitives.

- `FixedHorizonPrimitives` (OPAL-style): trajectories cut into chunks of H steps; a
  bidirectional-GRU encoder q(z | chunk), a state prior rho(z | s_0) and a decoder policy
  pi(a | s, z), trained as a VAE (action likelihood + KL to the prior).
- `SkillDynamicsPrimitives` (DADS-style, offline): K discrete skills chosen, by hard EM, to
  make a learned skill-dynamics model q(s' - s | s, z) most predictive of each chunk; then a
  skill-conditioned policy pi(a | s, z) by behaviour cloning.

Both infer their condition for a recorded trajectory with their own machinery (the encoder's
mean; the most predictive skill), as LOKI infers its skill ids with its own segmentation.
States and actions are expected normalised.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import torch
from sklearn.base import BaseEstimator
from sklearn.cluster import KMeans
from torch import nn
from tqdm.auto import trange

from skills.bc_training import BCConfig, BCData, gaussian_nll
from skills.nets import descend, gaussian_kl, minibatches, mlp, training_device
from skills.policy import ConditionedPolicy, GaussianPolicyNet


def chunk_starts(n_steps: int, horizon: int) -> np.ndarray:
    """Start of every full chunk; a short tail joins the last chunk's condition at inference."""
    return np.arange(0, max(n_steps - horizon, 0) + 1, horizon)


def _chunks(states: Sequence[np.ndarray], actions: Sequence[np.ndarray], horizon: int):
    s_out, a_out = [], []
    for s, a in zip(states, actions, strict=True):
        for t in chunk_starts(len(a), horizon):
            s_out.append(s[t : t + horizon + 1])
            a_out.append(a[t : t + horizon])
    return np.stack(s_out).astype(np.float32), np.stack(a_out).astype(np.float32)


def per_step(conditions: np.ndarray, n_steps: int, horizon: int) -> np.ndarray:
    """Spread one condition per chunk over the steps (the tail takes the last chunk's)."""
    idx = np.minimum(np.arange(n_steps) // horizon, len(conditions) - 1)
    return conditions[idx]


class _OPALNet(nn.Module):
    def __init__(self, n_state: int, n_action: int, latent: int, hidden: int, config: BCConfig):
        super().__init__()
        self.encoder = nn.GRU(n_state + n_action, hidden, batch_first=True, bidirectional=True)
        self.posterior = nn.Linear(2 * hidden, 2 * latent)
        self.prior = mlp(n_state, 2 * latent, hidden)
        self.policy = GaussianPolicyNet(n_state, latent, n_action, config)

    def encode(self, s: torch.Tensor, a: torch.Tensor):
        _, h = self.encoder(torch.cat([s[:, :-1], a], dim=-1))
        mu, log_var = self.posterior(torch.cat([h[0], h[1]], dim=-1)).chunk(2, dim=-1)
        return mu, log_var


def _one_step(config: BCConfig | None) -> BCConfig:
    """The behaviour-cloning settings of a baseline: one action per step, as OPAL and DADS."""
    return replace(config or BCConfig(), chunk=1)


class FixedHorizonPrimitives(BaseEstimator):
    """OPAL-style continuous primitives over fixed H-step chunks."""

    def __init__(
        self,
        *,
        horizon: int = 10,
        latent: int = 8,
        hidden: int = 128,
        kl_weight: float = 0.1,
        config: BCConfig | None = None,
        random_state: int = 0,
        progress: bool = False,
    ):
        self.horizon = horizon
        self.latent = latent
        self.hidden = hidden
        self.kl_weight = kl_weight
        self.config = config
        self.random_state = random_state
        self.progress = progress

    def fit(self, states: Sequence[np.ndarray], actions: Sequence[np.ndarray]) -> FixedHorizonPrimitives:
        s, a = _chunks(states, actions, self.horizon)
        self.bc_ = _one_step(self.config)
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        device = training_device()
        net = _OPALNet(s.shape[2], a.shape[2], self.latent, self.hidden, self.bc_).to(device)
        opt = torch.optim.Adam(net.parameters(), lr=self.bc_.lr)
        st, at = torch.from_numpy(s).to(device), torch.from_numpy(a).to(device)
        batch = max(1, self.bc_.batch_size // self.horizon)
        for _ in trange(self.bc_.epochs, desc="OPAL-style", disable=not self.progress, leave=False):
            for idx in minibatches(len(s), batch, rng, device):
                mu, log_var = net.encode(st[idx], at[idx])
                z = mu + torch.randn_like(mu) * torch.exp(0.5 * log_var)
                p_mu, p_log_var = net.prior(st[idx, 0]).chunk(2, dim=-1)
                zs = z[:, None, :].expand(-1, self.horizon, -1)
                nll = gaussian_nll(*net.policy(st[idx, :-1], zs), at[idx])
                kl = gaussian_kl(mu, log_var, p_mu, p_log_var).mean()
                loss = nll + self.kl_weight * kl
                descend(opt, loss)
        self.net_ = net.cpu().eval()
        return self

    @torch.no_grad()
    def conditions(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(T, latent) per-step primitive of a recorded trajectory: its chunk's posterior mean."""
        s, a = _chunks([states], [actions], self.horizon)
        mu, _ = self.net_.encode(torch.from_numpy(s), torch.from_numpy(a))
        return per_step(mu.numpy(), len(actions), self.horizon)

    @torch.no_grad()
    def act(self, state: np.ndarray, condition: np.ndarray) -> np.ndarray:
        s = torch.as_tensor(np.asarray(state, dtype=np.float32))
        mean, _ = self.net_.policy(s, torch.as_tensor(np.asarray(condition, dtype=np.float32)))
        return mean.numpy()


class SkillDynamicsPrimitives(BaseEstimator):
    """DADS-style discrete skills, made offline by hard EM on a skill-dynamics model."""

    def __init__(
        self,
        *,
        n_skills: int = 7,
        horizon: int = 10,
        hidden: int = 128,
        em_rounds: int = 4,
        dynamics_epochs: int = 15,
        config: BCConfig | None = None,
        random_state: int = 0,
        progress: bool = False,
    ):
        self.n_skills = n_skills
        self.horizon = horizon
        self.hidden = hidden
        self.em_rounds = em_rounds
        self.dynamics_epochs = dynamics_epochs
        self.config = config
        self.random_state = random_state
        self.progress = progress

    def _train_dynamics(self, s: torch.Tensor, labels: np.ndarray, rng) -> None:
        onehot = torch.from_numpy(np.eye(self.n_skills, dtype=np.float32)[labels]).to(s.device)
        opt = torch.optim.Adam(self.dynamics_.parameters(), lr=self.bc_.lr)
        x, delta = s[:, :-1], s[:, 1:] - s[:, :-1]
        z = onehot[:, None, :].expand(-1, self.horizon, -1)
        batch = max(1, self.bc_.batch_size // self.horizon)
        for _ in range(self.dynamics_epochs):
            for idx in minibatches(len(s), batch, rng, s.device):
                loss = gaussian_nll(*self.dynamics_(x[idx], z[idx]), delta[idx])
                descend(opt, loss)

    @torch.no_grad()
    def _most_predictive(self, s: torch.Tensor) -> np.ndarray:
        """For each chunk, the skill whose dynamics give its transitions the highest likelihood."""
        x, delta = s[:, :-1], s[:, 1:] - s[:, :-1]
        scores = []
        for k in range(self.n_skills):
            z = torch.zeros(len(s), self.horizon, self.n_skills, device=s.device)
            z[..., k] = 1.0
            mean, log_std = self.dynamics_(x, z)
            zsc = (delta - mean) * torch.exp(-log_std)
            scores.append(-(0.5 * zsc**2 + log_std).sum(dim=(1, 2)))
        return torch.stack(scores, dim=1).argmax(dim=1).cpu().numpy()

    def fit(self, states: Sequence[np.ndarray], actions: Sequence[np.ndarray]) -> SkillDynamicsPrimitives:
        s_np, _ = _chunks(states, actions, self.horizon)
        self.bc_ = _one_step(self.config)
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        device = training_device()
        s = torch.from_numpy(s_np).to(device)
        n_state = s.shape[2]
        # Start from K-means on each chunk's overall state change, then let the dynamics decide.
        labels = KMeans(self.n_skills, n_init=10, random_state=self.random_state).fit_predict(
            s_np[:, -1] - s_np[:, 0]
        )
        self.dynamics_ = GaussianPolicyNet(n_state, self.n_skills, n_state, self.bc_).to(device)
        for _ in trange(self.em_rounds, desc="DADS-style", disable=not self.progress, leave=False):
            self._train_dynamics(s, labels, rng)
            labels = self._most_predictive(s)
        self.dynamics_ = self.dynamics_.cpu().eval()
        onehots = [self.conditions(st, ac) for st, ac in zip(states, actions, strict=True)]
        data = BCData([st[:-1] for st in states], actions, onehots)
        self.policy_ = ConditionedPolicy(self.bc_, random_state=self.random_state).fit(
            data, "DADS-style policy"
        )
        return self

    def conditions(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """(T, K) per-step one-hot of the most predictive skill of each chunk."""
        s, _ = _chunks([states], [actions], self.horizon)
        labels = self._most_predictive(torch.from_numpy(s))
        return per_step(np.eye(self.n_skills, dtype=np.float32)[labels], len(actions), self.horizon)

    def act(self, state: np.ndarray, condition: np.ndarray) -> np.ndarray:
        return self.policy_.act(state, condition)
