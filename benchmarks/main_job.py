"""The main job as a new user meets it: `loki run` from an empty datasets folder, timed.

    python benchmarks/main_job.py [--seed 0] [--quick] [--out out/main_job] [--keep DIR]

Runs the README's `loki run` (with `--seed`, `--quick` as given) in a child process, with
MINARI_DATASETS_PATH pointing at a new empty folder, so the demonstrations are generated as
on a fresh machine. Prints the wall time from the command to the report, the split per stage
(from the run's own stage stamps), the share of the cores busy (the child's user and system
CPU time over wall time times cores), peak memory, and the report's closed-loop figures;
writes the record `main_job.json` to `--out`, with the run's own printout. The run's folder
is kept in `--keep` (default: a temporary folder, removed).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import ROOT, machine, write_record  # noqa: E402


def main() -> None:
    from loki_gym.scorecard import Scorecard

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="time `loki run --quick`")
    parser.add_argument("--out", default="out/main_job", help="folder for the record main_job.json")
    parser.add_argument("--keep", help="keep the run's output and datasets here (default: removed)")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="loki-main-job-"))
    if work.exists() and any(work.iterdir()):
        parser.error(f"--keep {work} is not empty: the run must start from nothing")
    datasets, out = work / "datasets", work / "run"
    datasets.mkdir(parents=True)
    command = [str(Path(sys.executable).parent / "loki"), "run", "--out", str(out), "--seed", str(args.seed)]
    command += ["--quick"] if args.quick else []
    env = os.environ | {"MINARI_DATASETS_PATH": str(datasets)}
    print("running:", " ".join(["loki", *command[1:]]), f"(datasets in {datasets})", flush=True)
    start = time.perf_counter()
    done = subprocess.run(command, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        sys.exit(f"loki run failed ({done.returncode}):\n{done.stderr[-3000:]}")
    results = json.loads((out / "report" / "results.json").read_text())
    cpu = usage.ru_utime + usage.ru_stime
    busy = cpu / (wall * (os.cpu_count() or 1))
    stages = {name: round(seconds, 1) for name, seconds in results["stage_seconds"].items()}
    card = Scorecard.from_results(results["closed_loop"])
    summary = {
        "seed": args.seed,
        "quick": args.quick,
        "wall_seconds": round(wall, 1),
        "stage_seconds": stages,
        "cpu_seconds": round(cpu, 1),
        "cores_busy": round(busy, 3),
        "peak_memory_mib": round(usage.ru_maxrss / 1024),
        "demonstrations": results["data"]["episodes"],
        "trained_on": results["evaluation"]["trained_on"],
        "scorecard": card.to_row(),
        "f1_10": results["evaluation"]["segmentation"]["rows"]["LOKI (stages 1-2)"]["f1_10"],
        "transcript": done.stdout.splitlines(),  # what the user's terminal shows, bars aside
    }
    print(f"\n`loki run{' --quick' if args.quick else ''} --seed {args.seed}` from an empty datasets folder:")
    print(f"wall {wall:.0f} s to the report; " + ", ".join(f"{k} {v:.0f} s" for k, v in stages.items()))
    print(
        f"CPU {cpu:.0f} s over {wall:.0f} s on {os.cpu_count()} cores: {busy:.0%} of the cores busy; "
        f"peak memory {summary['peak_memory_mib']} MiB (largest process)"
    )
    print(f"its report (strict): {card.line()}")
    path = write_record(Path(args.out) / "main_job.json", "main_job", summary, wall)
    print(f"wrote {path}")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    else:
        print(f"kept {work}")


if __name__ == "__main__":
    main()
