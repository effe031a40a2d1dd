"""SkillEnv: the Gymnasium API, registration, checkers, errors, programs."""

from __future__ import annotations

import copy
import dataclasses
import functools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env

import loki_gym  # noqa: F401
from loki_gym.envs import Approach, SkillEnv
from loki_gym.envs.programs import canonical_program, compose_program, play
from loki_gym.kitchen import SUBTASKS
from skills.execution import SkillRun

TASK = ["light switch", "slide cabinet"]


@pytest.fixture
def env(tiny_library):
    e = gym.make(
        "LokiKitchenSkills-v0", library=tiny_library.path, tasks_to_complete=TASK, max_skill_steps=15
    )
    yield e
    e.close()


def test_registered_env_tells_what_it_holds(env, tiny_library):
    u = env.unwrapped
    assert isinstance(u, SkillEnv)
    assert u.library_path == tiny_library.path
    assert u.skill_names == tiny_library.skill_names and env.action_space.n == len(u.skill_names)
    assert u.canonical_sequences == tiny_library.canonical_sequences
    obs, info = env.reset(seed=0)
    assert obs.shape == (66,) and env.observation_space.contains(obs)
    assert obs[59:].tolist() == [0, 0, 1, 1, 0, 0, 0]  # light switch and slide cabinet still to do


def test_step_reports_the_skill_and_caps_it(env):
    env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(0)
    assert info["skill"] == 0 and info["skill_name"] == env.unwrapped.skill_names[0]
    ran = info["low_level_steps"] - info["approach_steps"]
    assert 1 <= ran <= 15
    assert info["ended_by"] == ("cap" if ran == 15 else "beta")  # the episode is far from its end
    assert isinstance(reward, float) and isinstance(info["completed"], list)


def test_beta_never_firing_ends_at_the_cap(tiny_library):
    library = copy.deepcopy(tiny_library)
    library.termination.config = dataclasses.replace(library.termination.config, threshold=2.0, min_steps=1)
    env = SkillEnv(library, tasks_to_complete=TASK, max_skill_steps=7)
    env.reset(seed=0)
    _, _, _, _, info = env.step(1)
    assert info["ended_by"] == "cap" and info["low_level_steps"] - info["approach_steps"] == 7
    env.close()


def test_effect_share_is_the_normalised_move_over_the_skills_mean_move(tiny_library):
    rng = np.random.default_rng(0)
    start, now = rng.normal(size=(2, 59))
    with_effects = [k for k in range(tiny_library.n_skills) if (tiny_library.effects[k] > 0).any()]
    assert with_effects, "no skill of the library moves anything of its own"
    for k in with_effects:
        own = tiny_library.effects[k] > 0
        moved = np.abs(tiny_library.state(now)[0] - tiny_library.state(start)[0])[own].sum()
        expected = moved / tiny_library.effects[k][own].sum()
        assert tiny_library.effect_share(start, now, k) == pytest.approx(expected, rel=1e-5)


def test_beta_ends_a_skill_only_after_its_objects_moved(tiny_library):
    library = copy.deepcopy(tiny_library)
    assert library.effects is not None and library.effects.shape == (
        library.n_skills,
        len(library.scaler.keep_),
    )
    always = dataclasses.replace(library.termination.config, threshold=-1.0, min_steps=1)
    for min_effect, ended_by, steps in ((1e9, "cap", 7), (0.0, "beta", 1)):
        library.termination.config = dataclasses.replace(always, min_effect=min_effect)
        env = SkillEnv(library, tasks_to_complete=TASK, max_skill_steps=7, approach=None)
        env.reset(seed=0)
        info = env.step(1)[4]
        assert (info["ended_by"], info["low_level_steps"]) == (ended_by, steps)
        env.close()


def test_perturbed_starts_differ_by_seed_and_repeat(tiny_library):
    env = SkillEnv(tiny_library, tasks_to_complete=TASK, perturb_start=5)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    c, _ = env.reset(seed=4)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[:9] - c[:9]).max() > 0.01
    env.close()


@pytest.mark.parametrize("bad", [-1, 99, 1.5, "0", [0, 1]])
def test_invalid_actions_get_clear_errors(env, bad):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="skill id|integer skill id"):
        env.step(bad)


def test_gymnasium_and_sb3_checkers_pass(tiny_library):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = SkillEnv(tiny_library, tasks_to_complete=TASK, max_skill_steps=5)
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    env.close()


