"""Stage 3's trainings one after the other (all torch threads), one per core, and all at
once sharing the cores (`skills.parallel.fit_all`, worker processes of one torch thread).

    python benchmarks/parallel_fits.py --fits 4 --epochs 10 --repeats 2

Each fit is a kitchen-sized LOKI-O member (the recipe's network and chunking on 88,000 steps of the
kitchen's state and action widths; random numbers: the cost depends only on the shapes).
The figures are the medians over repeats of (one after the other / all at once) and
(one per core / all at once), all timed in the same process, in turn.
"""

from __future__ import annotations

import argparse
import os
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
from skills.bc_training import BCData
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
    config = replace(KITCHEN.policy, epochs=args.epochs, members=1)  # stage 3 fits one member each
    data = kitchen_sized(args.steps, np.random.default_rng(0))
    fits = {
        f"fit {i}": partial(ConditionedPolicy(config, random_state=i).fit, BCData(*data))
        for i in range(args.fits)
    }
    print(machine())
    cores = os.cpu_count() or 1
    over_sequential, over_per_core = [], []
    for r in range(args.repeats):
        times = {}
        for name, n_jobs in (("one after the other", None), ("one per core", cores), ("all at once", -1)):
            t = time.perf_counter()
            fit_all(fits, n_jobs=n_jobs)
            times[name] = time.perf_counter() - t
        over_sequential.append(times["one after the other"] / times["all at once"])
        over_per_core.append(times["one per core"] / times["all at once"])
        print(f"round {r + 1}: " + ", ".join(f"{name} {t:.1f} s" for name, t in times.items()))
    print(
        f"{args.fits} fits of {args.epochs} epochs on {args.steps} steps, {cores} cores: all at once is "
        f"{statistics.median(over_sequential):.2f}x faster than one after the other and "
        f"{statistics.median(over_per_core):.2f}x faster than one per core (medians of {args.repeats})"
    )


if __name__ == "__main__":
    main()
