"""One high-level policy for every task: DQN over the skills, semi-MDP discounted.

    loki train [--skill-steps 1500] [--out out/high_level]

Training episodes draw their task (four subtasks) from the training tasks (`split_tasks`: a
seeded draw of ten of the 35 is held out, never trained on); the observation's mask says
what is left, the reward is the kitchen's sparse one, and each skill step is discounted by
gamma^k for its k low-level steps (`SemiMDPReplayBuffer`). Every `eval_every` skill steps
the greedy policy plays the held-out tasks on evaluation seeds (disjoint from training);
writes the policy (`policy/`, loadable without unpickling), the learning curve
(`curve.json`, `curve.png`) and its scalars in a rerun recording (`curve.rrd`).
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import asdict
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

from loki_gym.envs.skill_env import DEFAULT_LIBRARY
from loki_gym.high_level.config import TrainConfig
from loki_gym.high_level.tasks import TaskSampler, split_tasks
from loki_gym.players import MAX_SKILLS, Player, Setting, WorkerFiles, chooser_runs, fan_out, worker_pool
from loki_gym.protocol import PROTOCOL
from loki_gym.writing import claim, scratch_beside, write_folder
from skills.saving import SavedFileError

#: What the output folder holds; `curve.json` (the results) marks it as one.
MARKER = "curve.json"
OUTPUTS = {"policy", MARKER, "curve.png", "curve.rrd"}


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


def high_level_runs(files: WorkerFiles, order, seeds, setting: Setting) -> list[dict]:
    """The player of a saved high-level policy (the folder `files.references_path`) picking
    the skills for the task `order` (the policy chooses their order)."""
    from loki_gym.high_level.policy import HighLevelPolicy

    policy = HighLevelPolicy.load(files.references_path)  # afresh: a training rewrites it between calls
    return chooser_runs(files.library(), lambda obs, _: policy.act(obs), order, seeds, setting.perturb_start)


def evaluate(
    pool, player: str | Player, library_path, tasks, episodes: int, perturb_start: int, policy=None
) -> dict:
    """All-four success and subtasks done per episode of `player` (`high_level_runs` with the
    `policy` folder, or "random_skills") on every task, on seeds from `PROTOCOL.high_level_seeds_from`."""
    seeds = PROTOCOL.seeds(episodes, PROTOCOL.high_level_seeds_from)
    setting = Setting(dataclasses.replace(PROTOCOL, perturb_start=perturb_start))
    runs = fan_out(pool, player, library_path, [list(t) for t in tasks], seeds, setting, references=policy)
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
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from loki_gym.high_level.policy import HighLevelPolicy
    from skills.library import SkillLibrary

    library = SkillLibrary.load(config.library or DEFAULT_LIBRARY)
    train_tasks, held_out = split_tasks(config.held_out, config.split_seed)
    envs = SubprocVecEnv([partial(make_env, config, train_tasks, i) for i in range(config.n_envs)], "spawn")
    envs.seed(config.seed)
    model = _dqn(config, envs)
    curve: list[dict] = []
    started = time.perf_counter()

    def score(episodes: int) -> dict:
        HighLevelPolicy.from_dqn(model, library, train_tasks).save(scratch / "policy")
        return evaluate(
            pool, high_level_runs, library.path, held_out, episodes, config.perturb_start, scratch / "policy"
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

    with worker_pool() as pool, scratch_beside(out) as scratch:  # scratch: the policy evaluations read
        curve.append({"skill_steps": 0, "low_level_steps": 0, "seconds": 0.0} | score(config.eval_episodes))
        seconds_in["evaluation"] += time.perf_counter() - started
        model.learn(config.skill_steps, callback=Evaluate(), progress_bar=progress)
        envs.close()
        seconds = time.perf_counter() - started
        final = score(config.final_eval_episodes)
    policy = HighLevelPolicy.from_dqn(model, library, train_tasks, config=asdict(config))
    result = _result(config, held_out, curve, final, seconds, seconds_in, low_level_steps[0])
    _write(out, policy, result)
    return result


def _result(
    config: TrainConfig, held_out, curve, final, seconds, seconds_in: dict, low_level_steps: int
) -> dict:
    """What a training reports: its curve, the final held-out score and where the time went
    (the simulator: the kitchen stepped by the skills' policies and the learner's choices)."""
    return {
        "config": asdict(config),
        "held_out": held_out,
        "curve": curve,
        "final": final,
        "seconds": seconds,
        "seconds_split": {
            "simulator": seconds_in["rollouts"],
            "learner": seconds - seconds_in["rollouts"] - seconds_in["evaluation"],
            "evaluation": seconds_in["evaluation"],
        },
        "low_level_steps": low_level_steps,
    }


def _dqn(config: TrainConfig, envs):
    """SB3's DQN with the semi-MDP replay buffer (a skill step of k low-level steps is
    discounted by gamma^k), set as `config` says."""
    from stable_baselines3 import DQN

    from loki_gym.high_level.semi_mdp import SemiMDPReplayBuffer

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
    return model


def _write(out: Path, policy, result: dict) -> None:
    """The output folder, whole: the policy, the results and the learning curve."""
    from loki_gym.viz.figures import learning_curves

    def build(staging: Path) -> None:
        policy.save(staging / "policy")
        (staging / MARKER).write_text(json.dumps(result, indent=1))
        learning_curves({f"seed {result['config']['seed']}": result["curve"]}, staging / "curve.png")
        log_curve(result["curve"], staging / "curve.rrd")

    write_folder(out, build, MARKER, "high-level training output", SavedFileError, OUTPUTS)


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
