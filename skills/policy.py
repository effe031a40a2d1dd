"""Stage 3 low-level control: a conditioned Gaussian policy trained by behaviour cloning.

One estimator serves every conditioned policy of the paper's Table I: LOKI-O (one-hot skill
id), LOKI-E (the skill's continuous embedding) and flat BC (one-hot task). The condition is
an array with one row per step, so the estimator does not care what it means.

    policy = ConditionedPolicy().fit(BCData(states, actions, conditions))   # lists of (T_i, .) arrays
    action = policy.act(state, condition)                            # the Gaussian's mean

With action chunking and `positions` (what each action increments, `ActionPositions`), a
chunk is learnt as position targets relative to the chunk's first state, and executed as
absolute targets (`ChunkedActor`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, replace

import numpy as np
import torch
from sklearn.base import BaseEstimator
from torch import nn

from skills.bc_training import BCConfig, BCData, TrainingSteps, augmentations, train_network
from skills.nets import SMALL_BATCH, NumpyMLP, NumpyMLPMean, from_tensors, mlp, mlp_tensors
from skills.saving import SavedFileError, config_from


class GaussianPolicyNet(nn.Module):
    """(state, condition) -> mean and log-std of a diagonal Gaussian over the action."""

    def __init__(self, n_state: int, n_condition: int, n_action: int, config: BCConfig):
        super().__init__()
        self.chunk = config.chunk
        self.body = mlp(n_state + n_condition, 2 * n_action * config.chunk, config.hidden, config.layers)
        self.n_action = n_action
        self.log_std_range = (config.min_log_std, config.max_log_std)

    def forward(self, state: torch.Tensor, condition: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std, (..., chunk, n_action) if chunk > 1, else (..., n_action)."""
        out = self.body(torch.cat([state, condition], dim=-1))
        if self.chunk > 1:
            out = out.reshape(*out.shape[:-1], self.chunk, 2 * self.n_action)
        mean, log_std = out[..., : self.n_action], out[..., self.n_action :]
        return mean, log_std.clamp(*self.log_std_range)


