"""Stage 3 on held-out trajectories: termination accuracy, the paper's Table I, skill names.

    python benchmarks/stage3_scores.py [--dataset-id loki/kitchen-scripted-v0] [--seed 0]

Fits discovery and stage 3 on the training split of `loki discover` (two thirds of each
task) and scores on the held-out third:

- termination: for every segment of a held-out trajectory, beta runs from the segment's
  start with its skill; correct if it first fires within +-4 steps of the segment's end.
  Against the boundaries discovery gives the held-out trajectory, and against the true
  subtask switches (then the skill starts at the true start);
- one-step action MSE per task (mean and std over steps) for LOKI-O, LOKI-E, flat BC and the
  OPAL-style and DADS-style baselines, each with the condition its own model infers;
- skill names against the majority true subtask of each skill's training segments.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym.data.load import load_trajectories, load_truth
from loki_gym.discovery import DiscoverConfig, make_discovery, make_library, split_episodes
from skills.align import edges
from skills.hierarchy import step_skills
from skills.primitives import FixedHorizonPrimitives, SkillDynamicsPrimitives

TOLERANCE = 4


def termination_hits(library, states, boundaries, skills) -> list[bool]:
    """Per segment: beta, started at the segment's start, first fires within +-4 of its end."""
    hits = []
    n = len(states) - 1
    for (a, b), k in zip(edges(boundaries, n), skills, strict=True):
        stop = library.termination.first_stop(states, k, a)
        hits.append(stop is not None and abs(stop - b) <= TOLERANCE)
    return hits


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-id", default="loki/kitchen-scripted-v0")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    trajectories = load_trajectories(args.dataset_id)
    truth = load_truth(args.dataset_id)
    config = DiscoverConfig(dataset_id=args.dataset_id, seed=args.seed)
    train, test = split_episodes(trajectories, config.test_fraction, config.seed)
    obs, act, tasks = [t.observations for t in train], [t.actions for t in train], [t.task for t in train]

    start = time.perf_counter()
    model = make_discovery(args.seed).fit(obs, act, tasks)
    discovery_s = time.perf_counter() - start
    start = time.perf_counter()
    library = make_library(model, obs, act, tasks, config)
    stage3_s = time.perf_counter() - start
    print(f"dataset {args.dataset_id}: {len(train)} training, {len(test)} held-out, seed {args.seed}")
    print(
        f"discovery (stages 1-2) {discovery_s:.0f} s; "
        f"stage 3 (beta, LOKI-O, LOKI-E, flat BC) {stage3_s:.0f} s (target < 180 s)"
    )
    scaler = library.scaler

    # -- termination ---------------------------------------------------------------------
    found, true_hits = [], []
    segs = {t.episode_id: model.segment(t.observations, t.actions, t.task) for t in test}
    for t in test:
        states, seg = scaler.states(t.observations), segs[t.episode_id]
        found += termination_hits(library, states, seg.boundaries, seg.skills)
        true_bounds = truth[t.episode_id].boundaries()
        if len(true_bounds) + 1 == len(seg.skills):
            true_hits += termination_hits(library, states, true_bounds, seg.skills)
    print(f"\ntermination within +-{TOLERANCE} steps on held-out trajectories:")
    print(f"  of the discovered segment ends: {np.mean(found):.1%} ({sum(found)}/{len(found)})")
    if true_hits:
        print(
            f"  of the true subtask ends:       {np.mean(true_hits):.1%} ({sum(true_hits)}/{len(true_hits)})"
        )
    else:
        print("  of the true subtask ends: not measurable (no canonical sequence has the true length)")

    # -- Table I -------------------------------------------------------------------------
    torch.manual_seed(args.seed)
    n_states = [scaler.states(o) for o in obs]
    n_acts = [scaler.actions(a) for a in act]
    start = time.perf_counter()
    opal = FixedHorizonPrimitives(random_state=args.seed).fit(n_states, n_acts)
    dads = SkillDynamicsPrimitives(n_skills=library.n_skills, random_state=args.seed).fit(n_states, n_acts)
    print(f"baselines (OPAL-style, DADS-style) trained in {time.perf_counter() - start:.0f} s")
    methods = ["LOKI-O", "LOKI-E", "flat BC", "OPAL-style", "DADS-style"]
    errors: dict[str, dict[str, list]] = {m: {} for m in methods}
    for t in test:
        s = scaler.states(t.observations)[:-1]
        a_n = scaler.actions(t.actions)
        seg = segs[t.episode_id]
        ids = step_skills(seg.boundaries, seg.skills, len(t.actions))
        task_row = np.eye(len(library.tasks), dtype=np.float32)[[library.tasks.index(t.task)] * len(ids)]
        predictions = {
            "LOKI-O": library.policy.act(s, library.skill_condition(ids)),
            "LOKI-E": library.embedding_policy.act(s, library.skill_condition(ids, embedding=True)),
            "flat BC": library.flat_bc.act(s, task_row),
            "OPAL-style": opal.act(s, opal.conditions(scaler.states(t.observations), a_n)),
            "DADS-style": dads.act(s, dads.conditions(scaler.states(t.observations), a_n)),
        }
        for m, pred_n in predictions.items():
            pred = np.clip(pred_n * scaler.act_std_ + scaler.act_mean_, -1, 1)
            errors[m].setdefault(t.task, []).append(((pred - t.actions) ** 2).mean(axis=1))
    task_names = sorted({t.task for t in test})
    print("\nTable I: one-step action MSE on held-out trajectories, x 1e-3 (mean +- std over steps)")
    print(f"{'method':12s}" + "".join(f"{n:>18s}" for n in [*task_names, "average"]))
    averages = {}
    for m in methods:
        cells = []
        for task in task_names:
            e = np.concatenate(errors[m][task]) * 1e3
            cells.append(f"{e.mean():8.2f} +- {e.std():6.2f}")
        everything = np.concatenate([np.concatenate(v) for v in errors[m].values()]) * 1e3
        averages[m] = everything.mean()
        cells.append(f"{everything.mean():8.2f} +- {everything.std():6.2f}")
        print(f"{m:12s}" + "".join(f"{c:>18s}" for c in cells))
    print(f"LOKI-O / flat BC = {averages['LOKI-O'] / averages['flat BC']:.2f} (target <= 1.5; paper 3.3)")

    # -- names ---------------------------------------------------------------------------
    votes = [Counter() for _ in range(library.n_skills)]
    for t, bounds, skills in zip(train, model.boundaries_, model.skills_, strict=True):
        labels = truth[t.episode_id].labels(len(t.actions))
        for (a, b), k in zip(edges(bounds, len(t.actions)), skills, strict=True):
            for j in labels[a:b]:
                votes[k][truth[t.episode_id].subtasks[j] if j >= 0 else "start"] += 1
    agree = 0
    print("\nskill names (majority true subtask of the skill's training steps):")
    for k, name in enumerate(library.skill_names):
        majority = votes[k].most_common(1)[0][0] if votes[k] else "-"
        agree += name == majority
        print(f"  {k}: {name:18s} true majority {majority:18s} {'ok' if name == majority else 'DIFFERENT'}")
    print(f"names agree: {agree} of {library.n_skills}")
    for task, seq in library.canonical_sequences.items():
        print(f"  {task}: {' -> '.join(library.skill_names[k] for k in seq)}")


if __name__ == "__main__":
    main()
