"""Throughput of SkillEnv copies in worker processes against one env in this process.

    python benchmarks/vector_envs.py [--library PATH] [--rounds 3] [--skill-steps 40]
        [--copies 2] [--context fork] [--out out/vector_envs]

One round: one `LokiKitchenSkills-v0` stepped here (`SyncVectorEnv` of one) for
`--skill-steps` random skills, then `--copies` copies in Gymnasium's `AsyncVectorEnv`
(start method `--context`) for as many steps of every copy, the same random skills
(seeded), right after. Throughput is kitchen steps a second (approaches included; making
the envs is not timed). Prints the median of each and the median of the rounds' ratios
(each pair measured back to back, so a shared machine's drift cancels), and writes the
record `vector_envs.json` to `--out`.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, shown_path, write_record  # noqa: E402

import loki_gym  # noqa: E402, F401
from loki_gym.envs.skill_env import DEFAULT_LIBRARY  # noqa: E402


def throughput(vec: gym.vector.VectorEnv, skill_steps: int, seed: int) -> float:
    """Kitchen steps a second over `skill_steps` steps of every copy of `vec`."""
    rng = np.random.default_rng(seed)
    vec.reset(seed=seed)
    steps = 0
    start = time.perf_counter()
    for _ in range(skill_steps):
        skills = rng.integers(vec.single_action_space.n, size=vec.num_envs)
        *_, infos = vec.step(skills)
        steps += int(
            np.sum(np.where(infos.get("_low_level_steps", False), infos.get("low_level_steps", 0), 0))
        )
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--skill-steps", type=int, default=40, help="skill steps of every copy a round")
    parser.add_argument("--copies", type=int, default=2, help="envs in the async vector env")
    parser.add_argument("--context", default="fork", choices=["fork", "spawn", "forkserver"])
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--out", default="out/vector_envs", help="folder for the record")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    started = time.perf_counter()

    def make() -> gym.Env:
        return gym.make("LokiKitchenSkills-v0", library=args.library, perturb_start=8)

    one, many = [], []
    for r in range(args.rounds):
        seed = args.seed + 1000 * r
        sync = gym.vector.SyncVectorEnv([make])
        one.append(throughput(sync, args.skill_steps, seed))
        sync.close()
        vec = gym.vector.AsyncVectorEnv([make] * args.copies, context=args.context)
        many.append(throughput(vec, args.skill_steps, seed))
        vec.close()
        print(f"  round {r + 1}: one env {one[-1]:.0f}, {args.copies} async {many[-1]:.0f} kitchen steps/s")
    ratio = statistics.median(m / o for m, o in zip(many, one, strict=True))
    print(
        f"one env in this process:   {statistics.median(one):.0f} kitchen steps/s (median of {args.rounds})"
    )
    print(f"{args.copies} async copies ({args.context}): {statistics.median(many):.0f} kitchen steps/s")
    print(f"speed-up: {ratio:.2f}x (median of the rounds' ratios)")
    results = {
        "library": shown_path(args.library),
        "rounds": args.rounds,
        "skill_steps": args.skill_steps,
        "copies": args.copies,
        "context": args.context,
        "one_env_steps_per_s": statistics.median(one),
        "async_steps_per_s": statistics.median(many),
        "speed_up": ratio,
    }
    path = write_record(
        Path(args.out) / "vector_envs.json", "vector_envs", results, time.perf_counter() - started
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
