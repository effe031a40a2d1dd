"""Learn a high-level policy over the discovered skills with stable-baselines3 PPO.

    python examples/high_level_ppo.py [--task MKSH] [--steps 400] [--eval-episodes 20]

SkillEnv is an ordinary discrete-action Gymnasium env, so PPO takes it as it is: each
action picks a skill, which runs until beta fires. The reward is the kitchen's sparse one
(one per subtask completed). The learned policy is compared in the same run with a
uniformly random choice of skills, on the same evaluation seeds (disjoint from training).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO

import loki_gym  # noqa: F401
from loki_gym.protocol import PROTOCOL


def evaluate(env, choose, episodes: int, max_skills: int) -> np.ndarray:
    """Subtasks completed per episode when `choose(obs)` picks the skills."""
    completed = []
    for i in range(episodes):
        obs, _ = env.reset(seed=PROTOCOL.high_level_seeds_from + i)
        info = {"completed": []}
        for _ in range(max_skills):
            obs, _, terminated, truncated, info = env.step(choose(obs))
            if terminated or truncated:
                break
        completed.append(len(info["completed"]))
    return np.asarray(completed)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", default="MKSH")
    parser.add_argument("--steps", type=int, default=400, help="PPO training steps (skills executed)")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    kwargs = dict(tasks_to_complete=args.task, perturb_start=8, max_kitchen_steps=600, max_skill_steps=120)
    max_skills = 6
    env = gym.wrappers.TimeLimit(gym.make("LokiKitchenSkills-v0", **kwargs), max_episode_steps=max_skills)
    start = time.perf_counter()
    model = PPO(
        "MlpPolicy", env, n_steps=32, batch_size=32, n_epochs=10, gamma=0.95, seed=args.seed, verbose=0
    )
    model.learn(total_timesteps=args.steps)
    train_s = time.perf_counter() - start
    test_env = gym.make("LokiKitchenSkills-v0", **kwargs)
    rng = np.random.default_rng(args.seed)
    learned = evaluate(
        test_env, lambda o: int(model.predict(o, deterministic=True)[0]), args.eval_episodes, max_skills
    )
    random = evaluate(
        test_env, lambda o: int(rng.integers(test_env.action_space.n)), args.eval_episodes, max_skills
    )
    print(f"task {args.task}: PPO trained on {args.steps} skill executions in {train_s:.0f} s")
    print(
        f"  subtasks completed per episode: PPO {learned.mean():.2f} "
        f"(p1 {np.mean(learned >= 1):.0%}), "
        f"random skills {random.mean():.2f} (p1 {np.mean(random >= 1):.0%}), "
        f"{args.eval_episodes} episodes each"
    )


if __name__ == "__main__":
    main()
