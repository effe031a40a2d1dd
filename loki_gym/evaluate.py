"""Every measured figure, as functions returning plain dicts (for `loki run` and the benchmarks).

All scores are on trajectories held out from fitting, against the ground truth (read here
only, never by discovery), or in closed loop on seeds disjoint from the demonstrations.
"""

from __future__ import annotations

import os
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial

import gymnasium as gym
import numpy as np

from loki_gym.data.generate import EVAL_SEED_BASE, evaluation_seeds
from loki_gym.data.load import Trajectory
from loki_gym.discovery import DiscoveryOutput
from loki_gym.envs.programs import canonical_program, compose_program, play_many
from loki_gym.envs.skill_env import DEFAULT_APPROACH, Approach
from loki_gym.kitchen import ROBOT_FEATURES, completed, parse_task, perturbed_start
from loki_gym.worker import spawn_pool
from skills.align import edges
from skills.baselines import FixedChunkBaseline, PeltBaseline
from skills.execution import first_stop
from skills.hierarchy import step_skills
from skills.macro import EVQVAESegmenter
from skills.metrics import boundary_scores, canonical_correct, hungarian_accuracy, step_labels
from skills.parallel import fit_all
from skills.primitives import FixedHorizonPrimitives, SkillDynamicsPrimitives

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
    true_b = [truth[t.episode_id].boundaries() for t in test]
    true_l = [_true_labels(truth[t.episode_id], len(t)) for t in test]
    acc, _ = hungarian_accuracy(
        [step_labels(s.boundaries, s.skills, len(t)) for s, t in zip(segs, test, strict=True)], true_l
    )
    orders = {t.task: truth[t.episode_id].subtasks for t in [*train, *test]}
    canon = canonical_correct(library.canonical_sequences, orders)
    obs, act, tasks = [t.observations for t in train], [t.actions for t in train], [t.task for t in train]
    rows = {
        "LOKI (stages 1-2)": _boundary_row([s.boundaries for s in segs], true_b, acc),
        "stage 1 only (EVQ-VAE)": _boundary_row([s.macro_boundaries for s in segs], true_b),
        "stage 2 candidates": _boundary_row([s.candidates for s in segs], true_b),
    }
    pelt = PeltBaseline().fit(obs, act, tasks)
    rows["Pelt on raw observations"] = _boundary_row(
        [pelt.segment(t.observations, t.actions) for t in test], true_b
    )
    chunks = FixedChunkBaseline(random_state=seed).fit(obs, act, tasks)
    chunk_out = [chunks.segment(t.observations, t.actions) for t in test]
    chunk_acc, _ = hungarian_accuracy(
        [step_labels(b, s, len(t)) for (b, s), t in zip(chunk_out, test, strict=True)], true_l
    )
    rows["fixed chunks H=10 + K-means"] = _boundary_row([b for b, _ in chunk_out], true_b, chunk_acc)
    vq_settings = {} if vq_epochs is None else {"epochs": vq_epochs}
    vq = EVQVAESegmenter(
        enforce=False, encoder_features=ROBOT_FEATURES, random_state=seed, **vq_settings
    ).fit(obs, act, tasks)
    rows["plain VQ-VAE (stage 1)"] = _boundary_row(
        [vq.segment(t.observations, t.actions).boundaries for t in test], true_b
    )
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
        out = []
        for (a, b), k in zip(edges(bounds, len(observations) - 1), skills, strict=True):
            stop = first_stop(library, observations, k, a)
            out.append(stop is not None and abs(stop - b) <= TOLERANCE)
        return out

    found, true_hits = [], []
    for t, seg in zip(test, segs, strict=True):
        found += hits(t.observations, seg.boundaries, seg.skills)
        true_bounds = truth[t.episode_id].boundaries()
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
    epochs: int | None = None,
    n_jobs: int = -1,
) -> dict:
    """The paper's Table I: one-step action MSE per task on held-out trajectories (x 1e-3);
    the two baselines train side by side (`n_jobs`, default one per core)."""
    scaler = library.scaler
    states = [scaler.states(t.observations) for t in train]
    acts = [scaler.actions(t.actions) for t in train]
    # The baselines' behaviour cloning has the settings of the policy they are compared with.
    config = library.policy.config if epochs is None else replace(library.policy.config, epochs=epochs)
    baselines = fit_all(
        {
            "DADS-style": partial(
                SkillDynamicsPrimitives(n_skills=library.n_skills, config=config, random_state=seed).fit,
                states,
                acts,
            ),
            "OPAL-style": partial(FixedHorizonPrimitives(config=config, random_state=seed).fit, states, acts),
        },
        n_jobs,
    )
    opal, dads = baselines["OPAL-style"], baselines["DADS-style"]
    errors: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for t, seg in zip(test, segs, strict=True):
        full = scaler.states(t.observations)
        s, a_n = full[:-1], scaler.actions(t.actions)
        ids = step_skills(seg.boundaries, seg.skills, len(t.actions))
        predictions = {
            "LOKI-O": library.policy.act(s, library.skill_condition(ids)),
            "LOKI-E": references.embedding_actions(library, s, ids),
            "flat BC": references.flat_bc.act(s, references.flat_bc_condition(t.task, len(ids))),
            "OPAL-style": opal.act(s, opal.conditions(full, a_n)),
            "DADS-style": dads.act(s, dads.conditions(full, a_n)),
        }
        for method, pred in predictions.items():
            errors[method][t.task].append(((library.env_action(pred) - t.actions) ** 2).mean(axis=1) * 1e3)
    table = {}
    for method, per_task in errors.items():
        cells = {task: np.concatenate(v) for task, v in sorted(per_task.items())}
        everything = np.concatenate(list(cells.values()))
        table[method] = {task: [float(e.mean()), float(e.std())] for task, e in cells.items()} | {
            "average": [float(everything.mean()), float(everything.std())]
        }
    ratio = table["LOKI-O"]["average"][0] / table["flat BC"]["average"][0]
    return {"unit": "x 1e-3", "table": table, "loki_o_over_flat_bc": ratio}


