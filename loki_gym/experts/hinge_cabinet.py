"""Open the hinge cabinet: grasp the right door's handle and swing it open round its hinge."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import back_off
from loki_gym.experts.door import grasp_handle, pull_round
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach

NAME = "hinge cabinet"
JOINT = "right_hinge_cabinet"
GOAL = 1.45
HINGE = np.array([-0.224, 0.71, 2.6])
TURN = 0.6
#: Most steps of the pull: under the executed-action noise the hand lags the door, and 90
#: steps left it short of the goal in about one episode in five.
PULL_STEPS = 150


def plan(scene: Scene, style: Style) -> Plan:
    # The bar spans 0.16 m either side of the site and is mounted at +-0.114; grasping it
    # between the centre and the lower mount keeps the hand well inside the arm's reach.
    yield from grasp_handle(scene, style, scene.site("hinge_site2") + np.array([0.0, 0.0, -0.055]))
    # the wrist turns part way with the door
    yield from pull_round(scene, style, (JOINT, HINGE, 1.0), GOAL - 0.1, PULL_STEPS, turn=TURN)
    yield from hold(scene, 4, 1.0, None)
    yield from back_off(scene, 0.12, 1.0, style)
    # Drop below the open door's lower edge, so the next transit cannot catch it.
    below = scene.hand + np.array([0.0, -0.08, -0.22])
    yield from reach(scene, below, scene.ctrl.ee_rot, 1.0, style, tol=0.02, max_steps=20)
