"""Torch modules of the toolkit, and the small helpers every training loop shares."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np
import torch
from torch import nn


def mlp(n_in: int, n_out: int, hidden: int = 128, layers: int = 2) -> nn.Sequential:
    """A plain MLP with ReLU between `layers` hidden layers."""
    mods: list[nn.Module] = []
    width = n_in
    for _ in range(layers):
        mods += [nn.Linear(width, hidden), nn.ReLU()]
        width = hidden
    mods.append(nn.Linear(width, n_out))
    return nn.Sequential(*mods)


def mlp_tensors(layers: int) -> int:
    """How many tensors an `mlp` of `layers` hidden layers has (a weight and a bias a layer)."""
    return 2 * (layers + 1)


def from_tensors(build: Callable[[], nn.Module], tensors: dict[str, torch.Tensor]) -> nn.Module:
    """`build()`'s module holding the saved `tensors` as its weights, in eval mode.

    The module is built on torch's meta device (no memory) and the tensors are assigned to
    it, so a saved description whose sizes disagree with its weights (a manifest edited to
    ask for 100,000 units) is refused before anything is allocated from what it says. The
    caller bounds how many modules `build` makes. ValueError names the tensors that differ."""
    with torch.device("meta"):
        module = build()
    try:
        module.load_state_dict(tensors, strict=True, assign=True)
    except RuntimeError as problem:  # torch lists every difference, a line each
        lines = [line.strip() for line in str(problem).splitlines()[1:] if line.strip()]
        more = f" (and {len(lines) - 2} more)" if len(lines) > 2 else ""
        raise ValueError(f"the weights do not fit their description: {'; '.join(lines[:2])}{more}") from None
    missing = [n for n, t in itertools.chain(module.named_parameters(), module.named_buffers()) if t.is_meta]
    if missing:
        raise ValueError(f"the weights hold no {', '.join(missing)}")
    return module.eval()


class NumpyMLP:
    """The forward pass of an `mlp` in numpy, for a few inputs at a time.

    At batch size 1 torch's per-call overhead costs more than the arithmetic; stepping an
    env runs the policy and beta once a step, so they use this copy of their weights.
    """

    def __init__(self, net: nn.Sequential):
        kinds = [type(m) for m in net]
        expected = [nn.Linear, nn.ReLU] * (len(net) // 2) + [nn.Linear]
        if kinds != expected:
            raise TypeError(f"NumpyMLP handles Linear/ReLU stacks made by `mlp`, got {kinds}")
        linears = [m for m in net if isinstance(m, nn.Linear)]
        self.weights = [m.weight.detach().numpy().T.copy() for m in linears]
        self.biases = [m.bias.detach().numpy().copy() for m in linears]

    @classmethod
    def from_arrays(cls, weights: list[np.ndarray], biases: list[np.ndarray]) -> NumpyMLP:
        """The same forward pass over given (in, out) weights and biases."""
        made = cls.__new__(cls)
        made.weights, made.biases = weights, biases
        return made

    def with_condition(self, condition: np.ndarray, input_mask: np.ndarray | None = None) -> NumpyMLP:
        """This net with its last len(`condition`) inputs fixed to `condition` (folded into the
        first layer's bias) and, with `input_mask` (0/1 per remaining input), the masked
        inputs weighing nothing: a conditioned net run once a step takes the state alone."""
        c = np.asarray(condition, dtype=np.float32).reshape(-1)
        n_state = self.weights[0].shape[0] - len(c)
        weights, biases = list(self.weights), list(self.biases)  # only the first layer changes
        biases[0] = biases[0] + c @ weights[0][n_state:]
        weights[0] = weights[0][:n_state]
        if input_mask is not None:
            weights[0] = np.ascontiguousarray(weights[0] * np.asarray(input_mask, dtype=np.float32)[:, None])
        return NumpyMLP.from_arrays(weights, biases)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x


class NumpyMLPMean:
    """The mean output of several `NumpyMLP`s of one shape, as one forward pass.

    Every net reads the same input, so their first layers run as one (in, n * hidden)
    product; their hidden layers as one batched product; and the mean of their outputs is
    one (n * hidden, out) product with the last layers stacked and divided by n. At batch
    size 1 the cost is in numpy's calls, so this is about a fifth cheaper than running
    the nets one by one or as a plain stack, and it needs no mean afterwards."""

    def __init__(self, nets: list[NumpyMLP]):
        if len(nets) < 2:
            raise ValueError(f"NumpyMLPMean needs at least 2 nets, got {len(nets)} (use the net itself)")
        n = len(nets)
        self.n_nets = n
        self.hidden = nets[0].weights[0].shape[1]
        self.first = (
            np.concatenate([m.weights[0] for m in nets], axis=1),
            np.concatenate([m.biases[0] for m in nets]),
        )
        self.middle = [
            (np.stack([m.weights[i] for m in nets]), np.stack([m.biases[i] for m in nets])[:, None, :])
            for i in range(1, len(nets[0].weights) - 1)
        ]
        self.last = (
            np.ascontiguousarray(np.concatenate([m.weights[-1] for m in nets]) / np.float32(n)),
            np.mean([m.biases[-1] for m in nets], axis=0, dtype=np.float32),
        )

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs (batch, in) -> the nets' mean output (batch, out)."""
        x = np.asarray(x, dtype=np.float32)
        batch = len(x)
        h = x @ self.first[0] + self.first[1]
        np.maximum(h, 0.0, out=h)
        h = h.reshape(batch, self.n_nets, self.hidden).transpose(1, 0, 2)  # (nets, batch, hidden)
        for w, b in self.middle:
            h = h @ w + b
            np.maximum(h, 0.0, out=h)
        return h.transpose(1, 0, 2).reshape(batch, -1) @ self.last[0] + self.last[1]


#: Batches up to this size run through `NumpyMLP` rather than torch.
SMALL_BATCH = 8


class EVQVAE(nn.Module):
    """Encoder, codebook and task-conditioned decoder of the enforced VQ-VAE (paper, III A).

    The encoder sees `x_enc` (what the transition looks like); the decoder reconstructs the
    targets from the quantised code, the task one-hot and the current state.
    """

    def __init__(
        self,
        n_enc: int,
        n_state: int,
        n_out: int,
        n_tasks: int,
        n_codes: int,
        latent: int = 8,
        hidden: int = 128,
    ):
        super().__init__()
        self.encoder = mlp(n_enc, latent, hidden)
        self.codebook = nn.Parameter(torch.randn(n_codes, latent) * 0.5)
        self.decoder = mlp(latent + n_tasks + n_state, n_out, hidden)

    def distances(self, z_e: torch.Tensor) -> torch.Tensor:
        """(N, K) squared distances from each embedding to each code."""
        return torch.cdist(z_e, self.codebook).pow(2)

    def quantise(self, z_e: torch.Tensor, allowed: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Nearest code among the `allowed` ones (N, K) bool; returns (codes (N, latent), index (N,))."""
        d = self.distances(z_e).masked_fill(~allowed, float("inf"))
        index = d.argmin(dim=1)
        return self.codebook[index], index

    def decode(self, z: torch.Tensor, task_onehot: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        return self.decoder(torch.cat([z, task_onehot, state], dim=1))


class SequenceVAE(nn.Module):
    """Sequential VAE on fixed windows (paper, III B).

    Posterior q(z | window) from a bidirectional GRU over the window's steps; prior
    p(z | s_i, c) from the window's first state and the task; a GRU decoder that unrolls the
    window from z alone, so that the window's course must live in z (given the first state as
    well, the decoder ignored z and the latent went unused).
    """

    def __init__(
        self,
        n_step: int,
        n_state: int,
        n_out: int,
        n_tasks: int,
        latent: int = 8,
        hidden: int = 128,
    ):
        super().__init__()
        self.posterior_rnn = nn.GRU(n_step, hidden, batch_first=True, bidirectional=True)
        self.posterior_head = nn.Linear(2 * hidden, 2 * latent)
        self.prior = mlp(n_state + n_tasks, 2 * latent, hidden)
        self.decoder_init = nn.Linear(latent, hidden)
        self.decoder_rnn = nn.GRU(latent, hidden, batch_first=True)
        self.decoder_head = nn.Linear(hidden, n_out)

    def encode(self, steps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Posterior mean and log-variance (B, latent) of windows `steps` (B, W, n_step)."""
        _, h = self.posterior_rnn(steps)
        mu, logvar = self.posterior_head(torch.cat([h[0], h[1]], dim=1)).chunk(2, dim=1)
        return mu, logvar.clamp(-8.0, 6.0)

    def prior_params(self, first_state: torch.Tensor, task_onehot: torch.Tensor):
        mu, logvar = self.prior(torch.cat([first_state, task_onehot], dim=1)).chunk(2, dim=1)
        return mu, logvar.clamp(-8.0, 6.0)

    def decode(self, z: torch.Tensor, length: int) -> torch.Tensor:
        """(B, length, n_out) reconstruction of a window from its code."""
        h0 = torch.tanh(self.decoder_init(z)).unsqueeze(0)
        out, _ = self.decoder_rnn(z.unsqueeze(1).expand(-1, length, -1).contiguous(), h0)
        return self.decoder_head(out)


def gaussian_kl(mu_q, logvar_q, mu_p, logvar_p) -> torch.Tensor:
    """KL(q || p) per row for diagonal Gaussians."""
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).pow(2)) / logvar_p.exp() - 1.0).sum(
        dim=1
    )


def training_device() -> torch.device:
    """Where every fit trains: the GPU where torch sees one, the CPU otherwise. A fit moves
    its data and networks there and hands its networks back on the CPU, where the numpy
    copies, the env steps and the saved files read them."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def minibatches(n: int, batch_size: int, rng: np.random.Generator, device: torch.device | None = None):
    """Index tensors (on `device`) of one shuffled pass over n samples, `batch_size` at a time."""
    order = torch.from_numpy(rng.permutation(n)).to(device)
    for i in range(0, n, batch_size):
        yield order[i : i + batch_size]


def descend(optimiser: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One gradient step on `loss`."""
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
