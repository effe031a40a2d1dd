"""HandTransit: the way from where the last skill left the hand to the next skill's start.

`Approach` moves the arm in joint space, which is right for short moves. A move across the
kitchen on a joint-space line swings the hand through what the skills before left open (the
microwave door, the hinge door) or into the kettle. The experts carry the hand in a straight
line instead (`loki_gym.motion.scene.transit`); so does this, with the same motion code, in four phases:

1. back off `back_off` metres along the hand's own axis with the fingers opening, to let go
   of whatever the last skill held (a hinge door dragged sideways closes again);
2. when the goal is more than `drop` metres lower, go straight down by up to `max_drop`
   first: what opens high up (the hinge door) swings out above the way, and a diagonal line
   down from its handle catches the door's lower edge and shuts it;
3. carry the hand straight to where the goal posture puts it, the arm drifting into that
   posture on the way (the Cartesian controller's posture pull);
4. once every joint is within `done_within` rad of the goal, leave the rest to `Approach`
   (`action` returns None from then on).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from loki_gym.kitchen import N_ROBOT
from loki_gym.motion.controller import Target
from loki_gym.motion.scene import Plan, Scene, Style, reach, steady_aim


@dataclass(frozen=True)
class StraightHandMove:
    """The `skills.execution.Mover` that starts every approach in the kitchen: a
    `HandTransit` to the run's goal."""

    scene: Scene

    def begin(self, run, observation: np.ndarray) -> HandTransit:
        return HandTransit(self.scene, run.goal)


class HandTransit:
    """Straight-line hand moves from the arm's current state to the joint positions `goal` (9,).

    The first two phases are the experts' `reach`: each ends when the hand is there or after
    its step budget."""

    def __init__(
        self,
        scene: Scene,
        goal: np.ndarray,
        back_off: float = 0.1,
        back_off_steps: int = 15,
        drop: float = 0.1,
        max_drop: float = 0.22,
        drop_steps: int = 25,
        done_within: float = 0.1,
    ):
        self.scene = scene
        self.goal = np.asarray(goal, dtype=np.float64)
        self.done_within = done_within
        self._posture = np.clip(self.goal[:7], scene.ctrl.lo, scene.ctrl.hi)
        self._pose = scene.hand_pose(self._posture)
        self._grip = float(np.clip(self.goal[7:N_ROBOT].sum() / 0.08, 0.0, 1.0))
        self.drop, self.max_drop = drop, max_drop
        self._leaving = self._leave(back_off, back_off_steps, drop_steps)
        self.done = False

    def action(self, observation: np.ndarray) -> np.ndarray | None:
        """The kitchen action for this step, or None once the joint-space approach takes over."""
        if self.done:
            return None
        ctrl = self.scene.ctrl
        if (target := next(self._leaving, None)) is not None:
            return ctrl.action(target, observation)
        if np.abs(np.asarray(observation)[:N_ROBOT] - self.goal).max() <= self.done_within:
            self.done = True
            return None
        pos, rot = self._pose
        aim = steady_aim(self.scene, rot)
        return ctrl.action(Target(pos=pos, rot=aim, grip=self._grip, posture=self._posture), observation)

    def _leave(self, back_off: float, back_off_steps: int, drop_steps: int) -> Plan:
        """Phases 1 and 2: back along the hand's axis, then down, the hand's turn held."""
        scene, rot = self.scene, self.scene.ctrl.ee_rot.copy()
        back = scene.hand - back_off * rot[:, 2]
        yield from reach(scene, back, rot, 1.0, Style(), tol=0.02, max_steps=back_off_steps)
        yield from reach(scene, self._drop_point(), rot, 1.0, Style(), tol=0.03, max_steps=drop_steps)

    def _drop_point(self) -> np.ndarray:
        """Where phase 2 takes the hand: straight below it, towards the goal's height."""
        here = self.scene.hand.copy()
        lower = here[2] - self._pose[0][2]
        if lower > self.drop:
            here[2] -= min(lower, self.max_drop)
        return here