def naming_agreement(library, stored, train: Sequence[Trajectory], truth) -> dict:
    """Each skill's name against the majority true subtask of its training steps."""
    votes = [Counter() for _ in range(library.n_skills)]
    for t in train:
        bounds, skills = stored[t.episode_id].boundaries, stored[t.episode_id].skills
        tr = truth[t.episode_id]
        labels = tr.labels(len(t.actions))
        for (a, b), k in zip(edges(bounds, len(t.actions)), skills, strict=True):
            for j in labels[a:b]:
                votes[k][tr.subtasks[j] if j >= 0 else "start"] += 1
    rows = []
    for k, name in enumerate(library.skill_names):
        majority = votes[k].most_common(1)[0][0] if votes[k] else None
        rows.append({"id": k, "name": name, "true_majority": majority, "agrees": name == majority})
    return {"skills": rows, "agree": sum(r["agrees"] for r in rows), "of": len(rows)}


def _p_levels(counts: Sequence[int], n: int) -> dict:
    counts = np.asarray(counts)
    return {f"p{k}": float(np.mean(counts >= k)) for k in range(1, n + 1)} | {
        "all": float(np.mean(counts >= n))
    }


def flat_bc_episode(
    library,
    references,
    env: gym.Env,
    task: str,
    seed: int,
    perturb: int,
    order: Sequence[str] | None = None,
) -> list[str]:
    """The subtasks of `order` (default: the task's) that flat BC conditioned on `task` (from
    `references`) completes in `env` (a kitchen for them) from SkillEnv's perturbed start for
    `seed`, in `order`'s order."""
    subtasks = parse_task(task) if order is None else tuple(order)
    obs, _ = env.reset(seed=seed)
    for action in perturbed_start(seed, perturb):
        obs, *_ = env.step(action)
    control = references.flat_bc_actor(library, task)  # chunked and ensembled, as the skills run
    done: set[str] = set()
    for _ in range(env.spec.max_episode_steps - perturb):
        action = control(obs["observation"])
        obs, _, terminated, truncated, _ = env.step(action)
        done |= {n for n in subtasks if completed(env.unwrapped.data.qpos, n)}
        if terminated or truncated:
            break
    return [n for n in subtasks if n in done]


