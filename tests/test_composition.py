"""The composition figures: which cells and orders are measured, how they are drawn and scored."""

from __future__ import annotations

import numpy as np
import pytest

from loki_gym import composition, players, success
from loki_gym.kitchen import SUBTASKS, TASK_CODES, parse_task
from loki_gym.protocol import EvaluationProtocol

#: Four random actions before the first skill: short episodes for the tests.
FOUR = players.Setting(EvaluationProtocol(perturb_start=4))


def test_every_pair_the_experts_can_do_is_a_cell():
    cells = composition.handover_cells(SUBTASKS)
    # 7 from the start + 7 * 6 ordered pairs, less the one order the experts cannot do.
    assert len(cells) == 7 + 42 - 1
    assert ("hinge cabinet", "slide cabinet") not in cells
    assert ("slide cabinet", "hinge cabinet") in cells and (composition.START, "kettle") in cells


def test_unseen_orders_leave_out_the_tasks_and_what_the_experts_cannot_do():
    seen = [parse_task(TASK_CODES[t]) for t in ("MKSH", "MBTH", "MSSH")]
    pool = composition.unseen_orders(SUBTASKS, seen)
    assert len(pool) == 717 and len(set(pool)) == 717
    assert not {tuple(s) for s in seen} & set(pool)
    for order in pool:
        assert not ("hinge cabinet" in order and "slide cabinet" in order) or order.index(
            "slide cabinet"
        ) < order.index("hinge cabinet")


def test_orders_are_drawn_by_the_seed_not_picked():
    pool = composition.unseen_orders(SUBTASKS, [])
    first = composition.draw_orders(pool, 20)
    assert first == composition.draw_orders(pool, 20) and len(set(first)) == 20
    assert composition.draw_orders(pool, 20, seed=1) != first
    with pytest.raises(ValueError, match="n_orders must be between 1 and"):
        composition.draw_orders(pool, 0)


def test_a_handover_counts_only_where_the_first_skill_succeeded():
    runs = [
        {"completed": ["kettle", "microwave"], "first": True},
        {"completed": ["kettle"], "first": True},
        {"completed": ["microwave"], "first": False},  # kettle failed: not counted
    ]
    assert composition._handover_rate("kettle", "microwave", runs) == [0.5, 2]
    assert composition._handover_rate(composition.START, "microwave", runs) == [pytest.approx(2 / 3), 3]
    assert composition._handover_rate("kettle", "microwave", runs[2:]) == [None, 0]
    summary = composition.handover_summary([[1.0, 5], [0.8, 5], [None, 0]])
    assert summary == {
        "cells": 3,
        "measurable": 2,
        "passed": 1,
        "pass_mark": 0.9,
        "median": 0.9,
        "lowest": 0.8,
    }
    assert composition.handover_summary([[1.0, 5], [0.8, 5]], cell_pass=0.8)["passed"] == 2


def test_orders_summary_scores_all_four_against_the_experts():
    order = ["kettle", "microwave", "light switch", "hinge cabinet"]
    rows = [
        {"order": order, "skills": [4, 4, 3, 4], "experts": [4, 4, 4, 4]},
        {"order": order, "skills": [2, 4, 4, 4], "experts": [4, 4, 4, 2]},
    ]
    s = composition.orders_summary(rows)
    assert s["passed"] == 0 and s["pass_mark"] == 0.8 and s["mean"] == pytest.approx(0.75)
    assert composition.orders_summary(rows, order_pass=0.75)["passed"] == 2
    assert s["experts_mean"] == pytest.approx(0.875) and s["ratio"] == pytest.approx(0.75 / 0.875)


def test_without_the_experts_there_is_no_ceiling_to_compare_with():
    order = ["kettle", "microwave", "light switch", "hinge cabinet"]
    s = composition.orders_summary([{"order": order, "skills": [4, 3]}])
    assert s["mean"] == 0.5 and s["experts_mean"] is None and s["ratio"] is None


