"""The examples of the README and of the reference pages run as written."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def test_the_readme_example_runs_as_written(tmp_path):
    example = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    result = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", example],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "MKSH: " in result.stdout and "bottom burner,top burner,kettle,microwave: " in result.stdout
    assert (tmp_path / "composed.rrd").stat().st_size > 0


@pytest.fixture(scope="module")
def docs_minari(tmp_path_factory) -> str:
    """A Minari folder whose `loki/kitchen-scripted-v2` (the pages' dataset) is a small one:
    two episodes each of MKSH and MBTH, so the pages' examples run in seconds."""
    from loki_gym.data.generate import GenerateConfig, generate
    from loki_gym.defaults import DEFAULT_DATASET_ID

    root = tmp_path_factory.mktemp("docs_minari")
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        config = GenerateConfig(tasks=("MKSH", "MBTH"), episodes=2, seed=5, dataset_id=DEFAULT_DATASET_ID)
        generate(config, progress=False)
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
    return str(root)


@pytest.mark.parametrize(
    "page",
    [
        "skill-env.md",
        "visualisation.md",
        "skill-library.md",
        "demonstrations.md",
        "method.md",
        "quickstart.md",
    ],
)
def test_a_reference_page_s_examples_run_as_written(page, tmp_path, docs_minari):
    """A page's Python blocks, in order, as one script, in a folder where `out/discovery` holds
    a discovery output's library (the shipped one) and the default dataset exists, as the
    pages assume."""
    shutil.copytree(ROOT / "loki_gym" / "library" / "default", tmp_path / "out" / "discovery" / "library")
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / page).read_text(), re.S)
    assert blocks, f"{page} has no Python example"
    command = [sys.executable, "-W", "ignore", "-c", "\n".join(blocks)]
    # SB3's default logger (the quickstart's PPO) writes its folder here, not in /tmp.
    env = os.environ | {"MINARI_DATASETS_PATH": docs_minari, "SB3_LOGDIR": str(tmp_path / "sb3")}
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0, result.stderr[-2000:]


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_link_between_the_pages_lands_on_a_page_and_heading_that_exist():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target):
                continue  # a web address
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f"{page.name}: {target}")
            elif anchor and file.suffix == ".md":
                headings = re.findall(r"^#+ (.+)$", file.read_text(), re.M)
                if anchor not in {_slug(h) for h in headings}:
                    broken.append(f"{page.name}: {target}")
    assert not broken, broken
