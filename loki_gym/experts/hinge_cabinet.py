"""Open the hinge cabinet: grasp the right door's handle and swing it open round its hinge."""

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
from loki_gym.experts.controller import Target, rot_z

NAME = "hinge cabinet"
JOINT = "right_hinge_cabinet"
GOAL = 1.45
HINGE = np.array([-0.224, 0.71, 2.6])
LEAD = 0.12
TURN = 0.6
#: Most steps of the pull: under the executed-action noise the hand lags the door, and 90
#: steps left it short of the goal in about one episode in five.
PULL_STEPS = 150


def plan(scene: Scene, style: Style) -> Plan:
    off = np.asarray(style.offset)
    # The bar spans 0.16 m either side of the site and is mounted at +-0.114; grasping it
    # between the centre and the lower mount keeps the hand well inside the arm's reach.
    handle = scene.site("hinge_site2") + np.array([0.0, 0.0, -0.055])
    front = handle + np.array([0.0, -0.12, 0.0]) + off
    yield from transit(scene, front, SIDE_GRASP, 1.0, style, tol=0.015)
    yield from open_fingers(scene, front, style)
    yield from reach(scene, handle + np.array([0.0, 0.005, off[2]]), SIDE_GRASP, 1.0, style, tol=0.008)
    yield from hold(scene, 6 + style.pause, 0.0, SIDE_GRASP)
    grasp = scene.hand
    final = GOAL - 0.1
    start = float(scene.joint(JOINT)[0])
    progress = Progress()
    for _ in range(PULL_STEPS):
        angle = float(scene.joint(JOINT)[0])
        if angle >= final or progress.stalled(angle):
            break
        aim = min(angle + LEAD, final)
        turn = rot_z(TURN * (aim - start)) @ SIDE_GRASP  # the wrist turns part way with the door
        yield Target(pos=arc_point(HINGE, grasp, aim - start), rot=turn, grip=0.0, speed=style.speed)
    yield from hold(scene, 4, 1.0, None)
    yield from back_off(scene, 0.12, 1.0, style)
    # Drop below the open door's lower edge, so the next transit cannot catch it.
    below = scene.hand + np.array([0.0, -0.08, -0.22])
    yield from reach(scene, below, scene.ctrl.ee_rot, 1.0, style, tol=0.02, max_steps=20)
