"""Rows of a long benchmark kept one file each beside what they measure, so a run resumes.

A row is taken again only when it was measured with the same settings (dataset, episodes,
recipe, ...); it is written whole or not at all.
"""

from __future__ import annotations

import json
from pathlib import Path


def kept_row(path: Path, settings: dict) -> dict | None:
    """The row kept at `path` if it was measured with `settings`, else None."""
    from skills.saving import read_json

    if not path.is_file():
        return None
    earlier = read_json(path)
    return earlier["row"] if earlier.get("settings") == settings else None


def keep_row(path: Path, settings: dict, row: dict) -> None:
    """Keep `row`, measured with `settings`, at `path`."""
    from loki_gym.writing import staged_file

    with staged_file(path) as staging:
        staging.write_text(json.dumps({"settings": settings, "row": row}, indent=1))
