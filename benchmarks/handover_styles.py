"""How a dataset's demonstrations hand one subtask over to the next: through the rest posture or not.

    python benchmarks/handover_styles.py                                   # both styles
    python benchmarks/handover_styles.py --dataset-id loki/kitchen-direct-v1 --record 3 --out out/styles

For every hand-over of every episode (from the step one subtask counts done to the step the
next one does) it measures how near the arm comes to the kitchen's start posture: the
smallest, over those steps, of the largest joint distance from it. Demonstrations that go
back to the start posture come within about 0.1 rad (at most 0.2) every time; recorded straight on they
never come near it. `--record N` writes rerun recordings of the first N episodes (the
kitchen replayed in 3D, the true subtask spans and this distance over time). Ground truth
(when each subtask counts done) is read here only to be measured.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, write_record  # noqa: E402

from loki_gym.data.load import load_trajectories, load_truth, open_dataset  # noqa: E402
from loki_gym.experts.base import start_posture_distance  # noqa: E402
from loki_gym.recording_styles import METADATA_KEY, STYLES  # noqa: E402

STYLE_DATASETS = [s.dataset_id for s in STYLES.values()]
#: A hand-over passes through the start posture when every arm joint comes this near it.
AT_REST = 0.25


def nearest_rest(observations: np.ndarray, completion_steps: dict[str, int], subtasks) -> list[float]:
    """For each hand-over, the closest the arm came to the start posture (largest joint distance, rad)."""
    away = start_posture_distance(observations)
    done = [completion_steps.get(s) for s in subtasks]
    return [
        float(away[a : b + 1].min())
        for a, b in zip(done, done[1:], strict=False)
        if a is not None and b is not None
    ]


def measure(dataset_id: str) -> dict:
    trajectories = load_trajectories(dataset_id)
    truth = load_truth(dataset_id)
    nearest = [
        d
        for t in trajectories
        for d in nearest_rest(
            t.observations, truth[t.episode_id].completion_steps, truth[t.episode_id].subtasks
        )
    ]
    metadata = open_dataset(dataset_id).storage.metadata
    return {
        "dataset_id": dataset_id,
        "handover": metadata.get(METADATA_KEY, "not recorded"),
        "episodes": len(trajectories),
        "steps_per_episode": float(np.median([len(t) for t in trajectories])),
        "handovers": len(nearest),
        "at_rest": int(sum(d < AT_REST for d in nearest)),
        "nearest_rest": {
            q: float(np.quantile(nearest, p)) for q, p in (("min", 0), ("median", 0.5), ("max", 1))
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-id", action="append", help=f"default: {', '.join(STYLE_DATASETS)}")
    parser.add_argument(
        "--record", type=int, default=0, metavar="N", help="rerun recordings of the first N episodes"
    )
    parser.add_argument("--out", type=Path, help="where the records and recordings go")
    args = parser.parse_args()
    if args.record and args.out is None:
        parser.error("--record needs --out")
    start = time.perf_counter()
    rows = [measure(d) for d in args.dataset_id or STYLE_DATASETS]
    print(f"machine: {machine()}")
    print(
        f"{'dataset':28s} {'handover':9s} {'episodes':>8s} {'steps':>6s}  through the start posture"
        f"  nearest it, rad (min / median / max)"
    )
    for r in rows:
        q = r["nearest_rest"]
        print(
            f"{r['dataset_id']:28s} {r['handover']:9s} {r['episodes']:8d} {r['steps_per_episode']:6.0f}  "
            f"{r['at_rest']:4d} of {r['handovers']:4d} hand-overs    "
            f"{q['min']:.3f} / {q['median']:.3f} / {q['max']:.3f}"
        )
    if args.record:
        from loki_gym.viz.dataset_view import record_episode

        args.out.mkdir(parents=True, exist_ok=True)
        for r in rows:
            for episode_id in range(args.record):
                path = args.out / f"{r['dataset_id'].replace('/', '_')}_{episode_id}.rrd"
                record_episode(r["dataset_id"], episode_id, path)
                print(f"recorded {path}")
    if args.out is not None:
        write_record(
            args.out / "handover_styles.json",
            "handover_styles",
            {"datasets": rows, "at_rest_below": AT_REST},
            time.perf_counter() - start,
        )


if __name__ == "__main__":
    main()
