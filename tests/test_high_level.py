"""Learning over the skills: the semi-MDP discount that reaches stable-baselines3's DQN."""

from __future__ import annotations

import json
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import DQN

from loki_gym.high_level.semi_mdp import SemiMDPReplayBuffer
from loki_gym.high_level.train import silent_logger


def test_each_transition_is_discounted_by_its_duration():
    obs_space, act_space = spaces.Box(-1, 1, (3,), dtype=np.float64), spaces.Discrete(2)
    buffer = SemiMDPReplayBuffer(100, obs_space, act_space, device="cpu", n_envs=2, gamma=0.99)
    for k in (1, 7, 250):  # the reward names the duration, to find it in a sample
        infos = [{"low_level_steps": k}, {"low_level_steps": k + 1}]
        buffer.add(
            np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2), np.array([k, k + 1.0]), np.zeros(2), infos
        )
    sample = buffer.sample(64)
    durations = sample.rewards.numpy().ravel()
    np.testing.assert_allclose(sample.discounts.numpy().ravel(), 0.99**durations, rtol=1e-5)
    assert {1, 7, 250} <= set(durations.astype(int).tolist())
    with pytest.raises(ValueError, match="gamma .* must be in"):
        SemiMDPReplayBuffer(10, obs_space, act_space, gamma=1.5)


class _Durations(gym.Env):
    """One-step episodes whose step takes 3 or 300 low-level steps, by the action."""

    observation_space = spaces.Box(-1, 1, (2,), dtype=np.float32)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        return np.zeros(2, dtype=np.float32), 0.0, False, True, {"low_level_steps": 3 if action == 0 else 300}


def test_dqn_reads_the_discount_from_the_buffer(monkeypatch):
    model = DQN(
        "MlpPolicy",
        _Durations(),
        learning_starts=8,
        batch_size=8,
        train_freq=1,
        replay_buffer_class=SemiMDPReplayBuffer,
        replay_buffer_kwargs={"gamma": 0.9},
        seed=0,
    )
    model.set_logger(silent_logger())
    model.learn(16)
    seen = []
    sample = model.replay_buffer.sample
    monkeypatch.setattr(
        model.replay_buffer, "sample", lambda *a, **k: seen.append(sample(*a, **k)) or seen[-1]
    )
    model.train(gradient_steps=1, batch_size=8)
    steps = torch.where(seen[0].actions == 0, 3.0, 300.0)
    torch.testing.assert_close(seen[0].discounts, 0.9**steps)


def test_held_out_tasks_are_never_drawn_for_training(tiny_library):
    from loki_gym.envs import SkillEnv
    from loki_gym.high_level.tasks import TaskSampler, split_tasks

    train, held = split_tasks(10, seed=0)
    assert len(train) == 25 and len(held) == 10 and not set(train) & set(held)
    assert split_tasks(10, seed=0) == (train, held) and split_tasks(10, seed=1)[1] != held
    env = TaskSampler(SkillEnv(tiny_library, tasks_to_complete="MKSH"), train)
    drawn = [tuple(env.reset(seed=s)[1]["tasks_to_complete"]) for s in range(20)]
    assert set(drawn) <= set(train) and len(set(drawn)) > 3
    assert env.reset(seed=3)[1]["tasks_to_complete"] == list(drawn[3])
    with pytest.raises(ValueError, match="n_held_out must be between 1 and 34"):
        split_tasks(35, seed=0)


