"""A saved high-level policy: which skill to run next, from SkillEnv's observation.

A folder holding `policy.json` (the settings: algorithm, network sizes, the library it was
trained over, the tasks it trained on) and `q_net.pt` (the Q-network's weights, loaded with
`weights_only=True`). stable-baselines3's own zip holds pickled objects; this folder holds
none, so loading it never runs code from it.

    HighLevelPolicy.from_dqn(model, library, trained_on).save("out/high_level/policy")
    policy = HighLevelPolicy.load("out/high_level/policy")
    skill = policy.act(obs)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from loki_gym.kitchen import OBS_DIM, SUBTASKS
from loki_gym.writing import write_folder
from skills.saving import SavedFileError, read_json, read_tensors, sha256, write_tensors

FORMAT = 1
FILES = {"policy.json", "q_net.pt"}
#: Bounds on what `policy.json` may ask for (a layer's units, the layers), checked before
#: anything is allocated.
MAX_UNITS, MAX_LAYERS = 4096, 8
#: What SkillEnv's observation holds: the kitchen's, then which subtasks are still to do.
SKILL_ENV_OBSERVATION = OBS_DIM + len(SUBTASKS)


def _mlp(n_inputs: int, net_arch: list[int], n_actions: int) -> nn.Sequential:
    """SB3's `create_mlp` layout with ReLU (its DQN default), so its weights load as they are."""
    layers: list[nn.Module] = []
    for size in net_arch:
        layers += [nn.Linear(n_inputs, size), nn.ReLU()]
        n_inputs = size
    return nn.Sequential(*layers, nn.Linear(n_inputs, n_actions))


@dataclass
class HighLevelPolicy:
    """Greedy in a Q-network over the skills of one library."""

    q_net: nn.Sequential
    settings: dict
    """algorithm, observation_dim, n_actions, net_arch, library (its manifest's SHA-256 and
    skill names), trained_on (the tasks), and whatever the trainer recorded."""

    @classmethod
    def from_dqn(cls, model, library, trained_on, **recorded) -> HighLevelPolicy:
        """The greedy policy of a trained stable-baselines3 `DQN` over `library`'s skills."""
        net_arch = [m.out_features for m in model.q_net.q_net if isinstance(m, nn.Linear)][:-1]
        n_in, n_out = model.observation_space.shape[0], int(model.action_space.n)
        q_net = _mlp(n_in, net_arch, n_out)
        q_net.load_state_dict(model.q_net.q_net.state_dict())
        settings = {
            "format": FORMAT,
            "algorithm": "DQN",
            "observation_dim": n_in,
            "n_actions": n_out,
            "net_arch": net_arch,
            "library": {
                "manifest_sha256": sha256(Path(library.path) / "manifest.json"),
                "skill_names": list(library.skill_names),
            },
            "trained_on": [list(t) for t in trained_on],
        } | recorded
        return cls(q_net.eval(), settings)

    def act(self, observation: np.ndarray) -> int:
        """The skill with the highest Q-value for one SkillEnv observation."""
        obs = np.asarray(observation, dtype=np.float32).reshape(-1)
        if obs.shape != (self.settings["observation_dim"],):
            raise ValueError(
                f"observation must have {self.settings['observation_dim']} values, got {obs.shape}"
            )
        with torch.no_grad():
            return int(self.q_net(torch.from_numpy(obs)).argmax())

    def check_library(self, library) -> None:
        """Refuse a library other than the one the policy chose skills of, or a policy that
        does not fit it or SkillEnv's observation."""
        mine = self.settings["library"]
        theirs = sha256(Path(library.path) / "manifest.json")
        if theirs != mine["manifest_sha256"]:
            raise ValueError(
                f"this high-level policy was trained over another skill library (skills "
                f"{mine['skill_names']}); {library.path} has {library.skill_names}"
            )
        if self.settings["n_actions"] != library.n_skills:
            raise ValueError(
                f"this high-level policy chooses among {self.settings['n_actions']} skills; "
                f"{library.path} has {library.n_skills}"
            )
        if self.settings["observation_dim"] != SKILL_ENV_OBSERVATION:
            raise ValueError(
                f"this high-level policy reads {self.settings['observation_dim']} values; SkillEnv's "
                f"observation has {SKILL_ENV_OBSERVATION} (the kitchen's {OBS_DIM} and one per subtask)"
            )

    def save(self, out: str | Path, force: bool = False) -> Path:
        def build(staging: Path) -> None:
            digest = write_tensors(staging / "q_net.pt", self.q_net.state_dict())
            (staging / "policy.json").write_text(
                json.dumps(self.settings | {"q_net_sha256": digest}, indent=1)
            )

        return write_folder(
            Path(out), build, "policy.json", "high-level policy", SavedFileError, FILES, force
        )

    @classmethod
    def load(cls, folder: str | Path) -> HighLevelPolicy:
        """The policy saved in `folder`. Every setting is checked, and the weights' file against
        its hash, before a network is made from them: its sizes are the weights' own."""
        folder = Path(folder)
        settings = read_json(folder / "policy.json")
        if settings.get("format") != FORMAT or settings.get("algorithm") != "DQN":
            raise SavedFileError(f"{folder / 'policy.json'}: not a high-level policy of format {FORMAT}")
        _check_settings(settings, folder / "policy.json")
        digest = settings.pop("q_net_sha256")
        tensors = read_tensors(folder / "q_net.pt", digest)
        sizes = [settings["observation_dim"], *settings["net_arch"], settings["n_actions"]]
        expected = {}
        for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            expected[f"{2 * i}.weight"], expected[f"{2 * i}.bias"] = (n_out, n_in), (n_out,)
        found = {name: tuple(t.shape) for name, t in tensors.items()}
        if found != expected:
            raise SavedFileError(
                f"{folder / 'q_net.pt'}: does not match policy.json (layers {sizes}: tensors "
                f"{expected}; the file holds {found})"
            )
        q_net = _mlp(sizes[0], sizes[1:-1], sizes[-1])
        q_net.load_state_dict(tensors)
        return cls(q_net.eval(), settings)


