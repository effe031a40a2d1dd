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
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _kept_rows import keep_row, kept_row  # noqa: E402
from _machine import machine, write_record  # noqa: E402


def main() -> None:
    from loki_gym import evaluate
    from loki_gym.composition import handover_matrix, random_orders
    from loki_gym.data.generate import generate, style_config
    from loki_gym.data.load import DatasetError, open_dataset
    from loki_gym.kitchen_discovery import DiscoverConfig, discover
    from loki_gym.players import worker_pool
    from loki_gym.recipe import KITCHEN
    from loki_gym.recording_styles import STYLES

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
    libraries.mkdir(parents=True, exist_ok=True)
    rows = []
    with worker_pool() as pool:
        for style in args.styles:
            dataset_id = STYLES[style].dataset_id
            try:
                open_dataset(dataset_id)
            except DatasetError:
                generate(style_config(STYLES[style]))
            recipe = KITCHEN.for_style(STYLES[style]).to_dict()  # what `discover` records
            settings = {"dataset_id": dataset_id, "episodes": args.episodes, "orders": args.orders}
            settings["recipe"] = recipe
            for seed in args.seeds:
                folder = libraries / f"{style}_s{seed}"
                row_file = folder.with_name(f"{folder.name}.json")
                if (earlier := kept_row(row_file, settings)) is not None:
                    rows.append(earlier)
                    print(f"{style}, seed {seed}: measured before ({row_file})", flush=True)
                    continue
                t = time.perf_counter()
                config = DiscoverConfig(dataset_id=dataset_id, seed=seed)
                if (library := _fitted(folder, config, recipe)) is None:
                    # the library alone: the reference policies are `stage3_scores.py`'s
                    _, _, library = discover(config, folder, False, force=True, references=())
                fit = time.perf_counter() - t
                played = evaluate.closed_loop(library, 2 * args.episodes, pool=pool)
                canonical = {name: row["all"] for name, row in played["rows"].items()}
                hand = handover_matrix(library, args.episodes, pool=pool, experts=False)["summary"]
                orders = random_orders(library, args.orders, args.episodes, pool=pool, experts=False)
                orders = orders["summary"]
                row = {
                    "style": style,
                    "seed": seed,
                    "canonical": canonical,
                    "cells_at_least_90": hand["skills"]["at_least_90"],
                    "cells": hand["skills"]["measurable"],
                    "cells_kitchen_at_least_90": hand["skills_kitchen"]["at_least_90"],
                    "orders_mean": orders["mean"],
                    "orders_at_least_80": orders["at_least_80"],
                    "orders_kitchen_mean": orders["kitchen_mean"],
                    "fit_seconds": round(fit, 1),
                    "seconds": round(time.perf_counter() - t, 1),
                }
                rows.append(row)
                keep_row(row_file, settings, row)
                print(f"{style}, seed {seed}: {describe(row)}", flush=True)
    print("\nper style, over the seeds (median, lowest-highest):")
    for s in spread(rows):
        print(
            f"{s['style']:6s}: canonical lowest {s['canonical_lowest'][0]:.1%} "
            f"({s['canonical_lowest'][1]:.1%}-{s['canonical_lowest'][2]:.1%}); hand-over cells at "
            f"or above 90% {s['cells_at_least_90'][0]:.0f} ({s['cells_at_least_90'][1]}-"
            f"{s['cells_at_least_90'][2]}) of {s['cells']}; random orders mean {s['orders_mean'][0]:.1%} "
            f"({s['orders_mean'][1]:.1%}-{s['orders_mean'][2]:.1%}), at or above 80% "
            f"{s['orders_at_least_80'][0]:.0f} ({s['orders_at_least_80'][1]}-{s['orders_at_least_80'][2]})"
        )
    seconds = sum(r["seconds"] for r in rows)
    record = {"episodes": args.episodes, "orders": args.orders, "rows": rows, "spread": spread(rows)}
    path = write_record(Path(args.out) / "data_styles.json", "data_styles", record, seconds)
    print(f"wrote {path} (the rows took {seconds:.0f} s)")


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
    canonical = ", ".join(f"{name.split()[0]} {rate:.0%}" for name, rate in row["canonical"].items())
    return (
        f"canonical {canonical}; hand-overs {row['cells_at_least_90']} of {row['cells']} at or above "
        f"90% (the kitchen's count {row['cells_kitchen_at_least_90']}); random orders mean "
        f"{row['orders_mean']:.1%} ({row['orders_at_least_80']} at or above 80%; the kitchen's count "
        f"{row['orders_kitchen_mean']:.1%}); fitted in {row['fit_seconds']:.0f} s"
    )


def spread(rows: list[dict]) -> list[dict]:
    """Per style, over its training seeds: (median, lowest, highest) of the lowest canonical
    task, the hand-over cells at or above 90% and the random orders' mean and count at 80%."""
    out = []
    for style in dict.fromkeys(r["style"] for r in rows):
        mine = [r for r in rows if r["style"] == style]
        values = {
            "canonical_lowest": [min(r["canonical"].values()) for r in mine],
            "cells_at_least_90": [r["cells_at_least_90"] for r in mine],
            "orders_mean": [r["orders_mean"] for r in mine],
            "orders_at_least_80": [r["orders_at_least_80"] for r in mine],
        }
        figures = {k: (statistics.median(v), min(v), max(v)) for k, v in values.items()}
        out.append({"style": style, "seeds": [r["seed"] for r in mine], "cells": mine[0]["cells"]} | figures)
    return out


if __name__ == "__main__":
    main()
