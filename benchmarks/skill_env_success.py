"""Closed-loop success of SkillEnv: canonical playback, unseen compositions, flat BC reference.

    python benchmarks/skill_env_success.py [--library PATH] [--episodes 50] [--perturb-start 8]

Every episode starts from a perturbed start (random actions drawn from the reset seed) on
seeds from 1,000,000 up, disjoint from the demonstration seeds. For each of the library's
tasks, canonical playback in SkillEnv and, in the same run on the same starts, the flat BC
reference of the library (pi(a | s, task) for the same number of low-level steps). For each
unseen order, the composition of named skills. Reports all-four success, p1..p4 (share of
episodes completing at least 1..4 subtasks) and each skill's own success rate (the share of
its executions in which the subtask it is named after was completed).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

import loki_gym  # noqa: F401
from loki_gym.data.generate import EVAL_SEED_BASE
from loki_gym.envs.programs import canonical_program, compose_program, play
from loki_gym.envs.skill_env import PERTURB_SCALE
from loki_gym.experts.task import ENV_ID, completed, parse_task

UNSEEN = (
    "kettle,microwave,light switch,hinge cabinet",
    "microwave,light switch,kettle,hinge cabinet",
    "microwave,bottom burner,light switch,hinge cabinet",
)


def p_levels(counts: list[int], n_subtasks: int) -> str:
    counts = np.asarray(counts)
    return " ".join(f"p{k} {np.mean(counts >= k):4.0%}" for k in range(1, n_subtasks + 1))


def flat_bc_episode(library, task: str, subtasks, seed: int, perturb: int, steps: int) -> int:
    """Subtasks completed by the library's flat BC from the same perturbed start as SkillEnv's."""
    env = gym.make(ENV_ID, tasks_to_complete=list(subtasks), max_episode_steps=steps)
    obs, _ = env.reset(seed=seed)
    rng = np.random.Generator(np.random.PCG64(seed))  # SkillEnv's np_random for this seed
    for _ in range(perturb):
        action = np.concatenate([rng.uniform(-PERTURB_SCALE, PERTURB_SCALE, 7), rng.uniform(-1, 1, 2)])
        obs, *_ = env.step(action)
    condition = np.eye(len(library.tasks), dtype=np.float32)[[library.tasks.index(task)]]
    done: set[str] = set()
    for _ in range(steps - perturb):
        s = library.state(obs["observation"])
        a = library.flat_bc.act(s, condition)[0] * library.scaler.act_std_ + library.scaler.act_mean_
        obs, _, terminated, truncated, _ = env.step(np.clip(a, -1, 1))
        done |= {n for n in subtasks if completed(env.unwrapped.data.qpos, n)}
        if terminated or truncated:
            break
    env.close()
    return len(done)


def run(env, program, seeds, skill_stats) -> list[int]:
    counts = []
    for seed in seeds:
        result = play(env, program, seed=seed)
        counts.append(len(result.completed))
        for s in result.skills:
            skill_stats[s["name"]].append(s["name"] in s["completed"])
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=None, help="skill-library folder (default: the shipped one)")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--perturb-start", type=int, default=8)
    parser.add_argument("--max-episode-steps", type=int, default=600)
    parser.add_argument("--no-flat-bc", action="store_true", help="skip the flat BC reference")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    kwargs = dict(perturb_start=args.perturb_start, max_episode_steps=args.max_episode_steps)
    if args.library:
        kwargs["library"] = args.library
    seeds = [EVAL_SEED_BASE + i for i in range(args.episodes)]
    skill_stats: dict[str, list[bool]] = defaultdict(list)
    start = time.perf_counter()
    probe = gym.make("LokiKitchenSkills-v0", **kwargs)
    library = probe.unwrapped.library
    print(f"library {probe.unwrapped.library_path}: skills {probe.unwrapped.skill_names}")
    print(f"{args.episodes} episodes per row, perturbed starts ({args.perturb_start} random actions)\n")
    for task in library.tasks:
        env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=task, **kwargs)
        program = canonical_program(env.unwrapped, task)
        counts = run(env, program, seeds, skill_stats)
        n = len(env.unwrapped.tasks_to_complete)
        print(f"{task} canonical playback: all {np.mean(np.array(counts) == n):5.1%}  {p_levels(counts, n)}")
        if not args.no_flat_bc and library.flat_bc is not None:
            flat = [
                flat_bc_episode(
                    library, task, parse_task(task), s, args.perturb_start, args.max_episode_steps
                )
                for s in seeds
            ]
            print(f"{task} flat BC reference: all {np.mean(np.array(flat) == n):5.1%}  {p_levels(flat, n)}")
        env.close()
    for order in UNSEEN:
        env = gym.make("LokiKitchenSkills-v0", tasks_to_complete=order, **kwargs)
        try:
            program = compose_program(env.unwrapped, order)
        except ValueError as error:
            print(f"{order}: cannot compose ({error})")
            continue
        counts = run(env, program, seeds, skill_stats)
        n = len(env.unwrapped.tasks_to_complete)
        print(f"{order} (unseen): all {np.mean(np.array(counts) == n):5.1%}  {p_levels(counts, n)}")
        env.close()
    print("\neach skill's own success (its named subtask completed while it ran):")
    for name, hits in sorted(skill_stats.items()):
        print(f"  {name:18s} {np.mean(hits):5.1%} of {len(hits)} executions")
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
