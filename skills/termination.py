"""Stage 3 termination: beta(s, k), the probability that skill k is done in state s.

The paper trains beta(s) as a binary classifier: the final state of each discovered segment
is positive, the other states of the segment negative. We condition it on the running skill
as well (the option framework's beta_o(s) is per option): with one skill-free beta, the state
that ends the microwave skill looks much like any other state with the microwave open. The
positives are a few hundred against tens of thousands of negatives, so the loss weighs
positives by the class ratio.

At run time a skill ends by the rule in `skills.execution` (at least `min_steps`, its objects
moved by `min_effect`, then beta above `threshold`); this config holds its numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from scipy.special import expit
from sklearn.base import BaseEstimator
from torch import nn
from tqdm.auto import trange

from skills.nets import (
    SMALL_BATCH,
    NumpyMLP,
    descend,
    from_tensors,
    minibatches,
    mlp,
    mlp_tensors,
    training_device,
)
from skills.saving import config_from
from skills.segments import Segments


@dataclass(frozen=True)
class TerminationConfig:
    """Hyper-parameters of beta and of its run-time rule."""

    hidden: int = 128
    layers: int = 2
    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    positives: str = "end"
    """"end" (the paper's form): a skill's examples are its segment's states, its final state
    positive. "after": the examples run on to the trajectory's end and every state from the
    segment's end on is positive, so beta answers "is this skill's work done?", which holds
    on a whole region of states rather than on the few the demonstrations ended in."""
    threshold: float = 0.5
    """The run-time rule ends a skill once beta exceeds this ..."""
    min_steps: int = 1
    """... after at least this many steps ..."""
    min_effect: float = 0.0
    """... and, above 0 (a deviation from the paper), only once the world dimensions the
    skill moves have moved, since it started, by at least this share of their mean move over
    its training segments (when the library knows them: `SkillLibrary.effects`). A skill is
    done when its work is done: beta alone, reading the robot too, can fire early in a
    context its demonstrations never showed."""

    def __post_init__(self) -> None:
        for name in ("hidden", "layers", "epochs", "batch_size", "min_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1; got {getattr(self, name)}")
        if not (np.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr must be a finite number > 0; got {self.lr}")
        if self.positives not in ("end", "after"):
            raise ValueError(f"positives must be 'end' or 'after'; got {self.positives!r}")
        if not np.isfinite(self.threshold):  # above 1 never fires, below 0 always does
            raise ValueError(f"threshold is compared with beta and must be finite; got {self.threshold}")
        if not (np.isfinite(self.min_effect) and self.min_effect >= 0):
            raise ValueError(f"min_effect is a share of a move, finite and >= 0; got {self.min_effect}")


class TerminationFunction(BaseEstimator):
    """beta(s, k) in [0, 1] from segmented trajectories; states are expected normalised."""

    def __init__(
        self, config: TerminationConfig | None = None, *, random_state: int = 0, progress: bool = False
    ):
        self.config = config or TerminationConfig()
        self.random_state = random_state
        self.progress = progress

    def _features(self, states: np.ndarray, skills: np.ndarray) -> np.ndarray:
        states = np.asarray(states, dtype=np.float32)
        skills = np.asarray(skills, dtype=int)
        masks = self.input_masks_
        # each skill sees only its own inputs (`skills.hierarchy_training.skill_inputs`)
        if masks is not None:
            states = states * masks[skills]
        return np.hstack([states, np.eye(self.n_skills_, dtype=np.float32)[skills]])

    def _inputs(self, states: np.ndarray, skills: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(self._features(states, skills))

    def fit(
        self,
        states: Sequence[np.ndarray],
        segments: Segments,
        input_masks: np.ndarray | None = None,
        last_done: Sequence[int | None] | None = None,
    ) -> TerminationFunction:
        """states: (T_i+1, d) per trajectory; `segments`: its discovered segments;
        `input_masks` (n_skills, d): which state dimensions beta sees for each skill;
        `last_done` (one per trajectory, None: its final state only): the step from which the
        trajectory's last skill counts as done ("after" positives; no next skill marks it)."""
        if self.config.positives not in ("end", "after"):
            raise ValueError(f"positives must be 'end' or 'after', got {self.config.positives!r}")
        self.n_skills_ = int(segments.n_skills)
        self.input_masks_ = None if input_masks is None else np.asarray(input_masks, dtype=np.float32)
        x, k, y = [], [], []
        last_done = [None] * len(states) if last_done is None else last_done
        for seg in segments.walk([len(s) - 1 for s in states]):
            s, done, a, b = states[seg.trajectory], last_done[seg.trajectory], seg.start, seg.end
            n = len(s) - 1
            # States a+1 .. b of the segment; s_b, reached by its last action, is where it ends.
            last = n if self.config.positives == "after" else b
            label = np.zeros(last - a, dtype=np.float32)
            first = b if done is None or b < n or self.config.positives != "after" else max(done, a + 1)
            label[first - a - 1 :] = 1.0
            x.append(s[a + 1 : last + 1])
            k.append(np.full(last - a, seg.skill))
            y.append(label)
        inputs = self._inputs(np.concatenate(x), np.concatenate(k))
        target = torch.from_numpy(np.concatenate(y))
        positives = float(target.sum())
        if positives == 0:
            raise ValueError("no segment ends to learn from: every trajectory is empty")
        torch.manual_seed(self.random_state)
        rng = np.random.default_rng(self.random_state)
        device = training_device()
        inputs, target = inputs.to(device), target.to(device)
        net = mlp(inputs.shape[1], 1, self.config.hidden, self.config.layers).to(device)
        weight = torch.tensor((len(target) - positives) / positives, device=device)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=weight)
        opt = torch.optim.Adam(net.parameters(), lr=self.config.lr, fused=True)  # as the policy's
        batch = self.config.batch_size
        for _ in trange(self.config.epochs, desc="termination", disable=not self.progress, leave=False):
            for idx in minibatches(len(target), batch, rng, device):
                loss = loss_fn(net(inputs[idx]).squeeze(-1), target[idx])
                descend(opt, loss)
        self.net_ = net.cpu().eval()
        return self

    def probability(self, states: np.ndarray, skills: np.ndarray | int) -> np.ndarray:
        """beta for each state (n, d) given the running skill (scalar or (n,))."""
        states = np.atleast_2d(states)
        skills = np.broadcast_to(np.asarray(skills, dtype=int), (len(states),))
        features = self._features(states, skills)
        if len(states) <= SMALL_BATCH:  # one env step: numpy beats torch's per-call overhead
            return expit(NumpyMLP(self.net_)(features)[:, 0])
        with torch.no_grad():
            return torch.sigmoid(self.net_(torch.from_numpy(features)).squeeze(-1)).numpy()

    def probability_for(self, skill: int) -> Callable[[np.ndarray], float]:
        """One normalised state (d,) -> beta under `skill`, in numpy, with the skill's input mask
        and one-hot folded into the first layer: what an env step needs."""
        masks = self.input_masks_
        one_hot = np.eye(self.n_skills_, dtype=np.float32)[int(skill)]
        folded = NumpyMLP(self.net_).with_condition(one_hot, None if masks is None else masks[skill])
        return lambda state: float(expit(folded(np.reshape(state, -1))[0]))

    def to_saved(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """(JSON entry, tensors): the settings, the fitted sizes and masks, the weights."""
        masks = None if self.input_masks_ is None else np.asarray(self.input_masks_, dtype=int).tolist()
        entry = {
            "config": asdict(self.config),
            "random_state": self.random_state,
            "n_skills": self.n_skills_,
            "n_state": self.net_[0].in_features - self.n_skills_,
            "input_masks": masks,
        }
        return entry, self.net_.state_dict()

    @classmethod
    def from_saved(cls, entry: dict, tensors: dict[str, torch.Tensor]) -> TerminationFunction:
        """The fitted estimator `to_saved` described (the caller checks the files)."""
        config = config_from(TerminationConfig, entry["config"], "saved TerminationConfig")
        beta = cls(config, random_state=int(entry["random_state"]))
        beta.n_skills_ = int(entry["n_skills"])
        masks = entry["input_masks"]
        beta.input_masks_ = None if masks is None else np.asarray(masks, dtype=np.float32)
        if beta.input_masks_ is not None and beta.input_masks_.shape != (
            beta.n_skills_,
            int(entry["n_state"]),
        ):
            raise ValueError(f"input_masks are {beta.input_masks_.shape}, not (n_skills, n_state)")
        if len(tensors) != mlp_tensors(config.layers):
            raise ValueError(
                f"{config.layers} hidden layers need {mlp_tensors(config.layers)} tensors, not {len(tensors)}"
            )
        n_input = int(entry["n_state"]) + beta.n_skills_
        beta.net_ = from_tensors(lambda: mlp(n_input, 1, config.hidden, config.layers), tensors)
        return beta