def _flat_bc_playback(
    library, references, seeds, perturb: int, max_steps: int, n_envs: int | None, on_episode
) -> dict[str, list[int]]:
    """Subtasks completed by flat BC told each library task, per seed, in worker processes."""
    from loki_gym.composition import _runs_in_worker  # composition imports this module

    n_workers = n_envs or os.cpu_count() or 1
    jobs = [(task, list(seeds[i::n_workers])) for task in library.tasks for i in range(n_workers)]
    jobs = [(task, chunk) for task, chunk in jobs if chunk]
    work = partial(_runs_in_worker, "flat_bc", str(library.path), str(references), max_steps=max_steps)
    orders = [list(parse_task(task)) for task, _ in jobs]
    counts: dict[str, list[int]] = {task: [] for task in library.tasks}
    with spawn_pool(n_workers) as pool:
        runs = pool.map(work, orders, [chunk for _, chunk in jobs], [perturb] * len(jobs))
        for (task, _), done in zip(jobs, runs, strict=True):
            counts[task] += [len(run["completed"]) for run in done]
            for _ in range(len(done) if on_episode else 0):
                on_episode()
    return counts


def closed_loop(
    library,
    episodes: int,
    perturb_start: int = 8,
    max_kitchen_steps: int = 800,
    references=None,
    unseen: Sequence[str] = (),
    on_episode: Callable[[], None] | None = None,
    n_envs: int | None = None,
    approach: Approach | None = DEFAULT_APPROACH,
) -> dict:
    """Canonical playback per task (with flat BC from the `references` folder, if given, on
    the same starts) and unseen compositions, on seeds from EVAL_SEED_BASE; p1..p4 and each
    skill's own success.

    SkillEnv episodes run in `n_envs` worker processes (default one per core) through
    `gymnasium.vector.AsyncVectorEnv` (`play_many`), then flat BC's in as many processes."""
    seeds = evaluation_seeds(episodes)
    kwargs = dict(
        library=library, perturb_start=perturb_start, max_kitchen_steps=max_kitchen_steps, approach=approach
    )
    # Worker processes load the library from its folder (a path pickles; torch modules need not).
    worker_kwargs = kwargs | {"library": str(library.path)}
    skill_hits: dict[str, list[bool]] = defaultdict(list)
    rows: dict[str, dict] = {}

    def run(task, program_of) -> list[int]:
        env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=task, **kwargs)
        program = program_of(env.unwrapped)
        env.close()
        make = partial(gym.make, "loki_gym:LokiKitchenSkills-v0", tasks_to_complete=task, **worker_kwargs)
        counts = []
        tick = (lambda _: on_episode()) if on_episode else None
        for result in play_many(make, program, seeds, n_envs, on_episode=tick):
            counts.append(len(result.completed))
            for s in result.skills:
                skill_hits[s["name"]].append(s["name"] in s["completed"])
        return counts

    for task in library.tasks:
        counts = run(task, lambda u, task=task: canonical_program(u, task))
        rows[f"{task} canonical"] = _p_levels(counts, len(parse_task(task)))
    if references is not None:
        flat = _flat_bc_playback(
            library, references, seeds, perturb_start, max_kitchen_steps, n_envs, on_episode
        )
        rows |= {f"{task} flat BC": _p_levels(c, len(parse_task(task))) for task, c in flat.items()}
    for order in unseen:
        try:
            counts = run(order, lambda u, order=order: compose_program(u, order))
        except ValueError as error:
            rows[f"{order} (unseen)"] = {"error": str(error)}
            continue
        rows[f"{order} (unseen)"] = _p_levels(counts, len(parse_task(order)))
    skills = {
        name: {"success": float(np.mean(h)), "executions": len(h)} for name, h in sorted(skill_hits.items())
    }
    return {
        "episodes": episodes,
        "perturb_start": perturb_start,
        "seeds_from": EVAL_SEED_BASE,
        "rows": rows,
        "skills": skills,
    }
