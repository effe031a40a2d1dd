"""Any Minari kitchen dataset -> trajectories as plain arrays plus weak task labels.

Works on the project's own datasets and on `D4RL/kitchen/{complete,partial,mixed}-v2` for
users who downloaded them (`minari download D4RL/kitchen/mixed-v2`). Ground truth is not
returned here: ask `load_truth` for it explicitly.

The actions a trajectory gives skill discovery are the behaviour-cloning labels, decided in
one place (`action_labels`): in a dataset whose metadata names a label array
(`action_labels`, the DART-style datasets `loki generate` writes: `actions` are what was
sent to the env, the expert's own action is in `infos["expert_action"]`), that array; in
one written by loki-gym before that change (it holds `infos["executed_action"]`, and its
`actions` are the labels), `actions`; in any other (D4RL's, a user's), the actions taken.
"""

from __future__ import annotations

import json
import os
import re
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import minari
import numpy as np

from loki_gym.data.truth import EpisodeTruth, completion_matrix, order_of_completion, truth_from_arrays
from loki_gym.kitchen import KITCHEN_ACTIONS, OBS_DIM, TASK_CODES, parse_task, task_label
from loki_gym.recording_styles import METADATA_KEY, REST, STYLES, RecordingStyle

KITCHEN_ENV_PREFIX = "FrankaKitchen"
#: Dataset metadata naming where the behaviour-cloning labels are ("infos/<key>"), and the
#: infos key `loki generate` keeps the expert's own actions under.
ACTION_LABELS, EXPERT_ACTION = "action_labels", "expert_action"
#: The infos key of loki-gym's datasets written before `actions` were the actions taken.
EARLIER_EXECUTED = "executed_action"
ACTION_DIM = len(KITCHEN_ACTIONS.dims)
#: FrankaKitchen-v1 takes actions in [-1, 1] (its Box action space) and clips the rest.
ACTION_BOUND = 1.0
_DATASET_ID = re.compile(r"(?:[A-Za-z0-9_-]+/)*[A-Za-z0-9_-]+-v[0-9]+")


class DatasetError(ValueError):
    """A dataset that does not exist, cannot be read or is not a kitchen dataset."""


def check_dataset_id(dataset_id: str) -> str:
    """`dataset_id` if it is a Minari id naming a folder under the datasets folder; else
    DatasetError before any work (Minari itself fails late, or outside its folder)."""
    if not isinstance(dataset_id, str) or not _DATASET_ID.fullmatch(dataset_id):
        raise DatasetError(
            f"dataset id {dataset_id!r} is not valid: Minari ids are (namespace/)name-v<version>, "
            "letters, digits, '_' and '-' only, e.g. loki/kitchen-scripted-v2 or D4RL/kitchen/mixed-v2"
        )
    return dataset_id


def dataset_path(dataset_id: str = "") -> Path:
    """Where Minari keeps `dataset_id` (the datasets folder for ""): Minari's own answer,
    with a DatasetError naming MINARI_DATASETS_PATH when that folder cannot be made."""
    try:
        return minari.storage.get_dataset_path(dataset_id)
    except OSError as problem:
        root = os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")
        why = "it is a file" if Path(root).expanduser().is_file() else (problem.strerror or str(problem))
        raise DatasetError(
            f"the datasets folder {root} (MINARI_DATASETS_PATH) cannot be used: {why}; "
            "point MINARI_DATASETS_PATH at a folder"
        ) from None


@contextmanager
def _reading(dataset_id: str) -> Iterator[None]:
    """Turn h5py's and Minari's errors on an unreadable dataset into one naming its files."""
    try:
        yield
    except DatasetError:
        raise
    except (
        OSError, KeyError, IndexError, ValueError, RuntimeError, TypeError, AttributeError, AssertionError,
        NotImplementedError,
    ) as problem:  # fmt: skip
        path = dataset_path(dataset_id)
        raise DatasetError(
            f"dataset {dataset_id!r} at {path} cannot be read ({type(problem).__name__}: {problem}); "
            "it may be truncated or written by another tool: make it again with `loki generate` "
            "(or `minari download` it again)"
        ) from None


