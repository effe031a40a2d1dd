"""What a benchmark ran on and from which code: printed with every figure, kept in its record.

A record (`write_record`) is one JSON file per benchmark run: the command, the machine, the
commit, the date, the seconds it took and the benchmark's results, which
`benchmarks/results_page.py` turns into docs/results.md.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    try:
        with open("/proc/meminfo") as f:
            mem_kb = int(f.readline().split()[1])
        mem = f"{mem_kb / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        mem = "? GiB"
    return f"{platform.node()} | {cpu} | {os.cpu_count()} cores | {mem} | Python {platform.python_version()}"


def commit() -> str:
    """The checked-out commit, with "+changes" when the work tree differs from it outside
    the docs (records written there by a benchmark run earlier do not change the code)."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


#: The code a benchmark runs: taken when it starts, not when it writes its record.
COMMIT_AT_START = commit()


def shown_path(path) -> str:
    """`path` relative to the repository when inside it, so records read the same anywhere."""
    path = Path(path).resolve()
    return str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)


def write_record(path: Path, benchmark: str, results: dict, seconds: float) -> Path:
    """Write the record of this run to `path` (temporary file, then rename)."""
    from loki_gym.writing import staged_file

    record = {
        "benchmark": benchmark,
        "command": " ".join(["python", shown_path(sys.argv[0]), *sys.argv[1:]]),
        "machine": machine(),
        "commit": COMMIT_AT_START,
        "date": datetime.date.today().isoformat(),
        "seconds": round(seconds, 1),
        "results": results,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with staged_file(path) as staging:
        staging.write_text(json.dumps(record, indent=1, default=str) + "\n")
    return path
