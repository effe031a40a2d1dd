"""Initiation sets: each skill's demonstrated starts, and the approach to them."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from skills.features import ActionPositions
from skills.initiation import InitiationSets, approach_action, typical_start
from skills.library import LibraryError, SkillLibrary
from skills.segments import Segments


def two_trajectories():
    """Skill 0 starts at step 0, skill 1 at the boundary; observation = [t, 10 t, 100 t]."""
    obs = [np.outer(np.arange(20.0) + 100 * i, [1.0, 10.0, 100.0]) for i in range(2)]
    return obs, [[5], [12]], [[0, 1], [0, 1]]


def test_starts_are_the_positions_at_each_segment_start():
    obs, bounds, skills = two_trajectories()
    sets = InitiationSets.from_segments(obs, Segments(bounds, skills, 2), dims=(0, 1))
    np.testing.assert_array_equal(sets.positions, [[0, 0], [5, 50], [100, 1000], [112, 1120]])
    np.testing.assert_array_equal(sets.skills, [0, 1, 0, 1])
    assert sets.distance(np.array([3.0, 46.0]), 1) == pytest.approx(np.hypot(2, 4))
    assert any(np.array_equal(sets.goal(1), row) for row in ([5, 50], [112, 1120]))


def test_each_demonstrated_context_has_its_own_start_and_the_nearest_is_the_goal():
    """Recorded straight on, skill 2 starts where skill 0 or skill 1 left the arm: the
    approach heads for the typical start of the context nearest where the arm is."""
    rng = np.random.default_rng(0)
    after_0 = rng.normal([0.0, 0.0], 0.05, (12, 2))
    after_1 = rng.normal([5.0, 5.0], 0.05, (12, 2))
    positions = np.vstack([after_0, after_1, [[9.0, 9.0], [-9.0, 0.0]]])
    skills = np.r_[np.full(24, 2), 0, 1]
    contexts = np.r_[np.zeros(12, int), np.ones(12, int), -1, -1]
    sets = InitiationSets(positions, skills, 3, predecessors=contexts)
    assert np.abs(sets.goal(2, np.array([4.0, 4.5])) - 5.0).max() < 0.2
    assert np.abs(sets.goal(2, np.array([-1.0, 0.5]))).max() < 0.2
    again = InitiationSets.from_arrays(sets.to_arrays(), 3)
    np.testing.assert_array_equal(again.predecessors, contexts)
    np.testing.assert_array_equal(again.goal(2, np.array([4.0, 4.5])), sets.goal(2, np.array([4.0, 4.5])))
    obs, bounds, skill_ids = two_trajectories()
    found = InitiationSets.from_segments(obs, Segments(bounds, skill_ids, 2), dims=(0, 1))
    np.testing.assert_array_equal(found.predecessors, [-1, 0, -1, 0])  # skill 1 always after skill 0


def test_predecessors_are_optional_and_checked():
    obs, bounds, skill_ids = two_trajectories()
    found = InitiationSets.from_segments(obs, Segments(bounds, skill_ids, 2), dims=(0, 1))
    unknown = InitiationSets(found.positions, found.skills, 2)  # no contexts recorded
    assert unknown.predecessors is None and "contexts" not in unknown.to_arrays()
    np.testing.assert_array_equal(unknown.goal(1, np.zeros(2)), unknown.goal(1))  # one context
    with pytest.raises(ValueError, match=r"predecessors must be skill ids 0..1 or -1 .* got \[-1, 0, 5\]"):
        InitiationSets(found.positions, found.skills, 2, predecessors=[-1, 0, -1, 5])


def test_a_start_unlike_the_others_is_no_approach_goal():
    """Forty trajectories start skill 1 near (1, 1); one starts it far off, at (5, 5)."""
    rng = np.random.default_rng(0)
    obs, bounds, skills = [], [], []
    for i in range(41):
        o = np.zeros((20, 2))
        o[10:] = (5.0, 5.0) if i == 40 else 1.0 + rng.normal(0, 0.05, 2)
        obs.append(o)
        bounds.append([10])
        skills.append([0, 1])
    sets = InitiationSets.from_segments(obs, Segments(bounds, skills, 2), dims=(0, 1))
    assert sets.distance(np.array([4.9, 5.0]), 1) == pytest.approx(0.1)  # still in the set ...
    assert np.abs(sets.goal(1) - 1.0).max() < 0.3  # ... but not a goal, however near the arm is


def test_the_approach_heads_for_the_most_typical_start():
    """Thirty starts packed at the origin, ten spread on a ring of radius 0.5 around it: the
    goal is a packed one, and among the starts an approach may use, the most packed of those."""
    rng = np.random.default_rng(1)
    angles = np.linspace(0, 2 * np.pi, 10, endpoint=False)
    ring = 0.5 * np.c_[np.cos(angles), np.sin(angles)]
    positions = np.r_[rng.normal(0, 0.02, (30, 2)), ring]
    everyone = np.ones(40, dtype=bool)
    best = typical_start(positions, everyone)
    assert best < 30
    sets = InitiationSets(positions, np.zeros(40, dtype=int), 1)
    np.testing.assert_array_equal(sets.goal(0), positions[best])
    ring_only = np.r_[np.zeros(30, dtype=bool), np.ones(10, dtype=bool)]
    assert typical_start(positions, ring_only) >= 30
    assert typical_start(positions[:1], everyone[:1]) == 0  # one start: that one


def test_bad_initiation_input_is_named():
    obs, bounds, skills = two_trajectories()
    with pytest.raises(ValueError, match="needs at least one start.*\\[2\\]"):
        InitiationSets.from_segments(obs, Segments(bounds, skills, 3), dims=(0,))
    with pytest.raises(ValueError, match="boundaries need"):
        Segments([[5, 9], [12]], skills, 2)
    with pytest.raises(ValueError, match="one skill id per row"):
        InitiationSets(np.zeros((3, 2)), np.zeros(2), 1)
    sets = InitiationSets.from_segments(obs, Segments(bounds, skills, 2), dims=(0,))
    with pytest.raises(ValueError, match="valid ids are 0..1"):
        sets.distance(np.zeros(1), 5)


def test_approach_moves_every_target_towards_the_goal_at_most_speed():
    moves = ActionPositions(dims=(2, 0), scale=0.5)
    obs = np.array([1.0, 7.0, 0.0])
    action = approach_action(obs, goal=np.array([0.1, 0.5]), positions=moves, speed=0.4)
    np.testing.assert_allclose(action, [0.2, -0.4])  # (0.1 - 0) / 0.5; (0.5 - 1) / 0.5 clipped


def test_library_rejects_a_tampered_initiation_file(tiny_library, tmp_path):
    assert tiny_library.initiation is not None  # the pipeline keeps every skill's starts
    assert set(tiny_library.initiation.skills.tolist()) == set(range(tiny_library.n_skills))
    path = copy.deepcopy(tiny_library).save(tmp_path / "lib")  # save() repoints the library it saves
    loaded = SkillLibrary.load(path)
    np.testing.assert_array_equal(loaded.initiation.positions, tiny_library.initiation.positions)
    np.savez_compressed(path / "initiation.npz", positions=np.zeros((1, 9)), skills=np.zeros(1, dtype=int))
    with pytest.raises(LibraryError, match="initiation.npz: corrupted"):
        SkillLibrary.load(path)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["components"].pop("initiation")
    (path / "manifest.json").write_text(json.dumps(manifest))
    assert SkillLibrary.load(path).initiation is None  # a library without starts still loads


def test_unusable_starts_are_never_approached_but_still_count_as_near():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]])
    sets = InitiationSets(positions, np.array([0, 0, 1]), 2, usable=np.array([False, True, True]))
    assert sets.distance(np.array([0.1, 0.0]), 0) == pytest.approx(0.1)  # near a demonstrated start
    np.testing.assert_array_equal(sets.goal(0), [1.0, 0.0])  # the usable one
    back = InitiationSets.from_arrays(sets.to_arrays(), 2)
    np.testing.assert_array_equal(back.usable, sets.usable)
    assert "usable" not in InitiationSets(positions, np.array([0, 0, 1]), 2).to_arrays()  # all usable
    none_usable = InitiationSets(positions, np.array([0, 0, 1]), 2, usable=np.array([False, False, True]))
    assert none_usable.goal(0).tolist() in ([0.0, 0.0], [1.0, 0.0])  # falls back on every start
    with pytest.raises(ValueError, match="one flag per start"):
        InitiationSets(positions, np.array([0, 0, 1]), 2, usable=np.array([True]))


def test_verification_marks_the_start_groups_a_skill_does_not_work_from(tiny_library, monkeypatch, tmp_path):
    """Groups come from each skill's predecessors in the canonical sequences; a group that
    works clearly less often than the skill's best is kept out of the approach goals."""
    import dataclasses

    import loki_gym.verify as verify

    skill = tiny_library.canonical_sequences[tiny_library.tasks[0]][-1]
    other = [s for s in range(tiny_library.n_skills) if s != skill][0]
    # Make `skill` follow two different skills in the canonical sequences.
    library = dataclasses.replace(tiny_library, canonical_sequences={"A": [other, skill], "B": [skill]})
    groups = verify.start_groups(library, skill)
    assert set(groups.tolist()) == {0, 1}
    rates = iter([0.9, 0.1])
    monkeypatch.setattr(verify, "works_from", lambda *args: next(rates))
    checked = verify.verify_initiation(library, episodes=2, log=lambda _: None)
    mine = checked.initiation.usable[checked.initiation.skills == skill]
    np.testing.assert_array_equal(mine, groups == 0)
    assert checked.initiation.usable[checked.initiation.skills != skill].all()
    path = checked.save(tmp_path / "verified")
    np.testing.assert_array_equal(SkillLibrary.load(path).initiation.usable, checked.initiation.usable)
