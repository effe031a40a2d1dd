"""Cartesian control of the Franka end effector through the kitchen's own joint-velocity actions.

`FrankaKitchen-v1` turns an action `a` in [-1, 1]^9 into position-actuator targets
`ctrl = q_obs + 2 * dt * a`, where `q_obs` is the *noisy* observed joint position of the
previous step. `CartesianController` inverts that: it solves a damped-least-squares step
towards a Cartesian target on the `end_effector` site, turns it into a joint target from the
true joint positions, adds gravity feed-forward, corrects for how far a position servo
moves in one control period, and expresses the result as the env's action. It only reads
the simulator; it never writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

N_ARM = 7
#: Joint-position bounds the env clips its targets to (franka_config.xml), intersected with
#: the model's joint ranges. Joint 6 is clipped to >= 0 by the env although its range is wider.
_ENV_BOUNDS = np.array(
    [[-2.9, 2.9], [-1.8, 1.8], [-2.9, 2.9], [-3.1, 0.0], [-2.9, 2.9], [0.0, 3.8], [-2.9, 2.9]]
)
FINGER_OPEN = 0.04


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and limits of the Cartesian controller (per 80 ms control step)."""

    pos_gain: float = 0.8
    """Fraction of the position error corrected per step."""
    pos_cap: float = 0.04
    """Largest commanded end-effector translation per step, metres."""
    rot_gain: float = 0.6
    """Fraction of the orientation error corrected per step."""
    rot_cap: float = 0.15
    """Largest commanded rotation per step, radians."""
    damping: float = 0.05
    """Damped-least-squares lambda."""
    limit_margin: float = 0.01
    """Joints are kept this far (rad) inside their limits."""
    rot_weight: float = 0.4
    """Weight of orientation against position rows in the least-squares step (position wins)."""
    null_gain: float = 0.05
    """Null-space pull towards the middle of the joint ranges, per step."""
    posture_gain: float = 0.5
    """Null-space pull towards a target's preferred posture, per step."""
    track: tuple[float, ...] = field(default=(0.55, 0.55, 0.55, 0.55, 0.65, 0.65, 0.65))
    """Fraction of a commanded joint change a position servo achieves in one step."""


@dataclass
class Target:
    """What the hand should do this step: a pose and the gripper."""

    pos: np.ndarray | None = None
    """World position of the `end_effector` site, shape (3,)."""
    rot: np.ndarray | None = None
    """World orientation of the site, rotation matrix of shape (3, 3); None keeps it free."""
    grip: float = 1.0
    """1 opens the fingers, 0 closes them, values between move them part way."""
    posture: np.ndarray | None = None
    """With a pose: a 7-D arm posture the redundant joints drift towards on the way."""
    speed: float = 1.0
    """Scales the step caps, so that demonstrations vary in tempo."""


