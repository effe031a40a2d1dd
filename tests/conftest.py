"""Shared fixtures (small generated kitchen datasets in a private Minari folder) and markers.

Tests of the kitchen are marked `sim` (they run MuJoCo); `pytest -m "not sim"` runs the
toolkit's own tests, which need numpy and torch only. Where MuJoCo is not installed the
kitchen's test modules are not collected at all. `slow` marks tests that run the whole
pipeline.
"""

from __future__ import annotations

import importlib.util
import os

import pytest

from tests.helpers import tiny_recipe

os.environ.setdefault("MUJOCO_GL", "egl")

#: Test modules that run the kitchen simulator, and fixtures that do.
SIM_MODULES = {
    "test_benchmarks.py",
    "test_checks.py",
    "test_cli.py",
    "test_dataset.py",
    "test_docs.py",
    "test_discovery_kitchen.py",
    "test_experts.py",
    "test_guards.py",
    "test_high_level.py",
    "test_kitchen_files.py",
    "test_run.py",
    "test_skill_env.py",
    "test_sweep.py",
    "test_viz.py",
}
SIM_FIXTURES = {"small_dataset", "discovery_dataset", "tiny_discovery", "tiny_library"}
SLOW_MODULES = {"test_run.py", "test_discovery_kitchen.py"}
HAVE_MUJOCO = importlib.util.find_spec("mujoco") is not None
if not HAVE_MUJOCO:
    collect_ignore = sorted(SIM_MODULES)


def pytest_collection_modifyitems(items) -> None:
    for item in items:
        if item.path.name in SIM_MODULES or SIM_FIXTURES & set(item.fixturenames):
            item.add_marker(pytest.mark.sim)
            if not HAVE_MUJOCO:
                item.add_marker(pytest.mark.skip(reason="needs MuJoCo (the kitchen simulator)"))
        if item.path.name in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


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
    from loki_gym.kitchen_discovery import DiscoverConfig, discover

    out = tmp_path_factory.mktemp("discovery") / "tiny"
    discover(DiscoverConfig(dataset_id=discovery_dataset, seed=0), out, False, tiny_recipe())
    return out


@pytest.fixture(scope="session")
def tiny_library(tiny_discovery):
    """The skill library of `tiny_discovery`."""
    from skills.library import SkillLibrary

    return SkillLibrary.load(tiny_discovery / "library")
