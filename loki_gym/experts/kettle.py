"""Move the kettle onto the top left burner: side-grasp its left handle post, lift, carry, set down.

A top-down grasp of the handle bar drags and tilts the 0.88 kg kettle; a side grasp of the
left post (a capsule in the kettle's frame) with the same hand orientation as the other
handles holds it level. Success is judged by where it rests after release.
"""

from __future__ import annotations

import numpy as np

from loki_gym.experts.base import SIDE_GRASP, open_fingers
from loki_gym.motion.controller import Target
from loki_gym.motion.scene import Plan, Scene, Style, hold, reach, transit

NAME = "kettle"
GOAL = np.array([-0.23, 0.75, 1.62])  # resting position of the kettle body the env asks for
POST = np.array([-0.092, 0.0, 0.0])  # left handle post, kettle frame (a vertical capsule)
CARRY_STEP = 0.02  # metres per step; faster makes the kettle swing
REST_Z = 1.625
DROP = 0.03  # after letting go the hand sinks this far: the handle no longer rests on the open fingers
RELEASE_Z = 1.64  # the kettle is let go once this low: a state it always reaches, not a step count


def plan(scene: Scene, style: Style) -> Plan:
    off = np.asarray(style.offset)
    base, rot = scene.body_pose("kettleroot")
    post = base + rot @ (POST + np.array([0.0, 0.0, 0.18 + 0.02 * off[2] / 0.012]))
    above_behind = post + np.array([0.0, -0.16, 0.07])
    yield from transit(scene, above_behind, SIDE_GRASP, 1.0, style, tol=0.015)
    front = post + np.array([0.0, -0.14, 0.0])
    yield from reach(scene, front, SIDE_GRASP, 1.0, style, tol=0.012)
    yield from open_fingers(scene, front, style)
    yield from reach(scene, post, SIDE_GRASP, 1.0, style, tol=0.007, max_steps=30)
    yield from hold(scene, 6 + style.pause, 0.0, SIDE_GRASP, post)
    grasp = scene.hand
    lifted = grasp + np.array([0.0, 0.0, 0.10])
    yield from reach(scene, lifted, SIDE_GRASP, 0.0, style, tol=0.01, max_steps=20, speed=0.6)
    kettle = scene.body_pose("kettleroot")[0]
    goal = GOAL + np.array([off[0], off[1], 0.0]) * 0.5
    carry_to = lifted + (goal - kettle) * np.array([1.0, 1.0, 0.0])
    here = scene.hand
    span = carry_to - here
    n = max(1, int(np.ceil(np.linalg.norm(span) / (CARRY_STEP * style.speed))))
    for i in range(1, n + 1):
        yield Target(pos=here + span * i / n, rot=SIDE_GRASP, grip=0.0, speed=style.speed)
    yield from hold(scene, 3, 0.0, SIDE_GRASP, carry_to)
    down = carry_to + np.array([0.0, 0.0, REST_Z - scene.body_pose("kettleroot")[0][2]])
    for i in range(1, 13):
        if scene.body_pose("kettleroot")[0][2] <= RELEASE_Z:
            break
        yield Target(pos=carry_to + (down - carry_to) * i / 12, rot=SIDE_GRASP, grip=0.0, speed=style.speed)
    yield from hold(scene, 5, 1.0, SIDE_GRASP)
    yield from reach(
        scene, scene.hand + np.array([0.0, 0.0, -DROP]), SIDE_GRASP, 1.0, style, tol=0.008, max_steps=10
    )
    yield from reach(
        scene, scene.hand + np.array([0.0, -0.12, 0.0]), SIDE_GRASP, 1.0, style, tol=0.015, max_steps=20
    )
    yield from reach(
        scene, scene.hand + np.array([0.0, -0.05, 0.12]), SIDE_GRASP, 1.0, style, tol=0.02, max_steps=20
    )
