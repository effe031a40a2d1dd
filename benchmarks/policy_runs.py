"""How much composition moves with LOKI-O's training run, and what averaging runs does.

    python benchmarks/policy_runs.py --discovery out/run/discovery [--seeds 0 1 2] [--episodes 3]

On one discovery output (its segments, normalisation, beta and initiation sets kept), LOKI-O
is trained again once per seed with the library's own settings, and each run plays the
random unseen orders (`loki_gym.composition`'s draw and seeds); then the runs together,
each action chunk the mean of theirs. Prints all-four success per run and for the mean,
and writes the record `policy_runs.json`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, write_record  # noqa: E402


class MeanOfPolicies:
    """Several trained policies run as one: each chunk the mean of theirs."""

    def __init__(self, members):
        self.members = members
        self.config = members[0].config
        self.relative_ = members[0].relative_

    def chunk_for(self, condition):
        forwards = [m.chunk_for(condition) for m in self.members]
        return lambda state: sum(f(state) for f in forwards) / len(forwards)


def train_run(discovery: str, seed: int, epochs: int | None, out: str) -> str:
    """LOKI-O trained with `seed` on the discovery output's training segments; the library
    with it saved to `out`."""
    from loki_gym.data.load import load_trajectories
    from loki_gym.discovery import DiscoveryOutput
    from loki_gym.kitchen import KITCHEN_ACTIONS, OBJECT_POSITIONS
    from skills.hierarchy import context_masks, effect_masks, skill_effects, step_skills
    from skills.policy import ConditionedPolicy

    output = DiscoveryOutput.open(discovery)
    library = output.library()
    segments = output.segments()
    episodes = {t.episode_id: t for t in load_trajectories(output.dataset_id)}
    train = [(episodes[e], segments[str(e)]) for e in output.manifest["train_episodes"]]
    scaler = library.scaler
    states = [scaler.states(t.observations) for t, _ in train]
    bounds, skills = [s["boundaries"] for _, s in train], [s["skills"] for _, s in train]
    ids = [step_skills(b, k, len(t.actions)) for b, k, (t, _) in zip(bounds, skills, train, strict=True)]
    world = scaler.kept_index(OBJECT_POSITIONS)
    moves = skill_effects(states, bounds, skills, library.n_skills, world)
    others = context_masks(np.where(effect_masks(moves, world) > 0, moves, 0.0))
    config = (
        library.policy.config if epochs is None else dataclasses.replace(library.policy.config, epochs=epochs)
    )
    onehot = np.eye(library.n_skills, dtype=np.float32)
    library.policy = ConditionedPolicy(config, random_state=seed).fit(
        [s[:-1] for s in states],
        [scaler.actions(t.actions) for t, _ in train],
        [onehot[i] for i in ids],
        [KITCHEN_ACTIONS.normalised(t.observations[:-1], scaler) for t, _ in train],
        context=[others[i] for i in ids],
    )
    library.save(out)
    return out


def play(job) -> list[int]:
    """Subtasks done per episode of one order, LOKI-O the mean of the libraries' policies."""
    paths, order, seeds, perturb = job
    from loki_gym.players import skill_runs
    from skills.library import SkillLibrary

    library = SkillLibrary.load(paths[0])
    if len(paths) > 1:
        library.policy = MeanOfPolicies([SkillLibrary.load(p).policy for p in paths])
    return [len(r["completed"]) for r in skill_runs(library, order, seeds, perturb)]


def main() -> None:
    from loki_gym.composition import DRAW_SEED, draw_orders, unseen_orders
    from loki_gym.data.generate import evaluation_seeds
    from loki_gym.kitchen import SUBTASKS, parse_task
    from skills.library import SkillLibrary

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--discovery", required=True, help="a `loki discover` (or `loki run`) output folder")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="one training run per seed")
    parser.add_argument("--orders", type=int, default=20, help="random unseen orders (default 20)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per order (default 3)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs (default: the library's)")
    parser.add_argument("--out", default="out/policy_runs", help="folder for the record policy_runs.json")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    started = time.perf_counter()
    library = SkillLibrary.load(Path(args.discovery) / "library")
    named = [n for n in SUBTASKS if n in library.skill_names]
    orders = draw_orders(unseen_orders(named, [parse_task(t) for t in library.tasks]), args.orders, DRAW_SEED)
    seeds = evaluation_seeds(args.episodes)
    rows = {}
    with (
        tempfile.TemporaryDirectory() as tmp,
        ProcessPoolExecutor(2, mp_context=get_context("spawn")) as pool,
    ):
        runs = {}
        for seed in args.seeds:
            print(f"training LOKI-O with seed {seed} ...", flush=True)
            runs[f"seed {seed}"] = [train_run(args.discovery, seed, args.epochs, f"{tmp}/seed{seed}")]
        runs["mean of the runs"] = [p for paths in list(runs.values()) for p in paths]
        for name, paths in runs.items():
            done = list(pool.map(play, [(paths, list(o), seeds, 8) for o in orders]))
            shares = [float(np.mean(np.array(d) == len(o))) for d, o in zip(done, orders, strict=True)]
            rows[name] = {
                "orders": shares,
                "mean": float(np.mean(shares)),
                "at_least_80": sum(s >= 0.8 for s in shares),
            }
            row = rows[name]
            share = f"{row['at_least_80']} of {len(orders)} at 80% or more"
            print(f"{name:18s} {share}, mean {100 * row['mean']:.1f}%")
    seconds = time.perf_counter() - started
    record = {
        "discovery": args.discovery,
        "seeds": args.seeds,
        "episodes": args.episodes,
        "orders": [list(o) for o in orders],
        "runs": rows,
    }
    path = write_record(Path(args.out) / "policy_runs.json", "policy_runs", record, seconds)
    print(f"wrote {path} in {seconds:.0f} s")


if __name__ == "__main__":
    main()
