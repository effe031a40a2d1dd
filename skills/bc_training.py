"""How a conditioned policy's networks learn: the settings, the data, the steps, the augmentations.

`BCConfig` holds the settings; `BCData` is what behaviour cloning is given (lists of
per-trajectory arrays and what reads them); `TrainingSteps` is every step made ready for
the loss (the state, the chunk of targets with its mask, the condition, the step's weight)
on the training device; `train_network` runs the minibatch loop. A deviation from plain
behaviour cloning that changes what a minibatch shows the network is an `Augmentation`: a
small class that `build`s itself from the settings and the steps (None: off) and turns a
minibatch into another. `AUGMENTATIONS` lists them in the order they act; a new one is a
new class there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import torch
from tqdm.auto import trange

from skills.nets import descend, minibatches, training_device


@dataclass(frozen=True)
class BCConfig:
    """Hyper-parameters of behaviour cloning. The defaults are the paper's one-step policy
    (network sizes fit a laptop CPU); chunking, the schedule and the context swap are
    deviations a recipe turns on."""

    hidden: int = 256
    layers: int = 3
    epochs: int = 60
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-5
    min_log_std: float = -5.0
    max_log_std: float = 1.0
    chunk: int = 1
    """Actions predicted per state (the current and the next chunk-1); >1 is action chunking,
    executed with temporal ensembling (`ChunkedActor`), against compounding errors and the
    demonstrations' pauses. 1: the paper's one-step policy."""
    ensemble_decay: float = 0.1
    """Temporal ensembling weight exp(-decay * age) of older predictions of the same step."""
    cosine: bool = False
    """Decay the learning rate to 0 along a cosine over the epochs, so that the last
    minibatches' noise does not decide what the policy ends up doing."""
    members: int = 1
    """Networks trained on the same steps, each a training run of its own seed
    (`member_seed`); the policy acts on the mean of their predictions. Which unseen
    compositions one network gets right moves with its training run; the mean of a few
    does not depend on one run's luck. 1: one network, as the paper."""
    context_swap: float = 0.0
    """Share of training steps whose context dimensions (`fit`'s `context`: in `fit_hierarchy`
    the world dimensions other skills move, `context_masks`) are replaced by those of a random
    training step, so a skill's policy meets object states its demonstrations never showed
    it (the kettle with the microwave closed) and learns to rely on its own objects without
    losing the context entirely. Acts only where a context is given; 0: off."""

    event_weight: float = 0.0
    """Extra weight, in the likelihood, of the steps where the demonstrated action jumps
    (`event_weights`): a release or a grasp is one step among hundreds, and a likelihood
    averaged over steps smooths it into "keep doing what you did". 0: every step weighs
    the same, as the paper."""

    mask_context: bool = False
    """Each condition's policy reads only its own state dimensions (`fit`'s `input_masks`:
    in `fit_hierarchy` every dimension but the world dimensions other skills move), the
    rest held at 0, the training mean: an object another skill left in a state no
    demonstration of this skill showed cannot sway it. Acts only where masks are given."""

    position_noise: float = 0.0
    """Standard deviation of a perturbation of every training state's positions (`fit`'s
    `position_columns`), as a share of each position's spread over the training steps, with
    the step's chunk targets kept on the demonstrated targets (noise injection with
    corrective labels, as DART): the policy is shown how to get back to where the
    demonstrations went from a little beside it. Needs relative chunks; 0: off."""

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "epochs", "batch_size", "chunk"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1; got {getattr(self, name)}")
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be a finite number > 0; got {self.lr}")
        if not self.min_log_std <= self.max_log_std:  # False for NaN too
            raise ValueError(
                f"min_log_std must be <= max_log_std; got {self.min_log_std}, {self.max_log_std}"
            )
        if not (np.isfinite(self.ensemble_decay) and self.ensemble_decay >= 0):
            raise ValueError(f"ensemble_decay is a rate, finite and >= 0; got {self.ensemble_decay}")
        if not (np.isfinite(self.position_noise) and self.position_noise >= 0):
            raise ValueError(
                f"position_noise is a share of a spread, finite and >= 0; got {self.position_noise}"
            )
        if self.members < 1:
            raise ValueError(f"members is a number of networks, at least 1; got {self.members}")
        if not (np.isfinite(self.event_weight) and self.event_weight >= 0):
            raise ValueError(f"event_weight is an extra weight, finite and >= 0; got {self.event_weight}")
        if not 0.0 <= self.context_swap <= 1.0:
            raise ValueError(f"context_swap is a share of training steps, in [0, 1]; got {self.context_swap}")


