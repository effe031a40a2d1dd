"""The kitchen's skill namer: a segment is named after the subtask element it moved most
towards its goal (the toolkit's `name_skills` takes this as its callback)."""

from __future__ import annotations

import numpy as np

from loki_gym.data.truth import qpos_from_observation
from loki_gym.experts.task import BONUS_THRESH, OBS_ELEMENT_GOALS, OBS_ELEMENT_INDICES, SUBTASKS

#: Least share of its remaining distance to the goal an element must close to name a segment.
MIN_PROGRESS = 0.25


def kitchen_segment_name(observations: np.ndarray) -> str | None:
    """The subtask whose element the segment (its observations, (n+1, 59)) brought closest to
    its goal, as a share of the distance left at the segment's start; None if none moved."""
    qpos = qpos_from_observation(observations)
    best, best_progress = None, MIN_PROGRESS
    for name in SUBTASKS:
        idx, goal = OBS_ELEMENT_INDICES[name], OBS_ELEMENT_GOALS[name]
        start = np.linalg.norm(qpos[0, idx] - goal)
        if start < BONUS_THRESH:  # already done when the segment began
            continue
        closest = np.linalg.norm(qpos[:, idx] - goal, axis=1).min()
        progress = (start - closest) / start
        if progress > best_progress:
            best, best_progress = name, progress
    return best
