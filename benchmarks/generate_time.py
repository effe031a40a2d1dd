"""Wall time to generate the default dataset (50 episodes each of MKSH, MBTH, MSSH).

    python benchmarks/generate_time.py [--workers N]   # default: one worker process per core

Writes to a temporary MINARI_DATASETS_PATH and removes it afterwards.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402


def main() -> None:
    import argparse

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        os.environ["MINARI_DATASETS_PATH"] = root
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        from loki_gym.backends import Backend
        from loki_gym.data.generate import GenerateConfig, generate

        start = time.perf_counter()
        summary = generate(GenerateConfig(), progress=False, backend=Backend(workers=args.workers))
        wall = time.perf_counter() - start
    for line in summary.lines():
        print(line)
    print(f"machine: {machine()}")
    print(f"default dataset generated in {wall:.0f} s wall with {args.workers or os.cpu_count()} workers")


if __name__ == "__main__":
    main()
