"""The skill library: one folder with everything needed to run the discovered skills.

    library.save("out/library")            # written beside, then renamed: whole or not at all
    library = SkillLibrary.load("out/library")
    a = library.act(observation, skill)     # raw observation in, raw action out
    run = SkillRun(library, skill, observation)  # skills.execution: when the skill ends

Layout (format version 3; folders of versions 1 and 2, which lack `action_positions` or
`initiation.npz`, still load):

- `manifest.json`: format version, env id, tasks the library was made from, skill ids and
  names, canonical sequence per task, normalisation statistics, hyper-parameters and the
  network shapes, skill embeddings, what the actions increment (`action_positions`, or
  null), which state dimensions each skill's policy and beta see (`skill_inputs`,
  `termination_inputs`, or null: all), how far each skill moves what it moves
  (`skill_effects`, or null), and the SHA-256 of every weight file;
- `termination.pt`, `policy.pt` (LOKI-O), `policy_embedding.pt` (LOKI-E), `flat_bc.pt`:
  plain tensor state dicts, read with `torch.load(..., weights_only=True)`, so loading never
  unpickles arbitrary objects;
- `initiation.npz` (optional): each skill's demonstrated start positions (`InitiationSets`),
  plain arrays read with `allow_pickle=False`;
- anything else the maker adds (`segments.json` and `signals.npz` from discovery).
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from skills.features import ActionPositions, TransitionScaler
from skills.initiation import InitiationSets
from skills.nets import mlp
from skills.policy import BCConfig, ChunkedActor, ConditionedPolicy, GaussianPolicyNet
from skills.termination import TerminationConfig, TerminationFunction

FORMAT_VERSION = 3
INITIATION = "initiation.npz"
MANIFEST = "manifest.json"
WEIGHTS = {
    "termination": "termination.pt",
    "policy": "policy.pt",
    "embedding_policy": "policy_embedding.pt",
    "flat_bc": "flat_bc.pt",
}


class LibraryError(ValueError):
    """A skill-library folder that cannot be used; the message names the file."""


@dataclass
class SkillLibrary:
    """Discovered skills, their termination function and low-level policies."""

    env_id: str
    tasks: list[str]
    skill_names: list[str]
    canonical_sequences: dict[str, list[int]]
    scaler: TransitionScaler
    skill_embeddings: np.ndarray
    """(K, latent) each skill's mean sequential-VAE code: LOKI-E's condition."""
    termination: TerminationFunction
    policy: ConditionedPolicy
    """LOKI-O: pi(a | s, one-hot k)."""
    embedding_policy: ConditionedPolicy | None = None
    """LOKI-E: pi(a | s, embedding of k)."""
    flat_bc: ConditionedPolicy | None = None
    """The reference: pi(a | s, one-hot task), tasks in `tasks` order."""
    metadata: dict = field(default_factory=dict)
    """Free-form provenance (dataset id, seed, episodes used, discovery settings, ...)."""
    path: Path | None = None
    action_positions: ActionPositions | None = None
    """What the actions increment, when the policies learnt relative position-target chunks."""
    input_masks: np.ndarray | None = None
    """(K, d) the normalised state dimensions skill k's policy sees (None: all); beta keeps
    its own (`termination.input_masks_`)."""
    initiation: InitiationSets | None = None
    """Where each skill was started in the demonstrations (raw positions of
    `action_positions.dims`); SkillEnv approaches them before a skill starts elsewhere."""
    effects: np.ndarray | None = None
    """(K, d) how far skill k moves each normalised state dimension it moves, on average over
    its training segments (0 for the rest); None: unknown, beta alone ends skills."""

    @property
    def n_skills(self) -> int:
        return len(self.skill_names)

    # -- run time ---------------------------------------------------------------------------

    def state(self, observation: np.ndarray) -> np.ndarray:
        """Normalised policy input for raw observations (d,) or (n, d)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        return self.scaler.states(obs).astype(np.float32)

    def skill_condition(self, skill: int | np.ndarray, embedding: bool = False) -> np.ndarray:
        skill = np.atleast_1d(np.asarray(skill, dtype=int))
        if embedding:
            return self.skill_embeddings[skill].astype(np.float32)
        return np.eye(self.n_skills, dtype=np.float32)[skill]

    def env_action(self, normalised: np.ndarray) -> np.ndarray:
        """A policy's normalised output in the env's action units, clipped to [-1, 1]."""
        return np.clip(normalised * self.scaler.act_std_ + self.scaler.act_mean_, -1.0, 1.0)

    def _check_skill(self, skill: int) -> None:
        if not 0 <= int(skill) < self.n_skills:
            raise ValueError(f"skill {skill} is not in this library; valid ids are 0..{self.n_skills - 1}")

    def act(self, observation: np.ndarray, skill: int, embedding: bool = False) -> np.ndarray:
        """pi's mean action for one raw observation, in the env's action units, clipped to [-1, 1]."""
        self._check_skill(skill)
        policy = self.embedding_policy if embedding else self.policy
        if policy is None:
            raise LibraryError("this library has no embedding-conditioned policy (LOKI-E)")
        state = self._skill_state(observation, skill)
        return self.env_action(policy.act(state, self.skill_condition(skill, embedding))[0])

    def actor(self, skill: int, embedding: bool = False) -> Callable[[np.ndarray], np.ndarray]:
        """A stateful controller running `skill` from now on: raw observation -> raw action.

        With an action-chunking policy it ensembles the overlapping chunks over time, so
        make a new one whenever a skill starts."""
        self._check_skill(skill)
        policy = self.embedding_policy if embedding else self.policy
        if policy is None:
            raise LibraryError("this library has no embedding-conditioned policy (LOKI-E)")
        return self._controller(policy, self.skill_condition(skill, embedding), skill)

    def flat_bc_actor(self, task: str) -> Callable[[np.ndarray], np.ndarray]:
        """The flat BC reference for `task`, run exactly as `actor` runs a skill."""
        if self.flat_bc is None:
            raise LibraryError("this library has no flat BC policy")
        if task not in self.tasks:
            raise ValueError(f"flat BC knows the tasks {self.tasks}, not {task!r}")
        onehot = np.eye(len(self.tasks), dtype=np.float32)[self.tasks.index(task)]
        return self._controller(self.flat_bc, onehot)

    def _skill_state(self, observation: np.ndarray, skill: int | None) -> np.ndarray:
        """The policy input for `skill` (None: the flat reference, which sees everything)."""
        state = self.state(observation)
        if skill is None or self.input_masks is None:
            return state
        return state * self.input_masks[skill]

    def _controller(
        self, policy: ConditionedPolicy, condition: np.ndarray, skill: int | None = None
    ) -> Callable:
        ensemble = ChunkedActor(policy)
        positions = self.action_positions

        def control(observation: np.ndarray) -> np.ndarray:
            position = None if positions is None else positions.normalised(observation, self.scaler)[0]
            return self.env_action(ensemble(self._skill_state(observation, skill), condition, position))

        return control

    def approach_goal(self, observation: np.ndarray, skill: int, radius: float) -> np.ndarray | None:
        """The demonstrated start of `skill` nearest to the robot, when every one is farther than
        `radius` (joint-space distance of the raw positions); None when the robot is already
        near one, or the library keeps no starts."""
        self._check_skill(skill)
        if self.initiation is None or self.action_positions is None:
            return None
        position = np.asarray(observation, dtype=np.float64)[list(self.action_positions.dims)]
        if self.initiation.distance(position, skill) <= radius:
            return None
        return self.initiation.nearest(position, skill)

    def beta(self, observation: np.ndarray, skill: int) -> float:
        self._check_skill(skill)
        return float(self.termination.probability(self.state(observation), skill)[0])

    def effect_share(self, start: np.ndarray, observation: np.ndarray, skill: int) -> float:
        """How much of its usual effect `skill` has made since the raw observation `start`:
        the summed |change| of the dimensions it moves over their summed mean move in its
        training segments (inf when the library has no effects or the skill moves nothing)."""
        self._check_skill(skill)
        if self.effects is None or not self.effects[skill].any():
            return float("inf")
        own = np.flatnonzero(self.effects[skill])  # among the kept dims; normalising is affine
        raw = self.scaler.keep_[own]
        moved = np.abs(np.asarray(observation)[raw] - np.asarray(start)[raw]) / self.scaler.obs_std_[own]
        return float(moved.sum() / self.effects[skill][own].sum())

    def skill_id(self, name: str) -> int:
        """The id of the skill called `name`; the error lists the names the library has."""
        if name not in self.skill_names:
            raise ValueError(f"no skill named {name!r}; this library has {self.skill_names}")
        return self.skill_names.index(name)

    # -- files ------------------------------------------------------------------------------

    def save(
        self,
        path: str | os.PathLike,
        extra_files: dict[str, str] | None = None,
        extra_arrays: dict[str, dict[str, np.ndarray]] | None = None,
    ) -> Path:
        """Write the library folder atomically (built beside `path`, then swapped into place).

        `path` must be new or hold a skill library already (a folder with `manifest.json`):
        anything else there is the user's, and is never replaced."""
        out = Path(path).resolve()
        check_writable(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
        staging.chmod(0o755)
        try:
            hashes = {}
            for attr, filename in WEIGHTS.items():
                est = getattr(self, attr)
                if est is None:
                    continue
                torch.save(est.net_.state_dict(), staging / filename)
                hashes[filename] = _sha256(staging / filename)
            if self.initiation is not None:
                np.savez_compressed(staging / INITIATION, **self.initiation.to_arrays())
                hashes[INITIATION] = _sha256(staging / INITIATION)
            for filename, text in (extra_files or {}).items():
                (staging / filename).write_text(text)
            for filename, arrays in (extra_arrays or {}).items():
                np.savez_compressed(staging / filename, **arrays)  # read back with allow_pickle=False
            (staging / MANIFEST).write_text(json.dumps(self._manifest(hashes), indent=1))
            _replace(staging, out)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        self.path = out
        return out

    def _manifest(self, hashes: dict[str, str]) -> dict:
        state_dim = len(self.scaler.keep_)
        return {
            "format_version": FORMAT_VERSION,
            "env_id": self.env_id,
            "tasks": list(self.tasks),
            "skills": [{"id": i, "name": n} for i, n in enumerate(self.skill_names)],
            "canonical_sequences": {t: [int(s) for s in seq] for t, seq in self.canonical_sequences.items()},
            "normalisation": self.scaler.to_dict(),
            "skill_embeddings": np.asarray(self.skill_embeddings).tolist(),
            "shapes": {"state": state_dim, "action": len(self.scaler.act_mean_)},
            "action_positions": None if self.action_positions is None else self.action_positions.to_dict(),
            "skill_inputs": _rows(self.input_masks),
            "termination_inputs": _rows(getattr(self.termination, "input_masks_", None)),
            "skill_effects": None if self.effects is None else np.asarray(self.effects).tolist(),
            "hyper_parameters": {
                "termination": self.termination.hyper_parameters(),
                "policy": self.policy.hyper_parameters(),
            },
            "metadata": self.metadata,
            "files": hashes,
        }

    @staticmethod
    def made_from(path: str | os.PathLike) -> str | None:
        """The dataset id in a library folder's manifest (None if it has none or is unreadable)."""
        try:
            return json.loads((Path(path) / MANIFEST).read_text()).get("metadata", {}).get("dataset_id")
        except (OSError, ValueError, AttributeError):
            return None

    @classmethod
    def load(cls, path: str | os.PathLike) -> SkillLibrary:
        """Read a library folder; any problem raises `LibraryError` naming the file."""
        root = Path(path)
        manifest_path = root / MANIFEST
        if not root.is_dir():
            raise LibraryError(f"{root}: no such skill-library folder")
        if not manifest_path.is_file():
            raise LibraryError(f"{manifest_path}: missing; a skill library holds {MANIFEST} and weight files")
        try:
            m = json.loads(manifest_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise LibraryError(f"{manifest_path}: not valid JSON ({error})") from None
        version = m.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION:
            raise LibraryError(
                f"{manifest_path}: format version {version!r} is newer than this loki-gym reads "
                f"({FORMAT_VERSION}); upgrade loki-gym or remake the library"
            )
        try:
            scaler = TransitionScaler.from_dict(m["normalisation"])
            names = [s["name"] for s in sorted(m["skills"], key=lambda s: s["id"])]
            hp = m["hyper_parameters"]
            n_state, n_action = int(m["shapes"]["state"]), int(m["shapes"]["action"])
            embeddings = np.asarray(m["skill_embeddings"], dtype=np.float64)
            files = dict(m["files"])
            positions = m.get("action_positions")
            action_positions = None if positions is None else ActionPositions.from_dict(positions)
            input_masks, termination_masks, effects = (
                None if m.get(key) is None else np.asarray(m[key], dtype=np.float32)
                for key in ("skill_inputs", "termination_inputs", "skill_effects")
            )
        except (KeyError, TypeError, ValueError) as error:
            raise LibraryError(f"{manifest_path}: malformed ({type(error).__name__}: {error})") from None
        n_skills, n_tasks = len(names), len(m["tasks"])
        for key, masks in (
            ("skill_inputs", input_masks),
            ("termination_inputs", termination_masks),
            ("skill_effects", effects),
        ):
            if masks is not None and masks.shape != (n_skills, n_state):
                raise LibraryError(
                    f"{manifest_path}: {key} is {masks.shape}, not (skills, state dims) {(n_skills, n_state)}"
                )

        def weights(filename: str, net: torch.nn.Module) -> torch.nn.Module:
            file = root / filename
            if not file.is_file():
                raise LibraryError(f"{file}: missing (listed in {MANIFEST})")
            if _sha256(file) != files[filename]:
                raise LibraryError(f"{file}: corrupted (its SHA-256 differs from the one in {MANIFEST})")
            try:
                state = torch.load(file, weights_only=True, map_location="cpu")
                net.load_state_dict(state)
            except Exception as error:  # torch raises several types for bad or mismatched files
                raise LibraryError(f"{file}: cannot be loaded into the network ({error})") from None
            return net.eval()

        if WEIGHTS["policy"] not in files or WEIGHTS["termination"] not in files:
            raise LibraryError(f"{manifest_path}: lists no {WEIGHTS['policy']} or {WEIGHTS['termination']}")
        term_hp = {k: v for k, v in hp["termination"].items() if k != "random_state"}
        termination = TerminationFunction(_config(TerminationConfig, term_hp, manifest_path, "termination"))
        termination.n_skills_ = n_skills
        termination.input_masks_ = termination_masks
        n_in = n_state + (n_skills if termination.config.conditioned else 0)
        termination.net_ = weights(
            WEIGHTS["termination"], mlp(n_in, 1, termination.config.hidden, termination.config.layers)
        )
        bc = _config(
            BCConfig, {k: v for k, v in hp["policy"].items() if k != "random_state"}, manifest_path, "policy"
        )

        def policy(filename: str, n_condition: int) -> ConditionedPolicy | None:
            if filename not in files:
                return None
            p = ConditionedPolicy(bc)
            p.net_ = weights(filename, GaussianPolicyNet(n_state, n_condition, n_action, bc))
            p.relative_ = action_positions is not None  # fit_hierarchy gives every policy the positions
            return p

        initiation = None
        if INITIATION in files:
            file = root / INITIATION
            if not file.is_file() or _sha256(file) != files[INITIATION]:
                raise LibraryError(f"{file}: missing or corrupted (its SHA-256 differs from {MANIFEST})")
            try:
                with np.load(file, allow_pickle=False) as arrays:
                    initiation = InitiationSets.from_arrays(arrays, n_skills)
            except (OSError, KeyError, ValueError) as error:
                raise LibraryError(f"{file}: not valid initiation sets ({error})") from None
            if action_positions is None or initiation.positions.shape[1] != len(action_positions.dims):
                raise LibraryError(f"{file}: needs action_positions with one dim per position column")
        return cls(
            env_id=m["env_id"],
            tasks=list(m["tasks"]),
            skill_names=names,
            canonical_sequences={t: [int(s) for s in seq] for t, seq in m["canonical_sequences"].items()},
            scaler=scaler,
            skill_embeddings=embeddings,
            termination=termination,
            policy=policy(WEIGHTS["policy"], n_skills),
            embedding_policy=policy(WEIGHTS["embedding_policy"], embeddings.shape[1]),
            flat_bc=policy(WEIGHTS["flat_bc"], n_tasks),
            metadata=dict(m.get("metadata", {})),
            path=root.resolve(),
            action_positions=action_positions,
            input_masks=input_masks,
            initiation=initiation,
            effects=effects,
        )


def _rows(masks: np.ndarray | None) -> list | None:
    """A 0/1 mask per skill as JSON rows (None stays null)."""
    return None if masks is None else np.asarray(masks, dtype=int).tolist()


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_writable(out: Path) -> None:
    """Raise `LibraryError` unless `out` is free or a skill-library folder that may be replaced."""
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir() or out.is_symlink():
        raise LibraryError(f"{out}: exists and is not a folder; give a new path or a skill-library folder")
    if not (out / MANIFEST).is_file() and any(out.iterdir()):
        raise LibraryError(
            f"{out}: holds files but no {MANIFEST}, so it is not a skill library and will not be "
            "replaced; give a new path, an empty folder or an existing skill-library folder"
        )


def _replace(staging: Path, out: Path) -> None:
    """Move `staging` to `out`; an existing folder is swapped out in one step, so that there
    is never a moment without a library at `out`, and then removed."""
    if not out.exists():
        staging.rename(out)
        return
    _exchange(staging, out)  # now `staging` holds the old library
    shutil.rmtree(staging, ignore_errors=True)


def _exchange(a: Path, b: Path) -> None:
    """Swap two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`); where the system has no
    such call, fall back to two renames, which leave a moment with neither."""
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is not None:
        at_fdcwd, rename_exchange = -100, 2
        if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
        errno = ctypes.get_errno()
        if errno not in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: the file system cannot swap
            raise OSError(errno, os.strerror(errno), str(b))
    old = a.with_name(f"{a.name}-old")
    b.rename(old)
    a.rename(b)
    old.rename(a)


def _config(kind: type, values: dict, manifest_path: Path, section: str):
    """A config dataclass from the manifest's hyper-parameters; unknown keys name the file."""
    known = {f.name for f in fields(kind)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise LibraryError(
            f"{manifest_path}: hyper_parameters.{section} has {unknown}, which this version of "
            f"{kind.__name__} does not know (it knows {sorted(known)}); was the library written by "
            "a newer loki-gym?"
        )
    return kind(**values)
