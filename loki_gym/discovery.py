"""Skill discovery on kitchen datasets: the kitchen-specific choices, the split, the output folder.

The toolkit (`skills`) knows nothing of the kitchen; this module supplies what it needs to
know: which observation dimensions are the robot's own readings (the EVQ-VAE encoder reads
only those, so that it cannot read the task off the object states), which are its joint
positions (appended, with their smoothed changes, to the sequence-VAE code in refinement and
alignment), and a held-out split.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loki_gym.data.load import Trajectory, load_trajectories
from skills.discovery import SkillDiscovery
from skills.macro import EVQVAESegmenter
from skills.micro import SequenceVAESegmenter

#: Robot joint positions and velocities: the first 18 of the kitchen's 59 observation dims.
ROBOT_FEATURES = tuple(range(18))
#: Robot joint positions alone (arm and fingers): where the robot is.
ROBOT_POSITIONS = tuple(range(9))
FORMAT_VERSION = 1


@dataclass(frozen=True)
class DiscoverConfig:
    """Settings of `loki discover` (the model's own hyper-parameters live in the estimators)."""

    dataset_id: str = "loki/kitchen-scripted-v0"
    seed: int = 0
    test_fraction: float = 1 / 3
    """Share of each task's episodes held out from fitting (for evaluation)."""


def split_episodes(trajectories: Sequence[Trajectory], test_fraction: float, seed: int):
    """Per task, a seeded random `test_fraction` of episodes held out; returns (train, test)."""
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
    rng = np.random.default_rng(seed)
    train, test = [], []
    for task in sorted({t.task for t in trajectories}):
        members = [t for t in trajectories if t.task == task]
        order = rng.permutation(len(members))
        n_test = int(round(test_fraction * len(members)))
        held = set(order[:n_test].tolist())
        for i, t in enumerate(members):
            (test if i in held else train).append(t)
    return train, test


def make_discovery(seed: int = 0, progress: bool = False, **overrides) -> SkillDiscovery:
    """The default LOKI discovery for kitchen data."""
    macro = EVQVAESegmenter(encoder_features=ROBOT_FEATURES, random_state=seed, **overrides.pop("macro", {}))
    micro = SequenceVAESegmenter(random_state=seed, **overrides.pop("micro", {}))
    overrides.setdefault("context_features", ROBOT_POSITIONS)
    overrides.setdefault("n_skills", 7)  # the paper's set-up: 3 shared + 4 task-specific
    overrides.setdefault("phases_per_skill", 2)  # approach, then work on the object
    return SkillDiscovery(macro=macro, micro=micro, random_state=seed, progress=progress, **overrides)


def discover(
    config: DiscoverConfig,
    out: str | os.PathLike,
    progress: bool = True,
    discovery: SkillDiscovery | None = None,
) -> tuple[SkillDiscovery, dict]:
    """Fit discovery on the training split and write `segments.json` and `skills.json` to `out`.

    The folder is written whole or not at all (built beside it, then renamed).
    """
    trajectories = load_trajectories(config.dataset_id)
    train, test = split_episodes(trajectories, config.test_fraction, config.seed)
    model = discovery or make_discovery(config.seed, progress)
    model.fit([t.observations for t in train], [t.actions for t in train], [t.task for t in train])
    segments = {}
    for t, bounds, skills, emb in zip(
        train, model.boundaries_, model.skills_, model.segment_embeddings_, strict=True
    ):
        segments[str(t.episode_id)] = _entry(t.task, "train", bounds, skills, emb)
    for t in test:
        seg = model.segment(t.observations, t.actions, t.task)
        segments[str(t.episode_id)] = _entry(t.task, "test", seg.boundaries, seg.skills, seg.embeddings)
    segments = dict(sorted(segments.items(), key=lambda kv: int(kv[0])))
    skills = {
        "format_version": FORMAT_VERSION,
        "dataset_id": config.dataset_id,
        "seed": config.seed,
        "tasks": list(model.tasks_),
        "n_skills": int(model.n_skills_),
        "intrinsic_skills": [int(s) for s in model.intrinsic_skills_],
        "canonical_sequences": {t: [int(s) for s in seq] for t, seq in model.canonical_sequences_.items()},
        "centroids": np.round(model.centroids_, 6).tolist(),
        "train_episodes": [t.episode_id for t in train],
        "test_episodes": [t.episode_id for t in test],
    }
    _write_folder(Path(out), {"segments.json": segments, "skills.json": skills})
    return model, segments


def _entry(task: str, split: str, bounds, skills, embeddings) -> dict:
    return {
        "task": task,
        "split": split,
        "boundaries": [int(b) for b in bounds],
        "skills": [int(s) for s in skills],
        "embeddings": np.round(np.asarray(embeddings), 5).tolist(),
    }


def _write_folder(out: Path, files: dict[str, dict]) -> None:
    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    staging.chmod(0o755)  # mkdtemp makes it private; the result is an ordinary folder
    try:
        for name, content in files.items():
            (staging / name).write_text(json.dumps(content, indent=1))
        if out.exists():
            old = out.with_name(f".{out.name}-old")
            shutil.rmtree(old, ignore_errors=True)
            out.rename(old)
            staging.rename(out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            staging.rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
