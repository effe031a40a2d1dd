"""Shared fixtures: a small generated kitchen dataset in a private Minari folder."""

from __future__ import annotations

import os

import pytest

from tests.helpers import tiny_recipe

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def minari_root(tmp_path_factory) -> str:
    root = tmp_path_factory.mktemp("minari")
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    yield str(root)
    if old is None:
        os.environ.pop("MINARI_DATASETS_PATH", None)
    else:
        os.environ["MINARI_DATASETS_PATH"] = old


@pytest.fixture(scope="session")
def small_dataset(minari_root) -> str:
    """Two MKSH episodes and one of an unseen order, with a perturbed start."""
    from loki_gym.data.generate import GenerateConfig, generate
    from loki_gym.experts.task import DemoConfig

    dataset_id = "loki/test-small-v0"
    generate(
        GenerateConfig(
            tasks=("MKSH", "kettle,microwave,top burner,light switch"),
            episodes=1,
            seed=7,
            dataset_id=dataset_id,
            demo=DemoConfig(perturb_start=4),
        ),
        progress=False,
    )
    return dataset_id


@pytest.fixture(scope="session")
def discovery_dataset(minari_root) -> str:
    """Two short tasks, three episodes each: enough for discovery to run end to end."""
    from loki_gym.data.generate import GenerateConfig, generate

    dataset_id = "loki/test-discovery-v0"
    generate(
        GenerateConfig(
            tasks=("light switch,slide cabinet", "light switch,bottom burner"),
            episodes=3,
            seed=3,
            dataset_id=dataset_id,
        ),
        progress=False,
    )
    return dataset_id


@pytest.fixture(scope="session")
def tiny_discovery(discovery_dataset, tmp_path_factory):
    """A `loki discover` output folder made by the real pipeline with tiny settings (fast, not good)."""
    from loki_gym.discovery import DiscoverConfig, discover

    out = tmp_path_factory.mktemp("discovery") / "tiny"
    discover(DiscoverConfig(dataset_id=discovery_dataset, seed=0), out, False, tiny_recipe())
    return out


@pytest.fixture(scope="session")
def tiny_library(tiny_discovery):
    """The skill library of `tiny_discovery`."""
    from skills.library import SkillLibrary

    return SkillLibrary.load(tiny_discovery / "library")