def check_episode(
    dataset_id: str,
    episode_id: int,
    observations: np.ndarray,
    actions: np.ndarray,
    actions_at: str = "actions",
) -> None:
    """DatasetError naming the episode, the array and the first bad step unless the episode
    has (T+1, 59) finite observations and (T, 9) finite actions (read from `actions_at`)."""
    where = f"dataset {dataset_id!r}, episode {episode_id}"
    if observations.ndim != 2 or observations.shape[1] != OBS_DIM or len(observations) < 2:
        raise DatasetError(f"{where}: observations are {observations.shape}, expected (T+1, {OBS_DIM}), T>=1")
    if actions.shape != (len(observations) - 1, ACTION_DIM):
        raise DatasetError(
            f"{where}: {actions_at} are {actions.shape}, expected ({len(observations) - 1}, {ACTION_DIM}) "
            f"for {len(observations)} observations"
        )
    for name, values in (("observations", observations), (actions_at, actions)):
        bad = np.argwhere(~np.isfinite(values))
        if len(bad):
            step, column = bad[0]
            raise DatasetError(
                f"{where}: {name} hold NaN or inf from step {step} (column {column}; bad steps in "
                f"all: {len(np.unique(bad[:, 0]))}); discovery needs finite data"
            )
    outside = np.argwhere(np.abs(actions) > ACTION_BOUND + 1e-6)
    if len(outside):
        step, column = outside[0]
        raise DatasetError(
            f"{where}: {actions_at} leave the kitchen's action space [-{ACTION_BOUND:g}, {ACTION_BOUND:g}] "
            f"from step {step} (column {column}: {actions[step, column]:g}; steps outside in all: "
            f"{len(np.unique(outside[:, 0]))}); a policy cannot learn actions the env clips"
        )


def check_episode_metadata(dataset_id: str, episode_id: int, metadata: dict) -> None:
    """DatasetError unless the episode's `success` (when given) is true or false and its
    `seed` (when given) an integer: a string "no" would otherwise count as a success."""
    where = f"dataset {dataset_id!r}, episode {episode_id}"
    success = metadata.get("success", True)
    if not isinstance(success, bool | np.bool_):
        raise DatasetError(f"{where}: its metadata's success is {success!r}, expected true or false")
    seed = metadata.get("seed")
    if seed is not None and (not isinstance(seed, int | np.integer) or isinstance(seed, bool) or seed < 0):
        raise DatasetError(f"{where}: its metadata's seed is {seed!r}, expected an integer >= 0")


@dataclass(frozen=True)
class Trajectory:
    """One episode as arrays: what skill discovery may read."""

    episode_id: int
    task: str
    """Weak task label: a code (MKSH, MBTH, MSSH) or the comma-joined subtask order."""
    observations: np.ndarray
    """(T+1, 59) kitchen observations."""
    actions: np.ndarray
    """(T, 9) the actions skill discovery learns from: the expert's labels where the dataset
    has them (DART-style data), else the actions taken (`action_labels`)."""
    seed: int | None = None

    def __len__(self) -> int:
        return len(self.actions)


#: What a Minari dataset's `data/metadata.json` must hold, with its type, before Minari reads it.
METADATA_FIELDS = {
    "dataset_id": str,
    "total_episodes": int,
    "total_steps": int,
    "observation_space": str,
    "action_space": str,
}


def check_metadata(dataset_id: str, path: Path) -> None:
    """DatasetError naming the file unless it is a JSON object with `METADATA_FIELDS` of
    their types (Minari itself fails on a list or a missing field with a bare traceback)."""
    try:
        metadata = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as problem:
        raise DatasetError(f"dataset {dataset_id!r}: {path} cannot be read ({problem})") from None
    if not isinstance(metadata, dict):
        raise DatasetError(
            f"dataset {dataset_id!r}: {path} holds a JSON {type(metadata).__name__}, not an object"
        )
    for name, kind in METADATA_FIELDS.items():
        value = metadata.get(name)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise DatasetError(
                f"dataset {dataset_id!r}: {path} has {name} {value!r}, expected a {kind.__name__}"
            )
    if metadata["total_episodes"] < 1 or metadata["total_steps"] < 1:
        raise DatasetError(f"dataset {dataset_id!r}: {path} counts no episodes or no steps")