def _units(value) -> bool:
    """A width a policy file may ask for: an integer in [1, MAX_UNITS]."""
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= MAX_UNITS


def valid_net_arch(arch) -> bool:
    """Hidden layer sizes a policy may have: at most MAX_LAYERS widths in [1, MAX_UNITS]."""
    return isinstance(arch, list | tuple) and len(arch) <= MAX_LAYERS and all(map(_units, arch))


def _check_settings(settings: dict, where: Path) -> None:
    """Refuse `policy.json` settings of the wrong type or out of range, naming the key."""
    count = _units
    problems = []
    if not count(settings.get("observation_dim")):
        problems.append(f"observation_dim must be an integer in [1, {MAX_UNITS}]")
    if not count(settings.get("n_actions")):
        problems.append(f"n_actions must be an integer in [1, {MAX_UNITS}]")
    if not (isinstance(settings.get("net_arch"), list) and valid_net_arch(settings["net_arch"])):
        problems.append(f"net_arch must be a list of at most {MAX_LAYERS} integers in [1, {MAX_UNITS}]")
    library = settings.get("library")
    if not (
        isinstance(library, dict)
        and isinstance(library.get("manifest_sha256"), str)
        and isinstance(library.get("skill_names"), list)
        and all(isinstance(n, str) for n in library["skill_names"])
    ):
        problems.append("library must name the manifest_sha256 and the skill_names of its library")
    if not isinstance(settings.get("q_net_sha256"), str):
        problems.append("q_net_sha256 must be the weights' SHA-256")
    if not isinstance(settings.get("config", {}), dict):
        problems.append("config must be an object of the trainer's settings")
    elif not count(settings.get("config", {}).get("max_skills", 1)):
        problems.append(f"config.max_skills must be an integer in [1, {MAX_UNITS}]")
    if problems:
        raise SavedFileError(f"{where}: " + "; ".join(problems))
