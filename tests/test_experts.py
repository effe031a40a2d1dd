"""The scripted experts in the real kitchen: each subtask, chained tasks, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from loki_gym.experts.task import (
    DETOUR_DELAY,
    SUBTASKS,
    TASK_CODES,
    DemoConfig,
    completed,
    make_kitchen,
    parse_task,
    run_episode,
)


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


def test_the_last_subtask_ends_when_the_hand_has_done_its_work(env):
    episode = run_episode(env, ["microwave", "slide cabinet"], 8)
    assert episode.success
    hand = env.unwrapped.data.site("end_effector").xpos
    handle = env.unwrapped.data.site("slide_site").xpos
    assert np.linalg.norm(hand - handle) < 0.12  # no withdrawal after the final subtask


def test_gripper_perturbation_closes_the_executed_fingers_and_records_the_expert(env):
    drawn = 0
    for seed in (6, 7, 8, 9):
        episode = run_episode(env, ["light switch", "slide cabinet"], seed, DemoConfig(perturb_grip=5))
        executed, recorded = np.array(episode.executed), np.array(episode.actions)
        forced = (executed[:, 7:] == -1.0).all(axis=1) & (recorded[:, 7:] != -1.0).any(axis=1)
        closing = np.flatnonzero(forced)
        switch = episode.subtask_index.index(1)  # the observation the second expert first acts on
        if len(closing):  # drawn at this switch, with probability 1/2: five steps from it on
            drawn += 1
            assert closing.tolist() == list(range(switch, switch + 5))
        assert episode.success
    assert drawn >= 1


def test_detour_heads_the_executed_arm_away_and_records_the_expert(env):
    drawn = 0
    for seed in (6, 7, 8):
        episode = run_episode(env, ["light switch", "slide cabinet"], seed, DemoConfig(detour=8))
        executed, recorded = np.array(episode.executed), np.array(episode.actions)
        differs = np.flatnonzero(np.abs(executed[:, :7] - recorded[:, :7]).max(axis=1) > 1e-9)
        starts = [episode.subtask_index.index(k) + DETOUR_DELAY for k in (0, 1)]
        for start in starts:
            run = [t for t in differs if start <= t < start + 8]
            if run:  # drawn in this subtask, with probability 1/2: eight steps from its delay on
                drawn += 1
                assert run == list(range(start, start + 8))
        assert set(differs) <= {t for s in starts for t in range(s, s + 8)}
        np.testing.assert_array_equal(executed[:, 7:], recorded[:, 7:])  # the fingers are the expert's
        assert episode.success
    assert drawn >= 1


def test_a_grasp_waits_for_fingers_left_closed(env):
    closed_at_start = 0
    for seed in (9, 10, 14):  # drawn at the switch for 9 and 10 (without the wait both fail)
        episode = run_episode(env, ["microwave", "kettle"], seed, DemoConfig(perturb_grip=25))
        switch = episode.subtask_index.index(1)
        closed_at_start += bool((np.array(episode.executed)[switch : switch + 25, 7:] == -1.0).all())
        assert episode.success, seed  # the kettle expert opens them in front of the handle first
    assert closed_at_start == 2