class PolicyMembers(nn.Module):
    """Several fitted `GaussianPolicyNet`s of one size, run as one policy."""

    def __init__(self, members: Sequence[GaussianPolicyNet], n_input: int):
        super().__init__()
        self.members = nn.ModuleList(members)
        self.n_input, self.n_action, self.chunk = n_input, members[0].n_action, members[0].chunk

    @classmethod
    def untrained(cls, n_state: int, n_condition: int, n_action: int, config: BCConfig) -> PolicyMembers:
        """`config.members` fresh nets (to load saved weights into)."""
        nets = [GaussianPolicyNet(n_state, n_condition, n_action, config) for _ in range(config.members)]
        return cls(nets, n_state + n_condition)

    def forward(self, state: torch.Tensor, condition: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every member's mean and log-std, stacked on a first axis."""
        out = [net(state, condition) for net in self.members]
        return torch.stack([mean for mean, _ in out]), torch.stack([log_std for _, log_std in out])


def member_seed(random_state: int, member: int) -> int:
    """Member 0 trains with `random_state` itself (one member is the plain policy); the others
    with seeds drawn from (random_state, member), so no two policies' members share a seed."""
    if member == 0:
        return random_state
    return int(np.random.SeedSequence([random_state, member]).generate_state(1)[0])


def _checked_masks(masks, shape: tuple[int, int], error: type[Exception]) -> np.ndarray:
    """`masks` as float32, refused with `error` unless 0/1 of `shape` (one row per condition
    dimension, one column per state dimension)."""
    out = np.asarray(masks, dtype=np.float32)
    if out.shape != shape or not np.isin(out, (0.0, 1.0)).all():
        raise error(
            f"input_masks must be 0/1, one row per condition dimension and one column per state "
            f"dimension, {shape}; got shape {out.shape}"
        )
    return out


class ChunkedActor:
    """Runs a chunking policy step by step with temporal ensembling (as ACT does): the action
    for now is the weighted mean of every stored prediction for now, newest weighted most.

    A policy fitted with positions predicts targets relative to the state it saw; the actor
    stores them as absolute targets (plus that state's position) and returns the ensembled
    target minus the current position, so an older prediction still points where it meant
    even when the arm lags behind it."""

    def __init__(self, policy: ConditionedPolicy):
        self.policy = policy
        self.reset()

    def reset(self) -> None:
        # Row i: the weighted sum of every stored prediction for i steps on (columns :A) and
        # the sum of their weights (column A); one step older means exp(-ensemble_decay) times
        # the weight.
        self._running: np.ndarray | None = None
        self._forward: Callable[[np.ndarray], np.ndarray] | None = None
        self._condition: np.ndarray | None = None
        self._key: bytes | None = None
        self._fade = np.exp(-self.policy.config.ensemble_decay)

    def __call__(
        self, state: np.ndarray, condition: np.ndarray, position: np.ndarray | None = None
    ) -> np.ndarray:
        """The action for now; `position` (A,) is required when the policy learnt relative chunks."""
        relative = self.policy.relative_
        if relative and position is None:
            raise ValueError("this policy predicts position targets: pass the current `position`")
        if self._forward is None or condition is not self._condition:  # fixed while a skill runs
            key = np.asarray(condition, dtype=np.float32).tobytes()
            if key != self._key:
                self._forward, self._key = self.policy.chunk_for(condition), key
            self._condition = condition
        chunk = self._forward(state)
        if relative:
            chunk = chunk + np.asarray(position, dtype=chunk.dtype)
        running = self._running
        if running is None:
            running = self._running = np.zeros((len(chunk), chunk.shape[1] + 1), dtype=chunk.dtype)
        else:  # one step on: shift, fade, in place
            running[:-1] = running[1:]
            running[-1] = 0.0
            running *= self._fade
        running[:, :-1] += chunk
        running[:, -1] += 1.0
        now = running[0, :-1] / running[0, -1]
        return now - position if relative else now


class ConditionedPolicy(BaseEstimator):
    """pi(a | s, c) by maximum likelihood (the paper's L_BC) on (state, action, condition) steps.

    States and actions are expected already normalised (the caller owns normalisation, so
    that every policy of a comparison sees exactly the same inputs).
    """

    def __init__(self, config: BCConfig | None = None, *, random_state: int = 0, progress: bool = False):
        self.config = config or BCConfig()
        self.random_state = random_state
        self.progress = progress

    def fit(self, data: BCData, desc: str = "behaviour cloning") -> ConditionedPolicy:
        """Train on `data` (`BCData`: states, actions and conditions, and what reads them);
        `config.members` networks, each a training run of its own seed."""
        n_state, n_condition = data.states[0].shape[1], data.conditions[0].shape[1]
        self.input_masks_ = None
        if data.input_masks is not None and self.config.mask_context:
            self.input_masks_ = _checked_masks(data.input_masks, (n_condition, n_state), ValueError)
        self.relative_ = data.positions is not None
        steps = TrainingSteps.build(data, self.config, self.input_masks_)
        augment = augmentations(self.config, steps, data)
        self.n_state_ = n_state
        n_action = steps.targets.shape[-1]

        def make_net() -> GaussianPolicyNet:
            return GaussianPolicyNet(n_state, n_condition, n_action, self.config)

        nets, self.losses_ = [], []
        for i in range(self.config.members):  # each member a training run of its own
            name = desc if self.config.members == 1 else f"{desc}, member {i + 1} of {self.config.members}"
            seed = member_seed(self.random_state, i)
            net, losses = train_network(make_net, steps, augment, self.config, seed, name, self.progress)
            nets.append(net)
            self.losses_.append(losses)
        self.net_ = PolicyMembers(nets, n_state + n_condition)
        return self

    @classmethod
    def from_members(cls, runs: Sequence[ConditionedPolicy], config: BCConfig, random_state: int = 0):
        """One policy of `config.members` networks from single-network runs fitted apart (run
        i with `member_seed(random_state, i)`, as `fit` would train member i): the same
        policy `fit` makes, its members trained side by side (`skills.parallel`)."""
        if len(runs) != config.members or any(r.config.members != 1 for r in runs):
            raise ValueError(
                f"from_members needs {config.members} fitted single-network runs, got {len(runs)}"
            )
        for i, run in enumerate(runs):
            if run.random_state != member_seed(random_state, i):
                raise ValueError(f"run {i} was trained with seed {run.random_state}, not member {i}'s seed")
        first = runs[0]
        policy = cls(config, random_state=random_state)
        policy.n_state_, policy.relative_, policy.input_masks_ = (
            first.n_state_,
            first.relative_,
            first.input_masks_,
        )
        policy.losses_ = [loss for run in runs for loss in run.losses_]
        policy.net_ = PolicyMembers([run.net_.members[0] for run in runs], first.net_.n_input)
        return policy

    def act_chunk(self, state: np.ndarray, condition: np.ndarray) -> np.ndarray:
        """Mean actions (n, chunk, A) for states (n, d) with matching condition rows."""
        s = np.atleast_2d(np.asarray(state, dtype=np.float32))
        c = np.atleast_2d(np.asarray(condition, dtype=np.float32))
        if self.input_masks_ is not None:
            s = s * (c @ self.input_masks_)
        chunk, n_action = self.net_.chunk, self.net_.n_action
        if len(s) <= SMALL_BATCH:  # one env step: numpy beats torch's per-call overhead
            x = np.hstack([s, c])
            out = np.mean([NumpyMLP(net.body)(x) for net in self.net_.members], axis=0)
            return out.reshape(len(s), chunk, 2 * n_action)[..., :n_action]
        with torch.no_grad():
            mean, _ = self.net_(torch.as_tensor(s), torch.as_tensor(c))
        return mean.mean(dim=0).numpy().reshape(len(s), chunk, n_action)

    def chunk_for(self, condition: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """One state -> its mean chunk (chunk, A) under a fixed `condition`, in numpy, with the
        condition folded into the first layer's bias and only the mean outputs computed: what
        an env step needs, at about half the cost of `act_chunk`."""
        chunk, n_action = self.net_.chunk, self.net_.n_action
        means = (np.arange(chunk)[:, None] * 2 * n_action + np.arange(n_action)).reshape(-1)
        masks = self.input_masks_
        reads = None if masks is None else np.asarray(condition, dtype=np.float32).reshape(-1) @ masks
        folded = []
        for net in self.net_.members:
            conditioned = NumpyMLP(net.body).with_condition(condition, reads)
            weights, biases = list(conditioned.weights), list(conditioned.biases)  # the outputs change
            # C order, as the full net's (a column pick is not, and BLAS would round differently)
            weights[-1], biases[-1] = np.ascontiguousarray(weights[-1][:, means]), biases[-1][means]
            folded.append(NumpyMLP.from_arrays(weights, biases))
        if len(folded) == 1:
            one = folded[0]
            return lambda state: one(np.reshape(state, -1)).reshape(chunk, n_action)
        mean = NumpyMLPMean(folded)
        return lambda state: mean(np.reshape(state, (1, -1))).reshape(chunk, n_action)

    def member(self, i: int) -> ConditionedPolicy:
        """Member `i` alone, as a fitted policy of one network (sharing its weights)."""
        seed = member_seed(self.random_state, i)
        alone = ConditionedPolicy(replace(self.config, members=1), random_state=seed)
        alone.n_state_, alone.relative_ = self.n_state_, self.relative_
        alone.input_masks_ = self.input_masks_
        alone.net_ = PolicyMembers([self.net_.members[i]], self.net_.n_input)
        return alone

    def act(self, state: np.ndarray, condition: np.ndarray) -> np.ndarray:
        """The mean action (n, A) for states (n, d): with chunking, the chunk's first action."""
        return self.act_chunk(state, condition)[:, 0]

    def to_saved(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """(JSON entry, tensors): the settings, the network's sizes, the weights."""
        n_condition = self.net_.n_input - self.n_state_
        entry = {
            "config": asdict(self.config),
            "random_state": self.random_state,
            "n_state": self.n_state_,
            "n_condition": n_condition,
            "n_action": self.net_.n_action,
            "relative": bool(self.relative_),
        }
        if self.input_masks_ is not None:
            entry["input_masks"] = self.input_masks_.astype(int).tolist()
        return entry, self.net_.state_dict()

    @classmethod
    def from_saved(cls, entry: dict, tensors: dict[str, torch.Tensor]) -> ConditionedPolicy:
        """The fitted estimator `to_saved` described (the caller checks the files)."""
        config = config_from(BCConfig, entry["config"], "saved BCConfig")
        policy = cls(config, random_state=int(entry["random_state"]))
        policy.n_state_ = int(entry["n_state"])
        policy.relative_ = bool(entry["relative"])
        n_condition, n_action = int(entry["n_condition"]), int(entry["n_action"])
        policy.input_masks_ = None
        if "input_masks" in entry:  # written only by a policy that masks its inputs
            shape = (n_condition, policy.n_state_)
            policy.input_masks_ = _checked_masks(entry["input_masks"], shape, SavedFileError)
        expected = config.members * mlp_tensors(config.layers)
        if len(tensors) != expected:
            raise ValueError(
                f"{config.members} members of {config.layers} hidden layers need {expected} tensors, "
                f"not {len(tensors)}"
            )
        policy.net_ = from_tensors(
            lambda: PolicyMembers.untrained(policy.n_state_, n_condition, n_action, config), tensors
        )
        return policy
