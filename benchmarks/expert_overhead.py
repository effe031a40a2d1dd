"""Cost of the experts and the recording over bare `env.step` on the same actions.

    python benchmarks/expert_overhead.py --episodes 6 --repeats 3

For each episode: time `run_episode` (experts + controller + recording), then replay the
exact executed actions with bare `env.step` from the same reset, in the same process. The
figure is the median over repeats of (expert time / bare time - 1).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym.experts.task import run_episode
from loki_gym.kitchen import TASK_CODES, make_kitchen


def one_round(env, episodes: int, offset: int) -> tuple[float, float, int]:
    expert_s = bare_s = 0.0
    steps = 0
    for i in range(episodes):
        task = list(TASK_CODES.values())[i % 3]
        seed = 50_000 + offset + i
        t0 = time.perf_counter()
        episode = run_episode(env, task, seed)
        expert_s += time.perf_counter() - t0
        actions = np.stack(episode.executed)
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        bare_s += time.perf_counter() - t0
        steps += len(actions)
    return expert_s, bare_s, steps


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    env = make_kitchen()
    ratios = []
    for r in range(args.repeats):
        expert_s, bare_s, steps = one_round(env, args.episodes, r * args.episodes)
        ratios.append(expert_s / bare_s - 1.0)
        print(
            f"round {r}: {steps} steps, experts+recording {1e3 * expert_s / steps:.2f} ms/step, "
            f"bare env.step {1e3 * bare_s / steps:.2f} ms/step, overhead {100 * ratios[-1]:.1f}%"
        )
    env.close()
    print(f"machine: {machine()}")
    print(
        f"overhead of experts+recording over bare env.step (median of {args.repeats}): "
        f"{100 * statistics.median(ratios):.1f}%"
    )


if __name__ == "__main__":
    main()