def test_a_saved_policy_acts_as_the_trained_one(tiny_library, tmp_path):
    from loki_gym.envs import SkillEnv
    from loki_gym.high_level.policy import HighLevelPolicy
    from skills.saving import SavedFileError

    env = SkillEnv(tiny_library, tasks_to_complete="random")
    model = DQN("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, seed=0)
    trained_on = [("kettle", "microwave", "light switch", "top burner")]
    HighLevelPolicy.from_dqn(model, tiny_library, trained_on).save(tmp_path / "policy")
    loaded = HighLevelPolicy.load(tmp_path / "policy")
    observations = [env.observation_space.sample() for _ in range(8)]
    assert [loaded.act(o) for o in observations] == [
        int(model.predict(o, deterministic=True)[0]) for o in observations
    ]
    loaded.check_library(tiny_library)
    assert loaded.settings["trained_on"] == [list(t) for t in trained_on]
    with pytest.raises(ValueError, match="observation must have 66 values"):
        loaded.act(np.zeros(3))
    (tmp_path / "policy" / "q_net.pt").write_bytes(b"not torch")
    with pytest.raises(SavedFileError, match="corrupted"):
        HighLevelPolicy.load(tmp_path / "policy")


@pytest.mark.parametrize(
    ("change", "refusal"),
    [
        ({"net_arch": [20000, 20000]}, "net_arch must be a list of at most 8 integers in"),
        ({"net_arch": [-5]}, "net_arch must be a list"),
        ({"observation_dim": 1e400}, "observation_dim must be an integer in"),
        ({"config": []}, "config must be an object"),
        ({"config": {"max_skills": -3}}, "config.max_skills must be an integer in"),
        ({"library": None}, "library must name the manifest_sha256"),
        ({"net_arch": [8]}, "does not match policy.json"),
        ({"nested": "DEEP"}, "nested too deeply"),
    ],
)
def test_a_saved_policy_is_checked_before_anything_is_made_from_it(tiny_library, tmp_path, change, refusal):
    from loki_gym.envs import SkillEnv
    from loki_gym.high_level.policy import HighLevelPolicy
    from skills.saving import SavedFileError

    model = DQN(
        "MlpPolicy", SkillEnv(tiny_library, tasks_to_complete="random"), policy_kwargs={"net_arch": [16]}
    )
    HighLevelPolicy.from_dqn(model, tiny_library, []).save(tmp_path / "policy")
    path = tmp_path / "policy" / "policy.json"
    text = json.dumps(json.loads(path.read_text()) | change)
    path.write_text(text.replace('"DEEP"', "[" * 100_000 + "]" * 100_000))
    with pytest.raises(SavedFileError, match=refusal):
        HighLevelPolicy.load(tmp_path / "policy")


def test_a_policy_that_does_not_fit_the_library_is_refused_before_playing(tiny_library, tmp_path):
    from loki_gym.envs import SkillEnv
    from loki_gym.high_level.policy import HighLevelPolicy

    model = DQN(
        "MlpPolicy", SkillEnv(tiny_library, tasks_to_complete="random"), policy_kwargs={"net_arch": [8]}
    )
    policy = HighLevelPolicy.from_dqn(model, tiny_library, [])
    policy.settings["n_actions"] = tiny_library.n_skills + 1
    with pytest.raises(ValueError, match=f"chooses among {tiny_library.n_skills + 1} skills"):
        policy.check_library(tiny_library)


def test_training_writes_a_policy_and_its_curve(tiny_library, tmp_path, monkeypatch):
    """A few skill steps of the real loop: the outputs, an output folder refused up front, and
    nothing of the run left outside its output (a killed run's scratch is cleaned by the next)."""
    from loki_gym.high_level.policy import HighLevelPolicy
    from loki_gym.high_level.train import TrainConfig, train
    from skills.saving import SavedFileError

    config = TrainConfig(
        library=str(tiny_library.path),
        skill_steps=8,
        learning_starts=4,
        batch_size=4,
        eval_every=4,
        eval_episodes=1,
        final_eval_episodes=1,
        held_out=2,
        net_arch=(16,),
    )
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep")
    with pytest.raises(SavedFileError, match="mine.txt"):
        train(config, foreign, progress=False)
    saved_in = []  # where every policy of the run is written, the evaluations' copies too
    save = HighLevelPolicy.save
    monkeypatch.setattr(HighLevelPolicy, "save", lambda self, path: saved_in.append(path) or save(self, path))
    killed_runs_scratch = tmp_path / ".hl.staging-0123abcd"
    (killed_runs_scratch / "policy").mkdir(parents=True)
    result = train(config, tmp_path / "hl", progress=False)
    # a kill leaves nothing elsewhere
    assert saved_in and all(Path(p).parent.parent == tmp_path for p in saved_in)
    assert not killed_runs_scratch.exists()
    assert [p["skill_steps"] for p in result["curve"]] == [0, 4, 8]
    assert result["low_level_steps"] == result["curve"][-1]["low_level_steps"] >= 8
    assert len(result["final"]["tasks"]) == 2 and 0.0 <= result["final"]["all"] <= 1.0
    split = result["seconds_split"]
    assert min(split.values()) >= 0 and split["simulator"] > 0 and split["evaluation"] > 0
    assert sum(split.values()) == pytest.approx(result["seconds"])
    assert {p.name for p in (tmp_path / "hl").iterdir()} == {"policy", "curve.json", "curve.png", "curve.rrd"}
    policy = HighLevelPolicy.load(tmp_path / "hl" / "policy")
    assert policy.settings["config"]["skill_steps"] == 8
    assert not {tuple(t) for t in policy.settings["trained_on"]} & {tuple(t) for t in result["held_out"]}


@pytest.mark.parametrize(
    ("setting", "value", "valid"),
    [
        ("skill_steps", 0, ">= 1, got 0"),
        ("gamma", 1.5, "(0.0, 1.0], got 1.5"),
        ("perturb_start", -1, "in [0, 799], got -1"),
        ("learning_rate", float("inf"), "(0.0, 1.0], got inf"),
        ("learning_rate", float("nan"), "(0.0, 1.0], got nan"),
        ("learning_rate", -1.0, "(0.0, 1.0], got -1.0"),
        ("held_out", 35, "tasks in [1, 34], got 35"),
        ("net_arch", (100_000,), "integers in [1, 4096]"),
        ("seed", 0.5, ">= 0, got 0.5"),
    ],
)
def test_a_bad_setting_is_refused_by_name(setting, value, valid):
    from loki_gym.high_level.train import TrainConfig

    with pytest.raises(ValueError, match=rf"TrainConfig\.{setting}.*{re.escape(valid)}"):
        TrainConfig(**{setting: value})


def test_the_flat_reference_starts_where_skill_env_starts(tiny_library):
    from gymnasium.utils.env_checker import check_env

    from loki_gym.envs import SkillEnv
    from loki_gym.envs.kitchen_task import KitchenTaskEnv

    flat = KitchenTaskEnv(perturb_start=5, max_kitchen_steps=30)
    skills = SkillEnv(tiny_library, tasks_to_complete="MKSH", perturb_start=5)
    task = ["kettle", "microwave", "top burner", "light switch"]
    obs, info = flat.reset(seed=11, options={"tasks_to_complete": task})
    assert np.array_equal(obs, skills.reset(seed=11, options={"tasks_to_complete": task})[0])
    assert info["tasks_to_complete"] == task and flat.action_space.shape == (9,)
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = flat.step(flat.action_space.sample() * 0)
        steps += 1
        assert reward == 0.0 and not terminated
        if truncated:
            break
    assert steps == 30 - 5  # the start's random actions count against the episode's steps
    check_env(KitchenTaskEnv(perturb_start=2), skip_render_check=True)
