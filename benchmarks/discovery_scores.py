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
from loki_gym.evaluate import baseline_rows, boundary_row, labelled_row, true_orders
from loki_gym.kitchen_discovery import split_episodes
from loki_gym.recipe import KITCHEN
from skills.ablations import WithoutMacro, WithoutMicro
from skills.metrics import canonical_correct


def show(name: str, row: dict, extra: str = "") -> None:
    acc = "   -  " if "accuracy" not in row else f"{row['accuracy']:6.3f}"
    print(
        f"{name:28s} {row['f1_4']:6.3f} {row['precision_10']:6.3f} {row['recall_10']:6.3f} "
        f"{row['f1_10']:6.3f} {acc}  {extra}"
    )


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
    orders = true_orders(trajectories, truth)

    def fitted(refiner=None, **stages):
        """The kitchen recipe's stages 1-2 (with `refiner` and `stages` in place of its own),
        fitted and applied to the held-out trajectories: (row, canonical right, segments)."""
        model = KITCHEN.discovery(seed, refiner=refiner).set_params(**stages).fit(obs, act, tasks)
        segs = [model.segment(t.observations, t.actions, t.task) for t in test]
        row = labelled_row([s.boundaries for s in segs], [s.skills for s in segs], test, truth)
        return row, canonical_correct(model.canonical_sequences_, orders), segs

    start = time.perf_counter()
    loki, canon, segs = fitted()
    fit_s = time.perf_counter() - start
    print(f"\ndataset {dataset_id}: {len(train)} training, {len(test)} held-out trajectories, seed {seed}")
    print(f"{'method':28s} {'F1@4':>6s} {'P@10':>6s} {'R@10':>6s} {'F1@10':>6s} {'acc':>6s}")
    show("LOKI (stages 1-2)", loki, f"canonical right: {sum(canon.values())}/{len(canon)} {canon}")
    show("  stage 1 only (EVQ-VAE)", boundary_row([s.macro.boundaries for s in segs], test, truth))
    show("  stage 2 candidates", boundary_row([s.candidates for s in segs], test, truth))
    for name, stages in (
        ("  paper's K-means refinement", {"refiner": KITCHEN.paper_refiner(seed)}),
        ("  without stage 1", {"macro": WithoutMacro()}),
        ("  without stage 2", {"micro": WithoutMicro()}),
    ):
        row, right, _ = fitted(**stages)
        show(name, row, f"canonical right: {sum(right.values())}/{len(right)}")
    for name, row in baseline_rows(train, test, truth, seed).items():
        show(name, row)
    print(f"LOKI stages 1-2 fit in {fit_s:.0f} s on {len(train)} trajectories")
    return loki["f1_10"], loki["accuracy"], sum(canon.values())


if __name__ == "__main__":
    main()