def test_skills_and_experts_play_the_same_starts(tiny_library):
    """One order from two seeds: the experts from SkillEnv's start, the skills in SkillEnv."""
    order = ["light switch"]
    experts = players.expert_runs(order, [1_000_000, 1_000_001], perturb_start=4)
    skills = players.skill_runs(tiny_library, order, [1_000_000, 1_000_001], perturb_start=4)
    assert [set(r) for r in experts] == [{"completed", "kitchen", "first"}] * 2
    assert all(r["completed"] == ["light switch"] for r in experts)  # the expert's ceiling
    assert len(skills) == 2 and all(set(r["completed"]) <= {"light switch"} for r in skills)


def test_flat_bc_is_told_the_task_that_begins_most_like_the_order():
    tasks = ["MBTH", "MKSH", "MSSH"]
    assert players.nearest_task(tasks, ["microwave", "kettle", "hinge cabinet", "top burner"]) == "MKSH"
    assert players.nearest_task(tasks, ["microwave", "light switch", "kettle", "top burner"]) == "MSSH"
    # No shared beginning: the task sharing most subtasks.
    assert players.nearest_task(tasks, ["top burner", "bottom burner", "kettle", "microwave"]) == "MBTH"


def test_the_references_play_the_same_orders(tiny_discovery):
    """The paper's execution and flat BC, from the discovery output's references."""
    order, seeds = ["light switch", "slide cabinet"], [1_000_000]
    library, references = str(tiny_discovery / "library"), str(tiny_discovery / "references")
    for player in ("skills", "experts", *composition.REFERENCE_PLAYERS):
        runs = players.play_in_worker(player, library, references, order, seeds, FOUR)
        assert len(runs) == 1 and set(runs[0]["completed"]) <= set(order)
    rows = [{"order": order, "skills": [2], "experts": [2], "paper": [1], "flat_bc": [0]}]
    summary = composition.orders_summary(rows)
    assert summary["paper_mean"] == 0.0 and summary["flat_bc_mean"] == 0.0 and summary["mean"] == 1.0


def test_one_pool_plays_every_player_in_the_seeds_order(tiny_discovery, tiny_library):
    """Chunks of seeds come back per order in the seeds' order, whoever plays them."""
    library, references = tiny_discovery / "library", tiny_discovery / "references"
    seeds, task = [1_000_000, 1_000_001, 1_000_002], tiny_library.tasks[0]
    ticks = []
    with players.worker_pool() as pool:
        canonical = players.fan_out(
            pool, "canonical", library, [task], seeds, FOUR, on_episode=lambda: ticks.append(1)
        )
        flat = players.fan_out(pool, "flat_bc", library, [parse_task(task)], seeds, FOUR, references)
    assert len(ticks) == 3 and [len(r) for r in canonical + flat] == [3, 3]
    one_by_one = [players.play_in_worker("canonical", str(library), None, task, [s], FOUR)[0] for s in seeds]
    assert canonical[0] == one_by_one
    assert all(set(name for name, _ in r["skills"]) <= set(tiny_library.skill_names) for r in canonical[0])
    with pytest.raises(ValueError, match="player must be one of"):
        players.fan_out(pool, "nobody", library, [task], seeds)


def test_success_is_judged_strictly_by_each_subtasks_own_skill():
    order = ["kettle", "light switch"]
    # The kettle passed the threshold on the way but its skill set it down short; the light
    # switch skill then shoved it in: the kitchen would count both, the strict rule neither.
    shoved = [("kettle", []), ("light switch", ["kettle", "light switch"])]
    assert success.strictly_done(order, shoved, at_end=order) == []
    done = [("kettle", ["kettle"]), ("light switch", ["kettle", "light switch"])]
    assert success.strictly_done(order, done, at_end=order) == order
    # Done by its skill but undone later: not done at the end.
    assert success.strictly_done(order, done, at_end=["light switch"]) == []
    # Out of order: done, but before the subtask named first.
    reversed_runs = [("light switch", ["light switch"]), ("kettle", ["kettle", "light switch"])]
    assert success.strictly_done(order, reversed_runs, at_end=order) == ["kettle"]
    # A high-level policy picks its own order.
    assert success.strictly_done(order, reversed_runs, at_end=order, ordered=False) == order


