"""The benchmark scripts start, and the results page is what their records make."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"

#: Runs each script given with --help in this one process: an import or argument error fails it.
HELP_EACH = """
import runpy, sys
for path in sys.argv[1:]:
    sys.argv = [path, "--help"]
    try:
        runpy.run_path(path, run_name="__main__")
    except SystemExit as exit_:
        if exit_.code not in (0, None):
            raise SystemExit(f"{path} --help exited {exit_.code}")
    else:
        raise SystemExit(f"{path} --help did not exit")
"""


def test_every_benchmark_starts():
    scripts = sorted(str(p) for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_"))
    result = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", HELP_EACH, *scripts],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.count("usage:") == len(scripts)


def test_the_results_page_is_what_the_records_make(tmp_path):
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / "results_page.py"), "--check"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    # The check can fail: a page that is not the records' is refused.
    stale = tmp_path / "results.md"
    stale.write_text((ROOT / "docs" / "results.md").read_text().replace("%", " percent", 1))
    result = subprocess.run(
        [sys.executable, str(BENCHMARKS / "results_page.py"), "--check", "--page", str(stale)],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 1 and "is not what" in result.stderr
    readme = tmp_path / "README.md"  # nor a README whose table is not the records'
    readme.write_text((ROOT / "README.md").read_text().replace("%", " percent", 1))
    command = [sys.executable, str(BENCHMARKS / "results_page.py"), "--check", "--readme", str(readme)]
    result = subprocess.run(command, capture_output=True, text=True)
    assert result.returncode == 1 and "README.md: is not what" in result.stderr


def test_the_results_page_reads_records_made_without_the_experts(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import results_page

    handovers = json.loads((ROOT / "docs" / "results" / "handovers.json").read_text())
    orders = json.loads((ROOT / "docs" / "results" / "random_orders.json").read_text())
    handovers["results"].pop("experts")
    handovers["results"]["summary"].pop("experts")
    handovers["results"]["skills"][0] = [0.5, 2]  # one cell below 90%: its experts column is "-"
    for row in orders["results"]["orders"]:
        row.pop("experts"), row.pop("experts_all")
    orders["results"]["summary"] |= {"experts_mean": None, "ratio": None}
    assert "| - |" in results_page.handovers(handovers, None)
    assert "(the experts not played)" in results_page.random_orders(orders)


def test_the_data_curve_section_gives_each_fit_and_the_spread_per_budget(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import results_page

    def row(budget, seed, cells, mean):
        return {
            "budget": budget,
            "seed": seed,
            "cells_passed": cells,
            "cells": 48,
            "orders_mean": mean,
            "orders_passed": 10,
            "orders_kitchen_mean": mean,
            "cell_pass": 0.9,
            "order_pass": 0.8,
            "fit_seconds": 60.0,
            "seconds": 300.0,
        }

    rows = [row(24, 0, 30, 0.5), row(24, 1, 40, 0.7), row(24, 2, 35, 0.6), row(45, 0, 48, 1.0)]
    record = {
        "command": "python benchmarks/data_curve.py",
        "commit": "abc",
        "date": "2026-12-22",
        "seconds": 1200.0,
        "machine": "vm | CPU | 2 cores",
        "results": {"dataset_id": "loki/kitchen-scripted-v2", "episodes": 5, "orders": 20, "rows": rows},
    }
    text = results_page.data_curve(record, None)
    assert "| 24 | 1 | 40 of 48 | 70% | 10 of 20 | 70% |" in text
    spread = "- 24 per task: random orders 60% (50%-70%); hand-over cells at or above 90% 35 (30-40) of 48."
    assert spread in text


def test_the_data_styles_section_sets_both_styles_side_by_side(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import results_page

    def row(style, seed, cells, mean, canonical):
        return {
            "style": style,
            "seed": seed,
            "canonical": {"MBTH": canonical, "MKSH": 1.0, "MSSH": 1.0},
            "cells_passed": cells,
            "cells": 48,
            "cells_kitchen_passed": cells,
            "orders_mean": mean,
            "orders_passed": 18,
            "orders_kitchen_mean": mean,
            "cell_pass": 0.9,
            "order_pass": 0.8,
            "fit_seconds": 600.0,
            "seconds": 900.0,
        }

    rows = [row("direct", 1, 44, 0.9, 0.95), row("rest", 0, 48, 1.0, 1.0), row("direct", 0, 46, 0.95, 1.0)]
    record = {
        "command": "python benchmarks/data_styles.py",
        "commit": "abc",
        "date": "2026-12-24",
        "seconds": 2700.0,
        "machine": "vm | CPU | 2 cores",
        "results": {"episodes": 10, "orders": 20, "rows": rows},
    }
    text = results_page.data_styles(record)
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("| rest"))
    assert lines[first] == "| rest | 0 | 100%, 100%, 100% | 48 of 48 | 100% | 18 of 20 | 100% |"
    assert lines[first + 1].startswith("| direct | 0 |") and lines[first + 2].startswith("| direct | 1 |")
    assert "- direct: random orders 92% (90%-95%); hand-over cells at or above 90% 45 (44-46) of 48; " in text
    assert "the lowest canonical task 98% (95%-100%)." in text
