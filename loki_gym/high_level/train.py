"""One high-level policy for every task: DQN over the skills, semi-MDP discounted.

    python -m loki_gym.high_level.train [--skill-steps 1500] [--out out/high_level]

Training episodes draw their task (four subtasks) from the training tasks (`split_tasks`: a
seeded draw of ten of the 35 is held out, never trained on); the observation's mask says
what is left, the reward is the kitchen's sparse one, and each skill step is discounted by
gamma^k for its k low-level steps (`SemiMDPReplayBuffer`). Every `eval_every` skill steps
the greedy policy plays the held-out tasks on evaluation seeds (disjoint from training);
writes the policy (`policy/`, loadable without unpickling), the learning curve
(`curve.json`, `curve.png`) and its scalars in a rerun recording (`curve.rrd`).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass, fields
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

from loki_gym.checks import as_option, check_amounts, check_counts
from loki_gym.data.generate import EVAL_SEED_BASE
from loki_gym.envs.skill_env import DEFAULT_LIBRARY
from loki_gym.high_level.policy import MAX_LAYERS, MAX_UNITS, valid_net_arch
from loki_gym.high_level.tasks import TaskSampler, split_tasks, task_sets
from loki_gym.kitchen import EPISODE_STEPS
from loki_gym.players import MAX_SKILLS, fan_out, worker_pool
from loki_gym.stopping import clean_stop
from skills.saving import SavedFileError, claim, write_folder

#: Evaluation seeds of the held-out tasks: past those the closed-loop benchmarks use.
EVAL_SEEDS = EVAL_SEED_BASE + 700_000
#: What the output folder holds; `curve.json` (the results) marks it as one.
MARKER = "curve.json"
OUTPUTS = {"policy", MARKER, "curve.png", "curve.rrd"}


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of one training run."""

    library: str | None = None
    """Skill-library folder (default: the shipped one)."""
    skill_steps: int = 1_500
    """Training budget in skill steps (decisions), all envs together."""
    n_envs: int = 2
    seed: int = 0
    held_out: int = 10
    """Tasks held out from training (drawn with `split_seed`)."""
    split_seed: int = 0
    perturb_start: int = 8
    gamma: float = 0.995
    """Discount of one low-level step; a skill step of k steps is discounted by gamma^k."""
    learning_rate: float = 5e-4
    buffer_size: int = 50_000
    learning_starts: int = 200
    gradient_steps: int = 2
    """Gradient steps after every step of the envs (the kitchen, not the learner, is the cost)."""
    batch_size: int = 64
    target_update_interval: int = 250
    exploration_fraction: float = 0.3
    exploration_final_eps: float = 0.05
    net_arch: tuple[int, ...] = (256, 256)
    eval_every: int = 250
    eval_episodes: int = 2
    """Episodes per held-out task at each evaluation (20 at the end)."""
    final_eval_episodes: int = 20

    def __post_init__(self) -> None:
        zero_or_more, bounded = ("seed", "split_seed"), ("held_out", "perturb_start")
        check_counts(
            **{
                f"TrainConfig.{f.name}": (getattr(self, f.name), 0 if f.name in zero_or_more else 1)
                for f in fields(self)
                if f.type == "int" and f.name not in bounded
            }
        )
        n_tasks = len(task_sets())
        check_counts("tasks", **{"TrainConfig.held_out": (self.held_out, 1, n_tasks - 1)})
        check_counts(
            "random actions", **{"TrainConfig.perturb_start": (self.perturb_start, 0, EPISODE_STEPS - 1)}
        )
        positive = ("gamma", "learning_rate", "exploration_fraction")
        check_amounts(above=True, **{f"TrainConfig.{n}": (getattr(self, n), 0.0, 1.0) for n in positive})
        check_amounts(**{"TrainConfig.exploration_final_eps": (self.exploration_final_eps, 0.0, 1.0)})
        if not self.net_arch or not valid_net_arch(self.net_arch):
            raise ValueError(
                f"TrainConfig.net_arch must be 1 to {MAX_LAYERS} layer sizes, integers in [1, {MAX_UNITS}], "
                f"got {self.net_arch!r}"
            )


