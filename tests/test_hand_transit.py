"""HandTransit: the straight-line hand move that starts every approach."""

from __future__ import annotations

import numpy as np

from loki_gym.envs.hand_transit import HandTransit, StraightHandMove
from loki_gym.envs.skill_env import SkillEnv
from loki_gym.kitchen import make_kitchen
from loki_gym.motion.scene import KITCHEN_START_POSTURE, Scene
from skills.execution import Approach, SkillRun

#: A posture across the kitchen from the start one, fingers open.
FAR_GOAL = np.r_[KITCHEN_START_POSTURE + [0.7, 0.25, -0.4, 0.35, 0.0, 0.25, -0.6], 0.04, 0.04]


def test_it_backs_off_along_the_hand_then_carries_it_to_the_goal():
    env = make_kitchen()
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    scene = Scene(u.model, u.data)
    start, axis = scene.hand.copy(), scene.ctrl.ee_rot[:, 2].copy()
    transit = HandTransit(scene, FAR_GOAL)
    for _ in range(5):
        obs, *_ = env.step(transit.action(obs["observation"]))
    assert np.dot(scene.hand - start, axis) < -0.03  # backing out the way the fingers point
    for _ in range(150):
        action = transit.action(obs["observation"])
        if action is None:
            break
        obs, *_ = env.step(action)
    assert action is None and transit.done, "no hand-over to the joint-space approach in 150 steps"
    assert np.abs(obs["observation"][:9] - FAR_GOAL).max() <= transit.done_within
    assert transit.action(obs["observation"]) is None  # it stays handed over
    env.close()


def test_it_goes_down_first_to_a_goal_well_below_the_hand():
    env = make_kitchen()
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    scene = Scene(u.model, u.data)
    start, rot = scene.hand.copy(), scene.ctrl.ee_rot.copy()
    below = np.r_[scene.posture(start + [0.2, -0.1, -0.2], rot), 0.04, 0.04]
    transit = HandTransit(scene, below, back_off=0.0)
    path = [scene.hand.copy()]
    for _ in range(150):
        action = transit.action(obs["observation"])
        if action is None:
            break
        obs, *_ = env.step(action)
        path.append(scene.hand.copy())
    path = np.array(path)
    assert action is None, "no hand-over to the joint-space approach in 150 steps"
    dropped = np.flatnonzero(path[:, 2] < start[2] - 0.15)[0]  # the first step 15 cm lower
    assert np.linalg.norm(path[dropped, :2] - start[:2]) < 0.06  # straight down, not diagonal
    env.close()


def test_skill_env_moves_the_hand_before_every_approach(tiny_library):
    """The run's movers: the straight hand move, then the joint-space approach; none without one."""
    skill = int(tiny_library.initiation.skills[1])
    env = SkillEnv(tiny_library, tasks_to_complete="MKSH")
    obs, _ = env.reset(seed=0)
    (mover,) = env.unwrapped._movers()
    assert isinstance(mover, StraightHandMove)
    run = SkillRun(tiny_library, skill, obs[:59], Approach(), movers=[mover])
    assert isinstance(mover.begin(run, obs[:59]), HandTransit) and run.movers[-1] == Approach()
    run.action(obs[:59])
    assert isinstance(run._moves[0], HandTransit)  # the hand move acts first
    env.close()
    assert SkillEnv(tiny_library, tasks_to_complete="MKSH", approach=None)._movers() == ()
