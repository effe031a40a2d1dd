"""Turning an oven knob, shared by the bottom- and top-burner experts.

The knob is a 2.8 cm bar standing out of the oven front; the closed fingers grip it and the
wrist rolls about world +y (a negative knob angle is a positive roll).
"""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, Progress, back_off, open_fingers
from loki_gym.motion.controller import Target, rot_y
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach, transit

GOAL = -0.88  # knob angle the env's goal asks for
LEAD = 0.25  # the wrist roll runs this far (rad) ahead of the knob


def turn_knob(scene: Scene, style: Style, site: str, joint: str) -> Plan:
    off = np.asarray(style.offset)
    # Pads over the bar, fingertips short of the knob's base disc.
    knob = scene.site(site) + np.array([0.0, -0.006, 0.0])
    front = knob + np.array([off[0] * 0.5, -0.11, off[2] * 0.5])
    yield from transit(scene, front, SIDE_GRASP, 1.0, style, tol=0.012)
    yield from open_fingers(scene, front, style)
    yield from reach(scene, knob, SIDE_GRASP, 1.0, style, tol=0.008, max_steps=25)
    yield from hold(scene, 5 + style.pause, 0.0, SIDE_GRASP, knob)
    final = GOAL + 0.05
    progress = Progress()
    for _ in range(60):
        angle = float(scene.joint(joint)[0])
        if angle <= final or progress.stalled(-angle):
            break
        roll = min(-angle + LEAD, -final)
        yield Target(pos=knob, rot=rot_y(roll) @ SIDE_GRASP, grip=0.0, speed=style.speed)
    yield from hold(scene, 4, 1.0, None)
    yield from back_off(scene, 0.1, 1.0, style)
