"""The examples of the README and of the reference pages run as written."""

from __future__ import annotations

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


@pytest.mark.parametrize("page", ["skill-env.md", "visualisation.md"])
def test_a_reference_page_s_examples_run_as_written(page, tmp_path):
    """A page's Python blocks, in order, as one script, in a folder where `out/discovery` holds
    a discovery output's library (the shipped one), as the pages assume."""
    shutil.copytree(ROOT / "loki_gym" / "library" / "default", tmp_path / "out" / "discovery" / "library")
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / page).read_text(), re.S)
    command = [sys.executable, "-W", "ignore", "-c", "\n".join(blocks)]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
