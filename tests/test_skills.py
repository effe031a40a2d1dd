"""The discovery toolkit: input checks, alignment, metrics, and a tiny end-to-end fit."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from skills.ablations import WithoutMacro, WithoutMicro
from skills.align import canonical_sequence, collapse, edit_distance, force_align, merge_short, step_skills
from skills.discovery import SkillDiscovery
from skills.effects import allowed_splits, displacement, effect_groups, noise_threshold
from skills.macro import EVQVAESegmenter, change_points
from skills.metrics import boundary_scores, canonical_correct, hungarian_accuracy
from skills.micro import SequenceVAESegmenter
from skills.refiners import EffectRefiner, KMeansRefiner
from tests.helpers import synthetic


def test_change_points_find_the_levels_of_an_entropy_like_signal():
    rng = np.random.default_rng(0)
    levels = np.repeat([0.1, 1.1, 0.1, 0.7], [60, 40, 80, 50])
    signal = levels + rng.normal(0.0, 0.05, len(levels))
    found = change_points(signal, penalty=3.0, min_size=10)
    assert len(found) == 3
    assert np.abs(np.array(found) - [60, 100, 180]).max() <= 2
    assert change_points(signal[:15], penalty=3.0, min_size=10) == []  # shorter than two segments
    assert change_points(np.zeros(50), penalty=3.0, min_size=10) == []  # constant: no change


def tiny_discovery(refiner=None, **kwargs) -> SkillDiscovery:
    """SkillDiscovery with stages 1 and 2 small enough to fit in a second."""
    stages = {
        "macro": EVQVAESegmenter(epochs=2, hidden=16, min_size=5),
        "micro": SequenceVAESegmenter(epochs=2, hidden=16, window=8),
    }
    return SkillDiscovery(
        refiner=refiner or KMeansRefiner(n_intrinsic=1, refine_clusters=3, random_state=3),
        **(stages | kwargs),
    )


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda o, a: (o[:1] + [o[1][:, :1]] + o[2:], a), "dimensions"),
        (lambda o, a: ([x.copy() for x in o], a), None),
        (lambda o, a: (o, a[:-1]), "observation arrays but"),
        (lambda o, a: ([o[0][:-1]] + o[1:], a), "expected T\\+1"),
    ],
)
def test_bad_trajectories_are_named(mutate, message):
    obs, act, tasks = synthetic()
    obs, act = mutate(obs, act)
    model = EVQVAESegmenter(epochs=1, hidden=8)
    if message is None:
        model.fit(obs, act, tasks)  # a valid copy fits
    else:
        with pytest.raises(ValueError, match=message):
            model.fit(obs, act, tasks)


def test_nan_short_and_lonely_inputs_get_clear_errors():
    obs, act, tasks = synthetic()
    bad = [o.copy() for o in obs]
    bad[2][5, 1] = np.nan
    with pytest.raises(
        ValueError, match=r"trajectory 2 \(0-based\): observations hold NaN or inf from step 5$"
    ):
        EVQVAESegmenter(epochs=1).fit(bad, act, tasks)
    with pytest.raises(ValueError, match="shorter than"):
        SequenceVAESegmenter(window=100, epochs=1).fit(obs, act, tasks)
    with pytest.raises(ValueError, match="at least two tasks"):
        EVQVAESegmenter(epochs=1).fit(obs, act, ["A"] * len(obs))
    with pytest.raises(ValueError, match="at least two trajectories"):
        SkillDiscovery().fit(obs[:3], act[:3], ["A", "B", "A"])


def test_force_align_finds_clean_switches():
    centroids = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    emb = np.vstack(
        [np.tile(centroids[2], (20, 1)), np.tile(centroids[0], (30, 1)), np.tile(centroids[1], (25, 1))]
    )
    emb += np.random.default_rng(0).normal(0, 0.3, emb.shape)
    assert force_align(emb, [2, 0, 1], centroids, min_length=5) == [20, 50]


def test_sequences_and_merging():
    assert collapse([3, 3, 1, 1, 2, 2, 2]) == (3, 1, 2)
    assert edit_distance([1, 2, 3], [1, 3]) == 1
    assert canonical_sequence([(1, 2), (1, 2), (1, 3)]) == (1, 2)
    emb = np.vstack([np.zeros((30, 1)), np.ones((3, 1)) * 0.9, np.ones((30, 1))])
    assert merge_short(emb, [30, 33], min_length=10) == [30]


def test_metrics_on_hand_made_cases():
    score = boundary_scores([[10, 50, 90]], [[12, 60]], tolerance=4)
    assert (score.precision, score.recall) == (pytest.approx(1 / 3), 0.5)
    assert boundary_scores([[10, 11]], [[10]], tolerance=4).precision == 0.5  # one match per truth
    labels = step_skills([3], [7, 9], 6)
    assert labels.tolist() == [7, 7, 7, 9, 9, 9]
    acc, match = hungarian_accuracy([labels], [np.array(list("aaabbb"))])
    assert acc == 1.0 and match == {7: "a", 9: "b"}
    right = canonical_correct({"X": [0, 1], "Y": [0, 2]}, {"X": ["m", "k"], "Y": ["m", "h"]})
    wrong = canonical_correct({"X": [0, 1], "Y": [1, 2]}, {"X": ["m", "k"], "Y": ["m", "h"]})
    assert right == {"X": True, "Y": True} and not all(wrong.values())


def test_discovery_end_to_end_on_synthetic_data_is_repeatable():
    obs, act, tasks = synthetic(n=6)

    def fit():
        return tiny_discovery(random_state=3).fit(obs, act, tasks)

    a, b = fit(), fit()
    assert a.canonical_sequences_ == b.canonical_sequences_
    assert [s.boundaries for s in a.segmentations_] == [s.boundaries for s in b.segmentations_]
    seg = a.segment(obs[0], act[0], "A")
    assert len(seg.boundaries) == len(a.canonical_sequences_["A"]) - 1
    assert seg.embeddings.shape[0] == len(seg.skills)
    with pytest.raises(ValueError, match="unknown task 'Z'"):
        a.segment(obs[0], act[0], "Z")


def world_trajectories(n: int = 6, seed: int = 0):
    """A 2-D hand that moves object 1, then object 2 (tasks A, B) or object 3 (task C)."""
    rng = np.random.default_rng(seed)
    obs, act, tasks = [], [], []
    for i in range(n):
        task = "AB"[i % 2]
        shift = int(rng.integers(-4, 5))
        a = np.zeros((90, 2))
        a[: 20 + shift] = [0.05, 0.0]  # reach object 1
        a[20 + shift : 40 + shift] = [0.0, 0.05]  # push it
        a[40 + shift : 65] = [-0.05, 0.0]  # reach the next object
        a[65:] = [0.0, -0.05] if task == "A" else [0.0, 0.08]  # push it
        a += rng.normal(0, 0.005, a.shape)
        hand = np.vstack([np.zeros((1, 2)), np.cumsum(a, axis=0)])
        world = np.zeros((91, 2))
        world[21 + shift : 41 + shift, 0] = np.linspace(0, 1, 20)
        world[41 + shift :, 0] = 1.0
        world[66:, 1] = np.linspace(0, 1, 25) * (1 if task == "A" else -1)
        world += rng.normal(0, 0.002, world.shape)
        obs.append(np.hstack([hand, world]))
        act.append(a)
        tasks.append(task)
    return obs, act, tasks


def test_effect_groups_bridge_pauses_and_separate_objects():
    world = np.zeros((101, 3))
    world[10:19, 0] = np.linspace(0, 0.4, 9)
    world[19:23, 0] = 0.4  # a short pause, bridged
    world[23:31, 0] = np.linspace(0.4, 1.0, 8)
    world[31:, 0] = 1.0
    world[50:71, 2] = np.linspace(0, 1, 21)
    world[71:, 2] = 1.0
    world += np.random.default_rng(0).normal(0, 0.001, world.shape)
    disp = displacement(world, lag=3)
    groups = effect_groups(disp, noise_threshold([disp.sum(axis=1)]))
    assert len(groups) == 2
    assert [int(np.argmax(g.profile)) for g in groups] == [0, 2]
    assert abs(groups[0].start - 8) <= 3 and abs(groups[0].end - 30) <= 3
    assert abs(groups[1].start - 48) <= 3 and abs(groups[1].end - 70) <= 3
    allowed = allowed_splits(groups, len(disp))
    assert not allowed[20] and allowed[40]
    with pytest.raises(ValueError, match="never move"):
        noise_threshold([np.zeros(50)])


def test_force_align_respects_allowed_cuts_and_drops_an_impossible_rule():
    centroids = np.array([[0.0], [5.0]])
    emb = np.vstack([np.zeros((30, 1)), np.full((30, 1), 5.0)])
    allowed = np.ones(60, dtype=bool)
    allowed[25:40] = False
    assert force_align(emb, [0, 1], centroids, min_length=5) == [30]
    assert force_align(emb, [0, 1], centroids, min_length=5, allowed=allowed) == [25 - 1]  # cheaper than 40
    nowhere = np.zeros(60, dtype=bool)
    assert force_align(emb, [0, 1], centroids, min_length=5, allowed=nowhere) == [30]


def test_discovery_is_a_scikit_learn_estimator_that_leaves_its_parts_untouched():
    """`fit` clones the stage estimators it was given (they stay unfitted, their settings
    as they were), `clone` and `set_params` work as in scikit-learn, and a clone fitted on
    the same data finds the same skills."""
    obs, act, tasks = synthetic(n=6)
    model = tiny_discovery(progress=True)
    given = {name: model.get_params()[name] for name in ("macro", "micro", "refiner")}
    before = {name: dict(vars(est)) for name, est in given.items()}
    model.fit(obs, act, tasks)
    for name, est in given.items():
        assert vars(est) == before[name]  # nothing fitted, no progress bar switched on
        fitted = getattr(model, f"{name}_")
        assert fitted is not est and fitted.get_params(deep=False).keys() == est.get_params(deep=False).keys()
    assert model.macro_.progress and not model.macro.progress
    twin = clone(model).set_params(macro__epochs=3)
    assert twin.macro.epochs == 3 and model.macro.epochs == 2 and twin.refiner is not model.refiner
    again = clone(model).fit(obs, act, tasks)
    assert again.canonical_sequences_ == model.canonical_sequences_
    assert [s.boundaries for s in again.segmentations_] == [s.boundaries for s in model.segmentations_]
    data = model.demonstrations_
    assert data.segments.boundaries == [s.boundaries for s in model.segmentations_]
    assert data.embeddings.shape == (data.segments.n_skills, model.micro_.latent_dim)


def test_effect_refinement_splits_between_what_moves():
    obs, act, tasks = world_trajectories(n=8)

    refiner = EffectRefiner(effect_features=[2, 3], split_features=[0, 1], n_skills=3)
    fitted = tiny_discovery(refiner).fit(obs[:6], act[:6], tasks[:6])
    a, b = fitted.canonical_sequences_["A"], fitted.canonical_sequences_["B"]
    assert len(a) == len(b) == 2 and a[0] == b[0] and a[1] != b[1]  # object 1 is shared
    for o, x, t in zip(obs[6:], act[6:], tasks[6:], strict=True):
        (split,) = fitted.segment(o, x, t).boundaries
        assert 40 <= split <= 66  # after object 1 stops, before the next object moves
    # The training segments are what `segment` gives on the same trajectories (beta and pi
    # learn from them), and their embeddings are the means over those very segments.
    for i, (o, x, t) in enumerate(zip(obs[:6], act[:6], tasks[:6], strict=True)):
        seg = fitted.segment(o, x, t)
        assert seg.boundaries == fitted.segmentations_[i].boundaries
        np.testing.assert_allclose(seg.embeddings, fitted.segmentations_[i].embeddings, rtol=1e-5, atol=1e-6)


def returning_trajectories(n: int = 8, seed: int = 0):
    """A 2-D hand that pushes object 1, goes back to where it started, then pushes object 2
    (task A) or object 3 (task B); returns (obs, act, tasks, the steps it is back at rest)."""
    rng = np.random.default_rng(seed)
    obs, act, tasks, rests = [], [], [], []
    for i in range(n):
        task = "AB"[i % 2]
        s = int(rng.integers(-4, 5))
        a = np.zeros((120, 2))
        a[: 20 + s] = [0.05, 0.0]  # reach object 1
        a[20 + s : 40 + s] = [0.0, 0.05]  # push it
        a[40 + s : 65 + s] = -np.array([0.05 * (20 + s), 1.0]) / 25  # back to the start
        a[65 + s : 85 + s] = [-0.05, 0.0]  # reach the next object
        a[85 + s : 105 + s] = [0.0, -0.05] if task == "A" else [0.0, 0.08]  # push it
        a += rng.normal(0, 0.002, a.shape)
        hand = np.vstack([np.zeros((1, 2)), np.cumsum(a, axis=0)])
        world = np.zeros((121, 3))
        world[21 + s : 41 + s, 0] = np.linspace(0, 1, 20)
        world[41 + s :, 0] = 1.0
        world[86 + s : 106 + s, 1 if task == "A" else 2] = np.linspace(0, 1, 20)
        world[106 + s :, 1 if task == "A" else 2] = 1.0
        world += rng.normal(0, 0.002, world.shape)
        obs.append(np.hstack([hand, world]))
        act.append(a)
        tasks.append(task)
        rests.append(65 + s)
    return obs, act, tasks, rests


def test_effect_refinement_can_hand_over_at_the_rest_posture():
    obs, act, tasks, rests = returning_trajectories()
    refiner = EffectRefiner(effect_features=[2, 3, 4], split_features=[0, 1], n_skills=3, handover="rest")
    fitted = tiny_discovery(refiner).fit(obs[:6], act[:6], tasks[:6])
    for o, x, t, rest in zip(obs[6:], act[6:], tasks[6:], rests[6:], strict=True):
        (split,) = fitted.segment(o, x, t).boundaries
        assert abs(split - rest) <= 2  # where the hand is back at its start
    with pytest.raises(ValueError, match="handover must be one of"):
        tiny_discovery(EffectRefiner(effect_features=[2], n_skills=3, handover="middle")).fit(obs, act, tasks)


def direct_trajectories(n: int = 8, seed: int = 0):
    """A 2-D hand that pushes object 1, backs off, pauses a while, then goes straight on to
    object 2 (task A) or object 3 (task B); returns (obs, act, tasks, the steps its approach
    to the next object begins)."""
    rng = np.random.default_rng(seed)
    obs, act, tasks, starts = [], [], [], []
    for i in range(n):
        task = "AB"[i % 2]
        s, pause = int(rng.integers(-4, 5)), int(rng.integers(3, 12))
        a = np.zeros((120, 2))
        a[: 20 + s] = [0.05, 0.0]  # reach object 1
        a[20 + s : 40 + s] = [0.0, 0.05]  # push it
        a[40 + s : 48 + s] = [0.0, -0.03]  # back off, then stay still for `pause` steps
        go = 48 + s + pause
        a[go : go + 25] = [-0.04, -0.02] if task == "A" else [0.04, 0.03]  # straight on
        a[go + 25 : go + 45] = [0.0, -0.05] if task == "A" else [0.0, 0.08]  # push it
        a += rng.normal(0, 0.002, a.shape)
        hand = np.vstack([np.zeros((1, 2)), np.cumsum(a, axis=0)])
        world = np.zeros((121, 3))
        world[21 + s : 41 + s, 0] = np.linspace(0, 1, 20)
        world[41 + s :, 0] = 1.0
        k = 1 if task == "A" else 2
        world[go + 26 : go + 46, k] = np.linspace(0, 1, 20)
        world[go + 46 :, k] = 1.0
        world += rng.normal(0, 0.002, world.shape)
        obs.append(np.hstack([hand, world]))
        act.append(a)
        tasks.append(task)
        starts.append(go)
    return obs, act, tasks, starts


def test_effect_refinement_can_hand_over_where_the_next_approach_begins():
    """Recorded straight on, there is no rest posture: the split falls where the hand, done
    withdrawing and pausing, sets off towards the next object."""
    obs, act, tasks, starts = direct_trajectories()
    refiner = EffectRefiner(effect_features=[2, 3, 4], split_features=[0, 1], n_skills=3, handover="approach")
    fitted = tiny_discovery(refiner).fit(obs[:6], act[:6], tasks[:6])
    for o, x, t, start in zip(obs[6:], act[6:], tasks[6:], starts[6:], strict=True):
        (split,) = fitted.segment(o, x, t).boundaries
        assert abs(split - start) <= 2, (split, start)


def test_the_approach_start_is_the_knee_of_the_remaining_distance():
    from skills.refiners.effect import approach_start

    level, descent = np.full(12, 3.0), np.linspace(2.85, 0.1, 20)
    assert approach_start(np.r_[level, descent]) == 12
    assert approach_start(np.array([1.0, 0.5])) == 1  # too short to fit: the middle


def test_each_stage_can_be_switched_off_to_measure_it():
    """The ablations fit and segment like the stages they replace."""
    obs, act, tasks = world_trajectories(n=6)
    refiner = EffectRefiner(effect_features=[2, 3], split_features=[0, 1], n_skills=3)
    for stage in ({"macro": WithoutMacro()}, {"micro": WithoutMicro(window=8)}):
        model = tiny_discovery(refiner, position_features=[0, 1], **stage).fit(obs, act, tasks)
        seg = model.segment(obs[0], act[0], tasks[0])
        assert len(seg.boundaries) == len(model.canonical_sequences_[tasks[0]]) - 1