def test_programs_map_names_and_play(env, tiny_library):
    u = env.unwrapped
    task = next(iter(u.canonical_sequences))
    assert canonical_program(u, task) == u.canonical_sequences[task]
    with pytest.raises(ValueError, match="no canonical sequence for 'XYZ'"):
        canonical_program(u, "XYZ")
    with pytest.raises(ValueError, match="valid"):
        compose_program(u, ["fridge"])
    named = [n for n in u.skill_names if n in SUBTASKS]  # "light switch (2)" is a second skill
    assert named, f"the library names none of its skills after a subtask: {u.skill_names}"
    assert compose_program(u, named[::-1]) == [u.skill_names.index(n) for n in named[::-1]]
    result = play(env, u.canonical_sequences[task], seed=0)
    assert len(result.skills) >= 1 and result.low_level_steps > 0


def test_a_skill_started_far_from_its_starts_approaches_them_first(tiny_library):
    env = SkillEnv(tiny_library, tasks_to_complete=TASK, perturb_start=20, approach=Approach())
    obs, _ = env.reset(seed=2)
    dims = list(tiny_library.action_positions.dims)
    before = tiny_library.initiation.distance(obs[dims], 1)
    steps = []

    def spy(action):
        steps.append(np.array(env._kitchen_obs[dims]))
        return real(action)

    real = env.kitchen.step
    env.kitchen.step = spy
    _, _, _, _, info = env.step(1)
    approached = info["approach_steps"]
    assert approached >= 1 and info["low_level_steps"] > approached
    after = tiny_library.initiation.distance(steps[approached], 1)  # where the policy took over
    assert after < 0.5 * before
    env.kitchen.step = real
    plain = SkillEnv(tiny_library, tasks_to_complete=TASK, perturb_start=20, approach=None)
    plain.reset(seed=2)
    assert plain.step(1)[4]["approach_steps"] == 0
    env.close()
    plain.close()


def test_a_skill_approaches_its_typical_start_for_at_least_one_step(tiny_library):
    sets, dims = tiny_library.initiation, list(tiny_library.action_positions.dims)
    skill = int(sets.skills[0])
    start = sets.goal(skill)
    obs = np.zeros(59)
    obs[dims] = start + 0.01  # within tolerance of that start already: still approached
    np.testing.assert_allclose(tiny_library.approach_goal(skill), start)
    run = SkillRun(tiny_library, skill, obs, Approach(settle=0))
    assert run.approaching
    obs[dims] = start + 0.02  # a step that ends within tolerance ends the approach
    assert not run.advance(obs) and not run.approaching and run.approach_steps == 1
    run = SkillRun(tiny_library, skill, obs, Approach(settle=2))
    for _ in range(2):  # ... once the arm has held still there for `settle` more steps
        run.advance(obs)
        assert run.approaching
    run.advance(obs)
    assert not run.approaching and run.approach_steps == 3 and run.settled_steps == 3
    run = SkillRun(tiny_library, skill, obs, Approach(max_steps=3))
    obs[dims[0]] += 0.05  # one joint a few hundredths off: the approach goes on
    run.advance(obs)
    assert run.approaching
    run.advance(obs), run.advance(obs)
    assert not run.approaching and run.approach_steps == 3  # held at most max_steps


def test_bad_settings_are_named(tiny_library):
    with pytest.raises(ValueError, match="approach must be an Approach or None"):
        SkillEnv(tiny_library, tasks_to_complete=TASK, approach={"speed": 0.5})
    with pytest.raises(ValueError, match="0 < speed <= 1"):
        Approach(speed=2.0)
    with pytest.raises(ValueError, match="settle >= 0"):
        Approach(settle=-1)
    with pytest.raises(ValueError, match="max_skill_steps"):
        SkillEnv(tiny_library, tasks_to_complete=TASK, max_skill_steps=0)
    for bad in (0, 1.5, "10", True):
        with pytest.raises(ValueError, match=f"max_kitchen_steps must be an integer .* got {bad!r}"):
            SkillEnv(tiny_library, tasks_to_complete=TASK, max_kitchen_steps=bad)
    with pytest.raises(ValueError, match="perturb_start must be an integer"):
        SkillEnv(tiny_library, tasks_to_complete=TASK, perturb_start=2.5)
    raw = SkillEnv(tiny_library, tasks_to_complete=TASK)  # outside gym.make: no OrderEnforcing
    with pytest.raises(ResetNeeded, match=r"step\(\) before reset\(\)"):
        raw.step(0)
    raw.close()
    env = gym.make("LokiKitchenSkills-v0", library=tiny_library.path, max_kitchen_steps=37)
    assert env.unwrapped.kitchen.spec.max_episode_steps == 37  # reaches the kitchen, not gym.make
    env.close()
    with pytest.raises(ValueError, match="unknown subtask|valid"):
        SkillEnv(tiny_library, tasks_to_complete=["fridge"])


