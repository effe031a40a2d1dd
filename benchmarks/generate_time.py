"""Wall time to generate the default dataset (24 episodes each of MKSH, MBTH, MSSH) on one core.

    python benchmarks/generate_time.py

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
    with tempfile.TemporaryDirectory() as root:
        os.environ["MINARI_DATASETS_PATH"] = root
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        from loki_gym.data.generate import GenerateConfig, generate

        start = time.perf_counter()
        cpu0 = time.process_time()
        summary = generate(GenerateConfig(), progress=False)
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu0
    for line in summary.lines():
        print(line)
    print(f"machine: {machine()}")
    print(f"default dataset generated in {wall:.0f} s wall, {cpu:.0f} s CPU in one process")


if __name__ == "__main__":
    main()
