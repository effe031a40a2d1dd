"""The skill library: one folder with what is needed to run the discovered skills, no more.

    library.save("out/library")            # built beside, then swapped in: whole or not at all
    library = SkillLibrary.load("out/library")
    a = library.act(observation, skill)     # raw observation in, raw action out
    run = SkillRun(library, skill, observation)   # skills.execution: when the skill ends

Layout (format version 5):

- `manifest.json`: format version, the package that wrote it, env id, the tasks the library
  was made from, skill ids and names, canonical sequence per task, normalisation, what the
  actions increment (`action_positions`, or null), how far each skill moves what it moves
  (`skill_effects`, or null), free-form `metadata` (dataset id, seed, the recipe), and one
  entry per component: its settings and fitted sizes, its file and that file's SHA-256;
- `termination.pt`, `policy.pt`: beta and LOKI-O, plain tensor dicts read with
  `weights_only=True`, so loading never unpickles objects;
- `initiation.npz` (optional): each skill's demonstrated start positions, read with
  `allow_pickle=False`.

Each component saves and restores itself (`to_saved`/`from_saved`), so a new fitted
attribute changes that component's entry, not the format.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skills.features import ActionPositions, TransitionScaler
from skills.initiation import InitiationSets
from skills.policy import ChunkedActor, ConditionedPolicy
from skills.saving import (
    SavedFileError,
    read_arrays,
    read_json,
    read_tensors,
    write_arrays,
    write_folder,
    write_tensors,
)
from skills.termination import TerminationFunction

FORMAT_VERSION = 5
MANIFEST = "manifest.json"
TERMINATION, POLICY, INITIATION = "termination.pt", "policy.pt", "initiation.npz"
#: Every file a library folder may hold.
LIBRARY_FILES = {MANIFEST, TERMINATION, POLICY, INITIATION}


def _object(manifest: dict, key: str) -> dict:
    """`manifest[key]`, which must be a JSON object."""
    value = manifest[key]
    if not isinstance(value, dict):
        raise TypeError(f"{key} is a JSON {type(value).__name__}, not an object")
    return value


def _skill_id(value) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise TypeError(f"a skill id is an integer, not {value!r}")
    return value


def _one_thread_after_fork() -> None:
    """A process forked after torch or scikit-learn ran a parallel op inherits their OpenMP
    pools without the pools' threads, and its next parallel op (loading a library, a policy
    step, a nearest-start query) waits for them for ever; a forked child of a process with a
    library therefore runs those pools on one thread (the parent is untouched; spawned
    processes start afresh)."""
    import sys

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


os.register_at_fork(after_in_child=_one_thread_after_fork)


class LibraryError(SavedFileError):
    """A skill-library folder that cannot be used; the message names the file."""


@dataclass
class SkillLibrary:
    """Discovered skills, their termination function and low-level policy."""

    env_id: str
    tasks: list[str]
    skill_names: list[str]
    canonical_sequences: dict[str, list[int]]
    scaler: TransitionScaler
    termination: TerminationFunction
    policy: ConditionedPolicy
    """LOKI-O: pi(a | s, one-hot k)."""
    metadata: dict = field(default_factory=dict)
    """Free-form provenance (dataset id, seed, the recipe, ...)."""
    path: Path | None = None
    action_positions: ActionPositions | None = None
    """What the actions increment, when the policy learnt relative position-target chunks."""
    initiation: InitiationSets | None = None
    """Where each skill was started in the demonstrations (raw positions of
    `action_positions.dims`); SkillEnv approaches them before a skill starts elsewhere."""
    effects: np.ndarray | None = None
    """(K, d) how far skill k moves each normalised state dimension it moves, on average over
    its training segments (0 for the rest); None: unknown, beta alone ends skills."""
    written_by: str = "unnamed"
    """The application and version that made the library, stamped into its manifest."""

    @property
    def n_skills(self) -> int:
        return len(self.skill_names)

    # -- run time ---------------------------------------------------------------------------

    def state(self, observation: np.ndarray) -> np.ndarray:
        """Normalised policy input for raw observations (d,) or (n, d)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        return self.scaler.states(obs).astype(np.float32)

    def skill_condition(self, skill: int | np.ndarray) -> np.ndarray:
        """(n, K) one-hot rows of skill ids: LOKI-O's condition."""
        return np.eye(self.n_skills, dtype=np.float32)[np.atleast_1d(np.asarray(skill, dtype=int))]

    def env_action(self, normalised: np.ndarray) -> np.ndarray:
        """A policy's normalised output in the env's action units, clipped to [-1, 1]."""
        return np.clip(normalised * self.scaler.act_std_ + self.scaler.act_mean_, -1.0, 1.0)

    def _check_skill(self, skill: int) -> None:
        if not 0 <= int(skill) < self.n_skills:
            raise ValueError(f"skill {skill} is not in this library; valid ids are 0..{self.n_skills - 1}")

    def act(self, observation: np.ndarray, skill: int) -> np.ndarray:
        """pi's mean action for one raw observation, in the env's action units, clipped to [-1, 1]."""
        self._check_skill(skill)
        return self.env_action(self.policy.act(self.state(observation), self.skill_condition(skill))[0])

    def actor(self, skill: int) -> Callable[[np.ndarray], np.ndarray]:
        """A stateful controller running `skill` from now on: raw observation -> raw action.

        With an action-chunking policy it ensembles the overlapping chunks over time, so
        make a new one whenever a skill starts."""
        self._check_skill(skill)
        return self.controller(self.policy, self.skill_condition(skill)[0])

    def controller(self, policy: ConditionedPolicy, condition: np.ndarray) -> Callable:
        """Any policy trained on this library's normalisation, run as `actor` runs a skill:
        raw observation -> raw action, chunks ensembled (the flat BC reference uses it)."""
        ensemble = ChunkedActor(policy)
        dims = per_unit = None
        if self.action_positions is not None:  # `ActionPositions.normalised`, checked once
            self.action_positions.check(self.scaler)
            dims = np.asarray(self.action_positions.dims)
            per_unit = 1.0 / (self.action_positions.scale * self.scaler.act_std_)

        def control(observation: np.ndarray) -> np.ndarray:
            observation = np.asarray(observation, dtype=np.float64)
            position = None if dims is None else observation[dims] * per_unit
            return self.env_action(ensemble(self.state(observation), condition, position))

        return control

    def approach_goal(self, skill: int, observation: np.ndarray | None = None) -> np.ndarray | None:
        """Where the robot goes before `skill` runs from the raw `observation`: the most
        typical demonstrated start of the context nearest it (raw joint positions,
        `InitiationSets.goal`); None when the library keeps no starts."""
        self._check_skill(skill)
        if self.initiation is None or self.action_positions is None:
            return None
        here = None if observation is None else np.asarray(observation)[list(self.action_positions.dims)]
        return self.initiation.goal(skill, here)

    def beta_for(self, skill: int) -> Callable[[np.ndarray], float]:
        """beta(s, k) of one skill for raw observations, with the skill's mask and one-hot
        folded into the net in numpy: made once when a skill starts, called every step."""
        self._check_skill(skill)
        probability = self.termination.probability_for(int(skill))
        return lambda observation: probability(self.state(observation)[0])

    def beta(self, observation: np.ndarray, skill: int) -> float:
        """beta(s, k) for one raw observation."""
        return self.beta_for(skill)(observation)

    def effect_share_for(self, skill: int, start: np.ndarray) -> Callable[[np.ndarray], float]:
        """How much of its usual effect `skill` has made since the raw observation `start`, for
        raw observations: the summed |change| of the dimensions it moves over their summed mean
        move in its training segments (inf when the library has no effects or the skill moves
        nothing). Made once when a skill starts, called every step."""
        self._check_skill(skill)
        if self.effects is None or not self.effects[skill].any():
            return lambda observation: float("inf")
        raw, weights = self._effect_weights(int(skill))
        before = np.asarray(start)[raw]
        return lambda observation: float(np.abs(np.asarray(observation)[raw] - before) @ weights)

    def effect_share(self, start: np.ndarray, observation: np.ndarray, skill: int) -> float:
        """`effect_share_for(skill, start)` at one raw observation."""
        return self.effect_share_for(skill, start)(observation)

    def _effect_weights(self, skill: int) -> tuple[np.ndarray, np.ndarray]:
        """The raw dims `skill` moves and the weight of each one's |change| in `effect_share`."""
        own = np.flatnonzero(self.effects[skill])  # among the kept dims; normalising is affine
        return self.scaler.keep_[own], 1.0 / (self.scaler.obs_std_[own] * self.effects[skill][own].sum())

    def skill_id(self, name: str) -> int:
        """The id of the skill called `name`; the error lists the names the library has."""
        if name not in self.skill_names:
            raise ValueError(f"no skill named {name!r}; this library has {self.skill_names}")
        return self.skill_names.index(name)

    # -- files ------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write the library folder atomically. `path` must be new, empty or hold a skill
        library already (a folder with `manifest.json`): anything else is never replaced."""

        def build(folder: Path) -> None:
            components = {}
            for name, est, filename in (
                ("termination", self.termination, TERMINATION),
                ("policy", self.policy, POLICY),
            ):
                entry, tensors = est.to_saved()
                components[name] = entry | {
                    "file": filename,
                    "sha256": write_tensors(folder / filename, tensors),
                }
            if self.initiation is not None:
                digest = write_arrays(folder / INITIATION, self.initiation.to_arrays())
                components["initiation"] = {"file": INITIATION, "sha256": digest}
            (folder / MANIFEST).write_text(json.dumps(_manifest(self, components), indent=1))

        self.path = write_folder(Path(path), build, MANIFEST, "skill library", LibraryError, LIBRARY_FILES)
        return self.path

    @classmethod
    def load(cls, path: str | os.PathLike) -> SkillLibrary:
        """Read a library folder; any problem raises `LibraryError` naming the file."""
        root = Path(path)
        if not root.is_dir():
            raise LibraryError(f"{root}: no such skill-library folder")
        manifest_path = root / MANIFEST
        m = read_json(manifest_path, LibraryError)
        found = m.get("format_version")
        if found != FORMAT_VERSION:
            raise LibraryError(
                f"{manifest_path}: format version {found!r}, but version {FORMAT_VERSION} is read here: "
                f"remake the library, or read it with what wrote it ({m.get('written_by', 'unknown')})"
            )
        try:
            library = _from_manifest(m, root)
        except LibraryError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as error:
            raise LibraryError(f"{manifest_path}: malformed ({type(error).__name__}: {error})") from None
        return library


def _manifest(library: SkillLibrary, components: dict) -> dict:
    """The manifest of `library` whose saved components are `components`."""
    return {
        "format_version": FORMAT_VERSION,
        "written_by": library.written_by,
        "env_id": library.env_id,
        "tasks": list(library.tasks),
        "skills": [{"id": i, "name": n} for i, n in enumerate(library.skill_names)],
        "canonical_sequences": {t: [int(s) for s in seq] for t, seq in library.canonical_sequences.items()},
        "normalisation": library.scaler.to_dict(),
        "action_positions": None if library.action_positions is None else library.action_positions.to_dict(),
        "skill_effects": None if library.effects is None else np.asarray(library.effects).tolist(),
        "components": components,
        "metadata": library.metadata,
    }


def _from_manifest(m: dict, root: Path) -> SkillLibrary:
    """The library a manifest `m` read from the folder `root` describes, its files checked."""
    scaler = TransitionScaler.from_dict(m["normalisation"])
    names = _skill_names(m)
    n_skills, n_state = len(names), len(scaler.keep_)
    sequences = _canonical_sequences(m, n_skills)
    components = _components(m)

    def tensors(name: str) -> dict:
        entry = components[name]
        return read_tensors(root / entry["file"], entry["sha256"], LibraryError)

    termination = TerminationFunction.from_saved(components["termination"], tensors("termination"))
    policy = ConditionedPolicy.from_saved(components["policy"], tensors("policy"))
    if termination.n_skills_ != n_skills or policy.net_.n_input != n_state + n_skills:
        raise ValueError(f"beta and the policy are not sized for {n_skills} skills of {n_state} state dims")
    initiation = None
    if "initiation" in components:
        entry = components["initiation"]
        arrays = read_arrays(root / entry["file"], entry["sha256"], LibraryError)
        initiation = InitiationSets.from_arrays(arrays, n_skills)
    positions = m.get("action_positions")
    action_positions = None if positions is None else ActionPositions.from_dict(positions)
    if initiation is not None and (
        action_positions is None or initiation.positions.shape[1] != len(action_positions.dims)
    ):
        raise ValueError(f"{INITIATION} needs action_positions with one dim per position column")
    effects = None if m.get("skill_effects") is None else np.asarray(m["skill_effects"], dtype=np.float32)
    if effects is not None and effects.shape != (n_skills, n_state):
        raise ValueError(f"skill_effects is {effects.shape}, not (skills, state dims) {(n_skills, n_state)}")
    if effects is not None and not (np.isfinite(effects).all() and (effects >= 0).all()):
        raise ValueError("skill_effects must be finite and >= 0")
    return SkillLibrary(
        env_id=m["env_id"],
        tasks=list(m["tasks"]),
        skill_names=names,
        canonical_sequences=sequences,
        scaler=scaler,
        termination=termination,
        policy=policy,
        metadata=dict(m.get("metadata", {})),
        path=root.resolve(),
        action_positions=action_positions,
        initiation=initiation,
        effects=effects,
        written_by=str(m.get("written_by", "unknown")),
    )


def _skill_names(m: dict) -> list[str]:
    """The manifest's skill names in id order: ids 0..K-1 each once, names distinct."""
    names = [s["name"] for s in sorted(m["skills"], key=lambda s: s["id"])]
    if sorted(s["id"] for s in m["skills"]) != list(range(len(names))):
        raise ValueError(f"skill ids must be 0..{len(names) - 1}, each once")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"skill names must be distinct, non-empty strings; {repeated or names} are not")
    return names


