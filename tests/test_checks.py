"""Settings are checked where they are set, with the setting and what is valid named."""

from __future__ import annotations

import numpy as np
import pytest

from loki_gym.backends import Backend
from loki_gym.checks import check_counts
from loki_gym.data.generate import GenerateConfig
from loki_gym.envs.skill_env import SkillEnv
from loki_gym.experts.task import DemoConfig
from loki_gym.kitchen import parse_task
from loki_gym.kitchen_discovery import DiscoverConfig
from loki_gym.run import RunConfig


def test_counts_are_checked_where_they_are_set():
    with pytest.raises(ValueError, match="episodes must be an integer >= 1, got 0"):
        GenerateConfig(episodes=0)
    with pytest.raises(ValueError, match="orders must be an integer >= 1, got True"):
        RunConfig(orders=True)
    with pytest.raises(ValueError, match=r"perturb_start must be an integer in \[0, 799\], got 1.5"):
        RunConfig(perturb_start=1.5)
    with pytest.raises(ValueError, match="n must be an integer number of steps >= 2, got 1"):
        check_counts("steps", n=(1, 2))
    check_counts(n=(np.int64(3), 1))  # numpy integers are integers


def test_random_start_actions_leave_the_episode_steps_for_the_skills():
    with pytest.raises(ValueError, match=r"perturb_start .* random actions in \[0, 799\], got 2000"):
        DemoConfig(perturb_start=2000)
    with pytest.raises(ValueError, match=r"perturb_start .* in \[0, 799\], got '8'"):
        DemoConfig(perturb_start="8")
    with pytest.raises(ValueError, match=r"perturb_start .* low-level steps in \[0, 99\], got 100"):
        SkillEnv(max_kitchen_steps=100, perturb_start=100)
    with pytest.raises(
        ValueError, match=r"perturb_start .* in \[0, 799\], got 1000000000000000000000000000000"
    ):
        RunConfig(perturb_start=10**30)


def test_noise_must_be_a_finite_amount():
    for bad in (float("nan"), float("inf"), -0.1, "0.1", True):
        with pytest.raises(ValueError, match="action_noise must be a finite number >= 0.0"):
            DemoConfig(action_noise=bad)
        with pytest.raises(ValueError, match="perturb_actions must be a finite number >= 0.0"):
            DemoConfig(perturb_actions=bad)


def test_demonstration_seeds_stay_below_the_evaluation_seeds():
    GenerateConfig(seed=5000)
    for bad in (-1, 1.0, 2**64, 1_000_000 - 1):
        with pytest.raises(
            ValueError, match=r"seed must be an integer in \[0, 997800\].*below the evaluation seeds"
        ):
            GenerateConfig(seed=bad)
    with pytest.raises(ValueError, match="seed must be an integer >= 0, got -1"):
        RunConfig(seed=-1)
    with pytest.raises(ValueError, match="seed must be an integer >= 0, got 0.5"):
        DiscoverConfig(seed=0.5)


def test_worker_counts_are_whole():
    with pytest.raises(
        ValueError, match="workers must be an integer number of worker processes >= 1, got 1.5"
    ):
        Backend(workers=1.5)


def test_a_task_that_is_not_names_is_refused_with_the_valid_forms():
    for bad in (None, 5, ["kettle", 3]):
        with pytest.raises(ValueError, match=r"a task is a code \(MKSH, MBTH, MSSH\).*got"):
            parse_task(bad)
    assert parse_task(("kettle", "microwave")) == ("kettle", "microwave")
