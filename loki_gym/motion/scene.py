"""Motion in the kitchen: a read-only view of its simulator and the primitives that move the hand.

What moves the arm by a plan of `Target`s, whoever plans: the scripted experts
(`loki_gym.experts`) and the kitchen's mover before a skill's approach
(`loki_gym.envs.hand_transit`). A plan is a generator of one `Target` per control step
that reads the live simulator through a `Scene` between steps.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import mujoco
import numpy as np

from loki_gym.motion.controller import N_ARM, CartesianController, Target, rotation_error

#: A remaining hand turn (rad) above which the orientation is left to the posture pull: a
#: near half-turn has no clear direction and can wind the wrist into its limit.
FREE_TURN = 1.0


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


#: The arm posture `FrankaKitchen-v1` resets to.
KITCHEN_START_POSTURE = np.array([0.148388, -1.768486, 1.843903, -2.476858, 0.260252, 0.712533, 1.595154])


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
        aim = rot if turn < FREE_TURN else None
        yield Target(pos=pos, rot=aim, grip=grip, speed=style.speed, posture=posture)


def hold(
    scene: Scene, steps: int, grip: float, rot: np.ndarray | None = None, pos: np.ndarray | None = None
) -> Plan:
    """Keep the hand where it is (or at `pos`) for `steps` steps while the fingers go to `grip`."""
    here = scene.hand if pos is None else pos
    for _ in range(steps):
        yield Target(pos=here, rot=rot, grip=grip)


def steady_aim(scene: Scene, rot: np.ndarray) -> np.ndarray | None:
    """`rot` while the hand's remaining turn to it is under `FREE_TURN`, else None (the
    posture pull turns the hand)."""
    turn = float(np.linalg.norm(rotation_error(rot, scene.ctrl.ee_rot)))
    return rot if turn < FREE_TURN else None
