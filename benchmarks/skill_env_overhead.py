"""Cost of SkillEnv over stepping bare FrankaKitchen-v1 for the same low-level steps.

    python benchmarks/skill_env_overhead.py [--library PATH] [--rounds 5] [--task MSSH]
        [--out out/skill_env_overhead]

One round: a canonical-playback SkillEnv episode (reset with its perturbed start, then the
skills: pi and beta every low-level step), its low-level actions recorded; then a bare
`FrankaKitchen-v1` reset and stepped with exactly those actions, right after. Prints the
median time of each and the median of the rounds' ratios (each measured back to back, so a
shared machine's drift between rounds cancels), and writes the record
`skill_env_overhead.json` to `--out`.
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

import loki_gym  # noqa: F401
from loki_gym.envs.programs import canonical_program, play
from loki_gym.envs.skill_env import DEFAULT_LIBRARY
from loki_gym.kitchen import make_kitchen, parse_task
from loki_gym.protocol import PROTOCOL  # noqa: E402


class RecordActions(gym.Wrapper):
    """Keeps every action sent to the wrapped env."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.actions: list[np.ndarray] = []

    def step(self, action):
        self.actions.append(np.array(action, dtype=np.float64))
        return self.env.step(action)


def skill_env_episode(library: str, task: str, seed: int) -> tuple[float, list[np.ndarray]]:
    env = gym.make(
        "LokiKitchenSkills-v0", library=library, tasks_to_complete=task, perturb_start=PROTOCOL.perturb_start
    )
    unwrapped = env.unwrapped
    task_env = unwrapped.task_env
    task_env.kitchen = RecordActions(task_env.kitchen)
    program = canonical_program(unwrapped, task)
    start = time.perf_counter()
    play(env, program, seed=seed)
    seconds = time.perf_counter() - start
    actions = task_env.kitchen.actions
    env.close()
    return seconds, actions


def bare_episode(task: str, seed: int, actions: list[np.ndarray]) -> float:
    env = make_kitchen(
        len(actions) + 1, tasks_to_complete=list(parse_task(task)), terminate_on_tasks_completed=True
    )
    start = time.perf_counter()
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    seconds = time.perf_counter() - start
    env.close()
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--task", default="MSSH")
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--out", default="out/skill_env_overhead", help="folder for the record")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    started = time.perf_counter()
    skill_env_episode(args.library, args.task, args.seed)  # warm-up: imports, first env, torch
    wrapped, bare = [], []
    for _ in range(args.rounds):
        seconds, actions = skill_env_episode(args.library, args.task, args.seed)
        wrapped.append(seconds)
        bare.append(bare_episode(args.task, args.seed, actions))
    a, b = statistics.median(bare), statistics.median(wrapped)
    ratio = statistics.median(w / x for w, x in zip(wrapped, bare, strict=True))
    n = len(actions)
    print(f"{args.task} episode of {n} low-level steps, median of {args.rounds} rounds")
    print(f"  bare FrankaKitchen-v1: {a:.2f} s ({1e3 * a / n:.2f} ms a step)")
    print(f"  SkillEnv:              {b:.2f} s ({1e3 * b / n:.2f} ms a step)")
    print(f"  overhead: {ratio - 1:+.1%} (median of the rounds' ratios)")
    results = {
        "library": shown_path(args.library),
        "task": args.task,
        "rounds": args.rounds,
        "low_level_steps": n,
        "bare_ms_per_step": 1e3 * a / n,
        "skill_env_ms_per_step": 1e3 * b / n,
        "overhead": ratio - 1,
    }
    path = write_record(
        Path(args.out) / "skill_env_overhead.json",
        "skill_env_overhead",
        results,
        time.perf_counter() - started,
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
