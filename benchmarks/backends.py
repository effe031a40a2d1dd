"""Episodes per second on each back end: one local worker, all local cores, Ray on as many CPUs.

    python benchmarks/backends.py [--episodes 12] [--rounds 3] [--out out/backends]

Two workloads, the same seeds on every back end (and checked to give the same results):
expert demonstrations (`loki generate`'s recorder, MKSH) and SkillEnv playbacks of the
shipped library (two orders of two subtasks). Each back end's pool is started, warmed up
with one job per worker (each worker builds its kitchen or loads the library once, as it
does once per run), then timed; the rounds alternate the back ends so a busy host slows
them alike, and the medians are compared as ratios. Pool start-up is reported apart; Ray's
overhead per episode is its time per episode less the local pool's with as many workers.
Writes the record `backends.json`.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, write_record  # noqa: E402

ORDERS = [["microwave", "kettle"], ["light switch", "slide cabinet"]]
DEMO_TASK = ["microwave", "kettle", "light switch", "hinge cabinet"]


def main() -> None:
    from loki_gym.backends import Backend
    from loki_gym.data.generate import _record_one
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.experts.task import DemoConfig
    from loki_gym.players import fan_out

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=12, help="episodes per workload and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default="out/backends", help="folder for the record backends.json")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f"machine: {machine()}")
    backends = {
        "local, 1 worker": Backend(workers=1),
        f"local, {cores} workers": Backend(workers=cores),
        f"ray, {cores} CPUs": Backend("ray", workers=cores),
    }
    demo = DemoConfig()
    seeds = list(range(5000, 5000 + args.episodes))
    play_seeds = [1_000_000 + i for i in range(args.episodes // len(ORDERS))]

    def demonstrations(pool, seeds):
        episodes = pool.map(_record_one, [(DEMO_TASK, s, demo) for s in seeds])
        return [np.asarray(e.actions) for e in episodes]

    def playbacks(pool, seeds):
        return fan_out(pool, "skills", DEFAULT_LIBRARY, ORDERS, seeds)

    workloads = {"demonstrations": (demonstrations, seeds), "playbacks": (playbacks, play_seeds)}
    counts = {"demonstrations": len(seeds), "playbacks": len(play_seeds) * len(ORDERS)}
    times = {(b, w): [] for b in backends for w in workloads}
    starts, results = {b: [] for b in backends}, {}
    started = time.perf_counter()
    for _ in range(args.rounds):
        for name, backend in backends.items():
            t = time.perf_counter()
            with backend.pool() as pool:
                starts[name].append(time.perf_counter() - t)
                for work, (run, work_seeds) in workloads.items():
                    run(pool, work_seeds[: pool.workers])  # warm-up: each worker builds what it keeps
                    t = time.perf_counter()
                    out = run(pool, work_seeds)
                    times[name, work].append(time.perf_counter() - t)
                    results.setdefault(work, out)
                    if not _same(out, results[work]):
                        raise SystemExit(f"{name} gave other {work} than the first back end did")
    rows = {}
    local = f"local, {cores} workers"
    for work in workloads:
        print(f"\n{work} ({counts[work]} episodes a round, median of {args.rounds} rounds):")
        base = statistics.median(times["local, 1 worker", work])
        for name in backends:
            median = statistics.median(times[name, work])
            rows.setdefault(name, {})[work] = {
                "seconds": median,
                "episodes_per_second": counts[work] / median,
                "speed_over_one_worker": base / median,
            }
            print(
                f"  {name:18s} {counts[work] / median:6.2f} episodes/s, "
                f"x{base / median:4.2f} of one local worker"
            )
        ray = f"ray, {cores} CPUs"
        extra = statistics.median(times[ray, work]) - statistics.median(times[local, work])
        overhead = extra / counts[work]
        rows[ray][work]["overhead_per_episode_s"] = overhead
        print(f"  Ray's overhead over {local}: {1000 * overhead:+.0f} ms per episode")
    for name in backends:
        rows[name]["pool_start_s"] = statistics.median(starts[name])
        print(f"pool start, {name}: {statistics.median(starts[name]):.1f} s")
    seconds = time.perf_counter() - started
    record = {"episodes": counts, "rounds": args.rounds, "backends": rows}
    path = write_record(Path(args.out) / "backends.json", "backends", record, seconds)
    print(f"wrote {path} in {seconds:.0f} s")


def _same(a, b) -> bool:
    if a and isinstance(a[0], np.ndarray):
        return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    return a == b


if __name__ == "__main__":
    main()
