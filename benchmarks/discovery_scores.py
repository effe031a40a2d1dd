"""Segmentation quality of LOKI stages 1-2 and the baselines on held-out trajectories.

    python benchmarks/discovery_scores.py [--dataset-id loki/kitchen-scripted-v2] [--seeds 0 1 2]

Fits on the training split of `loki discover` (two thirds of each task), scores on the held
out third against the ground truth (LOKI with the kitchen recipe; the same with the paper's
K-means merging in place of the effect refinement, without stage 1 (the sequence VAE on
every window) and without stage 2 (no sequence VAE), `skills.ablations`): boundary
precision/recall/F1 within +-4 and +-10 steps, per-step skill accuracy after Hungarian
matching, and whether each task's canonical sequence is the true one. Baselines in the same
run: Pelt on raw observations, fixed H=10 chunks + K-means, and a plain VQ-VAE (no task
enforcement) in stage 1.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym.data.load import load_trajectories, load_truth
from loki_gym.discovery import split_episodes
from loki_gym.kitchen import ROBOT_FEATURES
from loki_gym.recipe import KITCHEN
from skills.ablations import WithoutMacro, WithoutMicro
from skills.align import step_skills
from skills.baselines import FixedChunkBaseline, PeltBaseline
from skills.macro import EVQVAESegmenter
from skills.metrics import boundary_scores, canonical_correct, hungarian_accuracy


def true_labels(truth, n):
    return np.array([truth.subtasks[i] if i >= 0 else "start" for i in truth.labels(n)])


def row(name, pred_bounds, true_bounds, accuracy=None, extra=""):
    s4, s10 = boundary_scores(pred_bounds, true_bounds, 4), boundary_scores(pred_bounds, true_bounds, 10)
    acc = "   -  " if accuracy is None else f"{accuracy:6.3f}"
    print(f"{name:28s} {s4.f1:6.3f} {s10.precision:6.3f} {s10.recall:6.3f} {s10.f1:6.3f} {acc}  {extra}")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-id", default="loki/kitchen-scripted-v2")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one split and fit per seed")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    summary = [evaluate(args.dataset_id, seed) for seed in args.seeds]
    f1, acc, canon = (np.array([s[k] for s in summary]) for k in range(3))
    print(
        f"\nLOKI over seeds {args.seeds}: F1@10 median {np.median(f1):.3f} "
        f"(min {f1.min():.3f}, max {f1.max():.3f}), accuracy median {np.median(acc):.3f}, "
        f"canonical sequences right {canon.sum()} of {3 * len(canon)}"
    )


def evaluate(dataset_id: str, seed: int) -> tuple[float, float, int]:
    """One split, one fit, every method scored; returns LOKI's (F1@10, accuracy, canonical right)."""
    trajectories = load_trajectories(dataset_id)
    truth = load_truth(dataset_id)
    train, test = split_episodes(trajectories, 1 / 3, seed)
    obs, act, tasks = [t.observations for t in train], [t.actions for t in train], [t.task for t in train]
    true_b = [truth[t.episode_id].boundaries() for t in test]
    true_l = [true_labels(truth[t.episode_id], len(t)) for t in test]

    start = time.perf_counter()
    loki = KITCHEN.discovery(seed).fit(obs, act, tasks)
    fit_s = time.perf_counter() - start
    segs = [loki.segment(t.observations, t.actions, t.task) for t in test]
    acc, _ = hungarian_accuracy(
        [step_skills(s.boundaries, s.skills, len(t)) for s, t in zip(segs, test, strict=True)], true_l
    )
    orders = {t.task: truth[t.episode_id].subtasks for t in trajectories}
    canon = canonical_correct(loki.canonical_sequences_, orders)

    print(f"\ndataset {dataset_id}: {len(train)} training, {len(test)} held-out trajectories, seed {seed}")
    print(f"{'method':28s} {'F1@4':>6s} {'P@10':>6s} {'R@10':>6s} {'F1@10':>6s} {'acc':>6s}")
    row(
        "LOKI (stages 1-2)",
        [s.boundaries for s in segs],
        true_b,
        acc,
        f"canonical right: {sum(canon.values())}/{len(canon)} {canon}",
    )
    row("  stage 1 only (EVQ-VAE)", [s.macro.boundaries for s in segs], true_b)
    row("  stage 2 candidates", [s.candidates for s in segs], true_b)
    paper = KITCHEN.discovery(seed, refiner=KITCHEN.paper_refiner(seed)).fit(obs, act, tasks)
    paper_segs = [paper.segment(t.observations, t.actions, t.task) for t in test]
    paper_acc, _ = hungarian_accuracy(
        [step_skills(s.boundaries, s.skills, len(t)) for s, t in zip(paper_segs, test, strict=True)], true_l
    )
    paper_canon = canonical_correct(paper.canonical_sequences_, orders)
    row(
        "  paper's K-means refinement",
        [s.boundaries for s in paper_segs],
        true_b,
        paper_acc,
        f"canonical right: {sum(paper_canon.values())}/{len(paper_canon)}",
    )

    for name, stage in (
        ("  without stage 1", {"macro": WithoutMacro()}),
        ("  without stage 2", {"micro": WithoutMicro()}),
    ):
        ablation = KITCHEN.discovery(seed)
        for attr, standin in stage.items():
            setattr(ablation, attr, standin)
        ablation.fit(obs, act, tasks)
        ab_segs = [ablation.segment(t.observations, t.actions, t.task) for t in test]
        ab_acc, _ = hungarian_accuracy(
            [step_skills(s.boundaries, s.skills, len(t)) for s, t in zip(ab_segs, test, strict=True)], true_l
        )
        ab_canon = canonical_correct(ablation.canonical_sequences_, orders)
        row(
            name,
            [s.boundaries for s in ab_segs],
            true_b,
            ab_acc,
            f"canonical right: {sum(ab_canon.values())}/{len(ab_canon)}",
        )

    pelt = PeltBaseline().fit(obs, act, tasks)
    row("Pelt on raw observations", [pelt.segment(t.observations, t.actions) for t in test], true_b)
    chunks = FixedChunkBaseline(random_state=seed).fit(obs, act, tasks)
    chunk_out = [chunks.segment(t.observations, t.actions) for t in test]
    chunk_acc, _ = hungarian_accuracy(
        [step_skills(b, s, len(t)) for (b, s), t in zip(chunk_out, test, strict=True)], true_l
    )
    row("fixed chunks H=10 + K-means", [b for b, _ in chunk_out], true_b, chunk_acc)
    vq = EVQVAESegmenter(enforce=False, encoder_features=ROBOT_FEATURES, random_state=seed).fit(
        obs, act, tasks
    )
    row("plain VQ-VAE (stage 1)", [vq.segment(t.observations, t.actions).boundaries for t in test], true_b)
    print(f"LOKI stages 1-2 fit in {fit_s:.0f} s on {len(train)} trajectories")
    f1_10 = boundary_scores([s.boundaries for s in segs], true_b, 10).f1
    return f1_10, acc, sum(canon.values())


if __name__ == "__main__":
    main()
