"""Success rate of the scripted experts: tasks in order and single subtasks, plain and perturbed starts.

    python benchmarks/expert_success.py --seeds 30 --workers 2
    python benchmarks/expert_success.py --handover direct     # as people record: no rest posture

An attempt succeeds when every subtask was completed in the given order and is still
completed when the episode ends. Seeds are 0..N-1 (the demonstration seeds are the same
range: this measures the experts, not a learned model).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from loki_gym.experts.task import DemoConfig, check_feasible, run_episode
from loki_gym.kitchen import SUBTASKS, make_kitchen, parse_task, task_label
from loki_gym.protocol import PROTOCOL  # noqa: E402
from loki_gym.recording_styles import REST, STYLES

TASKS = [
    "MKSH",
    "MBTH",
    "MSSH",
    "kettle,microwave,top burner,light switch",
    "bottom burner,top burner,slide cabinet,microwave",
    "light switch,kettle,microwave,hinge cabinet",
    "top burner,kettle,slide cabinet,bottom burner",
]


def _attempt(job: tuple[str, int, int, str]) -> tuple[str, int, int, bool, int]:
    task, seed, perturb_start, handover = job
    env = make_kitchen()
    try:
        ep = run_episode(
            env, parse_task(task), seed, DemoConfig(perturb_start=perturb_start, handover=handover)
        )
    finally:
        env.close()
    return task, perturb_start, seed, ep.success, len(ep)


def random_orders(n: int, seed: int = 1) -> list[str]:
    """`n` distinct feasible orders of four subtasks, drawn with a fixed seed."""
    rng = random.Random(seed)
    out: list[str] = []
    while len(out) < n:
        order = rng.sample(SUBTASKS, 4)
        try:
            check_feasible(order)
        except ValueError:
            continue
        if ",".join(order) not in out + TASKS:
            out.append(",".join(order))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument(
        "--perturb-start", type=int, default=PROTOCOL.perturb_start, help="random actions before the expert"
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--handover",
        choices=list(STYLES),
        default=REST.name,
        help="how the experts go from one subtask to the next",
    )
    parser.add_argument("--no-subtasks", action="store_true", help="skip the single-subtask rows")
    parser.add_argument(
        "--random-orders", type=int, default=0, metavar="N", help="add N random 4-subtask orders"
    )
    args = parser.parse_args()
    rows = TASKS + ([] if args.no_subtasks else list(SUBTASKS)) + random_orders(args.random_orders)
    jobs = [
        (t, s, p, args.handover) for t in rows for p in (0, args.perturb_start) for s in range(args.seeds)
    ]
    start = time.perf_counter()
    with mp.Pool(args.workers) as pool:
        results = pool.map(_attempt, jobs, chunksize=1)
    wall = time.perf_counter() - start
    print(f"machine: {machine()}")
    print(f"hand-overs: {args.handover}")
    print(
        f"seeds 0..{args.seeds - 1}, perturbed start = {args.perturb_start} random actions, {wall:.0f} s wall"
    )
    print(f"{'task':52s} {'plain':>12s} {'perturbed':>12s} {'mean steps':>11s}")
    worst = 1.0
    for task in rows:
        cells = []
        steps = []
        for p in (0, args.perturb_start):
            r = [x for x in results if x[0] == task and x[1] == p]
            ok = sum(x[3] for x in r)
            worst = min(worst, ok / len(r))
            steps += [x[4] for x in r]
            cells.append(f"{ok}/{len(r)} {100 * ok / len(r):3.0f}%")
        label = task_label(parse_task(task))
        print(f"{label:52s} {cells[0]:>12s} {cells[1]:>12s} {sum(steps) / len(steps):11.0f}")
    print(f"worst row: {100 * worst:.1f}%")


if __name__ == "__main__":
    main()