def open_dataset(dataset_id: str) -> minari.MinariDataset:
    """Load a Minari dataset and check it is a FrankaKitchen one, with errors that name it."""
    path = dataset_path(check_dataset_id(dataset_id))
    if not (path / "data").exists():
        local = ", ".join(sorted(minari.list_local_datasets())) or "none"
        raise DatasetError(
            f"no Minari dataset {dataset_id!r} under {dataset_path()} "
            f"(MINARI_DATASETS_PATH); local datasets: {local}. Make one with `loki generate`, "
            f"or `minari download D4RL/kitchen/mixed-v2` for the human demonstrations."
        )
    check_metadata(dataset_id, path / "data" / "metadata.json")
    with _reading(dataset_id):
        dataset = minari.load_dataset(dataset_id)
    spec = dataset.spec.env_spec
    env_id = getattr(spec, "id", None) or ""
    obs_space = dataset.observation_space
    obs_ok = hasattr(obs_space, "spaces") and "observation" in obs_space.spaces
    if not env_id.startswith(KITCHEN_ENV_PREFIX) or not obs_ok:
        raise DatasetError(
            f"dataset {dataset_id!r} is not a kitchen dataset: env {env_id or 'unknown'!r}, expected "
            f"FrankaKitchen-v1 with a Dict observation holding a 59-D 'observation'"
        )
    shape = obs_space.spaces["observation"].shape
    if shape != (OBS_DIM,):
        raise DatasetError(f"dataset {dataset_id!r}: observation has shape {shape}, expected ({OBS_DIM},)")
    return dataset


def _episode_task(episode, metadata: dict) -> str:
    options = metadata.get("options") or {}
    if "subtasks" in options:
        return task_label(parse_task(str(options["subtasks"])))
    # Unannotated data (D4RL): the weak label is the order in which subtasks got done.
    order = order_of_completion(completion_matrix(np.asarray(episode.observations["observation"])))
    return task_label(order) if order else "none"


def action_labels(dataset_id: str, episode_id: int, episode, labels_at: str | None) -> np.ndarray:
    """(T, 9) what behaviour cloning learns from in one episode: the array the dataset's
    metadata names (`labels_at`, "infos/<key>", row t+1 for action t), else `actions` (the
    labels in loki-gym's earlier layout, the actions taken elsewhere)."""
    if labels_at is None:
        return np.asarray(episode.actions, dtype=np.float64)
    kind, _, key = labels_at.partition("/")
    infos = episode.infos if isinstance(episode.infos, dict) else {}
    if kind != "infos" or key not in infos:
        raise DatasetError(
            f"dataset {dataset_id!r}, episode {episode_id}: its metadata puts the action labels at "
            f"{labels_at!r}, which the episode does not have (infos: {sorted(infos)}); make it again "
            "with `loki generate`"
        )
    return np.asarray(infos[key], dtype=np.float64)[1:]


def actions_taken(dataset_id: str, episode_id: int) -> np.ndarray:
    """(T, 9) the actions the env received in one episode, what replays it from its seed:
    `actions`, or in loki-gym's earlier layout `infos["executed_action"]` (row t+1 for t)."""
    dataset = open_dataset(dataset_id)
    with _reading(dataset_id):
        episode = next(iter(dataset.iterate_episodes(episode_indices=[episode_id])))
    infos = episode.infos if isinstance(episode.infos, dict) else {}
    if labels_location(dataset) is None and EARLIER_EXECUTED in infos:
        return np.asarray(infos[EARLIER_EXECUTED], dtype=np.float64)[1:]
    return np.asarray(episode.actions, dtype=np.float64)


