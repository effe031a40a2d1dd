"""The kitchen's skill namer: a segment is named after the subtask element it moved towards
its goal for the most steps (the toolkit's `name_skills` takes this as its callback)."""

from __future__ import annotations

import numpy as np

from loki_gym.kitchen import (
    BONUS_THRESH,
    OBS_ELEMENT_GOALS,
    OBS_ELEMENT_INDICES,
    SUBTASKS,
    qpos_from_observation,
)

#: Least share of its remaining distance to the goal an element must close to count at all.
MIN_PROGRESS = 0.25
#: A step moves an element towards its goal when its distance falls by more than this.
MIN_STEP = 1e-3


def kitchen_segment_name(observations: np.ndarray) -> str | None:
    """Among the elements not yet done at the segment's start that it brought at least
    `MIN_PROGRESS` of the way to their goal, the one moved towards its goal for the most
    steps (so a segment that also flicks a switch on its way is named after its long work);
    None if no element qualifies. `observations`: the segment's (n+1, 59) observations."""
    qpos = qpos_from_observation(observations)
    best, best_steps = None, 0
    for name in SUBTASKS:
        distance = np.linalg.norm(qpos[:, OBS_ELEMENT_INDICES[name]] - OBS_ELEMENT_GOALS[name], axis=1)
        if distance[0] < BONUS_THRESH or (distance[0] - distance.min()) / distance[0] < MIN_PROGRESS:
            continue
        steps = int((np.diff(distance) < -MIN_STEP).sum())
        if steps > best_steps:
            best, best_steps = name, steps
    return best
