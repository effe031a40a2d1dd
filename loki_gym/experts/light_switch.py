"""Turn on the light: slide the closed hand against the switch lever from +x towards -x."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, Progress
from loki_gym.motion.controller import Target
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach, transit

NAME = "light switch"
JOINT = "light_switch"
GOAL = -0.69


def plan(scene: Scene, style: Style) -> Plan:
    off = np.asarray(style.offset)
    lever = scene.site("light_site")
    start = np.array([lever[0] + 0.075, 0.605, lever[2]]) + np.array([0.0, 0.0, 0.5 * off[2]])
    front = start + np.array([0.0, -0.12, 0.0])
    yield from transit(scene, front, SIDE_GRASP, 0.0, style, tol=0.015)
    yield from reach(scene, start, SIDE_GRASP, 0.0, style, tol=0.008)
    yield from hold(scene, style.pause, 0.0, SIDE_GRASP)
    final = GOAL + 0.07
    progress = Progress()
    for _ in range(60):
        angle = float(scene.joint(JOINT)[0])
        if angle <= final or progress.stalled(-angle):
            break
        push = np.array([scene.hand[0] - 0.05, start[1], start[2]])
        yield Target(pos=push, rot=SIDE_GRASP, grip=0.0, speed=0.6 * style.speed)
    yield from reach(
        scene, scene.hand + np.array([0.0, -0.1, 0.0]), SIDE_GRASP, 0.0, style, tol=0.02, max_steps=20
    )