class CartesianController:
    """Turns a `Target` into the kitchen's 9-D action for the current simulator state."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, config: ControllerConfig | None = None):
        self.model, self.data = model, data
        self.config = config or ControllerConfig()
        self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        if self.site < 0:
            raise ValueError("the MuJoCo model has no 'end_effector' site")
        lo = np.maximum(model.jnt_range[:N_ARM, 0], _ENV_BOUNDS[:, 0])
        hi = np.minimum(model.jnt_range[:N_ARM, 1], _ENV_BOUNDS[:, 1])
        self.lo, self.hi = lo + self.config.limit_margin, hi - self.config.limit_margin
        self.mid = 0.5 * (lo + hi)
        self.kp = model.actuator_gainprm[:N_ARM, 0].copy()
        self.dt = model.opt.timestep * 40  # the kitchen's frame_skip
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    # -- reading the state -------------------------------------------------------------
    @property
    def ee_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    @property
    def ee_rot(self) -> np.ndarray:
        return self.data.site_xmat[self.site].reshape(3, 3).copy()

    @property
    def arm_q(self) -> np.ndarray:
        return self.data.qpos[:N_ARM].copy()

    # -- control ----------------------------------------------------------------------------
    def joint_step(self, target: Target) -> np.ndarray:
        """The arm joint change (7,) that moves one step towards `target`."""
        cfg, q = self.config, self.data.qpos[:N_ARM]
        twist = np.zeros(6)
        rows = []
        if target.pos is not None:
            dp = cfg.pos_gain * (np.asarray(target.pos, dtype=float) - self.data.site_xpos[self.site])
            twist[:3] = _cap(dp, cfg.pos_cap * target.speed)
            rows += [0, 1, 2]
        if target.rot is not None:
            dr = cfg.rot_gain * rotation_error(np.asarray(target.rot), self.ee_rot)
            twist[3:] = _cap(dr, cfg.rot_cap * target.speed) * cfg.rot_weight
            rows += [3, 4, 5]
        if not rows:
            return np.zeros(N_ARM)
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        jac = np.vstack([self._jacp[:, :N_ARM], cfg.rot_weight * self._jacr[:, :N_ARM]])[rows]
        v = twist[rows]
        # Pull towards mid-range in the null space, stronger close to a limit.
        span = self.hi - self.lo
        closeness = np.clip(1.0 - np.minimum(q - self.lo, self.hi - q) / (0.15 * span), 0.0, 1.0)
        pull = cfg.null_gain * (self.mid - q) * (0.2 + closeness)
        if target.posture is not None:
            pull = pull + cfg.posture_gain * (np.asarray(target.posture) - q)
        free = np.ones(N_ARM, dtype=bool)
        dq = np.zeros(N_ARM)
        for _ in range(N_ARM):
            dq = self._solve(jac, v, free, pull)
            nxt = q + dq
            over = free & ((nxt < self.lo) & (dq < 0) | (nxt > self.hi) & (dq > 0))
            if not over.any():
                break
            free &= ~over
        return dq

    def _solve(self, jac: np.ndarray, v: np.ndarray, free: np.ndarray, pull: np.ndarray) -> np.ndarray:
        j = jac[:, free]
        lam2 = self.config.damping**2
        inv = np.linalg.solve(j @ j.T + lam2 * np.eye(len(v)), np.eye(len(v)))
        pinv = j.T @ inv
        dq_free = pinv @ v + (np.eye(j.shape[1]) - pinv @ j) @ pull[free]
        dq = np.zeros(N_ARM)
        dq[free] = dq_free
        return dq

    def action(self, target: Target, q_obs: np.ndarray) -> np.ndarray:
        """The env action (9,) for `target`, given the observed (noisy) joint positions `q_obs`."""
        cfg, q = self.config, self.data.qpos[:N_ARM]
        reach = 2.0 * self.dt  # largest target change one action can make, rad
        hold = q + self.data.qfrc_bias[:N_ARM] / self.kp - q_obs[:N_ARM]  # gravity feed-forward
        push = self.joint_step(target) / np.asarray(cfg.track)
        # Scale the whole step (not joint by joint) so that clipping never bends its direction.
        room = np.clip(reach - np.abs(hold), 1e-6, None)
        scale = min(1.0, float(np.min(room / np.maximum(np.abs(push), 1e-9))))
        arm = (hold + scale * push) / reach
        finger = FINGER_OPEN * float(np.clip(target.grip, 0.0, 1.0))
        fingers = (finger - q_obs[N_ARM:9]) / (2.0 * self.dt) * 4.0
        return np.clip(np.concatenate([arm, fingers]), -1.0, 1.0)


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) of the rotation that takes `current` to `target` (world frame)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).reshape(-1))
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel


def _cap(v: np.ndarray, cap: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= cap else v * (cap / n)


def rot_z(angle: float) -> np.ndarray:
    """Rotation matrix about world z."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    """Rotation matrix about world y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