def test_a_library_reading_past_the_kitchen_s_observation_is_refused_at_once(tiny_library):
    import dataclasses

    positions = dataclasses.replace(
        tiny_library.action_positions, dims=(99,) * len(tiny_library.action_positions.dims)
    )
    wide = dataclasses.replace(tiny_library, action_positions=positions)
    with pytest.raises(
        ValueError, match=r"observation indices up to 99; SkillEnv runs FrankaKitchen-v1 \(59-D"
    ):
        SkillEnv(wide, tasks_to_complete=TASK)


def test_default_env_loads_the_shipped_library():
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY

    env = gym.make("LokiKitchenSkills-v0")
    u = env.unwrapped
    assert u.library_path == DEFAULT_LIBRARY
    assert set(u.library.tasks) == {"MKSH", "MBTH", "MSSH"}  # made from the paper's set-up only
    assert set(u.canonical_sequences) == {"MKSH", "MBTH", "MSSH"}
    assert u.tasks_to_complete == ("microwave", "kettle", "light switch", "hinge cabinet")
    obs, _ = env.reset(seed=0)
    _, _, _, _, info = env.step(u.canonical_sequences["MKSH"][0])
    assert info["low_level_steps"] >= 1
    env.close()


def test_a_random_task_is_drawn_from_the_reset_seed(tiny_library):
    env = SkillEnv(tiny_library, tasks_to_complete="random", perturb_start=3)
    fixed = SkillEnv(tiny_library, tasks_to_complete=TASK, perturb_start=3)
    tasks = {}
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        task = tuple(info["tasks_to_complete"])
        assert len(set(task)) == 4 and set(task) <= set(SUBTASKS) and env.tasks_to_complete == task
        assert obs[59:].tolist() == [float(n in task and n not in info["completed"]) for n in SUBTASKS]
        assert np.array_equal(obs[:59], fixed.reset(seed=seed)[0][:59])  # the start any env makes
        tasks[seed] = task
    assert env.reset(seed=2)[1]["tasks_to_complete"] == list(tasks[2])
    assert len(set(tasks.values())) > 1


def test_reset_options_set_one_episode_s_task(tiny_library):
    env = SkillEnv(tiny_library, tasks_to_complete=TASK)
    obs, info = env.reset(seed=0, options={"tasks_to_complete": "kettle,microwave"})
    assert info["tasks_to_complete"] == ["kettle", "microwave"]
    assert obs[59:].tolist() == [float(n in ("kettle", "microwave")) for n in SUBTASKS]
    assert env.step(0)[4]["tasks_to_complete"] == ["kettle", "microwave"]
    assert env.reset(seed=0)[1]["tasks_to_complete"] == TASK  # the next episode: the env's own
    with pytest.raises(ValueError, match="unknown subtask 'toaster'"):
        env.reset(options={"tasks_to_complete": ["toaster"]})
    with pytest.raises(ValueError, match="only 'tasks_to_complete'"):
        env.reset(options={"task": "MKSH"})


def test_the_reward_and_the_end_follow_the_episode_s_task():
    """The kitchen's sparse reward: one per subtask of this episode's task, none for others."""
    env = gym.make("LokiKitchenSkills-v0")
    microwave = env.unwrapped.skill_id("microwave")
    env.reset(seed=1_000_000, options={"tasks_to_complete": ["microwave"]})
    _, reward, terminated, _, info = env.step(microwave)
    assert info["completed"] == ["microwave"] and reward == 1.0 and terminated
    env.reset(seed=1_000_000, options={"tasks_to_complete": ["kettle"]})
    _, reward, terminated, _, info = env.step(microwave)
    assert info["completed"] == [] and reward == 0.0 and not terminated
    env.close()


def test_a_new_mover_is_one_class_given_to_the_run(tiny_library):
    """A toy mover (hold the arm still for three steps) acts before the joint-space approach,
    its steps within the approach's one budget."""
    from loki_gym.kitchen import make_kitchen

    class HoldStill:
        actions = 0

        def begin(self, run, observation):
            mover = self

            class Hold:
                def action(self, observation):
                    if mover.actions == 3:
                        return None
                    mover.actions += 1
                    return np.zeros(9)

            return Hold()

    env = make_kitchen()
    obs = env.reset(seed=0)[0]["observation"]
    hold = HoldStill()
    run = SkillRun(tiny_library, 0, obs, Approach(max_steps=8, tolerance=1e-6), 5, movers=[hold])
    played = []
    while run.approaching:
        played.append(run.action(obs))
        obs = env.step(played[-1])[0]["observation"]
        run.advance(obs)
    env.close()
    assert hold.actions == 3 and run.approach_steps == len(played) == 8  # 3 held, 5 approaching
    assert not np.any(played[:3]) and np.abs(played[3]).max() > 0


