"""Skills from demonstrations recorded two ways: back through a rest posture, or straight on.

    python benchmarks/data_styles.py [--styles rest direct] [--seeds 0 1 2] [--episodes 10]
        [--orders 20] [--out out/data_styles] [--libraries out/data_styles/libraries]

For every recording style (`loki_gym.recording_styles`) and training seed, `loki discover`'s
pipeline (stages 1-3, the kitchen recipe set for the style by `discover`) is fitted on the
style's dataset (`RecordingStyle.dataset_id`: the main job's for "rest",
`loki/kitchen-direct-v1` for "direct"; generated if missing), and the library is scored as
`skill_env_success.py`, `handovers.py` and `random_orders.py` do: canonical playback of the
three tasks, hand-over cells at or above 90% and the random unseen orders' mean, judged
strictly, `--episodes` episodes a cell and an order (twice as many a task for canonical
playback), on the evaluation seeds.
Prints a row per fit and the spread over seeds per style; writes `data_styles.json` to
`--out`. Each fit's row is kept beside its library, and a run started again with the same
settings, recipe and dataset takes the rows already there; a library folder that already
holds a discovery of the same dataset, seed and recipe is scored, not refitted.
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
    from loki_gym.data.generate import generate, style_config
    from loki_gym.data.load import DatasetError, open_dataset
    from loki_gym.kitchen_discovery import DiscoverConfig, recipe_for_dataset
    from loki_gym.players import worker_pool
    from loki_gym.recording_styles import STYLES
    from loki_gym.scorecard import spread_by
    from loki_gym.stages import Stages

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--styles", nargs="+", choices=list(STYLES), default=list(STYLES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per hand-over cell and per order")
    parser.add_argument("--orders", type=int, default=20, help="random unseen orders")
    parser.add_argument("--out", default="out/data_styles", help="folder for data_styles.json")
    parser.add_argument("--libraries", help="folder for the fitted libraries (default: OUT/libraries)")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    libraries = Path(args.libraries or Path(args.out) / "libraries")
    stages = Stages(libraries)  # a row measured before with the same settings is taken again
    rows = []
    with worker_pool() as pool:
        for name in args.styles:
            style = STYLES[name]
            try:
                open_dataset(style.dataset_id)
            except DatasetError:
                generate(style_config(style))
            recipe = recipe_for_dataset(style.dataset_id).to_dict()  # what `discover` fits with
            settings = {"dataset_id": style.dataset_id, "episodes": args.episodes, "orders": args.orders}
            settings["recipe"] = recipe
            for seed in args.seeds:
                folder = libraries / f"{name}_s{seed}"

                config = DiscoverConfig(dataset_id=style.dataset_id, seed=seed)
                measure = partial(_measure, name, folder, config, recipe, args.episodes, args.orders, pool)
                rows.append(stages.run(folder.name, settings, measure))
                print(f"{name}, seed {seed}: {describe(rows[-1])}", flush=True)
    print("\nper style, over the seeds (median, lowest-highest):")
    for s in spread_by(rows, "style"):
        print(
            f"{s['style']:6s}: canonical lowest {s['canonical_lowest'][0]:.1%} "
            f"({s['canonical_lowest'][1]:.1%}-{s['canonical_lowest'][2]:.1%}); hand-over cells at "
            f"or above 90% {s['cells_passed'][0]:.0f} ({s['cells_passed'][1]}-"
            f"{s['cells_passed'][2]}) of {s['cells']}; random orders mean {s['orders_mean'][0]:.1%} "
            f"({s['orders_mean'][1]:.1%}-{s['orders_mean'][2]:.1%}), at or above 80% "
            f"{s['orders_passed'][0]:.0f} ({s['orders_passed'][1]}-{s['orders_passed'][2]})"
        )
    seconds = sum(r["seconds"] for r in rows)
    record = {
        "episodes": args.episodes,
        "orders": args.orders,
        "rows": rows,
        "spread": spread_by(rows, "style"),
    }
    path = write_record(Path(args.out) / "data_styles.json", "data_styles", record, seconds)
    print(f"wrote {path} (the rows took {seconds:.0f} s)")


def _measure(style: str, folder: Path, config, recipe: dict, episodes: int, orders: int, pool) -> dict:
    """Fit (or take the discovery `folder` holds of `config` and `recipe`) and score one library."""
    from loki_gym.kitchen_discovery import discover
    from loki_gym.scorecard import Scorecard, score

    t = time.perf_counter()
    if (library := _fitted(folder, config, recipe)) is None:
        # the library alone: the reference policies are `stage3_scores.py`'s
        _, _, library = discover(config, folder, False, force=True, references=())
    fit = time.perf_counter() - t
    card = Scorecard.from_results(score(library, 2 * episodes, episodes, orders, pool=pool))
    seconds = {"fit_seconds": round(fit, 1), "seconds": round(time.perf_counter() - t, 1)}
    return {"style": style, "seed": config.seed} | card.to_row() | seconds


def _fitted(folder: Path, config, recipe: dict):
    """The library of the discovery `folder` holds if it was made with `config` and `recipe`
    and its files are as written, else None."""
    from loki_gym.kitchen_discovery import DiscoveryOutput
    from skills.saving import SavedFileError

    try:
        output = DiscoveryOutput.open(folder, config.dataset_id)
        made = (output.manifest.get("seed"), output.manifest.get("recipe"))
        return output.verified() if made == (config.seed, recipe) else None
    except SavedFileError:
        return None


def describe(row: dict) -> str:
    from loki_gym.scorecard import Scorecard

    return f"{Scorecard.from_row(row).line()}; fitted in {row['fit_seconds']:.0f} s"


if __name__ == "__main__":
    main()
