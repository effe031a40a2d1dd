"""What every scripted subtask expert shares beyond the motion primitives (`loki_gym.motion`).

An expert is a generator function `plan(scene, style) -> Iterator[Target]`: it yields one
`Target` per control step, reading the live simulator state through `scene` between steps,
and returns when its motion is over. Writing experts as generators keeps each one a short,
top-to-bottom script (reach, grasp, pull, release, retreat) instead of a state machine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loki_gym.motion.controller import N_ARM, Target
from loki_gym.motion.scene import KITCHEN_START_POSTURE, Plan, Scene, Style, hold, reach, steady_aim

#: Side-grasp orientation of the `end_effector` site: approach along world +y, fingers
#: closing along world x, the hand turned 180 degrees about the approach axis from the
#: start pose so that joint 7 stays clear of its limit. Columns are the site's axes.
SIDE_GRASP = np.column_stack([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class MoveOn:
    """How a person goes on from one subtask to the next without a rest posture: a
    hesitation, and a detour through a point of their own (drawn under a seed)."""

    pause: int = 0
    """Steps the hand stays where the subtask left it."""
    via: tuple[float, float, float] | None = None
    """Offset from there of a point the hand passes on its way, metres (None: straight on)."""

    @classmethod
    def sample(cls, rng: np.random.Generator) -> MoveOn:
        pause = int(rng.integers(2, 12)) if rng.random() < 0.4 else 0
        via = None
        if rng.random() < 0.6:
            dx, dy, dz = rng.uniform(-0.12, 0.12), rng.uniform(-0.15, -0.03), rng.uniform(-0.04, 0.12)
            via = (float(dx), float(dy), float(dz))
        return cls(pause=pause, via=via)


#: Finger opening (0 closed .. 1 open) from which a grasp may start.
OPEN_ENOUGH = 0.8


def start_posture_distance(observations: np.ndarray) -> np.ndarray:
    """(T,) how far the arm is from the kitchen's start posture in each kitchen observation
    (T, 59): its largest joint distance, rad. Demonstrations that go back to the start
    posture between subtasks come within about 0.1 rad after each one."""
    return np.abs(np.asarray(observations)[:, :N_ARM] - KITCHEN_START_POSTURE).max(axis=1)


def go_home(scene: Scene, style: Style, tol: float = 0.08, max_steps: int = 60) -> Plan:
    """Bring the arm back to the kitchen's start posture, fingers open.

    Every subtask then starts from the same place whatever came before it, which is what
    lets skills learnt from a few orders be chained in any other: the hand moves in a
    straight line (clear of open doors) while the joints settle into the start posture."""
    home = np.clip(KITCHEN_START_POSTURE + np.asarray(style.posture_jitter), scene.ctrl.lo, scene.ctrl.hi)
    pos, rot = scene.hand_pose(home)
    for _ in range(max_steps):
        if np.max(np.abs(scene.ctrl.arm_q - home)) < tol and np.linalg.norm(scene.hand - pos) < 0.03:
            return
        yield Target(pos=pos, rot=steady_aim(scene, rot), grip=1.0, speed=1.5 * style.speed, posture=home)


def move_on(scene: Scene, style: Style, how: MoveOn) -> Plan:
    """Leave a finished subtask as a person would: pause a moment, perhaps swing the hand
    through a point of their own, then hand straight over to the next subtask's approach
    (from wherever the arm is, which its `transit` allows)."""
    grip = 1.0 if scene.gripper > 0.5 else 0.0
    yield from hold(scene, how.pause, grip)
    if how.via is not None:
        goal = scene.hand + np.asarray(how.via)
        yield from reach(scene, goal, scene.ctrl.ee_rot, grip, style, tol=0.03, max_steps=25)


def back_off(scene: Scene, distance: float, grip: float, style: Style, lift: float = 0.0) -> Plan:
    """Withdraw the open hand `distance` metres along its approach axis (and up by `lift`)."""
    rot = scene.ctrl.ee_rot
    goal = scene.hand - distance * rot[:, 2] + np.array([0.0, 0.0, lift])
    yield from reach(scene, goal, rot, grip, style, tol=0.02, max_steps=20)


def open_fingers(scene: Scene, pos: np.ndarray, style: Style, max_steps: int = 20) -> Plan:
    """Wait at `pos`, fingers opening, until they are open: a hand that arrives with them
    closed (a perturbed demonstration, or a learned skill before it) would push what it
    should grasp. Open fingers pass at once."""
    for _ in range(max_steps):
        if scene.gripper > OPEN_ENOUGH:
            return
        yield Target(pos=pos, rot=SIDE_GRASP, grip=1.0, speed=style.speed)


def arc_point(center: np.ndarray, point: np.ndarray, angle: float) -> np.ndarray:
    """`point` rotated by `angle` about the vertical axis through `center`."""
    c, s = np.cos(angle), np.sin(angle)
    dx, dy = point[0] - center[0], point[1] - center[1]
    return np.array([center[0] + c * dx - s * dy, center[1] + s * dx + c * dy, point[2]])


class Progress:
    """Tells when a monotone quantity (a door angle, a slide) has stopped improving."""

    def __init__(self, window: int = 6, min_gain: float = 0.004):
        self.window, self.min_gain, self.history = window, min_gain, []

    def stalled(self, value: float) -> bool:
        self.history.append(value)
        if len(self.history) <= self.window:
            return False
        return self.history[-1] - self.history[-1 - self.window] < self.min_gain
