"""How much data the skills need: composition against demonstrations per task.

    python benchmarks/data_curve.py [--budgets 24 33 45] [--seeds 0 1 2] [--episodes 5]
        [--orders 20] [--dataset-id loki/kitchen-scripted-v2] [--out out/data_curve]
        [--libraries out/data_curve/libraries]

For every budget B and training seed, the kitchen recipe is fitted (`loki discover`'s
pipeline: stages 1-3) on the first B training episodes of each task of the dataset (the
main job's, generated if missing; a tenth of each task held out as in the main job), and
the library is scored as `handovers.py` and `random_orders.py` do: hand-over cells at or
above 90% and the random unseen orders' mean, judged strictly, `--episodes` episodes a
cell and an order, on the evaluation seeds. Prints a row per fit and the spread over seeds
per budget; writes `data_curve.json` and `data_curve.png` to `--out`. Each fit's row is kept
beside its library as it is measured, and a run started again with the same settings, recipe
and dataset takes the rows already there (the whole curve is hours on a laptop); the
record's time is the rows' own (fit and evaluation), however many runs measured them.
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine, write_record  # noqa: E402


def main() -> None:
    from loki_gym.data.generate import GenerateConfig, generate
    from loki_gym.data.load import DatasetError, open_dataset
    from loki_gym.defaults import DEFAULT_DATASET_ID
    from loki_gym.kitchen_discovery import DiscoverConfig
    from loki_gym.players import worker_pool
    from loki_gym.recipe import KITCHEN
    from loki_gym.scorecard import Scorecard, spread_by
    from loki_gym.stages import Stages
    from loki_gym.viz.figures import data_curve
    from loki_gym.writing import staged_file

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--budgets", type=int, nargs="+", default=[24, 33, 45], help="demonstrations per task"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument("--episodes", type=int, default=5, help="episodes per hand-over cell and per order")
    parser.add_argument("--orders", type=int, default=20, help="random unseen orders")
    parser.add_argument("--dataset-id", default=DEFAULT_DATASET_ID)
    parser.add_argument("--out", default="out/data_curve", help="folder for data_curve.json and .png")
    parser.add_argument("--libraries", help="folder for the fitted libraries (default: OUT/libraries)")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    try:
        open_dataset(args.dataset_id)
    except DatasetError:
        if args.dataset_id != DEFAULT_DATASET_ID:
            raise
        generate(GenerateConfig(dataset_id=args.dataset_id))
    libraries = Path(args.libraries or Path(args.out) / "libraries")
    libraries.mkdir(parents=True, exist_ok=True)
    rows = []
    settings = {
        "dataset_id": args.dataset_id,
        "episodes": args.episodes,
        "orders": args.orders,
        "recipe": KITCHEN.to_dict(),
    }
    stages = Stages(libraries)  # a row measured before with the same settings is taken again
    with worker_pool() as pool:
        for budget in args.budgets:
            for seed in args.seeds:
                config = DiscoverConfig(dataset_id=args.dataset_id, seed=seed, train_per_task=budget)
                folder = libraries / f"b{budget}_s{seed}"
                measure = partial(_measure, folder, config, args.episodes, args.orders, pool)
                row = stages.run(folder.name, settings, measure)
                rows.append(row)
                line = Scorecard.from_row(row).line()
                print(f"{budget:3d} per task, seed {seed}: {line}; fitted in {row['fit_seconds']:.0f} s")
    print("\nper budget, over the seeds (median, lowest-highest):")
    for b in spread_by(sorted(rows, key=lambda r: r["budget"]), "budget"):
        print(
            f"{b['budget']:3d} per task: random orders mean {b['orders_mean'][0]:.1%} "
            f"({b['orders_mean'][1]:.1%}-{b['orders_mean'][2]:.1%}); hand-over cells at or above 90% "
            f"{b['cells_passed'][0]:.0f} ({b['cells_passed'][1]}-{b['cells_passed'][2]}) "
            f"of {b['cells']}"
        )
    seconds = sum(r["seconds"] for r in rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with staged_file(out / "data_curve.png") as staging:
        data_curve(rows, staging)
    record = {"dataset_id": args.dataset_id, "episodes": args.episodes, "orders": args.orders, "rows": rows}
    path = write_record(out / "data_curve.json", "data_curve", record, seconds)
    print(f"wrote {path} and {out / 'data_curve.png'} (the rows took {seconds:.0f} s)")


def _measure(folder: Path, config, episodes: int, orders: int, pool) -> dict:
    """Fit one library on `config`'s budget into `folder` and score it."""
    from loki_gym.kitchen_discovery import discover
    from loki_gym.scorecard import Scorecard, score

    t = time.perf_counter()
    # the library alone: the reference policies are `stage3_scores.py`'s
    _, _, library = discover(config, folder, progress=False, force=True, references=())
    fit = time.perf_counter() - t
    card = Scorecard.from_results(score(library, 0, episodes, orders, pool=pool))
    seconds = {"fit_seconds": round(fit, 1), "seconds": round(time.perf_counter() - t, 1)}
    return {"budget": config.train_per_task, "seed": config.seed} | card.to_row() | seconds


if __name__ == "__main__":
    main()
