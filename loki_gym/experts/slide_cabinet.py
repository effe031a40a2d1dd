"""Open the slide cabinet: put the closed hand left of its handle and push it along +x."""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, Progress
from loki_gym.motion.controller import Target
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach, transit

NAME = "slide cabinet"
JOINT = "slide_cabinet"
GOAL = 0.37


def plan(scene: Scene, style: Style) -> Plan:
    off = np.asarray(style.offset)
    handle = scene.site("slide_site") + np.array([0.0, 0.0, -0.1])  # lower part of the bar
    start = handle + np.array([-0.07, -0.005, off[2]])
    front = start + np.array([0.0, -0.12, 0.0])
    yield from transit(scene, front, SIDE_GRASP, 0.0, style, tol=0.015)
    yield from reach(scene, start, SIDE_GRASP, 0.0, style, tol=0.008)
    yield from hold(scene, style.pause, 0.0, SIDE_GRASP)
    final = GOAL - 0.05
    progress = Progress()
    for _ in range(60):
        opening = float(scene.joint(JOINT)[0])
        if opening >= final or progress.stalled(opening):
            break
        push = np.array([scene.hand[0] + 0.06, start[1], start[2]])
        yield Target(pos=push, rot=SIDE_GRASP, grip=0.0, speed=style.speed)
    yield from reach(
        scene, scene.hand + np.array([-0.03, -0.12, 0.0]), SIDE_GRASP, 0.0, style, tol=0.02, max_steps=20
    )
