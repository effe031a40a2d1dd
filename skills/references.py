"""The policies a skill library is compared with, kept apart from the library itself.

LOKI-E (the low-level policy conditioned on each skill's mean embedding instead of its id)
and flat BC (one policy conditioned on the task, no skills) are the paper's Table I
references; the paper's policy (LOKI-O trained as the paper does: one action a step, no
context swap) is the reference for the paper's execution. `SkillEnv` never runs them, so
they are not part of the runtime library; they are trained on the same steps and
normalisation and saved beside discovery's other outputs.

    refs = PolicyReferences.load("out/discovery/references")
    refs.embedding_actions(library, states, skill_ids)    # LOKI-E, normalised in and out
    control = refs.flat_bc_actor(library, "MKSH")          # raw observation -> raw action
    paper = refs.paper_library(library)                    # the library with the paper's policy
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from skills.policy import ConditionedPolicy
from skills.saving import SavedFileError, read_json, read_tensors, write_folder, write_tensors

MANIFEST = "references.json"
FILES = {
    "embedding_policy": "policy_embedding.pt",
    "flat_bc": "flat_bc.pt",
    "paper_policy": "policy_paper.pt",
}


@dataclass
class PolicyReferences:
    """LOKI-E, flat BC and the paper's policy for one skill library."""

    tasks: list[str]
    """Flat BC's tasks, in the order of its one-hot condition."""
    skill_embeddings: np.ndarray
    """(K, latent) each skill's mean sequence-VAE code: LOKI-E's condition."""
    embedding_policy: ConditionedPolicy | None = None
    flat_bc: ConditionedPolicy | None = None
    paper_policy: ConditionedPolicy | None = None
    metadata: dict = field(default_factory=dict)
    """Provenance: the dataset id they were trained on."""

    def embedding_actions(self, library, states: np.ndarray, skills: np.ndarray) -> np.ndarray:
        """LOKI-E's mean actions (n, A) for normalised states (n, d) and skill ids (n,)."""
        if self.embedding_policy is None:
            raise SavedFileError("these references hold no LOKI-E policy")
        condition = self.skill_embeddings[np.asarray(skills, dtype=int)].astype(np.float32)
        return self.embedding_policy.act(states, condition)

    def flat_bc_condition(self, task: str, n: int = 1) -> np.ndarray:
        """(n, n_tasks) flat BC's one-hot condition for `task`."""
        if task not in self.tasks:
            raise ValueError(f"flat BC knows the tasks {self.tasks}, not {task!r}")
        return np.repeat(np.eye(len(self.tasks), dtype=np.float32)[[self.tasks.index(task)]], n, axis=0)

    def flat_bc_actor(self, library, task: str) -> Callable[[np.ndarray], np.ndarray]:
        """Flat BC for `task`, run exactly as the library runs a skill."""
        if self.flat_bc is None:
            raise SavedFileError("these references hold no flat BC policy")
        return library.controller(self.flat_bc, self.flat_bc_condition(task)[0])

    def paper_library(self, library):
        """`library` with the paper's policy in place of its own (same skills, beta, starts)."""
        if self.paper_policy is None:
            raise SavedFileError("these references hold no paper's policy (they were made without it)")
        return dataclasses.replace(library, policy=self.paper_policy)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the folder atomically (new, empty, or references already)."""

        def build(folder: Path) -> None:
            components = {}
            for name, filename in FILES.items():
                policy = getattr(self, name)
                if policy is not None:
                    entry, tensors = policy.to_saved()
                    digest = write_tensors(folder / filename, tensors)
                    components[name] = entry | {"file": filename, "sha256": digest}
            manifest = {
                "tasks": list(self.tasks),
                "skill_embeddings": np.asarray(self.skill_embeddings).tolist(),
                "components": components,
                "metadata": self.metadata,
            }
            (folder / MANIFEST).write_text(json.dumps(manifest, indent=1))

        files = {MANIFEST, *FILES.values()}
        return write_folder(Path(path), build, MANIFEST, "policy references", contents=files)

    @classmethod
    def load(cls, path: str | os.PathLike) -> PolicyReferences:
        root = Path(path)
        m = read_json(root / MANIFEST)
        try:
            for name, entry in m["components"].items():
                if FILES.get(name) != entry["file"]:
                    raise ValueError(f"component {name!r} names file {entry['file']!r}; known: {FILES}")
            if not np.isfinite(np.asarray(m["skill_embeddings"], dtype=np.float64)).all():
                raise ValueError("skill_embeddings hold NaN or inf")
            policies = {
                name: ConditionedPolicy.from_saved(entry, read_tensors(root / entry["file"], entry["sha256"]))
                for name, entry in m["components"].items()
            }
            return cls(
                tasks=list(m["tasks"]),
                skill_embeddings=np.asarray(m["skill_embeddings"], dtype=np.float64),
                embedding_policy=policies.get("embedding_policy"),
                flat_bc=policies.get("flat_bc"),
                paper_policy=policies.get("paper_policy"),
                metadata=dict(m.get("metadata", {})),
            )
        except SavedFileError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            raise SavedFileError(f"{root / MANIFEST}: malformed ({type(error).__name__}: {error})") from None
