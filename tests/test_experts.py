"""The scripted experts in the real kitchen: each subtask, chained tasks, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from loki_gym.experts.task import DemoConfig, run_episode
from loki_gym.kitchen import SUBTASKS, TASK_CODES, completed, make_kitchen, parse_task


@pytest.fixture(scope="module")
def env():
    env = make_kitchen()
    yield env
    env.close()


@pytest.mark.parametrize("subtask", SUBTASKS)
def test_each_expert_completes_its_subtask(env, subtask):
    for seed, perturb in ((11, 0), (12, 8)):
        episode = run_episode(env, [subtask], seed, DemoConfig(perturb_start=perturb))
        assert episode.success, (subtask, seed, perturb, episode.completion_steps)
        assert completed(env.unwrapped.data.qpos, subtask)


def test_an_unseen_order_is_completed_in_order(env):
    episode = run_episode(env, parse_task("kettle,microwave,top burner,light switch"), 3)
    assert episode.success
    steps = [episode.completion_steps[n] for n in episode.subtasks]
    assert steps == sorted(steps)


def test_annotations_agree_with_the_env_s_own_completions(env):
    episode = run_episode(env, TASK_CODES["MBTH"], 5, DemoConfig(perturb_start=3))
    assert episode.success
    for name, step in episode.completion_steps.items():
        # env_completions[t - 1] is the env's list after the step that produced observation t
        first = next(t for t, done in enumerate(episode.env_completions, start=1) if name in done)
        assert first == step, name
    index = np.asarray(episode.subtask_index)
    assert len(index) == len(episode) + 1
    assert (index[:3] == -1).all() and index[3] == 0
    assert list(np.unique(index)) == [-1, 0, 1, 2, 3]
    assert (np.diff(index) >= 0).all()


def test_same_seed_same_episode_and_different_seeds_differ(env):
    a = run_episode(env, ["light switch"], 21)
    b = run_episode(env, ["light switch"], 21)
    c = run_episode(env, ["light switch"], 22)
    assert np.array_equal(np.stack(a.actions), np.stack(b.actions))
    assert len(a) != len(c) or not np.allclose(np.stack(a.actions), np.stack(c.actions))


def test_perturbed_actions_execute_noise_but_record_the_clean_action(env):
    episode = run_episode(env, ["slide cabinet"], 4, DemoConfig(perturb_actions=0.1))
    recorded, executed = np.stack(episode.actions), np.stack(episode.executed)
    assert not np.allclose(recorded, executed)
    assert np.abs(recorded - executed).max() < 1.0


@pytest.mark.parametrize(
    "bad, fragment",
    [("MKSX", "unknown task"), ("kettle,oven", "unknown subtask 'oven'"), ("", "at least one subtask")],
)
def test_bad_task_names_list_what_is_valid(bad, fragment):
    with pytest.raises(ValueError, match=fragment) as info:
        parse_task(bad)
    assert "microwave" in str(info.value)  # the valid names are listed


def test_a_repeated_subtask_is_refused():
    with pytest.raises(ValueError, match="repeats a subtask"):
        parse_task("kettle,kettle")


def test_the_one_blocked_order_is_refused_with_a_reason(env):
    with pytest.raises(ValueError, match="cannot do 'hinge cabinet' before 'slide cabinet'"):
        run_episode(env, ["hinge cabinet", "light switch", "slide cabinet"], 0)


def test_every_subtask_hands_over_at_the_start_posture(env):
    """Each expert brings the arm home, the last one too: every subtask starts from one place."""
    from loki_gym.motion.scene import KITCHEN_START_POSTURE

    episode = run_episode(env, ["microwave", "slide cabinet"], 8, DemoConfig(perturb_start=4))
    assert episode.success
    index = np.array(episode.subtask_index)
    for t in (int(np.flatnonzero(index == 1)[0]), len(index) - 1):  # the hand-over and the end
        arm = episode.observations[t]["observation"][:7]
        assert np.abs(arm - KITCHEN_START_POSTURE).max() < 0.2, (t, arm)


def test_direct_handovers_go_straight_on_without_the_start_posture(env):
    """Recorded as people record, the arm goes from one object to the next: between the first
    subtask's completion and the second's it never comes near the start posture."""
    from loki_gym.motion.scene import KITCHEN_START_POSTURE

    direct = DemoConfig(perturb_start=4, handover="direct")
    episode = run_episode(env, ["microwave", "slide cabinet"], 8, direct)
    assert episode.success
    done = [episode.completion_steps[n] for n in episode.subtasks]
    arm = np.stack([o["observation"][:7] for o in episode.observations[done[0] : done[1] + 1]])
    assert np.abs(arm - KITCHEN_START_POSTURE).max(axis=1).min() > 0.5
    rest = run_episode(env, ["microwave", "slide cabinet"], 8, DemoConfig(perturb_start=4))
    assert len(episode) < len(rest)  # no trip home


def test_a_handover_style_other_than_rest_or_direct_is_refused():
    refused = r"handover: recording style 'home' is not one of \['direct', 'rest'\]"
    with pytest.raises(ValueError, match=refused):
        DemoConfig(handover="home")


def test_the_kitchen_module_reads_the_env_as_the_env_does(env):
    """qpos from an observation, completions and the perturbed-start action agree with the env."""
    from loki_gym.kitchen import OBS_DIM, qpos_from_observation, random_start_action

    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = random_start_action(rng)
        assert action.shape == (9,) and np.abs(action[:7]).max() <= 0.4 and np.abs(action[7:]).max() <= 1
        obs, *_ = env.step(action)
    assert obs["observation"].shape == (OBS_DIM,)
    qpos = env.unwrapped.data.qpos
    np.testing.assert_allclose(qpos_from_observation(obs["observation"])[0, 9:], qpos[9:], atol=0.01)
    assert [completed(qpos, n) for n in SUBTASKS] == [False] * 7
