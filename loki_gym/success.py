"""Closed-loop success judged strictly, with the kitchen's own count beside it.

FrankaKitchen-v1 counts a subtask done the first step its object passes within
`BONUS_THRESH` of the goal and never takes it back: a kettle carried past its goal and set
down short counts, and so does a subtask the next skill happened to finish. Every player
here is judged by the stricter rule: each named subtask is within the threshold when the
skill (or expert) that carries it out ends, in the named order, and still within it when
the episode ends. The kitchen's count is kept beside it, never instead.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

import numpy as np

from loki_gym.kitchen import completed


def within(qpos: np.ndarray, subtasks: Sequence[str]) -> list[str]:
    """The `subtasks` whose objects are within the kitchen's threshold in state `qpos` now."""
    return [n for n in subtasks if completed(qpos, n)]


def strictly_done(
    order: Sequence[str],
    ends: Sequence[tuple[str, Collection[str]]],
    at_end: Collection[str],
    ordered: bool = True,
) -> list[str]:
    """The subtasks of `order` done strictly.

    `ends` holds, per executed skill (or expert) in the order they ran, its name and the
    subtasks within the threshold when it ended; `at_end` the subtasks within it when the
    episode ended. A subtask is done when a run named after it ended with it within the
    threshold, after the run that did the previous subtask (with `ordered`), and it is still
    within the threshold at the end. With `ordered`, the longest prefix of `order` so done;
    without (a high-level policy picks its own order), every subtask so done."""
    out: list[str] = []
    last = -1
    for name in order:
        runs = [i for i, (who, done) in enumerate(ends) if who == name and name in done]
        if ordered:
            runs = [i for i in runs if i > last]
        if not runs or name not in at_end:
            if ordered:
                break
            continue
        last = runs[0]
        out.append(name)
    return out
