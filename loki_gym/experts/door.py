"""What the two hinged doors' experts share: grasp a vertical handle from the front, then
pull it round the hinge with the target running ahead of the door."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, Progress, arc_point, open_fingers
from loki_gym.motion.controller import Target, rot_z
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach, transit

#: The pull target runs this far (rad) ahead of the door, so the grip never slips.
LEAD = 0.12


def grasp_handle(scene: Scene, style: Style, handle: np.ndarray) -> Plan:
    """Come in front of `handle` (with the episode's offset), open, reach it and close."""
    off = np.asarray(style.offset)
    front = handle + np.array([0.0, -0.12, 0.0]) + off
    yield from transit(scene, front, SIDE_GRASP, 1.0, style, tol=0.015)
    yield from open_fingers(scene, front, style)
    yield from reach(scene, handle + np.array([0.0, 0.005, off[2]]), SIDE_GRASP, 1.0, style, tol=0.008)
    yield from hold(scene, 6 + style.pause, 0.0, SIDE_GRASP)


def pull_round(
    scene: Scene,
    style: Style,
    door: tuple[str, np.ndarray, float],
    final: float,
    steps: int,
    turn: float = 0.0,
) -> Plan:
    """Pull the grasped handle along the arc round the hinge until the door's joint reaches
    `final`, at most `steps` steps or until the door stalls; the wrist turns `turn` of the
    door's angle with it. `door`: its joint, its hinge's position and the sign (+1 or -1)
    of the angles it opens towards."""
    joint, hinge, sign = door
    grasp = scene.hand
    start = float(scene.joint(joint)[0])
    progress = Progress()
    for _ in range(steps):
        angle = float(scene.joint(joint)[0])
        if sign * angle >= sign * final or progress.stalled(sign * angle):
            break
        aim = min(angle + LEAD, final) if sign > 0 else max(angle - LEAD, final)
        rot = SIDE_GRASP if turn == 0.0 else rot_z(turn * (aim - start)) @ SIDE_GRASP
        yield Target(pos=arc_point(hinge, grasp, aim - start), rot=rot, grip=0.0, speed=style.speed)
