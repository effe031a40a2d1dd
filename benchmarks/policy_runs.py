"""How much composition moves with one policy network, and what the mean of several does.

    python benchmarks/policy_runs.py [--library PATH] [--orders 20] [--episodes 3]
        [--out out/policy_runs]

A library's LOKI-O is the mean of several networks, each a training run of its own seed
(`BCConfig.members`). Each member alone, then all of them as the library runs them, play the same random
unseen orders (`loki_gym.composition`'s draw, seeds from 1,000,000 up) with the library's
beta, initiation sets and approach. Prints all-four success per member and for the mean,
and writes the record `policy_runs.json`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, shown_path, write_record  # noqa: E402


def main() -> None:
    from loki_gym.commands.options import add_backend, backend_from_options
    from loki_gym.composition import draw_orders, unseen_orders
    from loki_gym.envs.skill_env import DEFAULT_LIBRARY
    from loki_gym.kitchen import SUBTASKS, parse_task
    from loki_gym.players import fan_out, worker_pool
    from loki_gym.protocol import PROTOCOL
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY), help="skill-library folder")
    parser.add_argument("--orders", type=int, default=20, help="random unseen orders (default 20)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per order (default 3)")
    parser.add_argument("--out", default="out/policy_runs", help="folder for the record policy_runs.json")
    add_backend(parser)
    args = parser.parse_args()
    print(f"machine: {machine()}")
    started = time.perf_counter()
    library = SkillLibrary.load(args.library)
    members = library.policy.config.members
    if members < 2:
        parser.error(f"{args.library}: its policy has one network; this compares members (at least 2)")
    named = [n for n in SUBTASKS if n in library.skill_names]
    orders = draw_orders(
        unseen_orders(named, [parse_task(t) for t in library.tasks]), args.orders, PROTOCOL.order_draw_seed
    )
    orders = [list(o) for o in orders]
    seeds = PROTOCOL.seeds(args.episodes)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp, worker_pool(backend=backend_from_options(args)) as pool:
        paths = {}
        for i in range(members):
            alone = dataclasses.replace(library, policy=library.policy.member(i))
            paths[f"member {i}"] = alone.save(Path(tmp) / f"member{i}")
        paths[f"mean of the {members}"] = library.path
        for name, path in paths.items():
            done = fan_out(pool, "skills", path, orders, seeds)
            shares = [
                float(np.mean([len(r["completed"]) == len(o) for r in runs]))
                for runs, o in zip(done, orders, strict=True)
            ]
            rows[name] = {
                "orders": shares,
                "mean": float(np.mean(shares)),
                "passed": sum(s >= PROTOCOL.order_pass for s in shares),
            }
            print(
                f"{name:14s} {rows[name]['passed']} of {len(orders)} orders at or above "
                f"{PROTOCOL.order_pass:.0%}, "
                f"mean all-four {100 * rows[name]['mean']:.1f}%",
                flush=True,
            )
    seconds = time.perf_counter() - started
    record = {"library": shown_path(library.path), "episodes": args.episodes, "orders": orders, "runs": rows}
    path = write_record(Path(args.out) / "policy_runs.json", "policy_runs", record, seconds)
    print(f"wrote {path} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
