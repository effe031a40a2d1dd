"""Stamped stages: work that is done once and reused while its inputs stay the same.

A stage's stamp (`<folder>/stages/<name>.json`) keeps a digest of its inputs and of the
package version, its result and its time; `Stages.run` returns the stamped result when
both are unchanged and what the stage wrote is still there, else does the work and stamps
it (written whole, beside its place, then renamed). `loki run` resumes its stages so, and
the long benchmarks their rows.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

from loki_gym.writing import package_version, staged_file
from skills.saving import SavedFileError, read_json


def _atomic_json(path: Path, content: dict) -> None:
    """Write `path` whole (beside it, then renamed), with the user's umask."""
    with staged_file(path, SavedFileError) as staging:
        staging.write_text(json.dumps(content, indent=1))


def digest(obj) -> str:
    """A short SHA-256 of `obj` as sorted JSON."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


class Stages:
    """Stamps: a stage is reused when its stamp (a digest of its inputs, the recipe among
    them, and of the package version) is unchanged and what it wrote is still there."""

    def __init__(self, out: Path):
        self.dir = out / "stages"
        self.seconds: dict[str, float] = {}
        """Each stage's time (a reused stage's from when it ran)."""

    def run(self, name: str, inputs: dict, work: Callable[[], dict], still_there=None) -> dict:
        """`work()`'s result, or the stamped one when `inputs` (and its output) are unchanged."""
        t = time.perf_counter()
        cached = self.done(name, inputs, still_there)
        if cached is not None:
            self.seconds[name] = cached.get("seconds", 0.0)
            print(f"[{name}] reused (inputs unchanged; it took {self.seconds[name]:.0f} s)")
            return cached["result"]
        result = work()
        self.seconds[name] = time.perf_counter() - t
        self.finish(name, inputs, result, self.seconds[name])
        print(f"[{name}] done in {self.seconds[name]:.0f} s")
        return result

    def done(self, name: str, inputs: dict, still_there: Callable[[dict], bool] | None = None) -> dict | None:
        stamp = self.dir / f"{name}.json"
        if not stamp.is_file():
            return None
        try:
            content = read_json(stamp)
        except SavedFileError as problem:
            print(f"[{name}] {problem}: running the stage again")
            return None
        if content.get("inputs") != self._digest(inputs) or "result" not in content:
            return None
        if still_there is not None and not still_there(content["result"]):
            print(f"[{name}] its output is missing or changed since it ran: running it again")
            return None
        return content

    def finish(self, name: str, inputs: dict, result: dict, seconds: float) -> None:
        stamp = {"inputs": self._digest(inputs), "result": result, "seconds": seconds}
        _atomic_json(self.dir / f"{name}.json", stamp)

    @staticmethod
    def _digest(inputs: dict) -> str:
        """A stage's inputs and the package that ran it: another version never reuses it."""
        return digest(inputs | {"written_by": package_version()})
