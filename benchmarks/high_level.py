"""One high-level policy for every task, against the skills' best fixed orders, random skills
and PPO on raw actions.

    python benchmarks/high_level.py [--skill-steps 1500] [--seeds 0 1 2] [--episodes 20]
                                    [--out out/high_level] [--training FOLDER]

A DQN over SkillEnv's skills (`loki_gym.high_level.train`: semi-MDP discount, tasks of four
subtasks drawn from 25 of the 35 sets), one per training seed, is judged on the 10 held-out
sets, never trained on, `--episodes` episodes each on seeds disjoint from training. In the
same run, on the same tasks and seeds:
- the skills' ceiling: every order of each task the experts can do, tried on selection
  seeds (2 episodes each), the best one measured on the evaluation seeds;
- uniformly random skills, as many decisions (8) as the policy gets;
- PPO on bare FrankaKitchen-v1's raw actions (`loki_gym.high_level.flat`): the same
  observation, start, reward and tasks, for as many low-level steps as the first seed's
  training used.
Prints each and writes the record `high_level.json` and the learning curves
`high_level_curve.png` to `--out`, and each seed's training output to `--training`/seedN:
the policy (`loki play TASK --policy TRAINING/seed0/policy`) and its curve (curve.json,
curve.png, curve.rrd).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, write_record  # noqa: E402

from loki_gym.protocol import PROTOCOL  # noqa: E402


def best_orders(
    pool, library_path, tasks, episodes: int, perturb_start: int, select_episodes: int = 2
) -> dict:
    """Per task, the order of its subtasks (of those the experts can do) whose skills do best
    on the selection seeds, then measured on the evaluation seeds."""
    from loki_gym.composition import _feasible
    from loki_gym.high_level.train import summarise
    from loki_gym.players import Setting, fan_out

    setting = Setting(dataclasses.replace(PROTOCOL, perturb_start=perturb_start))
    orders = {task: [o for o in itertools.permutations(task) if _feasible(o)] for task in tasks}
    flat = [list(o) for task in tasks for o in orders[task]]
    selection = PROTOCOL.seeds(select_episodes, PROTOCOL.selection_seeds_from)
    runs = iter(fan_out(pool, "skills", library_path, flat, selection, setting))
    best = {}
    for task in tasks:
        scores = [np.mean([len(r["completed"]) == 4 for r in next(runs)]) for _ in orders[task]]
        best[task] = list(orders[task][int(np.argmax(scores))])
    seeds = PROTOCOL.seeds(episodes, PROTOCOL.high_level_seeds_from)
    measured = fan_out(pool, "skills", library_path, [best[t] for t in tasks], seeds, setting)
    result = summarise(tasks, [[len(r["completed"]) for r in m] for m in measured])
    for row in result["tasks"]:
        row["order"] = best[tuple(row["task"])]
    return result


def flat_ppo(
    train_tasks, held_out, low_level_steps: int, episodes: int, perturb_start: int, seed: int
) -> dict:
    """PPO on raw actions for `low_level_steps`, then its deterministic policy on `held_out`."""
    from functools import partial

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from loki_gym.envs.kitchen_task import KitchenTaskEnv
    from loki_gym.high_level.tasks import TaskSampler
    from loki_gym.high_level.train import silent_logger, summarise

    def make(tasks):
        return TaskSampler(KitchenTaskEnv(tasks[0], perturb_start=perturb_start), tasks)

    started = time.perf_counter()
    envs = SubprocVecEnv([partial(make, train_tasks) for _ in range(2)], "spawn")
    envs.seed(seed)
    model = PPO("MlpPolicy", envs, seed=seed, verbose=0)
    model.set_logger(silent_logger())
    model.learn(low_level_steps, progress_bar=True)
    envs.close()
    seconds = time.perf_counter() - started
    env = make(held_out)
    subtasks_done = []
    for task in held_out:
        done = []
        for i in range(episodes):
            obs, info = env.reset(
                seed=PROTOCOL.high_level_seeds_from + i, options={"tasks_to_complete": list(task)}
            )
            terminated = truncated = False
            while not (terminated or truncated):
                obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
            done.append(len(info["completed"]))
        subtasks_done.append(done)
    env.close()
    return summarise(held_out, subtasks_done) | {"seconds": seconds, "low_level_steps": low_level_steps}


def main() -> None:
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.high_level.tasks import split_tasks
    from loki_gym.high_level.train import TrainConfig, evaluate, train
    from loki_gym.players import worker_pool
    from loki_gym.viz.figures import learning_curves
    from loki_gym.writing import staged_file

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", help="skill-library folder (default: the shipped one)")
    parser.add_argument(
        "--skill-steps", type=int, default=TrainConfig.skill_steps, help="training budget of each seed"
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes per held-out task (default 20)")
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)"
    )
    parser.add_argument("--out", default="out/high_level", help="folder for the record and the curves' PNG")
    parser.add_argument("--training", help="folder for each seed's policy and curve (default: OUT/training)")
    args = parser.parse_args()
    training = Path(args.training or Path(args.out) / "training")
    print(f"machine: {machine()}")
    started = time.perf_counter()
    config = TrainConfig(
        library=args.library, skill_steps=args.skill_steps, final_eval_episodes=args.episodes
    )
    learned = []
    for seed in args.seeds:
        run = train(dataclasses.replace(config, seed=seed), training / f"seed{seed}")
        split = run["seconds_split"]
        print(
            f"seed {seed}: DQN over the skills, {args.skill_steps} skill steps "
            f"({run['low_level_steps']} low-level) in {run['seconds']:.0f} s (simulator "
            f"{split['simulator']:.0f} s, learner {split['learner']:.0f} s, held-out evaluations "
            f"{split['evaluation']:.0f} s); held-out all four {run['final']['all']:.1%}, "
            f"subtasks {run['final']['subtasks']:.2f}"
        )
        learned.append(run)
    held_out = [tuple(t) for t in learned[0]["held_out"]]
    library_path = args.library or str(DEFAULT_LIBRARY)
    with worker_pool() as pool:
        ceiling = best_orders(pool, library_path, held_out, args.episodes, config.perturb_start)
        random_skills = evaluate(
            pool, "random_skills", library_path, held_out, args.episodes, config.perturb_start
        )
    print(f"the skills' best fixed orders: all four {ceiling['all']:.1%}, subtasks {ceiling['subtasks']:.2f}")
    print(f"random skills: all four {random_skills['all']:.1%}, subtasks {random_skills['subtasks']:.2f}")
    train_tasks, _ = split_tasks(config.held_out, config.split_seed)
    flat = flat_ppo(
        train_tasks,
        held_out,
        learned[0]["low_level_steps"],
        args.episodes,
        config.perturb_start,
        args.seeds[0],
    )
    print(
        f"PPO on raw actions ({flat['low_level_steps']} steps, seed {args.seeds[0]}, "
        f"{flat['seconds']:.0f} s): all four {flat['all']:.1%}, subtasks {flat['subtasks']:.2f}"
    )
    ratios = [run["final"]["all"] / ceiling["all"] if ceiling["all"] else None for run in learned]
    print(
        "learned / best fixed orders, per seed: "
        + ", ".join("-" if r is None else f"{r:.2f}" for r in ratios)
    )
    results = {
        "seeds": args.seeds,
        "learned": learned,
        "best_fixed_orders": ceiling,
        "random_skills": random_skills,
        "flat_ppo": flat | {"seed": args.seeds[0]},
        "ratios_to_best_orders": ratios,
    }
    out = Path(args.out)
    path = write_record(out / "high_level.json", "high_level", results, time.perf_counter() - started)
    image = out / "high_level_curve.png"
    with staged_file(image) as staging:
        learning_curves(
            {f"seed {seed}": run["curve"] for seed, run in zip(args.seeds, learned, strict=True)}, staging
        )
    print(f"wrote {path}, {image} and {training}")


if __name__ == "__main__":
    main()
