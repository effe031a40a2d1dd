"""How well a skill library composes: the hand-over matrix and random unseen orders.

Both play the library's named skills in `SkillEnv` from perturbed starts (random actions
drawn from the reset seed; seeds from `PROTOCOL.seeds_from` up, disjoint from every
demonstration) and, unless told not to (`experts=False`: `loki run` leaves the ceiling to
the benchmarks), the scripted experts from the very same starts, as the ceiling.

- Hand-over matrix: cell (A, B) plays skill A then skill B (row "start": B alone); B's
  success counts over the episodes in which A completed its subtask. Pairs the experts
  cannot do in that order are left out.
- Random unseen orders: every order of four distinct subtasks the experts can do and that
  is none of the library's tasks is equally likely; `n_orders` are drawn with the
  protocol's `order_draw_seed`,
  never picked, and scored by all-four success. Given the discovery output's references,
  the same orders and starts are also played by the paper's execution (the library's skills
  with the paper's one-step policy, no approach) and by flat BC (conditioned on the library's
  task that begins most like the order), as references.

Every player runs in worker processes (`loki_gym.players`); give `pool` to share one pool
between several measurements. `protocol` (default: `PROTOCOL`) says where episodes start,
their seeds, the draw and what a cell and an order pass at.

    from loki_gym.composition import handover_matrix, random_orders
    matrix = handover_matrix(library, episodes=20)
    orders = random_orders(library, n_orders=20, episodes=20, references="out/discovery/references")
"""

from __future__ import annotations

import itertools
import os
import statistics
from collections.abc import Callable, Sequence
from concurrent.futures import Executor

import numpy as np

from loki_gym.experts.task import check_feasible
from loki_gym.kitchen import SUBTASKS, parse_task
from loki_gym.players import Setting, fan_out, worker_pool
from loki_gym.protocol import PROTOCOL, EvaluationProtocol

#: The hand-over matrix's column for a skill played first.
START = "start"
#: Who plays random orders beside the skills and the experts, given the references.
REFERENCE_PLAYERS = ("paper", "flat_bc")


def handover_cells(names: Sequence[str]) -> list[tuple[str, str]]:
    """(A, B) for every skill B from the start and after every other skill A the experts can
    do before it."""
    out = []
    for b in names:
        out.append((START, b))
        for a in names:
            if a != b and _feasible([a, b]):
                out.append((a, b))
    return out


def unseen_orders(
    names: Sequence[str], seen: Sequence[Sequence[str]], length: int = 4
) -> list[tuple[str, ...]]:
    """Every order of `length` of `names` the experts can do, less the `seen` ones."""
    seen = {tuple(s) for s in seen}
    return [o for o in itertools.permutations(names, length) if _feasible(o) and o not in seen]


def draw_orders(
    candidates: Sequence[tuple[str, ...]], n: int, seed: int = PROTOCOL.order_draw_seed
) -> list[tuple[str, ...]]:
    """`n` of `candidates` drawn uniformly without replacement, in their order."""
    if not 1 <= n <= len(candidates):
        raise ValueError(f"n_orders must be between 1 and {len(candidates)} (the unseen orders), got {n}")
    rng = np.random.default_rng(seed)
    return [candidates[i] for i in sorted(rng.choice(len(candidates), n, replace=False))]


def handover_matrix(
    library,
    episodes: int,
    protocol: EvaluationProtocol = PROTOCOL,
    on_episode: Callable[[], None] | None = None,
    n_cells: int | None = None,
    pool: Executor | None = None,
    experts: bool = True,
) -> dict:
    """Success of every skill B after every skill A (and from the start), skills and (with
    `experts`) experts; with `n_cells`, of that many cells drawn at random (the protocol's
    `order_draw_seed`), for a quick look.

    Returns {"cells": [[A, B], ...], "skills"/"experts": [[rate or None, n], ...] in the
    cells' order, "seeds": [first, last], "summary": {"skills": ..., "experts": ...}}."""
    names = [n for n in SUBTASKS if n in library.skill_names]
    cells = handover_cells(names)
    if n_cells is not None and n_cells < len(cells):
        cells = draw_orders(cells, n_cells, protocol.order_draw_seed)
    seeds = protocol.seeds(episodes)
    orders = [[b] if a == START else [a, b] for a, b in cells]
    runs = _play(library, orders, seeds, protocol, on_episode, pool=pool, experts=experts)
    result = {
        "cells": [list(c) for c in cells],
        "seeds": [seeds[0], seeds[-1]],
        "perturb_start": protocol.perturb_start,
    }
    for who, played in runs.items():
        result[who] = [_handover_rate(a, b, r) for (a, b), r in zip(cells, played, strict=True)]
    result["skills_kitchen"] = [
        _kitchen_handover_rate(a, b, r) for (a, b), r in zip(cells, runs["skills"], strict=True)
    ]
    result["summary"] = {
        who: handover_summary(result[who], protocol.cell_pass) for who in (*runs, "skills_kitchen")
    }
    return result


def handover_summary(rates: Sequence[Sequence], cell_pass: float = PROTOCOL.cell_pass) -> dict:
    """Cells at or above `cell_pass` of the measurable ones (A succeeded at least once),
    median, lowest."""
    values = [r for r, _ in rates if r is not None]
    return {
        "cells": len(rates),
        "measurable": len(values),
        "passed": sum(v >= cell_pass for v in values),
        "pass_mark": cell_pass,
        "median": statistics.median(values) if values else None,
        "lowest": min(values) if values else None,
    }


