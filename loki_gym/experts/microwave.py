"""Open the microwave door: grasp its vertical handle from the front and pull it round the hinge."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import (
    SIDE_GRASP,
    Plan,
    Progress,
    Scene,
    Style,
    arc_point,
    back_off,
    hold,
    open_fingers,
    reach,
    transit,
)
from loki_gym.experts.controller import Target

NAME = "microwave"
JOINT = "microwave"
GOAL = -0.75  # door angle (rad); the env counts the door open within 0.3 of it
HINGE = np.array([-1.128, 0.455, 1.792])
LEAD = 0.12  # the pull target runs this far (rad) ahead of the door, so the grip never slips


def plan(scene: Scene, style: Style) -> Plan:
    off = np.asarray(style.offset)
    handle = scene.site("microhandle_site")
    front = handle + np.array([0.0, -0.12, 0.0]) + off
    yield from transit(scene, front, SIDE_GRASP, 1.0, style, tol=0.015)
    yield from open_fingers(scene, front, style)
    yield from reach(scene, handle + np.array([0.0, 0.005, off[2]]), SIDE_GRASP, 1.0, style, tol=0.008)
    yield from hold(scene, 6 + style.pause, 0.0, SIDE_GRASP)
    grasp = scene.hand
    final = GOAL + 0.07
    start = float(scene.joint(JOINT)[0])
    progress = Progress()
    for _ in range(80):  # pull along the arc, the bar turning inside the closed fingers
        angle = float(scene.joint(JOINT)[0])
        if angle <= final or progress.stalled(-angle):
            break
        aim = max(angle - LEAD, final)
        yield Target(pos=arc_point(HINGE, grasp, aim - start), rot=SIDE_GRASP, grip=0.0, speed=style.speed)
    yield from hold(scene, 4, 1.0, SIDE_GRASP)
    yield from back_off(scene, 0.1, 1.0, style)
    # Clear the open door's free edge before whatever comes next swings the arm round.
    yield from reach(
        scene, scene.hand + np.array([0.1, -0.1, 0.0]), SIDE_GRASP, 1.0, style, tol=0.02, max_steps=15
    )