def _canonical_sequences(m: dict, n_skills: int) -> dict[str, list[int]]:
    """Every task's sequence: known skill ids, one at least."""
    sequences = {t: [_skill_id(s) for s in seq] for t, seq in _object(m, "canonical_sequences").items()}
    bad = sorted({s for seq in sequences.values() for s in seq if not 0 <= s < n_skills})
    if bad:
        raise ValueError(f"canonical sequences name skills {bad}; the library has 0..{n_skills - 1}")
    empty = sorted(t for t, seq in sequences.items() if not seq)
    if empty:
        raise ValueError(f"canonical sequences of {empty} are empty; every task needs one skill at least")
    return sequences


def _components(m: dict) -> dict[str, dict]:
    """The manifest's component entries: each names its format's file and a SHA-256; beta
    and the policy are there."""
    components = _object(m, "components")
    expected = {"termination": TERMINATION, "policy": POLICY, "initiation": INITIATION}
    for name, entry in components.items():
        if not isinstance(entry, dict):
            raise TypeError(f"component {name!r} is a JSON {type(entry).__name__}, not an object")
        if expected.get(name) != entry.get("file"):
            found = entry.get("file")
            raise ValueError(f"component {name!r} names file {found!r}; a library has {expected}")
        if not isinstance(entry.get("sha256"), str):
            raise ValueError(f"component {name!r} has no sha256 string")
    missing = sorted({"termination", "policy"} - set(components))
    if missing:
        raise ValueError(f"components lack {missing}")
    return components