def gaussian_nll(
    mean: torch.Tensor,
    log_std: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor | None = None,
    weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """-log N(target | mean, exp(log_std)^2), summed over action dims (and chunk steps, weighted
    by `mask`), averaged over the batch (each sample weighted by `weight`)."""
    z = (target - mean) * torch.exp(-log_std)
    nll = (0.5 * z**2 + log_std + 0.5 * np.log(2 * np.pi)).sum(dim=-1)
    if mask is not None:
        nll = (nll * mask).sum(dim=-1)
    if weight is not None:
        nll = nll * weight
    return nll.mean()


#: A step is an event when some action dimension (normalised) moves by more than this many
#: standard deviations from the step before ...
EVENT_JUMP = 2.0
#: ... and the event weighs on it and the steps after, this many in all.
EVENT_SPAN = 3


def event_weights(actions: np.ndarray, weight: float) -> np.ndarray:
    """(T,) 1 + `weight` at the steps of one trajectory's normalised actions (T, A) where an
    action dimension jumps by more than `EVENT_JUMP` from the step before, and the
    `EVENT_SPAN` - 1 steps after; 1 elsewhere."""
    actions = np.asarray(actions, dtype=np.float32)
    jump = np.zeros(len(actions), dtype=bool)
    jump[1:] = np.abs(np.diff(actions, axis=0)).max(axis=1) > EVENT_JUMP
    near = jump.copy()
    for k in range(1, EVENT_SPAN):
        near[k:] |= jump[:-k]
    return (1.0 + weight * near).astype(np.float32)


def chunk_targets(actions: np.ndarray, chunk: int, positions: np.ndarray | None = None) -> np.ndarray:
    """(T, A) -> (T, chunk, A) with row t holding actions t..t+chunk-1 (the last repeated past
    the end); chunk 1 keeps (T, A). With `positions` (T, A), entry i of row t is step t+i's
    target relative to step t's position: actions[t+i] + positions[t+i] - positions[t]."""
    actions = np.asarray(actions, dtype=np.float32)
    if chunk == 1:
        return actions
    idx = np.minimum(np.arange(len(actions))[:, None] + np.arange(chunk)[None, :], len(actions) - 1)
    if positions is None:
        return actions[idx]
    positions = np.asarray(positions, dtype=np.float32)
    return actions[idx] + positions[idx] - positions[:, None, :]


def chunk_mask(n: int, chunk: int) -> np.ndarray:
    """(n, chunk) 1 where step t + i is inside the trajectory, 0 past its end (n: chunk 1)."""
    if chunk == 1:
        return np.ones(n, dtype=np.float32)
    return (np.arange(n)[:, None] + np.arange(chunk)[None, :] < n).astype(np.float32)


@dataclass(frozen=True)
class BCData:
    """What behaviour cloning learns from: lists of (T_i, .) arrays, one per trajectory.

    States and actions are expected already normalised (the caller owns normalisation, so
    that every policy of a comparison sees exactly the same inputs)."""

    states: Sequence[np.ndarray]
    actions: Sequence[np.ndarray]
    conditions: Sequence[np.ndarray]
    """One condition row a step (a one-hot skill, an embedding, a one-hot task)."""
    positions: Sequence[np.ndarray] | None = None
    """(T_i, A) what each action increments, in the actions' units
    (`ActionPositions.normalised`): the chunks are then learnt as relative targets."""
    context: Sequence[np.ndarray] | None = None
    """(T_i, d) 0/1: the state dimensions `BCConfig.context_swap` may replace."""
    input_masks: np.ndarray | None = None
    """(n_condition, d) 0/1, for one-hot conditions: the state dimensions each condition's
    policy reads (with `BCConfig.mask_context`)."""
    position_columns: Sequence[int] | None = None
    """(A,) the state column of each position (with `BCConfig.position_noise`)."""

    def __post_init__(self) -> None:
        if self.positions is not None and (
            len(self.positions) != len(self.actions)
            or any(np.shape(p) != np.shape(x) for p, x in zip(self.positions, self.actions, strict=True))
        ):
            raise ValueError("positions must have one (T_i, A) array per trajectory, shaped like its actions")


@dataclass
class Batch:
    """One minibatch: states (n, d), targets (n, A) or (n, chunk, A), conditions, the chunk
    mask (None: one action a step) and the steps' weights (None: all alike)."""

    states: torch.Tensor
    targets: torch.Tensor
    conditions: torch.Tensor
    mask: torch.Tensor | None
    weights: torch.Tensor | None


@dataclass
class TrainingSteps:
    """Every training step, as tensors on the training device."""

    states: torch.Tensor
    targets: torch.Tensor
    conditions: torch.Tensor
    mask: torch.Tensor
    weights: torch.Tensor | None
    chunked: bool

    @classmethod
    def build(cls, data: BCData, config: BCConfig, input_masks: np.ndarray | None) -> TrainingSteps:
        """The steps of `data`: states read through `input_masks` (one row per one-hot
        condition; None: all of them), chunk targets (relative, with positions) and their
        mask, the event weights (with `config.event_weight`)."""
        chunk = config.chunk
        s, c = (np.concatenate(x).astype(np.float32) for x in (data.states, data.conditions))
        if input_masks is not None:
            s = s * (c @ input_masks)  # one-hot conditions: each step keeps its own condition's row
        positions = data.positions if data.positions is not None else [None] * len(data.actions)
        # With chunking the target of step t is actions t .. t+chunk-1 of its own trajectory;
        # past the end, the mask drops the missing ones from the likelihood.
        a = np.concatenate([chunk_targets(x, chunk, p) for x, p in zip(data.actions, positions, strict=True)])
        m = np.concatenate([chunk_mask(len(x), chunk) for x in data.actions])
        if not (len(s) == len(a) == len(c)):
            raise ValueError(f"states, actions and conditions differ in length: {len(s)}, {len(a)}, {len(c)}")
        w = None
        if config.event_weight > 0:
            w = np.concatenate([event_weights(x, config.event_weight) for x in data.actions])
        device = training_device()
        st, at, ct, mt, wt = (None if x is None else torch.from_numpy(x).to(device) for x in (s, a, c, m, w))
        return cls(st, at, ct, mt, wt, chunk > 1)

    def __len__(self) -> int:
        return len(self.states)

    def batch(self, idx: torch.Tensor) -> Batch:
        weights = None if self.weights is None else self.weights[idx]
        mask = self.mask[idx] if self.chunked else None
        return Batch(self.states[idx], self.targets[idx], self.conditions[idx], mask, weights)


class Augmentation(Protocol):
    """A change to what a minibatch shows the network (`idx`: its steps' indices)."""

    def __call__(
        self, batch: Batch, steps: TrainingSteps, idx: torch.Tensor, rng: np.random.Generator
    ) -> Batch: ...


@dataclass(frozen=True)
class ContextSwap:
    """`BCConfig.context_swap`: a share of the steps get the context dimensions of random
    training steps, so a skill's policy meets object states its demonstrations never showed
    it and learns to rely on its own objects."""

    share: float
    context: torch.Tensor

    @classmethod
    def build(cls, config: BCConfig, steps: TrainingSteps, data: BCData) -> ContextSwap | None:
        if data.context is None or config.context_swap <= 0:
            return None
        context = np.concatenate(data.context).astype(np.float32)
        if context.shape != tuple(steps.states.shape):
            raise ValueError(
                f"context must be shaped like the states {tuple(steps.states.shape)}, got {context.shape}"
            )
        return cls(config.context_swap, torch.from_numpy(context).to(steps.states.device))

    def __call__(self, batch: Batch, steps: TrainingSteps, idx, rng: np.random.Generator) -> Batch:
        device = steps.states.device
        chosen = torch.from_numpy(rng.random(len(idx)) < self.share).to(device)
        donors = torch.from_numpy(rng.integers(0, len(steps), len(idx))).to(device)
        m = self.context[idx] * chosen[:, None]
        return replace(batch, states=batch.states * (1 - m) + steps.states[donors] * m)


@dataclass(frozen=True)
class PositionNoise:
    """`BCConfig.position_noise`: every state's positions moved by a random offset (a share
    of each position's spread) and the chunk's targets, relative to them, moved back by it:
    they still point where the demonstration went (noise injection with corrective labels)."""

    columns: np.ndarray
    per_unit: np.ndarray
    """State units of one position unit, per column."""
    std: np.ndarray
    """The offset's standard deviation per position, in position units."""

    @classmethod
    def build(cls, config: BCConfig, steps: TrainingSteps, data: BCData) -> PositionNoise | None:
        if config.position_noise <= 0:
            return None
        if data.positions is None or data.position_columns is None:
            raise ValueError("position_noise needs positions (relative chunks) and position_columns")
        p = np.concatenate([np.asarray(x) for x in data.positions])
        s = steps.states.cpu().numpy()
        columns = np.asarray(data.position_columns, dtype=int)
        if columns.shape != (p.shape[1],) or not (0 <= columns.min() and columns.max() < s.shape[1]):
            raise ValueError(f"position_columns must hold one state column per position, got {columns}")
        spread = np.maximum(p.std(axis=0), 1e-8)
        per_unit = s[:, columns].std(axis=0) / spread
        return cls(columns, per_unit.astype(np.float32), (config.position_noise * spread).astype(np.float32))

    def __call__(self, batch: Batch, steps: TrainingSteps, idx, rng: np.random.Generator) -> Batch:
        x = batch.states
        draw = rng.standard_normal((len(x), len(self.std))).astype(np.float32) * self.std
        offset = torch.from_numpy(draw).to(x.device)
        x = x.clone()
        x[:, self.columns] += offset * torch.from_numpy(self.per_unit).to(x.device)
        shift = offset[:, None, :] if batch.targets.ndim == 3 else offset
        return replace(batch, states=x, targets=batch.targets - shift)


#: The augmentations, in the order they act on a minibatch.
AUGMENTATIONS: list = [ContextSwap, PositionNoise]


def augmentations(config: BCConfig, steps: TrainingSteps, data: BCData) -> list[Augmentation]:
    """Those of `AUGMENTATIONS` the settings and data turn on."""
    built = (kind.build(config, steps, data) for kind in AUGMENTATIONS)
    return [a for a in built if a is not None]


def train_network(
    make_net,
    steps: TrainingSteps,
    augment: Sequence[Augmentation],
    config: BCConfig,
    seed: int,
    desc: str,
    progress: bool = False,
) -> tuple[torch.nn.Module, list[float]]:
    """One network (`make_net()`) trained by maximum likelihood from `seed`; its loss per epoch."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    net = make_net().to(steps.states.device)
    # fused: the update of every weight in one kernel (less time a minibatch than the
    # default's per-tensor loop; the same update)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay, fused=True)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs) if config.cosine else None
    losses = []
    for _ in trange(config.epochs, desc=desc, disable=not progress, leave=False):
        total = 0.0
        for idx in minibatches(len(steps), config.batch_size, rng, steps.states.device):
            batch = steps.batch(idx)
            for change in augment:
                batch = change(batch, steps, idx, rng)
            loss = gaussian_nll(
                *net(batch.states, batch.conditions), batch.targets, batch.mask, batch.weights
            )
            descend(opt, loss)
            total += loss.item() * len(idx)
        losses.append(total / len(steps))
        if schedule is not None:
            schedule.step()
    return net.cpu().eval(), losses