def labels_location(dataset: minari.MinariDataset) -> str | None:
    """Where `dataset` keeps its behaviour-cloning labels (`ACTION_LABELS` in its metadata),
    None when they are its `actions`."""
    where = dataset.storage.metadata.get(ACTION_LABELS)
    if where is not None and not isinstance(where, str):
        raise DatasetError(
            f"dataset {dataset.spec.dataset_id!r}: metadata {ACTION_LABELS} is {where!r}, not a path"
        )
    return where


def recorded_style(dataset_id: str) -> RecordingStyle:
    """How `dataset_id`'s demonstrations were recorded, as its metadata says
    (`loki_gym.recording_styles`); `REST` for datasets that do not say (loki-gym's own
    before the key existed went back to the start posture)."""
    name = open_dataset(dataset_id).storage.metadata.get(METADATA_KEY, REST.name)
    if not isinstance(name, str) or name not in STYLES:
        raise DatasetError(
            f"dataset {dataset_id!r}: metadata {METADATA_KEY} is {name!r}, not one of {sorted(STYLES)}"
        )
    return STYLES[name]


def load_trajectories(
    dataset_id: str,
    tasks: Sequence[str] | None = None,
    per_task: int | None = None,
    successful_only: bool = True,
) -> list[Trajectory]:
    """Trajectories of a kitchen dataset, optionally only some tasks and at most `per_task` each.

    `tasks` takes codes or subtask orders (for D4RL data, the paper's selection is
    ``tasks=["MKSH", "MBTH", "MSSH"]``). Episodes marked failed (``--keep-failures``) are
    skipped unless `successful_only` is False.
    """
    dataset = open_dataset(dataset_id)
    wanted = None if tasks is None else {task_label(parse_task(t)) for t in tasks}
    with _reading(dataset_id):
        ids = list(dataset.episode_indices)
        metadata = list(dataset.storage.get_episode_metadata(ids))
        labels_at = labels_location(dataset)
    counts: Counter = Counter()
    out = []
    for episode_id, meta in zip(ids, metadata, strict=True):
        check_episode_metadata(dataset_id, int(episode_id), meta)
        if successful_only and not bool(meta.get("success", True)):
            continue
        with _reading(dataset_id):
            episode = dataset[int(episode_id)]
            observations = np.asarray(episode.observations["observation"], dtype=np.float64)
            actions = action_labels(dataset_id, int(episode_id), episode, labels_at)
        task = _episode_task(episode, meta)
        if wanted is not None and task not in wanted:
            continue
        if per_task is not None and counts[task] >= per_task:
            continue
        check_episode(dataset_id, int(episode_id), observations, actions, labels_at or "actions")
        counts[task] += 1
        out.append(
            Trajectory(
                episode_id=int(episode_id),
                task=task,
                observations=observations,
                actions=actions,
                seed=None if meta.get("seed") is None else int(meta["seed"]),
            )
        )
    if not out:
        raise DatasetError(
            f"dataset {dataset_id!r} has no episodes of tasks {sorted(wanted or [])}; "
            f"known codes: {', '.join(TASK_CODES)}"
        )
    return out


def load_truth(dataset_id: str, episode_ids: Sequence[int] | None = None) -> dict[int, EpisodeTruth]:
    """Ground truth per episode id: subtask order, completion steps, and annotations if recorded."""
    dataset = open_dataset(dataset_id)
    ids = list(dataset.episode_indices) if episode_ids is None else list(episode_ids)
    metadata = list(dataset.storage.get_episode_metadata(ids))
    out = {}
    for episode_id, meta in zip(ids, metadata, strict=True):
        episode = dataset[int(episode_id)]
        observations = np.asarray(episode.observations["observation"])
        options = meta.get("options") or {}
        infos = dict(episode.infos) if options.get("subtasks") else {}
        subtasks = (
            parse_task(str(options["subtasks"]))
            if "subtasks" in options
            else order_of_completion(completion_matrix(observations))
        )
        out[int(episode_id)] = truth_from_arrays(subtasks, observations, infos)
    return out