def test_the_kitchens_own_count_is_kept_beside_the_strict_one():
    runs = [
        {"completed": [], "kitchen": ["kettle", "microwave"], "first": False},
        {"completed": ["kettle", "microwave"], "kitchen": ["kettle", "microwave"], "first": True},
    ]
    assert composition._handover_rate("kettle", "microwave", runs) == [1.0, 1]
    assert composition._kitchen_handover_rate("kettle", "microwave", runs) == [1.0, 2]
    order = ["kettle", "microwave", "light switch", "hinge cabinet"]
    rows = [{"order": order, "skills": [0, 4], "experts": [4, 4], "skills_kitchen": [4, 4]}]
    summary = composition.orders_summary(rows)
    assert summary["mean"] == 0.5 and summary["kitchen_mean"] == 1.0


def test_the_split_holds_out_a_tenth_and_a_budget_keeps_the_first_per_task():
    from loki_gym.data.load import Trajectory
    from loki_gym.kitchen_discovery import DiscoverConfig, at_most_per_task, split_episodes

    def trajectory(i: int, task: str) -> Trajectory:
        return Trajectory(i, task, np.zeros((3, 59)), np.zeros((2, 9)))

    data = [trajectory(i, "MKSH") for i in range(20)] + [trajectory(20 + i, "MBTH") for i in range(3)]
    train, test = split_episodes(data, 0.1, seed=0)
    assert sorted(t.task for t in test) == ["MBTH", "MKSH", "MKSH"]  # a tenth, at least one
    kept = at_most_per_task(train, 2)
    assert [t.task for t in kept].count("MKSH") == 2 and [t.task for t in kept].count("MBTH") == 2
    mksh = sorted(t.episode_id for t in train if t.task == "MKSH")[:2]
    assert sorted(t.episode_id for t in kept if t.task == "MKSH") == mksh
    assert at_most_per_task(train, None) == train
    with pytest.raises(ValueError, match="train_per_task must be None or a positive int"):
        DiscoverConfig(train_per_task=0)


def test_one_scorecard_reads_what_a_library_scored_and_spreads_it_over_seeds():
    from loki_gym.scorecard import Scorecard, spread_by

    def skills(passed, measurable):
        return {"passed": passed, "measurable": measurable, "pass_mark": 0.9}

    results = {
        "rows": {"MKSH canonical": {"all": 1.0}, "MKSH flat BC": {"all": 0.0}},
        "handovers": {"summary": {"skills": skills(40, 48), "skills_kitchen": skills(41, 48)}},
        "random_orders": {"summary": {"orders": 20, "passed": 18, "pass_mark": 0.8, "mean": 0.9}},
    }
    card = Scorecard.from_results(results)
    assert card.canonical == {"MKSH": 1.0} and (card.cells_passed, card.cells) == (40, 48)
    assert card.orders_kitchen_mean is None and Scorecard.from_row({"seed": 3} | card.to_row()) == card
    assert "40 of 48 cells at or above 90%" in card.line() and "18 at or above 80%" in card.line()
    rows = [
        {"style": "a", "seed": s} | card.to_row() | {"orders_mean": m}
        for s, m in ((0, 0.5), (1, 0.7), (2, 0.6))
    ]
    (spread,) = spread_by(rows, "style")
    assert spread["orders_mean"] == (0.6, 0.5, 0.7) and spread["seeds"] == [0, 1, 2]
    assert spread["canonical_lowest"] == (1.0, 1.0, 1.0)
