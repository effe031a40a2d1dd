"""Stage 3 of LOKI: from segmented trajectories to an executable hierarchy.

Trains, on the same normalised steps, the termination function beta(s, k), the low-level
policy pi(a | s, k) with a one-hot skill (LOKI-O) and with the skill's embedding (LOKI-E),
the flat behaviour-cloning reference pi(a | s, task), and LOKI-O trained as the paper does.
The high-level program is the canonical sequence per task, which discovery already chose.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from skills.bc_training import BCConfig, BCData
from skills.features import ActionPositions, TransitionScaler
from skills.initiation import InitiationSets
from skills.parallel import fit_all
from skills.policy import ConditionedPolicy, member_seed
from skills.segments import Segments
from skills.termination import TerminationConfig, TerminationFunction


@dataclass(frozen=True)
class HierarchyConfig:
    """Settings of stage 3."""

    termination: TerminationConfig = field(default_factory=TerminationConfig)
    policy: BCConfig = field(default_factory=BCConfig)
    embedding_policy: bool = True
    """Also train LOKI-E (one network of `policy`'s settings, as every reference)."""
    flat_bc: bool = True
    """Also train the flat BC reference."""
    paper_policy: bool = True
    """Also train LOKI-O as the paper does (`BCConfig`'s defaults: one action a step, no
    context swap; `policy`'s epochs), the reference for the paper's execution."""


#: A world dimension belongs to a skill when the skill moves it by at least this share of the
#: most it moves any world dimension.
OWN_SHARE = 0.25


def skill_effects(states: Sequence[np.ndarray], segments: Segments, world: Sequence[int]) -> np.ndarray:
    """(K, d) how far each skill moves each world dimension: mean |end - start| over its
    segments (indices `world` into the states' columns; 0 elsewhere and for a skill
    without segments)."""
    d, n_skills = states[0].shape[1], segments.n_skills
    world = np.asarray(world, dtype=int)
    moved, counts = np.zeros((n_skills, len(world))), np.zeros(n_skills)
    for seg in segments.walk([len(s) - 1 for s in states]):
        s = states[seg.trajectory]
        moved[seg.skill] += np.abs(s[seg.end, world] - s[seg.start, world])
        counts[seg.skill] += 1
    effects = np.zeros((n_skills, d))
    effects[:, world] = moved / np.maximum(counts, 1)[:, None]
    return effects


def skill_inputs(
    states: Sequence[np.ndarray], segments: Segments, world: Sequence[int], share: float = OWN_SHARE
) -> np.ndarray:
    """(K, d) 0/1 mask of the state dimensions each skill depends on: every dimension outside
    `world` (indices into the states' columns), and the world dimensions the skill's segments
    move by at least `share` of the most they move any (`skill_effects`). A skill without
    segments sees everything."""
    return effect_masks(skill_effects(states, segments, world), world, share)


def effect_masks(effects: np.ndarray, world: Sequence[int], share: float = OWN_SHARE) -> np.ndarray:
    """`skill_inputs` from already computed `skill_effects`."""
    world = np.asarray(world, dtype=int)
    masks = np.ones(effects.shape, dtype=np.float32)
    for k in range(len(effects)):
        change = effects[k, world]
        if change.max() > 0:
            masks[k, world] = change >= share * change.max()
    return masks


def context_masks(effects: np.ndarray) -> np.ndarray:
    """(K, d) 0/1: the dimensions other skills move and skill k does not, from each skill's
    own moves (`Hierarchy.effects`: 0 where a skill is not the mover), the context
    `BCConfig.context_swap` replaces. A dimension no skill moves much (say an object's
    small tilt) stays real for every skill."""
    own = np.asarray(effects) > 0
    owned_by_others = own.sum(axis=0, keepdims=True) - own > 0
    return (owned_by_others & ~own).astype(np.float32)


def skill_embeddings(segment_embeddings: Sequence[np.ndarray], segments: Segments) -> np.ndarray:
    """(K, d) mean embedding of every skill's segments (one row a segment, per trajectory;
    zeros for a skill with none)."""
    d, n_skills = segment_embeddings[0].shape[1], segments.n_skills
    sums, counts = np.zeros((n_skills, d)), np.zeros(n_skills)
    for emb, ids in zip(segment_embeddings, segments.skills, strict=True):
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
    initiation: InitiationSets | None = None
    """Where each skill was started in the training segments (with `action_positions`)."""
    effects: np.ndarray | None = None
    """(K, d) each skill's own moves: `skill_effects` on the dimensions it moves (with
    `world_features`), for the run-time rule's `min_effect`."""
    paper_policy: ConditionedPolicy | None = None
    """LOKI-O as the paper trains it (`HierarchyConfig.paper_policy`)."""


@dataclass(frozen=True)
class SegmentedDemonstrations:
    """What stage 3 learns from: the demonstrations as arrays, the skills stages 1 and 2
    found in them, and how to read the observations."""

    observations: Sequence[np.ndarray]
    """(T_i + 1, D) each trajectory's observations."""
    actions: Sequence[np.ndarray]
    """(T_i, A) its actions."""
    tasks: Sequence[Hashable]
    """One weak task label per trajectory."""
    segments: Segments
    """Each trajectory's segments and their skills."""
    embeddings: np.ndarray
    """(n_skills, d) each skill's embedding (`skill_embeddings`), LOKI-E's condition."""
    scaler: TransitionScaler
    """The normalisation stages 1 and 2 used."""
    action_positions: ActionPositions | None = None
    """Which actions are positions: every policy then learns its chunks as relative position
    targets, and each skill's demonstrated start positions are kept (`Hierarchy.initiation`)."""
    world_features: Sequence[int] | None = None
    """Raw observation dimensions of the objects: beta of each skill then sees the robot and
    only the objects it moves (`skill_inputs`), the policies the context `BCConfig` asks for."""

    def __post_init__(self) -> None:
        n = len(self.observations)
        counts = {"actions": len(self.actions), "tasks": len(self.tasks), "segments": len(self.segments)}
        wrong = {name: c for name, c in counts.items() if c != n}
        if wrong:
            raise ValueError(f"{n} trajectories, but {wrong}: one of each per trajectory")


def _own_objects(data: SegmentedDemonstrations, states: list[np.ndarray]):
    """(masks, effects) of the world dimensions each skill moves (None, None without a world)."""
    if data.world_features is None:
        return None, None
    world = data.scaler.kept_index(data.world_features)
    moves = skill_effects(states, data.segments, world)
    masks = effect_masks(moves, world)
    return masks, np.where(masks > 0, moves, 0.0)


def _contexts(effects: np.ndarray | None, ids: list[np.ndarray], bc: BCConfig):
    """What the policies' context swap draws from (per step: the dimensions other skills
    move) and what LOKI-O's skills read (all but those), each None where not asked for."""
    if effects is None:
        return None, None
    others = context_masks(effects)
    context = [others[i] for i in ids] if bc.context_swap > 0 else None
    reads = 1.0 - others if bc.mask_context else None  # each skill: all but what other skills move
    return context, reads


def fit_hierarchy(
    data: SegmentedDemonstrations,
    config: HierarchyConfig | None = None,
    random_state: int = 0,
    progress: bool = False,
    n_jobs: int | None = None,
) -> Hierarchy:
    """Train beta and the policies on discovered segments (normalised by `data.scaler`).

    With "after" positives every state from k's end on is "done", so a beta that reads
    everything also learns what happens to follow k in the demonstrations: with
    `data.world_features` it reads the robot and its own objects. The policies read
    everything, with the objects other skills move swapped in from random steps
    (`BCConfig.context_swap`), or LOKI-O's skills not reading them at all
    (`BCConfig.mask_context`). The trainings are independent: `n_jobs` runs them side by
    side (`skills.parallel`)."""
    config = config or HierarchyConfig()
    steps = _Steps.of(data)
    inner = progress and n_jobs in (None, 1)  # a worker's own bars would interleave
    fits = _policy_fits(data, steps, config, random_state, inner)
    termination = TerminationFunction(config.termination, random_state=random_state, progress=inner)
    done = None if steps.effects is None else last_done(steps.states, data.segments, steps.effects)
    fits["termination"] = partial(termination.fit, steps.states, data.segments, steps.masks, done)
    fitted = fit_all(fits, n_jobs, desc="stage 3", progress=progress)
    n = config.policy.members
    members = [fitted.pop(f"policy {i}") for i in range(n)]
    fitted["policy"] = ConditionedPolicy.from_members(members, config.policy, random_state)
    return Hierarchy(
        fitted["termination"],
        fitted["policy"],
        fitted.get("embedding_policy"),
        fitted.get("flat_bc"),
        sorted(set(data.tasks), key=str),
        _initiation(data),
        steps.effects,
        fitted.get("paper_policy"),
    )


@dataclass(frozen=True)
class _Steps:
    """The demonstrations normalised as every stage-3 fit reads them."""

    states: list[np.ndarray]
    """(T_i + 1, d) normalised states."""
    actions: list[np.ndarray]
    positions: list[np.ndarray] | None
    """(T_i, A) what each action increments (with `action_positions`)."""
    columns: list[int] | None
    skill_ids: list[np.ndarray]
    """(T_i,) the skill of every step."""
    masks: np.ndarray | None
    effects: np.ndarray | None

    @classmethod
    def of(cls, data: SegmentedDemonstrations) -> _Steps:
        scaler, positions = data.scaler, data.action_positions
        states = [scaler.states(o) for o in data.observations]
        normalised = None
        if positions is not None:
            normalised = [positions.normalised(o[:-1], scaler) for o in data.observations]
        ids = [data.segments.step_skills(i, len(a)) for i, a in enumerate(data.actions)]
        masks, effects = _own_objects(data, states)
        acts = [scaler.actions(a) for a in data.actions]
        return cls(states, acts, normalised, _position_columns(scaler, positions), ids, masks, effects)


def _policy_fits(
    data: SegmentedDemonstrations, steps: _Steps, config: HierarchyConfig, random_state: int, inner: bool
) -> dict[str, Callable[[], ConditionedPolicy]]:
    """The policy trainings: LOKI-O's members (each a fit of its own, side by side) and the
    references asked for, each one network of the same settings (the members are the
    library's own)."""
    inputs = [s[:-1] for s in steps.states]
    onehot = np.eye(data.segments.n_skills, dtype=np.float32)
    onehot_ids = [onehot[i] for i in steps.skill_ids]
    context, reads = _contexts(steps.effects, steps.skill_ids, config.policy)

    def policy(bc: BCConfig, conditions, desc: str, swap=None, masks=None, seed: int = random_state):
        unfit = ConditionedPolicy(bc, random_state=seed, progress=inner)
        bc_data = BCData(inputs, steps.actions, conditions, steps.positions, swap, masks, steps.columns)
        return partial(unfit.fit, bc_data, desc)

    one, n = replace(config.policy, members=1), config.policy.members
    fits = {
        f"policy {i}": policy(
            one,
            onehot_ids,
            f"LOKI-O policy, member {i + 1} of {n}",
            context,
            reads,
            member_seed(random_state, i),
        )
        for i in range(n)
    }
    if config.embedding_policy:
        conditions = [data.embeddings[i] for i in steps.skill_ids]
        fits["embedding_policy"] = policy(one, conditions, "LOKI-E policy", context)
    if config.flat_bc:
        task_list = sorted(set(data.tasks), key=str)
        fits["flat_bc"] = policy(one, _task_conditions(data.tasks, steps.actions, task_list), "flat BC")
    if config.paper_policy:
        paper_config = replace(BCConfig(), epochs=config.policy.epochs)
        fits["paper_policy"] = policy(paper_config, onehot_ids, "LOKI-O, the paper's policy")
    return fits


#: A skill's objects have settled once they stay this near, as a share of the skill's usual
#: move, to where they end.
SETTLED = 0.1


def last_done(states: Sequence[np.ndarray], segments: Segments, effects: np.ndarray) -> list[int | None]:
    """Per trajectory, the step from which its last skill counts as done: as many steps after
    its objects settle as the demonstrations' other skills end after theirs (their median),
    since the end of a recording is no hand-over (a demonstrator may stop anywhere, or go on
    moving). None where the last skill moves nothing."""
    tails, settles = [], []
    for seg in segments.walk([len(s) - 1 for s in states]):
        a, b = seg.start, seg.end
        settle = _settled(states[seg.trajectory][a : b + 1], effects[seg.skill])
        if not seg.last:
            if settle is not None:
                tails.append(b - (a + settle))
        else:
            settles.append(None if settle is None else a + settle)
    tail = int(np.median(tails)) if tails else 0
    return [None if t is None else min(t + tail, len(s) - 1) for t, s in zip(settles, states, strict=True)]


def _settled(segment: np.ndarray, effect: np.ndarray) -> int | None:
    """First row of `segment` from which the dimensions `effect` moves stay within `SETTLED`
    of its norm of where they end (None if the effect is zero)."""
    own = effect > 0
    size = float(np.linalg.norm(effect[own])) if own.any() else 0.0
    if size == 0.0:
        return None
    away = np.linalg.norm(segment[:, own] - segment[-1, own], axis=1)
    far = np.flatnonzero(away >= SETTLED * size)
    return 0 if len(far) == 0 else int(far[-1]) + 1


def _task_conditions(tasks: Sequence[Hashable], acts: list[np.ndarray], task_list: list) -> list[np.ndarray]:
    """Flat BC's condition: every step's task, one-hot."""
    task_onehot = np.eye(len(task_list), dtype=np.float32)
    return [
        np.repeat(task_onehot[[task_list.index(t)]], len(a), axis=0) for t, a in zip(tasks, acts, strict=True)
    ]


def _initiation(data: SegmentedDemonstrations) -> InitiationSets | None:
    """Each skill's demonstrated start positions, where the actions are positions."""
    if data.action_positions is None:
        return None
    return InitiationSets.from_segments(data.observations, data.segments, data.action_positions.dims)


def _position_columns(scaler: TransitionScaler, positions: ActionPositions | None) -> list[int] | None:
    """The state column of each action position (None: no positions, or one not kept)."""
    if positions is None:
        return None
    kept = [int(k) for k in scaler.keep_]
    return [kept.index(d) for d in positions.dims] if set(positions.dims) <= set(kept) else None
