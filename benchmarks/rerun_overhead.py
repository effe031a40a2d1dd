"""Cost of rerun logging on a SkillEnv episode (3D poses of every moving body every step).

    python benchmarks/rerun_overhead.py [--rounds 3] [--task MKSH]

Runs the same canonical-playback episode (same seed, same start) with and without
`rerun=<file>.rrd`, alternating, and prints the median time of each and their ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

import loki_gym  # noqa: F401
from loki_gym.envs.programs import canonical_program, play
from loki_gym.protocol import PROTOCOL  # noqa: E402


def episode(task: str, rerun: str | None) -> tuple[float, int]:
    env = gym.make(
        "LokiKitchenSkills-v0", tasks_to_complete=task, perturb_start=PROTOCOL.perturb_start, rerun=rerun
    )
    program = canonical_program(env.unwrapped, task)
    start = time.perf_counter()
    result = play(env, program, seed=1_000_000)
    env.close()  # the recording is complete only once closed: count it
    return time.perf_counter() - start, result.low_level_steps


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--task", default="MKSH")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    episode(args.task, None)  # warm-up: imports, first env
    plain, logged = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            t, steps = episode(args.task, None)
            plain.append(t)
            t, steps_logged = episode(args.task, str(Path(tmp) / f"round{r}.rrd"))
            logged.append(t)
            assert steps == steps_logged, "the two episodes must be the same"
            size = (Path(tmp) / f"round{r}.rrd").stat().st_size / 1e6
    a, b = statistics.median(plain), statistics.median(logged)
    print(f"{args.task} episode of {steps} low-level steps, median of {args.rounds} rounds")
    print(f"  without rerun: {a:.2f} s   with rerun: {b:.2f} s   ({size:.1f} MB recording)")
    print(f"  overhead: {b / a - 1:+.1%}")


if __name__ == "__main__":
    main()