def make_env(config: TrainConfig, tasks, rank: int = 0) -> gym.Env:
    """A SkillEnv whose every episode plays one of `tasks`, at most `MAX_SKILLS` decisions."""
    import loki_gym  # noqa: F401 - registers the env in a fresh worker

    env = gym.make(
        "LokiKitchenSkills-v0",
        library=config.library,
        tasks_to_complete=list(tasks[0]),
        perturb_start=config.perturb_start,
        max_episode_steps=MAX_SKILLS,
    )
    return TaskSampler(env, tasks)


def evaluate(pool, player: str, library_path, tasks, episodes: int, perturb: int, policy=None) -> dict:
    """All-four success and subtasks done per episode of `player` ("high_level" with the
    `policy` folder, or "random_skills") on every task, on seeds from EVAL_SEEDS."""
    seeds = [EVAL_SEEDS + i for i in range(episodes)]
    runs = fan_out(pool, player, library_path, [list(t) for t in tasks], seeds, perturb, references=policy)
    return summarise(tasks, [[len(r["completed"]) for r in played] for played in runs])


def silent_logger():
    """An SB3 logger that writes nothing: the one SB3 sets up by default makes a folder in
    /tmp for every `learn`, even with verbose 0."""
    from stable_baselines3.common.logger import Logger

    return Logger(folder=None, output_formats=[])


def summarise(tasks, subtasks_done) -> dict:
    """All-four success per task and overall, and subtasks done per episode, from the count
    of subtasks each episode of each task completed."""
    per_task = [
        {"task": list(task), "subtasks_done": list(done), "all": float(np.mean(np.array(done) == len(task)))}
        for task, done in zip(tasks, subtasks_done, strict=True)
    ]
    return {
        "all": float(np.mean([t["all"] for t in per_task])),
        "subtasks": float(np.mean([d for t in per_task for d in t["subtasks_done"]])),
        "tasks": per_task,
    }


def train(config: TrainConfig, out: str | Path, progress: bool = True) -> dict:
    """Train, evaluate and write `out` (policy/, curve.json, curve.png, curve.rrd) whole; `out`
    is checked and locked before the training starts."""
    with claim(Path(out), MARKER, "high-level training output", SavedFileError, OUTPUTS) as out:
        return _train(config, out, progress)


