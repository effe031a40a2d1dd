"""Ground truth about kitchen episodes, for evaluation only (discovery never calls this module).

Works on the project's own datasets (annotations recorded by the experts) and on data
without annotations such as D4RL's, where completions are derived from the object states
in the 59-D observation with the env's own rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from loki_gym.kitchen import SUBTASKS, completed, qpos_from_observation


def completion_matrix(observations: np.ndarray) -> np.ndarray:
    """(T+1, 7) bools in `SUBTASKS` order: which subtasks count as done at each observation."""
    return np.array([[completed(q, n) for n in SUBTASKS] for q in qpos_from_observation(observations)])


def completion_steps(completed_matrix: np.ndarray) -> dict[str, int]:
    """First observation index at which each subtask counts as done (absent if never)."""
    steps = {}
    for j, name in enumerate(SUBTASKS):
        hits = np.flatnonzero(completed_matrix[:, j])
        if len(hits):
            steps[name] = int(hits[0])
    return steps


def order_of_completion(completed_matrix: np.ndarray) -> tuple[str, ...]:
    """Subtasks in the order they were first completed (the weak label of unannotated data)."""
    steps = completion_steps(completed_matrix)
    return tuple(sorted(steps, key=steps.get))


@dataclass(frozen=True)
class EpisodeTruth:
    """What really happened in one episode."""

    subtasks: tuple[str, ...]
    """The task's subtasks in order."""
    completion_steps: dict[str, int]
    """Observation index at which each subtask was first completed."""
    subtask_index: np.ndarray | None
    """(T+1,) expert's subtask position per observation; None for data without annotations."""

    def boundaries(self) -> list[int]:
        """Steps at which a new subtask segment starts (0 excluded).

        From the annotations when there are any (the expert's switches); else the completion
        steps of all but the last subtask, the only boundaries unannotated data gives.
        """
        if self.subtask_index is not None:
            idx = np.asarray(self.subtask_index)
            changes = np.flatnonzero(np.diff(idx) != 0) + 1
            return [int(c) for c in changes if idx[c] >= 0]
        steps = [self.completion_steps[n] for n in self.subtasks if n in self.completion_steps]
        return sorted(steps)[:-1]

    def switches(self) -> list[int]:
        """Steps at which one subtask hands over to the next: `boundaries` without the start
        of the first subtask (the end of a perturbed start is no skill's end)."""
        bounds = self.boundaries()
        if self.subtask_index is None:
            return bounds
        idx = np.asarray(self.subtask_index)
        return [b for b in bounds if idx[b - 1] >= 0]

    def labels(self, n_steps: int) -> np.ndarray:
        """(n_steps,) position of the true subtask at each step (-1 before the first)."""
        if self.subtask_index is not None:
            return np.asarray(self.subtask_index[:n_steps])
        out = np.zeros(n_steps, dtype=int)
        for k, b in enumerate(self.boundaries()):
            out[b:] = k + 1
        return out


def truth_from_arrays(
    subtasks: Sequence[str], observations: np.ndarray, infos: dict | None = None
) -> EpisodeTruth:
    """Ground truth of one episode from its arrays (annotations used if `infos` has them)."""
    infos = infos or {}
    matrix = np.asarray(infos["completed"]) if "completed" in infos else completion_matrix(observations)
    index = np.asarray(infos["subtask_index"]) if "subtask_index" in infos else None
    return EpisodeTruth(tuple(subtasks), completion_steps(matrix), index)
