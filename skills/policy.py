"""Stage 3 low-level control: a conditioned Gaussian policy trained by behaviour cloning.

One estimator serves every conditioned policy of the paper's Table I: LOKI-O (one-hot skill
id), LOKI-E (the skill's continuous embedding) and flat BC (one-hot task). The condition is
an array with one row per step, so the estimator does not care what it means.

    policy = ConditionedPolicy().fit(states, actions, conditions)   # lists of (T_i, .) arrays
    action = policy.act(state, condition)                            # the Gaussian's mean
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn
from tqdm.auto import trange

from skills.nets import mlp


@dataclass(frozen=True)
class BCConfig:
    """Hyper-parameters of behaviour cloning (defaults fit the kitchen on a laptop CPU)."""

    hidden: int = 256
    layers: int = 3
    epochs: int = 60
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-5
    min_log_std: float = -5.0
    max_log_std: float = 1.0


class GaussianPolicyNet(nn.Module):
    """(state, condition) -> mean and log-std of a diagonal Gaussian over the action."""

    def __init__(self, n_state: int, n_condition: int, n_action: int, config: BCConfig):
        super().__init__()
        self.body = mlp(n_state + n_condition, 2 * n_action, config.hidden, config.layers)
        self.n_action = n_action
        self.log_std_range = (config.min_log_std, config.max_log_std)

    def forward(self, state: torch.Tensor, condition: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.body(torch.cat([state, condition], dim=-1))
        mean, log_std = out[..., : self.n_action], out[..., self.n_action :]
        return mean, log_std.clamp(*self.log_std_range)


def gaussian_nll(mean: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """-log N(target | mean, exp(log_std)^2), summed over action dims, averaged over the batch."""
    z = (target - mean) * torch.exp(-log_std)
    return (0.5 * z**2 + log_std + 0.5 * np.log(2 * np.pi)).sum(dim=-1).mean()


class ConditionedPolicy:
    """pi(a | s, c) by maximum likelihood (the paper's L_BC) on (state, action, condition) steps.

    States and actions are expected already normalised (the caller owns normalisation, so
    that every policy of a comparison sees exactly the same inputs).
    """

    def __init__(self, config: BCConfig | None = None, *, random_state: int = 0, progress: bool = False):
        self.config = config or BCConfig()
        self.random_state = random_state
        self.progress = progress

    def fit(
        self,
        states: Sequence[np.ndarray],
        actions: Sequence[np.ndarray],
        conditions: Sequence[np.ndarray],
        desc: str = "behaviour cloning",
    ) -> ConditionedPolicy:
        s, a, c = (np.concatenate(x).astype(np.float32) for x in (states, actions, conditions))
        if not (len(s) == len(a) == len(c)):
            raise ValueError(f"states, actions and conditions differ in length: {len(s)}, {len(a)}, {len(c)}")
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        self.net_ = GaussianPolicyNet(s.shape[1], c.shape[1], a.shape[1], self.config)
        opt = torch.optim.AdamW(
            self.net_.parameters(), lr=self.config.lr, weight_decay=self.config.weight_decay
        )
        st, at, ct = (torch.from_numpy(x) for x in (s, a, c))
        batch = self.config.batch_size
        self.losses_ = []
        for _ in trange(self.config.epochs, desc=desc, disable=not self.progress, leave=False):
            order = torch.from_numpy(rng.permutation(len(s)))
            total = 0.0
            for i in range(0, len(s), batch):
                idx = order[i : i + batch]
                loss = gaussian_nll(*self.net_(st[idx], ct[idx]), at[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                total += loss.item() * len(idx)
            self.losses_.append(total / len(s))
        self.net_.eval()
        return self

    @torch.no_grad()
    def act(self, state: np.ndarray, condition: np.ndarray) -> np.ndarray:
        """The mean action for one state (d,) or a batch (n, d), with matching condition rows."""
        s = torch.as_tensor(np.asarray(state, dtype=np.float32))
        c = torch.as_tensor(np.asarray(condition, dtype=np.float32))
        mean, _ = self.net_(s, c)
        return mean.numpy()

    def hyper_parameters(self) -> dict:
        return asdict(self.config) | {"random_state": self.random_state}