def _train(config: TrainConfig, out: Path, progress: bool) -> dict:
    from stable_baselines3 import DQN
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from loki_gym.high_level.policy import HighLevelPolicy
    from loki_gym.high_level.semi_mdp import SemiMDPReplayBuffer
    from skills.library import SkillLibrary

    library = SkillLibrary.load(config.library or DEFAULT_LIBRARY)
    train_tasks, held_out = split_tasks(config.held_out, config.split_seed)
    envs = SubprocVecEnv([partial(make_env, config, train_tasks, i) for i in range(config.n_envs)], "spawn")
    envs.seed(config.seed)
    model = DQN(
        "MlpPolicy",
        envs,
        learning_rate=config.learning_rate,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        train_freq=1,
        gradient_steps=config.gradient_steps,
        batch_size=config.batch_size,
        target_update_interval=config.target_update_interval,
        exploration_fraction=config.exploration_fraction,
        exploration_final_eps=config.exploration_final_eps,
        replay_buffer_class=SemiMDPReplayBuffer,
        replay_buffer_kwargs={"gamma": config.gamma},
        policy_kwargs={"net_arch": list(config.net_arch)},
        seed=config.seed,
        verbose=0,
    )
    model.set_logger(silent_logger())
    curve: list[dict] = []
    started = time.perf_counter()
    scratch = Path(tempfile.mkdtemp(prefix="loki-policy-"))  # the policy the evaluations read

    def score(episodes: int) -> dict:
        HighLevelPolicy.from_dqn(model, library, train_tasks).save(scratch / "policy")
        return evaluate(
            pool, "high_level", library.path, held_out, episodes, config.perturb_start, scratch / "policy"
        )

    low_level_steps = [0]
    # Wall time in the envs' rollouts (the kitchen and the skills' policies) and in the held-out
    # evaluations (not counted in the rollouts they interrupt); the rest is the learner's.
    seconds_in = {"rollouts": 0.0, "evaluation": 0.0}

    class Evaluate(BaseCallback):
        def _on_rollout_start(self) -> None:
            self.rollout_started = time.perf_counter()

        def _on_rollout_end(self) -> None:
            seconds_in["rollouts"] += time.perf_counter() - self.rollout_started

        def _on_step(self) -> bool:
            low_level_steps[0] += sum(int(i.get("low_level_steps", 0)) for i in self.locals["infos"])
            if self.num_timesteps // config.eval_every > len(curve) - 1:
                point = {
                    "skill_steps": self.num_timesteps,
                    "low_level_steps": low_level_steps[0],
                    "seconds": time.perf_counter() - started,
                }
                evaluation_started = time.perf_counter()
                curve.append(point | score(config.eval_episodes))
                took = time.perf_counter() - evaluation_started
                seconds_in["evaluation"] += took
                self.rollout_started += took  # not the rollout's
            return True

    try:
        with worker_pool() as pool:
            curve.append(
                {"skill_steps": 0, "low_level_steps": 0, "seconds": 0.0} | score(config.eval_episodes)
            )
            seconds_in["evaluation"] += time.perf_counter() - started
            model.learn(config.skill_steps, callback=Evaluate(), progress_bar=progress)
            envs.close()
            seconds = time.perf_counter() - started
            final = score(config.final_eval_episodes)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    policy = HighLevelPolicy.from_dqn(model, library, train_tasks, config=asdict(config))
    result = {
        "config": asdict(config),
        "held_out": held_out,
        "curve": curve,
        "final": final,
        "seconds": seconds,
        # the simulator: the kitchen stepped by the skills' policies (and the learner's choices)
        "seconds_split": {
            "simulator": seconds_in["rollouts"],
            "learner": seconds - seconds_in["rollouts"] - seconds_in["evaluation"],
            "evaluation": seconds_in["evaluation"],
        },
        "low_level_steps": low_level_steps[0],
    }

    from loki_gym.viz.figures import learning_curves

    def build(staging: Path) -> None:
        policy.save(staging / "policy")
        (staging / MARKER).write_text(json.dumps(result, indent=1))
        learning_curves({f"seed {config.seed}": curve}, staging / "curve.png")
        log_curve(curve, staging / "curve.rrd")

    write_folder(out, build, MARKER, "high-level training output", SavedFileError, OUTPUTS)
    return result


def log_curve(curve: list[dict], path: Path) -> None:
    """The same scalars in a rerun recording, on a `skill_steps` timeline."""
    import rerun as rr

    rec = rr.RecordingStream("loki-high-level")
    rec.save(str(path))
    for c in curve:
        rec.set_time("skill_steps", sequence=int(c["skill_steps"]))
        rec.log("held_out/all_four", rr.Scalars(c["all"]))
        rec.log("held_out/subtasks", rr.Scalars(c["subtasks"]))
    rec.flush()
    rec.disconnect()


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m loki_gym.high_level.train",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    for f in fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in ("int", "float", "str | None"):
            kind = {"int": int, "float": float, "str | None": str}[f.type]
            parser.add_argument(flag, type=kind, default=f.default)
    parser.add_argument("--out", default="out/high_level")
    args = vars(parser.parse_args())
    out = args.pop("out")
    try:
        config = TrainConfig(**args)
    except ValueError as problem:
        parser.error(as_option(str(problem), args))
    try:
        with clean_stop(parser.prog):
            result = train(config, out)
    except (SavedFileError, OSError) as problem:
        raise SystemExit(f"{parser.prog}: error: {problem}") from None
    print(
        f"held-out tasks: all four {result['final']['all']:.0%}, subtasks {result['final']['subtasks']:.2f} "
        f"after {config.skill_steps} skill steps in {result['seconds']:.0f} s; wrote {out}"
    )


if __name__ == "__main__":
    main()