def random_orders(
    library,
    n_orders: int,
    episodes: int,
    protocol: EvaluationProtocol = PROTOCOL,
    on_episode: Callable[[], None] | None = None,
    references: str | os.PathLike | None = None,
    pool: Executor | None = None,
    experts: bool = True,
) -> dict:
    """All-four success of `n_orders` random unseen orders, skills and (with `experts`)
    experts on the same starts (a library of fewer than four skills: orders of all of them,
    as many as there are),
    and with `references` (the discovery output's folder) the paper's execution and flat BC.
    Returns {"orders": [{"order", "skills", "experts", ... (subtasks done per episode),
    "skills_all", "experts_all", ... (share of episodes with all done)}], "pool": how many
    unseen orders there were, "summary": {...}}."""
    names = [n for n in SUBTASKS if n in library.skill_names]
    candidates = unseen_orders(names, [parse_task(t) for t in library.tasks], min(4, len(names)))
    n = min(n_orders, len(candidates))
    picked = draw_orders(candidates, n, protocol.order_draw_seed) if candidates else []
    seeds = protocol.seeds(episodes)
    orders = [list(o) for o in picked]
    runs = _play(library, orders, seeds, protocol, on_episode, references, pool, experts)
    rows = []
    for i, order in enumerate(picked):
        counts = {who: [len(r["completed"]) for r in played[i]] for who, played in runs.items()}
        counts |= {f"{who}_kitchen": [len(r["kitchen"]) for r in played[i]] for who, played in runs.items()}
        rows.append(
            {"order": list(order)} | counts | {f"{who}_all": _all_done(order, c) for who, c in counts.items()}
        )
    return {
        "orders": rows,
        "pool": len(candidates),
        "draw_seed": protocol.order_draw_seed,
        "seeds": [seeds[0], seeds[-1]],
        "perturb_start": protocol.perturb_start,
        "summary": orders_summary(rows, protocol.order_pass),
    }


def orders_summary(rows: Sequence[dict], order_pass: float = PROTOCOL.order_pass) -> dict:
    """Orders at or above `order_pass` all-four, the mean all-four success and its ratio to the
    experts' (None where they did not play), and the references' means (`paper_mean`,
    `flat_bc_mean`) where they played."""
    if not rows:
        return {
            "orders": 0,
            "passed": 0,
            "pass_mark": order_pass,
            "mean": None,
            "experts_mean": None,
            "ratio": None,
        }
    skills = np.array([_all_done(r["order"], r["skills"]) for r in rows])
    out = {
        "orders": len(rows),
        "passed": int((skills >= order_pass).sum()),
        "pass_mark": order_pass,
        "mean": float(skills.mean()),
        "experts_mean": None,
        "ratio": None,
    }
    if "experts" in rows[0]:
        experts = np.array([_all_done(r["order"], r["experts"]) for r in rows])
        out["experts_mean"] = float(experts.mean())
        out["ratio"] = float(skills.mean() / experts.mean()) if experts.mean() else None
    if "skills_kitchen" in rows[0]:
        out["kitchen_mean"] = float(np.mean([_all_done(r["order"], r["skills_kitchen"]) for r in rows]))
    for who in REFERENCE_PLAYERS:
        if who in rows[0]:
            out[f"{who}_mean"] = float(np.mean([_all_done(r["order"], r[who]) for r in rows]))
    return out


def _all_done(order: Sequence[str], counts: Sequence[int]) -> float:
    """Share of episodes that completed every subtask of `order` (`counts`: subtasks done)."""
    return float(np.mean(np.asarray(counts) == len(order)))


def _handover_rate(a: str, b: str, runs: Sequence[dict]) -> list:
    """[B's success over the episodes where A succeeded (None: never), how many those were],
    strictly: A within the threshold when its skill ended; B within it when its own ended
    and A still at the end."""
    given = [b in r["completed"] for r in runs if a == START or r["first"]]
    return [float(np.mean(given)) if given else None, len(given)]


def _kitchen_handover_rate(a: str, b: str, runs: Sequence[dict]) -> list:
    """`_handover_rate` by the kitchen's own count (a subtask done once it passed the threshold)."""
    given = [b in r["kitchen"] for r in runs if a == START or a in r["kitchen"]]
    return [float(np.mean(given)) if given else None, len(given)]


def _feasible(order: Sequence[str]) -> bool:
    try:
        check_feasible(order)
    except ValueError:
        return False
    return True


def _play(
    library,
    orders: list,
    seeds: list[int],
    protocol: EvaluationProtocol,
    on_episode: Callable | None = None,
    references: str | os.PathLike | None = None,
    pool: Executor | None = None,
    experts: bool = True,
) -> dict[str, list]:
    """Per player ("skills", with `experts` "experts", with `references` `REFERENCE_PLAYERS`),
    the runs of every order from every seed (`loki_gym.players.fan_out`), in `pool` or a pool
    of its own; `on_episode` is called once per episode played."""
    players = ("skills",) + (("experts",) if experts else ())
    players += REFERENCE_PLAYERS if references is not None else ()
    setting = Setting(protocol)
    with worker_pool(pool) as pool:
        return {
            who: fan_out(pool, who, library.path, orders, seeds, setting, references, on_episode=on_episode)
            for who in players
        }
