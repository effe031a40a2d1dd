"""Stage 3 of LOKI: from segmented trajectories to an executable hierarchy.

Trains, on the same normalised steps, the termination function beta(s, k), the low-level
policy pi(a | s, k) with a one-hot skill (LOKI-O) and with the skill's embedding (LOKI-E),
and the flat behaviour-cloning reference pi(a | s, task). The high-level program is the
canonical sequence per task, which discovery already chose.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field

import numpy as np

from skills.align import edges
from skills.features import TransitionScaler
from skills.policy import BCConfig, ConditionedPolicy
from skills.termination import TerminationConfig, TerminationFunction


@dataclass(frozen=True)
class HierarchyConfig:
    """Settings of stage 3."""

    termination: TerminationConfig = field(default_factory=TerminationConfig)
    policy: BCConfig = field(default_factory=BCConfig)
    embedding_policy: bool = True
    """Also train LOKI-E."""
    flat_bc: bool = True
    """Also train the flat BC reference."""


def step_skills(boundaries: Sequence[int], skills: Sequence[int], n_steps: int) -> np.ndarray:
    """(n_steps,) skill id of every step."""
    out = np.empty(n_steps, dtype=int)
    for (a, b), k in zip(edges(boundaries, n_steps), skills, strict=True):
        out[a:b] = k
    return out


def skill_embeddings(
    segment_embeddings: Sequence[np.ndarray], skills: Sequence[Sequence[int]], n_skills: int
) -> np.ndarray:
    """(K, d) mean embedding of every skill's segments (zeros for a skill with none)."""
    d = segment_embeddings[0].shape[1]
    sums, counts = np.zeros((n_skills, d)), np.zeros(n_skills)
    for emb, ids in zip(segment_embeddings, skills, strict=True):
        for e, k in zip(emb, ids, strict=True):
            sums[k] += e
            counts[k] += 1
    return sums / np.maximum(counts, 1)[:, None]


@dataclass
class Hierarchy:
    termination: TerminationFunction
    policy: ConditionedPolicy
    embedding_policy: ConditionedPolicy | None
    flat_bc: ConditionedPolicy | None
    tasks: list


def fit_hierarchy(
    observations: Sequence[np.ndarray],
    actions: Sequence[np.ndarray],
    tasks: Sequence[Hashable],
    boundaries: Sequence[Sequence[int]],
    skills: Sequence[Sequence[int]],
    n_skills: int,
    embeddings: np.ndarray,
    scaler: TransitionScaler,
    config: HierarchyConfig | None = None,
    random_state: int = 0,
    progress: bool = False,
) -> Hierarchy:
    """Train beta and the policies on discovered segments (normalisation from `scaler`)."""
    config = config or HierarchyConfig()
    states = [scaler.states(o) for o in observations]
    acts = [scaler.actions(a) for a in actions]
    inputs = [s[:-1] for s in states]
    ids = [step_skills(b, k, len(a)) for b, k, a in zip(boundaries, skills, actions, strict=True)]
    onehot = np.eye(n_skills, dtype=np.float32)
    termination = TerminationFunction(config.termination, random_state=random_state, progress=progress)
    termination.fit(states, boundaries, skills, n_skills)
    policy = ConditionedPolicy(config.policy, random_state=random_state, progress=progress)
    policy.fit(inputs, acts, [onehot[i] for i in ids], desc="LOKI-O policy")
    embedding_policy = None
    if config.embedding_policy:
        embedding_policy = ConditionedPolicy(config.policy, random_state=random_state, progress=progress)
        embedding_policy.fit(inputs, acts, [embeddings[i] for i in ids], desc="LOKI-E policy")
    task_list = sorted(set(tasks), key=str)
    flat = None
    if config.flat_bc:
        task_onehot = np.eye(len(task_list), dtype=np.float32)
        conds = [
            np.repeat(task_onehot[[task_list.index(t)]], len(a), axis=0)
            for t, a in zip(tasks, acts, strict=True)
        ]
        flat = ConditionedPolicy(config.policy, random_state=random_state, progress=progress)
        flat.fit(inputs, acts, conds, desc="flat BC")
    return Hierarchy(termination, policy, embedding_policy, flat, task_list)
