"""Skill discovery on kitchen datasets: the split, stages 1-3 with a recipe, the output folder.

The toolkit (`skills`) knows nothing of the kitchen; `loki_gym.recipe` says which observation
dimensions play which part and every tuned value, this module runs the stages on a dataset's
training split and writes (and reads back) the output folder.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from functools import cached_property, partial
from pathlib import Path

import numpy as np

from loki_gym.checks import check_counts
from loki_gym.data.load import Trajectory, check_dataset_id, load_trajectories, recorded_style
from loki_gym.defaults import DEFAULT_DATASET_ID, TEST_FRACTION
from loki_gym.kitchen import ENV_ID
from loki_gym.kitchen_naming import kitchen_segment_name
from loki_gym.recipe import KITCHEN, Recipe
from loki_gym.writing import claim, package_version, write_folder
from skills import library as library_format
from skills import references as references_format
from skills.discovery import Segmentation, SkillDiscovery
from skills.hierarchy_training import fit_hierarchy
from skills.library import SkillLibrary
from skills.naming import name_skills
from skills.references import PolicyReferences
from skills.saving import SavedFileError, check_file, read_arrays, read_json, sha256

#: The files of a discovery output folder.
OUTPUT_MANIFEST, LIBRARY, REFERENCES = "discovery.json", "library", "references"
#: The policies the library is compared with (`HierarchyConfig`'s switches): LOKI-E, flat BC
#: and LOKI-O as the paper trains it.
REFERENCE_POLICIES = ("embedding_policy", "flat_bc", "paper_policy")
SEGMENTS, SIGNALS = "segments.json", "signals.npz"
LIBRARY_MANIFEST = f"{LIBRARY}/{library_format.MANIFEST}"
REFERENCES_MANIFEST = f"{REFERENCES}/{references_format.MANIFEST}"
#: Files whose SHA-256 `discovery.json` keeps (the two folders' manifests hash their own files).
CHECKED_FILES = (SEGMENTS, SIGNALS, LIBRARY_MANIFEST, REFERENCES_MANIFEST)
OUTPUT_FILES = {OUTPUT_MANIFEST, LIBRARY, REFERENCES, SEGMENTS, SIGNALS}


@dataclass(frozen=True)
class DiscoverConfig:
    """Settings of `loki discover` (the model's own hyper-parameters live in the estimators)."""

    dataset_id: str = DEFAULT_DATASET_ID
    seed: int = 0
    test_fraction: float = TEST_FRACTION
    """Share of each task's episodes held out from fitting (for evaluation): enough to score
    segmentation and Table I, while the skills learn from the rest."""
    train_per_task: int | None = None
    """Fit on at most this many of each task's training episodes (the first by episode id),
    to see how much data the skills need; None: all of them."""

    def __post_init__(self) -> None:
        check_dataset_id(self.dataset_id)
        check_counts(seed=(self.seed, 0))
        if not 0.0 <= self.test_fraction < 1.0:
            raise ValueError(f"test_fraction must be in [0, 1), got {self.test_fraction}")
        if self.train_per_task is not None and (
            not isinstance(self.train_per_task, int) or self.train_per_task < 1
        ):
            raise ValueError(f"train_per_task must be None or a positive int, got {self.train_per_task!r}")


def split_episodes(trajectories: Sequence[Trajectory], test_fraction: float, seed: int):
    """Per task, a seeded random `test_fraction` of episodes held out (at least one, if the
    task has two or more and the fraction is not 0); returns (train, test)."""
    if not 0.0 <= test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in [0, 1), got {test_fraction}")
    rng = np.random.default_rng(seed)
    train, test = [], []
    for task in sorted({t.task for t in trajectories}):
        members = [t for t in trajectories if t.task == task]
        order = rng.permutation(len(members))
        n_test = int(round(test_fraction * len(members)))
        if test_fraction > 0 and len(members) > 1:
            n_test = max(n_test, 1)  # every task keeps one episode to evaluate on
        held = set(order[:n_test].tolist())
        for i, t in enumerate(members):
            (test if i in held else train).append(t)
    return train, test


def at_most_per_task(trajectories: Sequence[Trajectory], n: int | None) -> list[Trajectory]:
    """The first `n` trajectories (by episode id) of each task, in their order; all if None."""
    if n is None:
        return list(trajectories)
    keep: dict[str, list[int]] = {}
    for t in sorted(trajectories, key=lambda t: t.episode_id):
        keep.setdefault(t.task, []).append(t.episode_id)
    chosen = {e for ids in keep.values() for e in ids[:n]}
    return [t for t in trajectories if t.episode_id in chosen]


def recipe_for_dataset(dataset_id: str, base: Recipe = KITCHEN) -> Recipe:
    """The recipe `discover` fits `dataset_id` with: `base` set for the recording style the
    dataset's metadata names (`Recipe.for_style`)."""
    return base.for_style(recorded_style(dataset_id))


def discover(
    config: DiscoverConfig,
    out: str | os.PathLike,
    progress: bool = True,
    recipe: Recipe | None = None,
    discovery: SkillDiscovery | None = None,
    n_jobs: int = -1,
    force: bool = False,
    references: Collection[str] = REFERENCE_POLICIES,
) -> tuple[SkillDiscovery, dict, SkillLibrary]:
    """Stages 1-3 on the training split with `recipe` (default: the kitchen recipe) set for
    the dataset's recording style (`Recipe.for_style`, the style its metadata names; the
    recipe used is kept in `discovery.json`); `discovery`, if given,
    replaces its stages 1 and 2, for ablations; stage 3's trainings run `n_jobs` at a time,
    default one per core); writes a discovery output folder to `out`:

    - `library/`: the skill library (what `SkillEnv` runs);
    - `references/`: the `references` (of `REFERENCE_POLICIES`: LOKI-E, flat BC, the
      paper's policy), what the library is compared with;
    - `segments.json`, `signals.npz`: every episode's segments and discovery signals;
    - `discovery.json`: the dataset id, the split, timings and the files' SHA-256.

    The folder is written whole or not at all; `out` must be new, empty or an earlier
    discovery output (anything else only with `force`), which is checked, with the free
    space and `out`'s lock, before any training."""
    _reference_switches(references)  # a wrong name is refused before the training, too
    with claim(out, OUTPUT_MANIFEST, "discovery output", DiscoveryError, OUTPUT_FILES, force) as out:
        trajectories = load_trajectories(config.dataset_id)
        recipe = recipe_for_dataset(config.dataset_id, recipe or KITCHEN)
        train, test = split_episodes(trajectories, config.test_fraction, config.seed)
        train = at_most_per_task(train, config.train_per_task)
        model = discovery or recipe.discovery(config.seed, progress)
        start = time.perf_counter()
        model.fit([t.observations for t in train], [t.actions for t in train], [t.task for t in train])
        fit_seconds = time.perf_counter() - start
        segments, signals = _segments_and_signals(model, train, test)
        start = time.perf_counter()
        library, references = make_library(model, config, recipe, progress, n_jobs, references)
        seconds = {"stages_1_2": round(fit_seconds, 1), "stage_3": round(time.perf_counter() - start, 1)}
        manifest = {
            "dataset_id": config.dataset_id,
            "seed": config.seed,
            "test_fraction": config.test_fraction,
            "train_per_task": config.train_per_task,
            "train_episodes": [t.episode_id for t in train],
            "test_episodes": [t.episode_id for t in test],
            "seconds": seconds,
            "written_by": package_version(),
            "recipe": recipe.to_dict(),
        }
        build = partial(_write_output, library, references, segments, signals, manifest)
        write_folder(out, build, OUTPUT_MANIFEST, "discovery output", DiscoveryError, OUTPUT_FILES, force)
    library.path = out / LIBRARY
    return model, segments, library


def _segments_and_signals(model: SkillDiscovery, train, test) -> tuple[dict, dict]:
    """Every episode's segments (training ones as fitted, held-out ones segmented) by
    episode id, and their discovery signals."""
    found = [(t, "train", seg) for t, seg in zip(train, model.segmentations_, strict=True)]
    found += [(t, "test", model.segment(t.observations, t.actions, t.task)) for t in test]
    segments, signals = {}, {}
    for t, split, seg in found:
        segments[str(t.episode_id)] = _entry(t.task, split, seg)
        signals |= _signals(t.episode_id, seg)
    return dict(sorted(segments.items(), key=lambda kv: int(kv[0]))), signals


def _write_output(library, references, segments: dict, signals: dict, manifest: dict, folder: Path) -> None:
    """The discovery output's files into `folder`, `discovery.json` last with their SHA-256."""
    library.save(folder / LIBRARY)
    references.save(folder / REFERENCES)
    (folder / SEGMENTS).write_text(json.dumps(segments))
    np.savez_compressed(folder / SIGNALS, **signals)
    files = {name: sha256(folder / name) for name in CHECKED_FILES}
    (folder / OUTPUT_MANIFEST).write_text(json.dumps(manifest | {"files": files}, indent=1))


def make_library(
    model: SkillDiscovery,
    config: DiscoverConfig,
    recipe: Recipe = KITCHEN,
    progress: bool = False,
    n_jobs: int = -1,
    references: Collection[str] = REFERENCE_POLICIES,
) -> tuple[SkillLibrary, PolicyReferences]:
    """Stage 3 on a fitted discovery: beta, LOKI-O and skill names (the library) and the
    `references` among `REFERENCE_POLICIES`; `n_jobs` trainings at a time."""
    switches = _reference_switches(references)
    data = recipe.stage3_data(model.demonstrations_)
    stage_3 = dataclasses.replace(recipe.hierarchy(), **switches)
    parts = fit_hierarchy(data, stage_3, random_state=config.seed, progress=progress, n_jobs=n_jobs)
    names = name_skills(data.observations, data.segments, kitchen_segment_name)
    library = SkillLibrary(
        env_id=ENV_ID,
        tasks=list(parts.tasks),
        skill_names=names,
        canonical_sequences={t: [int(s) for s in seq] for t, seq in model.canonical_sequences_.items()},
        scaler=data.scaler,
        termination=parts.termination,
        policy=parts.policy,
        action_positions=data.action_positions,
        initiation=parts.initiation,
        effects=parts.effects,
        written_by=package_version(),
        metadata={
            "dataset_id": config.dataset_id,
            "seed": config.seed,
            "intrinsic_skills": [int(s) for s in model.intrinsic_skills_],
            "recipe": recipe.to_dict(),
        },
    )
    references = PolicyReferences(
        tasks=list(parts.tasks),
        skill_embeddings=data.embeddings,
        embedding_policy=parts.embedding_policy,
        flat_bc=parts.flat_bc,
        paper_policy=parts.paper_policy,
        metadata={"dataset_id": config.dataset_id, "seed": config.seed},
    )
    return library, references


def _reference_switches(references: Collection[str]) -> dict[str, bool]:
    """`HierarchyConfig`'s switch of every reference policy: on for those in `references`."""
    unknown = sorted(set(references) - set(REFERENCE_POLICIES))
    if unknown:
        raise ValueError(
            f"references {unknown} are not reference policies; valid: {list(REFERENCE_POLICIES)}"
        )
    return {name: name in references for name in REFERENCE_POLICIES}


class DiscoveryError(SavedFileError):
    """A discovery output folder that cannot be used, or does not belong to the data."""


@dataclass(frozen=True)
class DiscoveryOutput:
    """A folder `discover` wrote; every reader names the dataset it expects, and is refused
    another's output (episode ids of two datasets name different episodes)."""

    root: Path

    @classmethod
    def open(cls, path: str | os.PathLike, dataset_id: str | None = None) -> DiscoveryOutput:
        output = cls(Path(path).resolve())
        manifest = output.manifest
        if dataset_id is not None and manifest.get("dataset_id") != dataset_id:
            raise DiscoveryError(
                f"{output.root} was made from {manifest.get('dataset_id')!r}, not {dataset_id!r}: its "
                "segments and signals belong to other episodes; give the output made from this dataset"
            )
        return output

    @cached_property
    def manifest(self) -> dict:
        if not self.root.is_dir():
            raise DiscoveryError(f"{self.root}: no such discovery output folder")
        return read_json(self.root / OUTPUT_MANIFEST, DiscoveryError)

    @property
    def dataset_id(self) -> str:
        return self.manifest["dataset_id"]

    @property
    def library_path(self) -> Path:
        return self.root / LIBRARY

    def _recorded(self, name: str) -> str:
        """The SHA-256 `discovery.json` keeps of `name`, one of `CHECKED_FILES`."""
        files = self.manifest.get("files")
        if not isinstance(files, dict) or not isinstance(files.get(name), str):
            raise DiscoveryError(
                f"{self.root / OUTPUT_MANIFEST}: keeps no SHA-256 of {name}; remake the output with "
                "`loki discover`"
            )
        return files[name]

    def checked(self, name: str) -> Path:
        """The path of one of `CHECKED_FILES`, after checking it against `discovery.json`."""
        check_file(self.root / name, self._recorded(name), DiscoveryError)
        return self.root / name

    def verified(self) -> SkillLibrary:
        """The library, after checking every file `discovery.json` keeps a SHA-256 of and
        loading the references: what a stage that reuses this output relies on."""
        for name in CHECKED_FILES:
            self.checked(name)
        self.references()
        return self.library()

    def library(self) -> SkillLibrary:
        self.checked(LIBRARY_MANIFEST)
        return SkillLibrary.load(self.library_path)

    def references(self) -> PolicyReferences:
        self.checked(REFERENCES_MANIFEST)
        return PolicyReferences.load(self.root / REFERENCES)

    def segments(self) -> dict:
        """Episode id (a string) -> task, split, boundaries, skills, segment embeddings."""
        return read_json(self.checked(SEGMENTS), DiscoveryError)

    def signals(self) -> dict[str, np.ndarray]:
        """ "<episode id>/<signal>" -> per-step array (entropy, code_log_probs, error, ...)."""
        return read_arrays(self.root / SIGNALS, self._recorded(SIGNALS), DiscoveryError)


#: Per-step signals of an episode (one value a step) and the step indices into them.
STEP_SIGNALS, STEP_INDICES = (
    ("entropy", "code_log_probs", "error"),
    (
        "macro_boundaries",
        "candidates",
        "refined_boundaries",
    ),
)


def check_contents(
    segments: dict, signals: dict, lengths: dict[str, int], n_skills: int, where: Path
) -> None:
    """DiscoveryError unless every episode's segments and signals fit the episode they name:
    boundaries increasing inside its `lengths[id]` steps, one skill id in 0..n_skills-1 and
    one finite embedding per segment, one signal value a step and step indices inside it
    (a hash only says a file is the one written, not that it was written for this data)."""
    for key, entry in segments.items():
        if key not in lengths:
            continue
        n, at = lengths[key], f"{where / SEGMENTS}, episode {key}"
        if not isinstance(entry, dict):
            raise DiscoveryError(f"{at}: a JSON {type(entry).__name__}, not an object")
        bounds, skills = entry.get("boundaries"), entry.get("skills")
        if not (_ints(bounds) and _ints(skills) and len(skills) == len(bounds) + 1):
            raise DiscoveryError(
                f"{at}: boundaries and skills must be integer lists, one more skill than boundaries"
            )
        if any(not 0 < b < n for b in bounds) or any(
            b >= c for b, c in zip(bounds, bounds[1:], strict=False)
        ):
            raise DiscoveryError(f"{at}: boundaries must increase inside the episode's 0..{n}, got {bounds}")
        if any(not 0 <= k < n_skills for k in skills):
            raise DiscoveryError(f"{at}: skills must be ids 0..{n_skills - 1}, got {skills}")
        embeddings = np.asarray(entry.get("embeddings"), dtype=object)
        try:
            finite = embeddings.ndim == 2 and np.isfinite(embeddings.astype(np.float64)).all()
        except (TypeError, ValueError):
            finite = False
        if not finite or len(embeddings) != len(skills):
            raise DiscoveryError(f"{at}: embeddings must be one finite vector a segment")
        for name in STEP_SIGNALS:
            values = signals.get(f"{key}/{name}")
            if values is not None and (len(values) != n or not np.isfinite(values).all()):
                raise DiscoveryError(
                    f"{where / SIGNALS}: {key}/{name} must hold {n} finite values, one a step"
                )
        for name in STEP_INDICES:
            values = signals.get(f"{key}/{name}")
            if values is not None and (values.ndim != 1 or ((values < 0) | (values >= n)).any()):
                raise DiscoveryError(f"{where / SIGNALS}: {key}/{name} must be steps inside 0..{n - 1}")


def _ints(values) -> bool:
    return isinstance(values, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in values)


def _signals(episode_id: int, seg: Segmentation) -> dict[str, np.ndarray]:
    """The per-step discovery signals of one episode, for the paper's figures in `loki view`."""
    macro = seg.macro
    out = {
        f"{episode_id}/entropy": np.asarray(macro.entropy, dtype=np.float32),
        f"{episode_id}/code_log_probs": np.asarray(macro.log_probs, dtype=np.float32),
        f"{episode_id}/macro_boundaries": np.asarray(macro.boundaries, dtype=np.int64),
        f"{episode_id}/error": np.asarray(seg.error, dtype=np.float32),
        f"{episode_id}/candidates": np.asarray(seg.candidates, dtype=np.int64),
    }
    if seg.refined is not None:
        out[f"{episode_id}/refined_boundaries"] = np.asarray(seg.refined, dtype=np.int64)
    return out


def _entry(task: str, split: str, seg: Segmentation) -> dict:
    return {
        "task": task,
        "split": split,
        "boundaries": [int(b) for b in seg.boundaries],
        "skills": [int(s) for s in seg.skills],
        "embeddings": np.round(np.asarray(seg.embeddings), 5).tolist(),
    }
