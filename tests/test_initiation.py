"""Initiation sets: each skill's demonstrated starts, and the approach to them."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from skills.features import ActionPositions
from skills.initiation import InitiationSets, approach_action
from skills.library import LibraryError, SkillLibrary


def two_trajectories():
    """Skill 0 starts at step 0, skill 1 at the boundary; observation = [t, 10 t, 100 t]."""
    obs = [np.outer(np.arange(20.0) + 100 * i, [1.0, 10.0, 100.0]) for i in range(2)]
    return obs, [[5], [12]], [[0, 1], [0, 1]]


def test_starts_are_the_positions_at_each_segment_start():
    obs, bounds, skills = two_trajectories()
    sets = InitiationSets.from_segments(obs, bounds, skills, n_skills=2, dims=(0, 1))
    np.testing.assert_array_equal(sets.positions, [[0, 0], [5, 50], [100, 1000], [112, 1120]])
    np.testing.assert_array_equal(sets.skills, [0, 1, 0, 1])
    assert sets.distance(np.array([3.0, 46.0]), 1) == pytest.approx(np.hypot(2, 4))
    np.testing.assert_array_equal(sets.nearest(np.array([110.0, 1100.0]), 1), [112, 1120])
    np.testing.assert_array_equal(sets.nearest(np.array([110.0, 1100.0]), 0), [100, 1000])


def test_bad_initiation_input_is_named():
    obs, bounds, skills = two_trajectories()
    with pytest.raises(ValueError, match="needs at least one start.*\\[2\\]"):
        InitiationSets.from_segments(obs, bounds, skills, n_skills=3, dims=(0,))
    with pytest.raises(ValueError, match="boundaries need"):
        InitiationSets.from_segments(obs, [[5, 9], [12]], skills, n_skills=2, dims=(0,))
    with pytest.raises(ValueError, match="one skill id per row"):
        InitiationSets(np.zeros((3, 2)), np.zeros(2), 1)
    sets = InitiationSets.from_segments(obs, bounds, skills, n_skills=2, dims=(0,))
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
