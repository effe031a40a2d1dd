"""What a skill library scored in closed loop: canonical playback, hand-over cells, random orders.

`score` plays the three measurements on one pool (`loki run`'s closed-loop stage and the
curves over data budgets and recording styles call it); `Scorecard.from_results` reads the
figures back out of what it returned, or out of a saved `results.json`. Every figure is
strict (`loki_gym.success`), the kitchen's own count beside it; what passes is the
protocol's (`EvaluationProtocol.cell_pass`, `order_pass`).

    results = score(library, canonical_episodes=20, episodes=10, n_orders=20)
    card = Scorecard.from_results(results)
    print(card.line())
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass

from loki_gym.protocol import PROTOCOL, EvaluationProtocol

CANONICAL = " canonical"


@dataclass(frozen=True)
class Scorecard:
    """A library's closed-loop figures, strict, with the kitchen's own count beside them."""

    canonical: dict[str, float]
    """Task code -> share of episodes its canonical sequence did all of (empty: not played)."""
    cells_passed: int
    """Hand-over cells at or above `cell_pass` ..."""
    cells: int
    """... of the measurable ones (the first skill succeeded at least once)."""
    cells_kitchen_passed: int
    orders_mean: float | None
    """Random unseen orders: the mean share of episodes that did all four."""
    orders_passed: int
    """Orders at or above `order_pass`."""
    orders: int
    orders_kitchen_mean: float | None
    cell_pass: float = PROTOCOL.cell_pass
    order_pass: float = PROTOCOL.order_pass

    @classmethod
    def from_results(cls, results: dict) -> Scorecard:
        """From `score`'s result (`loki run`'s `results.json["closed_loop"]`)."""
        rows = results.get("rows", {})
        canonical = {k.removesuffix(CANONICAL): v["all"] for k, v in rows.items() if k.endswith(CANONICAL)}
        hand = results["handovers"]["summary"]
        orders = results["random_orders"]["summary"]
        return cls(
            canonical=canonical,
            cells_passed=hand["skills"]["passed"],
            cells=hand["skills"]["measurable"],
            cells_kitchen_passed=hand["skills_kitchen"]["passed"],
            orders_mean=orders["mean"],
            orders_passed=orders["passed"],
            orders=orders["orders"],
            orders_kitchen_mean=orders.get("kitchen_mean"),
            cell_pass=hand["skills"]["pass_mark"],
            order_pass=orders["pass_mark"],
        )

    def to_row(self) -> dict:
        """The figures as a record's row."""
        return asdict(self)

    @classmethod
    def from_row(cls, row: dict) -> Scorecard:
        """Back from a row `to_row` made (other keys of the row, its seed say, left aside)."""
        return cls(**{k: v for k, v in row.items() if k in cls.__dataclass_fields__})

    def line(self) -> str:
        """One line for a terminal."""
        canonical = ", ".join(f"{t} {v:.0%}" for t, v in self.canonical.items())
        return (
            (f"canonical {canonical}; " if canonical else "")
            + f"hand-overs {self.cells_passed} of {self.cells} cells at or above {self.cell_pass:.0%} "
            f"(the kitchen's count {self.cells_kitchen_passed}); {self.orders} random unseen orders: mean "
            f"{_share(self.orders_mean)}, {self.orders_passed} at or above {self.order_pass:.0%} (the "
            f"kitchen's count {_share(self.orders_kitchen_mean)})"
        )


def score(
    library,
    canonical_episodes: int,
    episodes: int,
    n_orders: int,
    protocol: EvaluationProtocol = PROTOCOL,
    pool: Executor | None = None,
    on_episode: Callable[[], None] | None = None,
    n_cells: int | None = None,
) -> dict:
    """Canonical playback (`canonical_episodes` a task; 0: not played), the hand-over matrix
    (`n_cells` of it drawn, default all) and `n_orders` random unseen orders, `episodes` a
    cell and an order, the skills alone (the experts' ceiling is the benchmarks'), on one
    pool. Returns `evaluate.closed_loop`'s result with "handovers" and "random_orders"."""
    from loki_gym import composition, evaluate
    from loki_gym.players import worker_pool

    shared = {"on_episode": on_episode, "experts": False}
    with worker_pool(pool) as pool:
        played = {"rows": {}}
        if canonical_episodes:
            played = evaluate.closed_loop(
                library, canonical_episodes, protocol, on_episode=on_episode, pool=pool
            )
        return played | {
            "handovers": composition.handover_matrix(
                library, episodes, protocol, n_cells=n_cells, pool=pool, **shared
            ),
            "random_orders": composition.random_orders(
                library, n_orders, episodes, protocol, pool=pool, **shared
            ),
        }


def spread(values: Sequence[float]) -> tuple[float, float, float]:
    """(median, lowest, highest): a figure over training seeds, never its best run alone."""
    return statistics.median(values), min(values), max(values)


#: The figures of a scorecard row spread over training seeds.
SPREAD_FIGURES = ("orders_mean", "orders_passed", "cells_passed")


def spread_by(rows: Sequence[dict], key: str) -> list[dict]:
    """Per value of `key` (a budget, a style), in first-seen order: the seeds and the `spread`
    of `SPREAD_FIGURES` and of the lowest canonical task (where played) over its rows."""
    out = []
    for group in dict.fromkeys(r[key] for r in rows):
        mine = [r for r in rows if r[key] == group]
        figures = {name: spread([r[name] for r in mine]) for name in SPREAD_FIGURES}
        if all(r.get("canonical") for r in mine):
            figures["canonical_lowest"] = spread([min(r["canonical"].values()) for r in mine])
        out.append({key: group, "seeds": [r["seed"] for r in mine], "cells": mine[0]["cells"]} | figures)
    return out


def _share(x: float | None) -> str:
    return "-" if x is None else f"{x:.1%}"