def test_offline_rule_ends_a_skill_where_the_env_ends_it(tiny_library):
    """`skills.execution.first_stop` replayed on the observations SkillEnv saw gives the step
    at which the env ended the skill: the offline termination score runs the env's rule."""
    from skills.execution import first_stop

    library = copy.deepcopy(tiny_library)
    config = dataclasses.replace(library.termination.config, min_steps=2, min_effect=0.0, threshold=2.0)
    seen = []

    def run(skill: int) -> tuple[dict, np.ndarray]:
        env = SkillEnv(library, tasks_to_complete=TASK, max_skill_steps=30, approach=None)
        step = env.kitchen.step

        def recording_step(action):
            out = step(action)
            seen.append(np.array(out[0]["observation"]))
            return out

        env.kitchen.step = recording_step
        env.reset(seed=skill)
        seen.clear()
        start = env._kitchen_obs.copy()
        info = env.step(skill)[4]
        env.close()
        return info, np.vstack([start, *seen])

    for skill in range(library.n_skills):
        library.termination.config = config  # beta never fires: the skill runs to its cap
        info, observations = run(skill)
        assert info["ended_by"] == "cap" and first_stop(library, observations, skill, 0) is None
        # A threshold that beta crosses part-way through: the env and the replay end together.
        betas = [library.beta(o, skill) for o in observations[config.min_steps :]]
        library.termination.config = dataclasses.replace(config, threshold=float(np.median(betas)))
        info, observations = run(skill)
        assert info["ended_by"] == "beta"
        assert first_stop(library, observations, skill, 0) == info["low_level_steps"]


def test_constructing_the_env_leaves_torch_threads_alone(tiny_library):
    import torch

    before = torch.get_num_threads()
    env = SkillEnv(tiny_library, tasks_to_complete=TASK)
    env.close()
    assert torch.get_num_threads() == before


def test_both_env_checkers_pass_headless_without_mujoco_gl(tmp_path):
    """No display and no MUJOCO_GL: importing loki_gym picks the offscreen backend itself."""
    import os
    import subprocess
    import sys

    script = """
import gymnasium as gym
import loki_gym
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
env = gym.make("LokiKitchenSkills-v0", render_mode="rgb_array", max_skill_steps=5).unwrapped
check_env(env)
sb3_check_env(env, warn=True)
print("frame", env.render().shape)
env.close()
"""
    environment = {
        k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")
    }
    result = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", script],
        env=environment,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "frame (480, 480, 3)" in result.stdout and "Traceback" not in result.stderr


def test_a_chosen_mujoco_gl_is_never_overridden(monkeypatch):
    from loki_gym import _headless_backend

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert _headless_backend() is None
    monkeypatch.delenv("MUJOCO_GL")
    assert _headless_backend() in ("egl", "osmesa", None)
    monkeypatch.setenv("DISPLAY", ":0")
    assert _headless_backend() is None


def test_render_without_a_render_mode_says_how_to_get_one(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"render\(\) needs a render mode: make the env with render_mode in"):
        env.unwrapped.render()


def test_a_copy_is_refused_rather_than_drifting(env):
    env.reset(seed=0)
    with pytest.raises(TypeError, match="cannot be copied faithfully"):
        copy.deepcopy(env.unwrapped)
    with pytest.raises(TypeError, match="cannot be copied faithfully"):
        copy.deepcopy(env.unwrapped.task_env)


def test_async_vector_envs_run_with_fork_after_torch_ran_in_parallel(tiny_library):
    """Forked workers inherit torch's thread pool without its threads; they must not wait on it."""
    import multiprocessing

    import torch

    torch.randn(512, 512) @ torch.randn(512, 512)  # the parent's thread pool is up
    make = functools.partial(
        gym.make, "LokiKitchenSkills-v0", library=tiny_library.path, tasks_to_complete=TASK, max_skill_steps=5
    )
    vec = gym.vector.AsyncVectorEnv([make] * 2, context="fork")
    try:
        vec.reset_async(seed=0)
        observations, _ = vec.reset_wait(timeout=120)
        vec.step_async(np.zeros(2, dtype=np.int64))
        observations, *_ = vec.step_wait(timeout=120)
    except multiprocessing.TimeoutError:
        for worker in vec.processes:  # closing would wait for the hung call first
            worker.kill()
        pytest.fail("a forked SkillEnv worker hung")
    vec.close()
    assert observations.shape == (2, 66) and np.isfinite(observations).all()
