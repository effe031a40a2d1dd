"""Open the microwave door: grasp its vertical handle from the front and pull it round the hinge."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, back_off
from loki_gym.experts.door import grasp_handle, pull_round
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach

NAME = "microwave"
JOINT = "microwave"
GOAL = -0.75  # door angle (rad); the env counts the door open within 0.3 of it
HINGE = np.array([-1.128, 0.455, 1.792])


def plan(scene: Scene, style: Style) -> Plan:
    yield from grasp_handle(scene, style, scene.site("microhandle_site"))
    # the bar turns inside the closed fingers
    yield from pull_round(scene, style, (JOINT, HINGE, -1.0), GOAL + 0.07, 80)
    yield from hold(scene, 4, 1.0, SIDE_GRASP)
    yield from back_off(scene, 0.1, 1.0, style)
    # Clear the open door's free edge before whatever comes next swings the arm round.
    yield from reach(
        scene, scene.hand + np.array([0.1, -0.1, 0.0]), SIDE_GRASP, 1.0, style, tol=0.02, max_steps=15
    )
