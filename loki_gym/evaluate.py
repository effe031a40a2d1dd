"""Every measured figure, as functions returning plain dicts (for `loki run` and the benchmarks).

All scores are on trajectories held out from fitting, against the ground truth (read here
only, never by discovery), or in closed loop on seeds disjoint from the demonstrations.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from functools import partial

import numpy as np

from loki_gym.data.load import Trajectory
from loki_gym.envs.programs import compose_program
from loki_gym.envs.skill_env import DEFAULT_APPROACH, Approach
from loki_gym.kitchen import ROBOT_FEATURES, parse_task
from loki_gym.kitchen_discovery import DiscoveryOutput
from loki_gym.players import Setting, fan_out, worker_pool
from loki_gym.protocol import PROTOCOL, EvaluationProtocol
from skills.align import step_skills
from skills.execution import first_stop
from skills.macro import EVQVAESegmenter
from skills.metrics import boundary_scores, canonical_correct, hungarian_accuracy
from skills.parallel import fit_all
from skills.policy_baselines import FixedHorizonPrimitives, SkillDynamicsPrimitives
from skills.segmentation_baselines import FixedChunkBaseline, PeltBaseline
from skills.segments import Segments

TOLERANCE = 4


def _true_labels(truth, n: int) -> np.ndarray:
    return np.array([truth.subtasks[i] if i >= 0 else "start" for i in truth.labels(n)])


def _boundary_row(pred, true, accuracy=None) -> dict:
    s4, s10 = boundary_scores(pred, true, 4), boundary_scores(pred, true, 10)
    row = {"f1_4": s4.f1, "precision_10": s10.precision, "recall_10": s10.recall, "f1_10": s10.f1}
    if accuracy is not None:
        row["accuracy"] = accuracy
    return row


@dataclass(frozen=True)
class StoredSegmentation:
    """What discovery wrote for one episode (its output's segments.json and signals.npz)."""

    split: str
    boundaries: list[int]
    skills: list[int]
    macro_boundaries: list[int]
    candidates: list[int]


def load_segmentations(output: DiscoveryOutput) -> dict[int, StoredSegmentation]:
    """Episode id -> its stored segmentation; evaluation needs nothing but the output folder."""
    signals = output.signals()
    return {
        int(key): StoredSegmentation(
            e["split"],
            list(e["boundaries"]),
            list(e["skills"]),
            signals[f"{key}/macro_boundaries"].tolist(),
            signals[f"{key}/candidates"].tolist(),
        )
        for key, e in output.segments().items()
    }


def boundary_row(boundaries: Sequence[Sequence[int]], test: Sequence[Trajectory], truth) -> dict:
    """Boundary precision, recall and F1 within +-4 and +-10 steps of the true subtask switches."""
    return _boundary_row(boundaries, [truth[t.episode_id].boundaries() for t in test])


def labelled_row(
    boundaries: Sequence[Sequence[int]], skills: Sequence[Sequence[int]], test: Sequence[Trajectory], truth
) -> dict:
    """`boundary_row` and the per-step accuracy of the segments' skill ids after Hungarian
    matching to the true subtasks."""
    true_l = [_true_labels(truth[t.episode_id], len(t)) for t in test]
    steps = [step_skills(b, k, len(t)) for b, k, t in zip(boundaries, skills, test, strict=True)]
    accuracy, _ = hungarian_accuracy(steps, true_l)
    return _boundary_row(boundaries, [truth[t.episode_id].boundaries() for t in test], accuracy)


def baseline_rows(
    train: Sequence[Trajectory], test: Sequence[Trajectory], truth, seed: int, vq_epochs: int | None = None
) -> dict[str, dict]:
    """The segmentation baselines fitted on `train`, scored on `test`: Pelt on raw
    observations, fixed H=10 chunks + K-means, a plain VQ-VAE (no task enforcement)."""
    obs, act, tasks = [t.observations for t in train], [t.actions for t in train], [t.task for t in train]
    pelt = PeltBaseline().fit(obs, act, tasks)
    rows = {
        "Pelt on raw observations": boundary_row(
            [pelt.segment(t.observations, t.actions) for t in test], test, truth
        )
    }
    chunks = FixedChunkBaseline(random_state=seed).fit(obs, act, tasks)
    chunk_out = [chunks.segment(t.observations, t.actions) for t in test]
    rows["fixed chunks H=10 + K-means"] = labelled_row(
        [b for b, _ in chunk_out], [s for _, s in chunk_out], test, truth
    )
    vq_settings = {} if vq_epochs is None else {"epochs": vq_epochs}
    vq = EVQVAESegmenter(
        enforce=False, encoder_features=ROBOT_FEATURES, random_state=seed, **vq_settings
    ).fit(obs, act, tasks)
    rows["plain VQ-VAE (stage 1)"] = boundary_row(
        [vq.segment(t.observations, t.actions).boundaries for t in test], test, truth
    )
    return rows


def true_orders(trajectories: Sequence[Trajectory], truth) -> dict[str, tuple[str, ...]]:
    """Each task's true order of subtasks (what a canonical sequence should name)."""
    return {t.task: truth[t.episode_id].subtasks for t in trajectories}


def segmentation_scores(
    library,
    stored,
    train: Sequence[Trajectory],
    test: Sequence[Trajectory],
    truth,
    seed: int,
    vq_epochs: int | None = None,
) -> dict:
    """LOKI and the baselines on the held-out trajectories (boundary F1, accuracy, canonical)."""
    segs = [stored[t.episode_id] for t in test]
    canon = canonical_correct(library.canonical_sequences, true_orders([*train, *test], truth))
    rows = {
        "LOKI (stages 1-2)": labelled_row(
            [s.boundaries for s in segs], [s.skills for s in segs], test, truth
        ),
        "stage 1 only (EVQ-VAE)": boundary_row([s.macro_boundaries for s in segs], test, truth),
        "stage 2 candidates": boundary_row([s.candidates for s in segs], test, truth),
    }
    rows |= baseline_rows(train, test, truth, seed, vq_epochs)
    return {
        "rows": rows,
        "canonical_correct": {str(k): bool(v) for k, v in canon.items()},
        "canonical_sequences": {str(k): [int(s) for s in v] for k, v in library.canonical_sequences.items()},
    }


def termination_scores(library, test: Sequence[Trajectory], segs, truth) -> dict:
    """Each skill, started at a segment's start, ends by SkillEnv's run-time rule
    (`skills.execution`) within +-4 steps of the segment's end: against the discovered
    held-out segments and against the true subtask switches."""

    def hits(observations, bounds, skills) -> list[bool]:
        segments = Segments([bounds], [skills], library.n_skills)
        return [
            (stop := first_stop(library, observations, seg.skill, seg.start)) is not None
            and abs(stop - seg.end) <= TOLERANCE
            for seg in segments.walk([len(observations) - 1])
        ]

    found, true_hits = [], []
    for t, seg in zip(test, segs, strict=True):
        found += hits(t.observations, seg.boundaries, seg.skills)
        true_bounds = truth[t.episode_id].switches()
        if len(true_bounds) + 1 == len(seg.skills):
            true_hits += hits(t.observations, true_bounds, seg.skills)
    return {
        "discovered_ends": float(np.mean(found)),
        "discovered_n": len(found),
        "true_ends": float(np.mean(true_hits)) if true_hits else None,
        "true_n": len(true_hits),
    }


def policy_table(
    library,
    references,
    train: Sequence[Trajectory],
    test: Sequence[Trajectory],
    segs,
    seed: int,
    baselines: bool = True,
    n_jobs: int = -1,
) -> dict:
    """The paper's Table I: one-step action MSE per task on held-out trajectories (x 1e-3)
    of LOKI-O, and of LOKI-E and flat BC where `references` hold them; with `baselines`, the OPAL- and
    DADS-style primitives are trained (side by side, `n_jobs`, default all at once) and
    scored too."""
    scaler = library.scaler
    states = [scaler.states(t.observations) for t in train]
    acts = [scaler.actions(t.actions) for t in train]
    # Every row is one network with the settings of the library's policy (LOKI-O: its first
    # member; the library acts on the mean of its members, a row of its own).
    config = replace(library.policy.config, members=1)
    fitted = {}
    if baselines:
        fitted = fit_all(
            {
                "DADS-style": partial(
                    SkillDynamicsPrimitives(n_skills=library.n_skills, config=config, random_state=seed).fit,
                    states,
                    acts,
                ),
                "OPAL-style": partial(
                    FixedHorizonPrimitives(config=config, random_state=seed).fit, states, acts
                ),
            },
            n_jobs,
        )

    errors: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for t, seg in zip(test, segs, strict=True):
        for method, pred in _predictions(library, references, fitted, t, seg).items():
            errors[method][t.task].append(((library.env_action(pred) - t.actions) ** 2).mean(axis=1) * 1e3)
    table = {}
    for method, per_task in errors.items():
        cells = {task: np.concatenate(v) for task, v in sorted(per_task.items())}
        everything = np.concatenate(list(cells.values()))
        table[method] = {task: [float(e.mean()), float(e.std())] for task, e in cells.items()} | {
            "average": [float(everything.mean()), float(everything.std())]
        }
    ratio = table["LOKI-O"]["average"][0] / table["flat BC"]["average"][0] if "flat BC" in table else None
    return {"unit": "x 1e-3", "table": table, "loki_o_over_flat_bc": ratio}


def _predictions(library, references, fitted: dict, t: Trajectory, seg) -> dict[str, np.ndarray]:
    """Every compared policy's normalised actions on the held-out trajectory `t`, each
    skill-conditioned one told the skills of its discovered segments `seg`."""
    scaler = library.scaler
    full = scaler.states(t.observations)
    s, a_n = full[:-1], scaler.actions(t.actions)
    ids = step_skills(seg.boundaries, seg.skills, len(t.actions))
    condition = library.skill_condition(ids)
    predictions = {
        "LOKI-O": library.policy.member(0).act(s, condition),
        f"LOKI-O, mean of {library.policy.config.members} members": library.policy.act(s, condition),
    }
    if references.embedding_policy is not None:  # `loki run` trains no references
        predictions["LOKI-E"] = references.embedding_actions(library, s, ids)
    if references.flat_bc is not None:
        predictions["flat BC"] = references.flat_bc.act(s, references.flat_bc_condition(t.task, len(ids)))
    for name, primitives in fitted.items():
        predictions[name] = primitives.act(s, primitives.conditions(full, a_n))
    return predictions


def naming_agreement(library, stored, train: Sequence[Trajectory], truth) -> dict:
    """Each skill's name against the majority true subtask of its training steps."""
    votes = [Counter() for _ in range(library.n_skills)]
    segments = Segments(
        [stored[t.episode_id].boundaries for t in train],
        [stored[t.episode_id].skills for t in train],
        len(votes),
    )
    true = [truth[t.episode_id] for t in train]
    labels = [tr.labels(len(t.actions)) for tr, t in zip(true, train, strict=True)]
    for seg in segments.walk([len(t.actions) for t in train]):
        subtasks = true[seg.trajectory].subtasks
        for j in labels[seg.trajectory][seg.start : seg.end]:
            votes[seg.skill][subtasks[j] if j >= 0 else "start"] += 1
    rows = []
    for k, name in enumerate(library.skill_names):
        majority = votes[k].most_common(1)[0][0] if votes[k] else None
        rows.append({"id": k, "name": name, "true_majority": majority, "agrees": name == majority})
    return {"skills": rows, "agree": sum(r["agrees"] for r in rows), "of": len(rows)}


def _each_skill(played: list[list[dict]]) -> dict:
    """Per skill name, the share of its executions that did its own subtask, and how many."""
    hits: dict[str, list[bool]] = defaultdict(list)
    for runs in played:
        for run in runs:
            for name, done in run["skills"]:
                hits[name].append(done)
    return {name: {"success": float(np.mean(h)), "executions": len(h)} for name, h in sorted(hits.items())}


def _levels(runs: list[dict], order) -> dict:
    """p1..pn, all, and all by the kitchen's count, of one order's runs."""
    n = len(parse_task(order))
    kitchen = float(np.mean([len(r["kitchen"]) == n for r in runs]))
    return _p_levels([len(r["completed"]) for r in runs], n) | {"kitchen_all": kitchen}


def _p_levels(counts: Sequence[int], n: int) -> dict:
    counts = np.asarray(counts)
    return {f"p{k}": float(np.mean(counts >= k)) for k in range(1, n + 1)} | {
        "all": float(np.mean(counts >= n))
    }


def closed_loop(
    library,
    episodes: int,
    protocol: EvaluationProtocol = PROTOCOL,
    references=None,
    unseen: Sequence[str] = (),
    on_episode: Callable[[], None] | None = None,
    approach: Approach | None = DEFAULT_APPROACH,
    pool: Executor | None = None,
) -> dict:
    """Canonical playback per task (with flat BC from the `references` folder, if given, on
    the same starts) and the `unseen` compositions, from the `protocol`'s starts and seeds;
    p1..p4 and each skill's own success. Episodes run in `pool` (default: a pool of its own,
    one process per core)."""
    seeds = protocol.seeds(episodes)
    errors, composable = {}, {}
    for order in unseen:
        try:
            compose_program(library, order)  # names it cannot compose raise here, not in a worker
            composable[order] = list(parse_task(order))
        except ValueError as error:
            errors[order] = {"error": str(error)}
    skills = Setting(protocol, approach)
    play = partial(fan_out, library_path=library.path, seeds=seeds, on_episode=on_episode)
    with worker_pool(pool) as pool:
        canonical = play(pool, "canonical", orders=list(library.tasks), setting=skills)
        flat = (
            []
            if references is None
            else play(
                pool,
                "flat_bc",
                orders=[parse_task(t) for t in library.tasks],
                setting=Setting(protocol),
                references=references,
            )
        )
        composed = play(pool, "skills", orders=list(composable.values()), setting=skills)

    rows = {
        f"{task} canonical": _levels(runs, task) for task, runs in zip(library.tasks, canonical, strict=True)
    }
    rows |= {f"{task} flat BC": _levels(runs, task) for task, runs in zip(library.tasks, flat, strict=False)}
    composed_rows = dict(zip(composable, composed, strict=True))
    for order in unseen:
        rows[f"{order} (unseen)"] = (
            _levels(composed_rows[order], order) if order in composed_rows else errors[order]
        )
    skills = _each_skill(canonical + composed)
    return {
        "episodes": episodes,
        "perturb_start": protocol.perturb_start,
        "seeds_from": protocol.seeds_from,
        "rows": rows,
        "skills": skills,
    }
