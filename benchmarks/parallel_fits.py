"""Stage 3's trainings one after the other (all torch threads) against side by side
(`skills.parallel.fit_all`, one worker process per core).

    python benchmarks/parallel_fits.py --fits 4 --epochs 10 --repeats 2

Each fit is a kitchen-sized LOKI-O (the recipe's network and chunking on 88,000 steps of the
kitchen's state and action widths; random numbers: the cost depends only on the shapes).
The figure is the median over repeats of (one after the other / side by side), both timed in
the same process, alternately.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym.recipe import KITCHEN
from skills.parallel import fit_all
from skills.policy import ConditionedPolicy


def kitchen_sized(steps: int, rng: np.random.Generator) -> tuple[list, list, list]:
    episodes = steps // 600
    states = [rng.normal(size=(600, 42)).astype(np.float32) for _ in range(episodes)]
    actions = [rng.normal(size=(600, 9)).astype(np.float32) for _ in range(episodes)]
    skills = [np.eye(7, dtype=np.float32)[rng.integers(0, 7, 600)] for _ in range(episodes)]
    return states, actions, skills


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fits", type=int, default=4)
    parser.add_argument("--epochs", type=int, default=10)
    parser.add_argument("--steps", type=int, default=88_000)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    config = replace(KITCHEN.policy, epochs=args.epochs)
    data = kitchen_sized(args.steps, np.random.default_rng(0))
    fits = {
        f"fit {i}": partial(ConditionedPolicy(config, random_state=i).fit, *data) for i in range(args.fits)
    }
    print(machine())
    ratios = []
    for r in range(args.repeats):
        t = time.perf_counter()
        fit_all(fits, n_jobs=None)
        sequential = time.perf_counter() - t
        t = time.perf_counter()
        fit_all(fits, n_jobs=-1)
        parallel = time.perf_counter() - t
        ratios.append(sequential / parallel)
        print(f"round {r + 1}: one after the other {sequential:.1f} s, side by side {parallel:.1f} s")
    print(
        f"{args.fits} fits of {args.epochs} epochs on {args.steps} steps: side by side is "
        f"{statistics.median(ratios):.2f}x faster (median of {args.repeats})"
    )


if __name__ == "__main__":
    main()
