"""What every scripted subtask expert shares: a read-only view of the kitchen and motion primitives.

An expert is a generator function `plan(scene, style) -> Iterator[Target]`: it yields one
`Target` per control step, reading the live simulator state through `scene` between steps,
and returns when its motion is over. Writing experts as generators keeps each one a short,
top-to-bottom script (reach, grasp, pull, release, retreat) instead of a state machine.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from loki_gym.experts.controller import N_ARM, CartesianController, Target, rotation_error

#: Side-grasp orientation of the `end_effector` site: approach along world +y, fingers
#: closing along world x, the hand turned 180 degrees about the approach axis from the
#: start pose so that joint 7 stays clear of its limit. Columns are the site's axes.
SIDE_GRASP = np.column_stack([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

Plan = Iterator[Target]


@dataclass(frozen=True)
class Style:
    """How one demonstration of a subtask varies: tempo, offsets, pauses (drawn under a seed)."""

    speed: float = 1.0
    """Scales every step cap; 1 is the controller's nominal tempo."""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Shift of the approach waypoints, metres."""
    pause: int = 0
    """Steps of stillness inserted after the grasp (a hesitation)."""
    posture_jitter: tuple[float, ...] = (0.0,) * N_ARM
    """Noise added to the joint-space pre-grasp posture, radians."""

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Style:
        return cls(
            speed=float(rng.uniform(0.75, 1.15)),
            offset=tuple(float(x) for x in rng.uniform(-0.012, 0.012, size=3)),
            pause=int(rng.integers(0, 5)) if rng.random() < 0.5 else 0,
            posture_jitter=tuple(float(x) for x in rng.normal(0.0, 0.04, size=N_ARM)),
        )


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


class Scene:
    """Read-only access to the kitchen's simulator for experts (positions, joints, the hand)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self.ctrl = CartesianController(model, data)
        self._scratch = mujoco.MjData(model)

    def site(self, name: str) -> np.ndarray:
        return self.data.site(name).xpos.copy()

    def joint(self, name: str) -> np.ndarray:
        """Position(s) of a joint: a scalar joint gives shape (1,), the kettle's free joint (7,)."""
        return np.atleast_1d(self.data.joint(name).qpos.copy())

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self.data.body(name)
        return body.xpos.copy(), body.xmat.reshape(3, 3).copy()

    @property
    def hand(self) -> np.ndarray:
        return self.ctrl.ee_pos

    @property
    def gripper(self) -> float:
        """Finger opening, 0 (closed) .. 1 (open)."""
        return float(self.data.qpos[7:9].sum() / 0.08)

    def hand_pose(self, posture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where the arm `posture` (7,) puts the hand: position (3,) and orientation (3, 3)."""
        m, d = self.model, self._scratch
        d.qpos[:] = self.data.qpos
        d.qpos[:N_ARM] = posture
        mujoco.mj_kinematics(m, d)
        site = self.ctrl.site
        return d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy()

    def posture(self, pos: np.ndarray, rot: np.ndarray, iters: int = 200) -> np.ndarray:
        """An arm posture (7,) that puts the hand at `pos`, `rot`, by IK on a scratch copy.

        Solved from the kitchen's start posture, so the answer does not depend on where the
        previous subtask left the arm; the live simulator is not touched.
        """
        m, d = self.model, self._scratch
        d.qpos[:] = self.data.qpos
        d.qpos[:N_ARM] = KITCHEN_START_POSTURE
        ctrl = CartesianController(m, d)
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            dq = ctrl.joint_step(Target(pos=pos, rot=rot, speed=2.0))
            d.qpos[:N_ARM] += dq
            pos_err = np.linalg.norm(pos - d.site_xpos[ctrl.site])
            rot_err = np.linalg.norm(rotation_error(rot, d.site_xmat[ctrl.site].reshape(3, 3)))
            if pos_err < 1e-3 and rot_err < 1e-2:
                break
        return d.qpos[:N_ARM].copy()


#: Finger opening (0 closed .. 1 open) from which a grasp may start.
OPEN_ENOUGH = 0.8
#: The arm posture `FrankaKitchen-v1` resets to.
KITCHEN_START_POSTURE = np.array([0.148388, -1.768486, 1.843903, -2.476858, 0.260252, 0.712533, 1.595154])


def start_posture_distance(observations: np.ndarray) -> np.ndarray:
    """(T,) how far the arm is from the kitchen's start posture in each kitchen observation
    (T, 59): its largest joint distance, rad. Demonstrations that go back to the start
    posture between subtasks come within about 0.1 rad after each one."""
    return np.abs(np.asarray(observations)[:, :N_ARM] - KITCHEN_START_POSTURE).max(axis=1)


# -- motion primitives ----------------------------------------------------------------------
def reach(
    scene: Scene,
    pos: np.ndarray | Callable[[], np.ndarray],
    rot: np.ndarray,
    grip: float,
    style: Style,
    tol: float = 0.01,
    max_steps: int = 60,
    speed: float = 1.0,
) -> Plan:
    """Move the hand to `pos` (a point, or a function giving one each step) until within `tol`."""
    for _ in range(max_steps):
        goal = pos() if callable(pos) else pos
        if np.linalg.norm(scene.hand - goal) < tol:
            return
        yield Target(pos=goal, rot=rot, grip=grip, speed=style.speed * speed)


def transit(
    scene: Scene,
    pos: np.ndarray,
    rot: np.ndarray,
    grip: float,
    style: Style,
    tol: float = 0.015,
    max_steps: int = 60,
) -> Plan:
    """Carry the hand in a straight line to `pos`, the arm settling into the IK posture for it.

    A straight hand path keeps clear of what the previous subtask left open (a joint-space
    path swings the hand through the microwave door); drifting towards a posture solved from
    the kitchen's start pose makes the arrival independent of where the arm came from.
    """
    posture = np.clip(
        scene.posture(pos, rot) + np.asarray(style.posture_jitter), scene.ctrl.lo, scene.ctrl.hi
    )
    for _ in range(max_steps):
        turn = float(np.linalg.norm(rotation_error(rot, scene.ctrl.ee_rot)))
        settled = np.max(np.abs(scene.ctrl.arm_q - posture)) < 0.1
        if turn < 0.05 and settled and np.linalg.norm(scene.hand - pos) < tol:
            return
        # A large turn (near 180 degrees about the approach axis) has no clear direction and
        # can wind the wrist into its limit: leave the orientation to the posture pull until
        # the remaining turn is small.
        aim = rot if turn < 1.0 else None
        yield Target(pos=pos, rot=aim, grip=grip, speed=style.speed, posture=posture)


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
        turn = float(np.linalg.norm(rotation_error(rot, scene.ctrl.ee_rot)))
        aim = rot if turn < 1.0 else None
        yield Target(pos=pos, rot=aim, grip=1.0, speed=1.5 * style.speed, posture=home)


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


def hold(
    scene: Scene, steps: int, grip: float, rot: np.ndarray | None = None, pos: np.ndarray | None = None
) -> Plan:
    """Keep the hand where it is (or at `pos`) for `steps` steps while the fingers go to `grip`."""
    here = scene.hand if pos is None else pos
    for _ in range(steps):
        yield Target(pos=here, rot=rot, grip=grip)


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
