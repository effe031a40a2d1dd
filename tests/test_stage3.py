"""Stage 3: termination, policies, baselines, naming, and the skill-library file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from skills.align import step_skills
from skills.bc_training import BCConfig, BCData, chunk_targets
from skills.features import ActionPositions, TransitionScaler
from skills.hierarchy_training import (
    HierarchyConfig,
    SegmentedDemonstrations,
    context_masks,
    fit_hierarchy,
    last_done,
    skill_effects,
    skill_embeddings,
    skill_inputs,
)
from skills.library import SkillLibrary
from skills.naming import name_skills
from skills.nets import NumpyMLP, NumpyMLPMean, mlp, training_device
from skills.parallel import fit_all
from skills.policy import ChunkedActor, ConditionedPolicy, member_seed
from skills.policy_baselines import FixedHorizonPrimitives, SkillDynamicsPrimitives
from skills.references import PolicyReferences
from skills.segments import Segments
from skills.termination import TerminationConfig, TerminationFunction
from tests.helpers import FAST, synthetic


def first_fire(beta: TerminationFunction, states: np.ndarray, skill: int, start: int) -> int | None:
    """The first step after `start` + min_steps at which beta exceeds its threshold."""
    first = start + beta.config.min_steps
    fired = np.flatnonzero(beta.probability(states[first:], skill) > beta.config.threshold)
    return int(first + fired[0]) if len(fired) else None


def test_beta_fires_at_the_end_of_a_hand_made_skill():
    """1-D states walk 0 -> 1 in 20 steps, then 1 -> 0: a skill ends wherever the state is 1 or 0."""
    rng = np.random.default_rng(0)
    up = np.linspace(0, 1, 21)
    states, bounds, skills = [], [], []
    for _ in range(8):
        s = np.concatenate([up, up[::-1][1:]])[:, None] + rng.normal(0, 0.005, (41, 1))
        states.append(s)
        bounds.append([20])
        skills.append([0, 1])
    # The paper's end-state form: the states themselves come back, so "done from here on"
    # (the default) is not a function of the state in this 1-D walk.
    config = TerminationConfig(epochs=150, hidden=32, min_steps=5, positives="end")
    beta = TerminationFunction(config).fit(states, Segments(bounds, skills, 2))
    test = np.concatenate([up, up[::-1][1:]])[:, None]
    assert first_fire(beta, test, 0, 0) in range(16, 25)  # within the +-4 of the metric
    assert first_fire(beta, test, 1, 20) in range(36, 41)
    # the skill-conditioned beta does not end "going up" when the state is at the bottom
    assert beta.probability(test[:1], 0)[0] < 0.5


def test_beta_after_form_says_done_from_the_end_on():
    """With positives='after', skill 0 counts as done on the whole rest of the trajectory.

    The hand walks 0 -> 1 and back; an object it pushes near the top moves 0 -> 1 and stays:
    what skill 0 did persists in the world, so "done" is a region of states, not one state.
    """
    rng = np.random.default_rng(1)
    up = np.linspace(0, 1, 21)
    hand = np.concatenate([up, up[::-1][1:]])
    thing = np.clip((np.arange(41) - 14) / 6, 0, 1)
    walk = np.stack([hand, thing], axis=1)
    states = [walk + rng.normal(0, 0.005, walk.shape) for _ in range(8)]
    config = TerminationConfig(epochs=150, hidden=32, min_steps=5, positives="after")
    beta = TerminationFunction(config).fit(states, Segments([[20]] * 8, [[0, 1]] * 8, 2))
    assert first_fire(beta, walk, 0, 0) in range(16, 25)
    assert (beta.probability(walk[24:], 0) > 0.5).all()  # on the way back, skill 0 is done
    assert (beta.probability(walk[:15], 0) < 0.5).all()
    with pytest.raises(ValueError, match="positives must be"):
        TerminationFunction(TerminationConfig(positives="late")).fit(
            states, Segments([[20]] * 8, [[0, 1]] * 8, 2)
        )


def test_the_last_skill_is_done_a_usual_tail_after_its_objects_settle():
    """Skill 0 moves thing 0 over steps 0-10 and hands over 5 steps later; skill 1 moves thing
    1 over steps 15-25 and the recording goes on to step 40. Skill 1 counts as done 5 steps
    after its thing settles, not only at the recording's last state."""
    t = np.arange(41.0)
    walk = np.stack([np.clip(t / 10, 0, 1), np.clip((t - 15) / 10, 0, 1)], axis=1)
    effects = np.eye(2)
    assert last_done([walk, walk], Segments([[15], [15]], [[0, 1], [0, 1]], 2), effects) == [30, 30]
    assert last_done([walk], Segments([[15]], [[1, 0]], 2), np.array([[0.0, 0.0], [1.0, 0.0]])) == [None]
    rng = np.random.default_rng(2)
    states = [walk + rng.normal(0, 0.005, walk.shape) for _ in range(8)]
    config = TerminationConfig(epochs=150, hidden=32, min_steps=5, positives="after")
    beta = TerminationFunction(config).fit(states, Segments([[15]] * 8, [[0, 1]] * 8, 2), last_done=[30] * 8)
    assert (beta.probability(walk[32:], 1) > 0.5).all()  # the tail counts as done ...
    assert (beta.probability(walk[16:24], 1) < 0.5).all()  # ... the move itself does not


def _library(tmp_path):
    obs, act, tasks = synthetic(n=6)
    scaler = TransitionScaler().fit(obs, act)
    bounds, skills = [[30]] * 6, [[0, 1]] * 6
    segments = Segments(bounds, skills, 2)
    emb = skill_embeddings([np.eye(2)] * 6, segments)
    parts = fit_hierarchy(SegmentedDemonstrations(obs, act, tasks, segments, emb, scaler), FAST)
    library = SkillLibrary(
        env_id="Test-v0",
        tasks=parts.tasks,
        skill_names=["first", "second"],
        canonical_sequences={"A": [0, 1], "B": [0, 1]},
        scaler=scaler,
        termination=parts.termination,
        policy=parts.policy,
        metadata={"note": "test"},
        written_by="an-app 1.0",
    )
    library.save(tmp_path / "lib")
    references = PolicyReferences(parts.tasks, emb, parts.embedding_policy, parts.flat_bc)
    references.save(tmp_path / "refs")
    return library, obs


def test_library_round_trip_gives_identical_actions(tmp_path):
    library, obs = _library(tmp_path)
    loaded = SkillLibrary.load(tmp_path / "lib")
    assert loaded.written_by == "an-app 1.0"  # the caller's stamp, kept by a re-save
    refs, refs_loaded = (PolicyReferences.load(tmp_path / "refs") for _ in range(2))
    for o in obs[0][:5]:
        for k in (0, 1):
            np.testing.assert_array_equal(library.act(o, k), loaded.act(o, k))
            assert library.beta(o, k) == loaded.beta(o, k)
    states = loaded.state(obs[0][:5])
    np.testing.assert_array_equal(
        refs.embedding_actions(loaded, states, [0, 1, 1, 0, 1]),
        refs_loaded.embedding_actions(loaded, states, [0, 1, 1, 0, 1]),
    )
    assert loaded.skill_names == ["first", "second"] and loaded.skill_id("second") == 1
    assert loaded.metadata == {"note": "test"} and loaded.env_id == "Test-v0"
    assert sorted(p.name for p in (tmp_path / "lib").iterdir()) == [
        "manifest.json",
        "policy.pt",
        "termination.pt",
    ]
    with pytest.raises(ValueError, match=r"no skill named 'third'; this library has \['first', 'second'\]"):
        loaded.skill_id("third")
    with pytest.raises(ValueError, match="valid ids are 0..1"):
        loaded.act(obs[0][0], 2)
    with pytest.raises(ValueError, match="flat BC knows the tasks"):
        refs_loaded.flat_bc_actor(loaded, "Z")


def test_library_errors_name_the_file(tmp_path):
    _library(tmp_path)
    lib = tmp_path / "lib"
    manifest = json.loads((lib / "manifest.json").read_text())

    def broken(change, pattern):
        bad = json.loads(json.dumps(manifest))
        change(bad)
        (lib / "manifest.json").write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=pattern):
            SkillLibrary.load(lib)
        (lib / "manifest.json").write_text(json.dumps(manifest))

    broken(lambda m: m.update(format_version=99), r"manifest.json: format version 99, but version \d+ is")
    broken(lambda m: m.update(format_version=0), r"format version 0")
    broken(lambda m: m["components"]["termination"]["config"].update(later=1), r"has no settings \['later'\]")
    broken(lambda m: m.update(format_version=-1), r"format version -1")
    norm = lambda m: m["normalisation"]  # noqa: E731
    broken(lambda m: norm(m)["obs_std_"].__setitem__(0, float("nan")), "obs_std_ must be .* finite")
    broken(lambda m: norm(m)["act_mean_"].__setitem__(0, float("inf")), "act_mean_ must be .* finite")
    broken(lambda m: norm(m)["act_std_"].__setitem__(0, 0.0), "act_std_ must be positive")
    broken(lambda m: m["components"]["policy"].update(file="../policy.pt"), "names file '../policy.pt'")
    broken(lambda m: m["skills"][1].update(id=0), r"skill ids must be 0..1, each once")
    broken(lambda m: m["canonical_sequences"].update(A=[0, 5]), r"name skills \[5\]; the library has 0..1")
    broken(lambda m: m["components"]["policy"].update(n_state=3), "cannot|size|malformed")
    broken(lambda m: m["skills"][1].update(name=m["skills"][0]["name"]), r"skill names must be distinct")
    broken(lambda m: m["skills"][1].update(name=""), r"skill names must be distinct, non-empty strings")
    (lib / "manifest.json").write_text('{"format_version": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ValueError, match="nested too deeply"):
        SkillLibrary.load(lib)
    (lib / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="holds a JSON list, not an object"):
        SkillLibrary.load(lib)
    (lib / "manifest.json").write_text(json.dumps(manifest)[:-20])
    with pytest.raises(ValueError, match="manifest.json: not valid JSON"):
        SkillLibrary.load(lib)
    (lib / "manifest.json").write_text(json.dumps(manifest))

    weights = (lib / "policy.pt").read_bytes()
    (lib / "policy.pt").write_bytes(weights[:-10] + b"0123456789")
    with pytest.raises(ValueError, match=r"policy.pt: corrupted"):
        SkillLibrary.load(lib)
    (lib / "policy.pt").write_bytes(weights)

    (lib / "termination.pt").unlink()
    with pytest.raises(ValueError, match=r"termination.pt: missing"):
        SkillLibrary.load(lib)
    with pytest.raises(ValueError, match="no such skill-library folder"):
        SkillLibrary.load(tmp_path / "nowhere")


def test_names_come_from_the_callback_and_stay_unique():
    obs = [np.arange(11.0)[:, None]] * 3
    namer = lambda seg: "up" if seg[-1, 0] > seg[0, 0] else None  # noqa: E731
    names = name_skills(obs, Segments([[5]] * 3, [[0, 1]] * 3, 3), namer)
    assert names == ["up", "up (2)", "skill 2"]
    assert name_skills(obs, Segments([[5]] * 3, [[0, 1]] * 3, 2)) == ["skill 0", "skill 1"]


def test_step_skills_and_baselines_fit():
    assert step_skills([2, 5], [3, 1, 4], 7).tolist() == [3, 3, 1, 1, 1, 4, 4]
    obs, act, _ = synthetic(n=4)
    states = [o / 10 for o in obs]
    opal = FixedHorizonPrimitives(latent=2, hidden=16, config=BCConfig(epochs=2, hidden=16)).fit(states, act)
    cond = opal.conditions(states[0], act[0])
    assert cond.shape == (len(act[0]), 2) and opal.act(states[0][:-1], cond).shape == act[0].shape
    dads = SkillDynamicsPrimitives(
        n_skills=2, hidden=16, em_rounds=1, dynamics_epochs=1, config=BCConfig(epochs=2, hidden=16)
    ).fit(states, act)
    onehot = dads.conditions(states[0], act[0])
    assert onehot.shape == (len(act[0]), 2) and set(onehot.sum(axis=1)) == {1.0}


def test_the_training_device_is_the_gpu_torch_sees_else_the_cpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert training_device() == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert training_device() == torch.device("cuda")


def test_every_fit_trains_on_the_training_device_and_hands_back_cpu_nets(monkeypatch):
    """One code path: each estimator asks `training_device` where to train; what it hands
    back lives on the CPU (the numpy copies and the saved files read it there)."""
    import skills.bc_training
    import skills.macro
    import skills.micro
    import skills.policy_baselines
    import skills.termination

    asked = []
    modules = (skills.macro, skills.micro, skills.bc_training, skills.policy_baselines, skills.termination)
    for module in modules:
        monkeypatch.setattr(
            module, "training_device", lambda m=module: asked.append(m) or torch.device("cpu")
        )
    obs, act, tasks = synthetic(n=4)
    states = [o / 10 for o in obs]
    conditions = [np.tile(np.eye(2, dtype=np.float32)[i % 2], (len(a), 1)) for i, a in enumerate(act)]
    small = BCConfig(epochs=1, hidden=16, layers=1)
    nets = [
        skills.macro.EVQVAESegmenter(epochs=1, hidden=8, min_size=5).fit(obs, act, tasks).model_,
        skills.micro.SequenceVAESegmenter(epochs=1, hidden=8, window=8).fit(obs, act, tasks).model_,
        ConditionedPolicy(small).fit(BCData([s[:-1] for s in states], act, conditions)).net_,
        FixedHorizonPrimitives(latent=2, hidden=8, config=small).fit(states, act).net_,
        SkillDynamicsPrimitives(n_skills=2, hidden=8, em_rounds=1, dynamics_epochs=1, config=small)
        .fit(states, act)
        .dynamics_,
        TerminationFunction(TerminationConfig(epochs=1, hidden=8))
        .fit(states, Segments([[30]] * 4, [[0, 1]] * 4, 2))
        .net_,
    ]
    assert set(asked) == set(modules)
    assert all(p.device.type == "cpu" for net in nets for p in net.parameters())


def test_numpy_forward_matches_torch_for_single_steps():
    """SkillEnv's one-state calls run in numpy; they must agree with the batched torch path."""
    obs, act, _ = synthetic(n=4)
    states = [np.asarray(o, dtype=np.float32) for o in obs]
    conditions = [np.tile(np.eye(2, dtype=np.float32)[i % 2], (len(a), 1)) for i, a in enumerate(act)]
    batch = np.vstack([s[:-1] for s in states])[:20]
    cond = np.vstack(conditions)[:20]
    for members in (1, 2):
        policy = ConditionedPolicy(BCConfig(epochs=2, hidden=32, layers=2, chunk=3, members=members))
        policy.fit(BCData([s[:-1] for s in states], act, conditions))
        one_by_one = np.stack([policy.act_chunk(x, c)[0] for x, c in zip(batch, cond, strict=True)])
        np.testing.assert_allclose(one_by_one, policy.act_chunk(batch, cond), rtol=1e-4, atol=1e-5)
    beta = TerminationFunction(TerminationConfig(epochs=2, hidden=16))
    beta.fit(states, Segments([[30]] * 4, [[0, 1]] * 4, 2))
    single = np.array([beta.probability(x, 1)[0] for x in batch])
    np.testing.assert_allclose(single, beta.probability(batch, 1), rtol=1e-4, atol=1e-6)


def test_chunk_for_a_fixed_condition_matches_act_chunk():
    obs, act, tasks = synthetic(n=2)
    states = [np.asarray(o[:-1], dtype=np.float32) for o in obs]
    conds = [np.tile(np.eye(3, dtype=np.float32)[[i]], (len(a), 1)) for i, a in enumerate(act)]
    for chunk, members in ((1, 1), (4, 1), (4, 3)):
        config = BCConfig(epochs=2, hidden=16, chunk=chunk, members=members)
        policy = ConditionedPolicy(config).fit(BCData(states, act, conds))
        probe = np.random.default_rng(1).normal(size=(5, 2)).astype(np.float32)
        for k in range(3):
            forward = policy.chunk_for(np.eye(3)[k])
            expected = policy.act_chunk(probe, np.tile(np.eye(3)[[k]], (5, 1)))
            got = np.stack([forward(p) for p in probe])
            np.testing.assert_allclose(got, expected.reshape(5, chunk, -1), rtol=1e-5, atol=1e-6)


def test_numpy_mlp_mean_is_the_mean_of_its_nets():
    torch.manual_seed(0)
    for layers in (1, 3):
        nets = [NumpyMLP(mlp(5, 4, hidden=8, layers=layers)) for _ in range(3)]
        x = np.random.default_rng(0).normal(size=(6, 5)).astype(np.float32)
        expected = np.mean([net(x) for net in nets], axis=0)
        np.testing.assert_allclose(NumpyMLPMean(nets)(x), expected, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="at least 2 nets, got 1"):
        NumpyMLPMean(nets[:1])


def test_members_train_apart_and_the_policy_acts_on_their_mean():
    obs, act, _ = synthetic(n=4)
    states = [np.asarray(o[:-1], dtype=np.float32) for o in obs]
    conds = [np.tile(np.eye(2, dtype=np.float32)[[i % 2]], (len(a), 1)) for i, a in enumerate(act)]
    config = BCConfig(epochs=3, hidden=16, chunk=2, members=3)
    policy = ConditionedPolicy(config, random_state=4).fit(BCData(states, act, conds))
    probe, cond = np.vstack(states)[:30], np.vstack(conds)[:30]
    with torch.no_grad():
        s, c = torch.as_tensor(probe), torch.as_tensor(cond)
        each = np.stack([net(s, c)[0].numpy() for net in policy.net_.members])
    assert min(np.abs(each[i] - each[j]).max() for i, j in ((0, 1), (0, 2), (1, 2))) > 1e-3
    np.testing.assert_allclose(policy.act_chunk(probe, cond), each.mean(axis=0), rtol=1e-5, atol=1e-6)
    for i in range(3):
        np.testing.assert_array_equal(policy.member(i).act_chunk(probe, cond), each[i])
    again = ConditionedPolicy(config, random_state=4).fit(BCData(states, act, conds))
    np.testing.assert_array_equal(again.act_chunk(probe, cond), policy.act_chunk(probe, cond))
    entry, tensors = policy.to_saved()
    back = ConditionedPolicy.from_saved(json.loads(json.dumps(entry)), tensors)
    np.testing.assert_array_equal(back.act_chunk(probe, cond), policy.act_chunk(probe, cond))
    with pytest.raises(ValueError, match="members is a number of networks, at least 1; got 0"):
        BCConfig(members=0)


def test_chunked_actor_is_the_exponentially_weighted_mean_of_overlapping_chunks():
    class Stub:
        config = BCConfig(chunk=3, ensemble_decay=0.5)
        relative_ = False

        def __init__(self):
            self.calls = 0

        def chunk_for(self, condition):
            def forward(state):
                self.calls += 1
                return np.arange(3, dtype=float)[:, None] + 10.0 * self.calls  # (chunk, 1)

            return forward

    actor = ChunkedActor(Stub())
    out = [float(actor(None, None)[0]) for _ in range(4)]
    # at step t the predictions made at t, t-1, t-2 (ages 0, 1, 2) cover now: 10(t+1), 10t+1, 10(t-1)+2
    w = np.exp(-0.5 * np.arange(3))
    expected = [10.0, (20 * w[0] + 11 * w[1]) / w[:2].sum()]
    for t in (2, 3):
        expected.append((10 * (t + 1) * w[0] + (10 * t + 1) * w[1] + (10 * (t - 1) + 2) * w[2]) / w.sum())
    np.testing.assert_allclose(out, expected)


def test_relative_chunks_are_targets_from_the_chunk_start():
    """Entry i of step t's chunk is where step t+i's action sends the target, seen from step t."""
    actions = np.array([[1.0], [2.0], [3.0]])
    positions = np.array([[0.0], [10.0], [30.0]])
    chunks = chunk_targets(actions, 2, positions)
    # t=0: a0 + p0 - p0, a1 + p1 - p0;  t=2: past the end the last step repeats
    np.testing.assert_array_equal(chunks[:, :, 0], [[1, 12], [2, 23], [3, 3]])
    np.testing.assert_array_equal(chunk_targets(actions, 2)[:, :, 0], [[1, 2], [2, 3], [3, 3]])


def test_chunked_actor_with_positions_ensembles_absolute_targets():
    """A policy that always aims at the target 5 gives 5 - position, however the arm lags;
    ensembled as increments, the older predictions would pull it elsewhere."""

    class Aims:
        config = BCConfig(chunk=3, ensemble_decay=0.1)
        relative_ = True

        def chunk_for(self, condition):
            return lambda state: np.full((3, 1), 5.0 - state[0])  # the target relative to the position seen

    actor = ChunkedActor(Aims())
    for position in (0.0, 1.0, 1.5, 4.0):
        p = np.array([position])
        np.testing.assert_allclose(actor(p, None, p), 5.0 - p)
    with pytest.raises(ValueError, match="pass the current `position`"):
        ChunkedActor(Aims())(np.zeros(1), None)


def test_library_with_action_positions_round_trips(tmp_path):
    obs, act, tasks = synthetic(n=6)
    scaler = TransitionScaler().fit(obs, act)
    moves = ActionPositions(dims=tuple(range(act[0].shape[1])), scale=0.5)
    bounds, skills = [[30]] * 6, [[0, 1]] * 6
    segments = Segments(bounds, skills, 2)
    emb = skill_embeddings([np.eye(2)] * 6, segments)
    data = SegmentedDemonstrations(
        obs, act, tasks, segments, emb, scaler, action_positions=moves, world_features=[1]
    )
    parts = fit_hierarchy(data, FAST)
    assert parts.policy.relative_ and parts.flat_bc.relative_
    library = SkillLibrary(
        env_id="Test-v0",
        tasks=parts.tasks,
        skill_names=["first", "second"],
        canonical_sequences={"A": [0, 1]},
        scaler=scaler,
        termination=parts.termination,
        policy=parts.policy,
        action_positions=moves,
        initiation=parts.initiation,
        effects=parts.effects,
    )
    library.save(tmp_path / "lib")
    loaded = SkillLibrary.load(tmp_path / "lib")
    assert loaded.action_positions == moves and loaded.policy.relative_
    np.testing.assert_array_equal(loaded.initiation.positions, parts.initiation.positions)
    np.testing.assert_array_equal(loaded.initiation.skills, parts.initiation.skills)
    np.testing.assert_array_equal(loaded.termination.input_masks_, parts.termination.input_masks_)
    np.testing.assert_array_equal(loaded.effects, parts.effects.astype(np.float32))
    references = PolicyReferences(parts.tasks, emb, parts.embedding_policy, parts.flat_bc)
    run, run_loaded = library.actor(1), loaded.actor(1)
    flat, flat_loaded = references.flat_bc_actor(library, "A"), references.flat_bc_actor(loaded, "A")
    for o in obs[0][:6]:
        np.testing.assert_allclose(run(o), run_loaded(o), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(flat(o), flat_loaded(o), rtol=1e-5, atol=1e-6)
        assert library.beta(o, 1) == pytest.approx(loaded.beta(o, 1), abs=1e-6)
    with pytest.raises(ValueError, match="ActionPositions has 1 dims for 2 actions"):
        ActionPositions(dims=(0,), scale=1.0).normalised(obs[0], scaler)
    with pytest.raises(ValueError, match="positive scale"):
        ActionPositions(dims=(0, 1), scale=0.0)


def test_skill_inputs_keep_the_robot_and_what_each_skill_moves():
    """Dim 0 is the robot; skill 0 moves object dim 1, skill 1 moves object dim 2."""
    t = np.arange(41, dtype=float)
    robot = np.sin(t / 5)
    first = np.clip(t / 20, 0, 1)  # moves during steps 0-20
    second = np.clip((t - 20) / 20, 0, 1)
    states = [np.stack([robot, first, second + 0.001 * np.cos(t)], axis=1)] * 3
    masks = skill_inputs(states, Segments([[20]] * 3, [[0, 1]] * 3, 3), world=[1, 2])
    np.testing.assert_array_equal(masks, [[1, 1, 0], [1, 0, 1], [1, 1, 1]])  # skill 2 has no segment
    effects = skill_effects(states, Segments([[20]] * 3, [[0, 1]] * 3, 3), world=[1, 2])
    np.testing.assert_allclose(effects[:, :2], [[0, 1], [0, 0], [0, 0]])  # the robot is not an effect
    assert effects[1, 2] == pytest.approx(1.0, abs=0.01) and effects[0, 2] < 0.01
    obs, act, tasks = synthetic(n=2)
    scaler = TransitionScaler().fit(obs, act)
    data = SegmentedDemonstrations(
        obs, act, tasks, Segments([[30]] * 2, [[0, 1]] * 2, 2), np.zeros((2, 2)), scaler
    )
    parts = fit_hierarchy(data, FAST)
    assert parts.termination.input_masks_ is None  # no world named
    parts = fit_hierarchy(replace(data, world_features=[1]), FAST)  # beta: the robot and its own objects
    assert parts.termination.input_masks_ is not None


def test_context_masks_are_what_other_skills_move():
    """Dim 0 the robot; skill 0 moves 1, skill 1 moves 2 and 3, skill 2 has no segment."""
    effects = np.array([[0, 0.5, 0, 0], [0, 0, 0.2, 0.3], [0, 0, 0, 0]])
    np.testing.assert_array_equal(context_masks(effects), [[0, 0, 1, 1], [0, 1, 0, 0], [0, 1, 1, 1]])


def test_context_swap_teaches_the_policy_to_ignore_the_context():
    """The action equals a context dimension in the data: with every step's context swapped
    for a random step's, the policy can no longer follow it; unswapped, it does."""
    rng = np.random.default_rng(0)
    states = rng.normal(size=(600, 2)).astype(np.float32)
    actions = states[:, 1:].copy()  # dim 1 is the context
    context = np.tile(np.array([[0, 1]], dtype=np.float32), (600, 1))
    cond = np.ones((600, 1), dtype=np.float32)
    probe = np.array([[0.0, -1.0], [0.0, 1.0]], dtype=np.float32)

    def slope(swap: float) -> float:
        config = BCConfig(epochs=40, hidden=32, chunk=1, context_swap=swap, cosine=False)
        policy = ConditionedPolicy(config).fit(BCData([states], [actions], [cond], context=[context]))
        out = policy.act(probe, np.ones((2, 1)))[:, 0]
        return float(out[1] - out[0]) / 2

    assert slope(0.0) > 0.8 and abs(slope(1.0)) < 0.2
    with pytest.raises(ValueError, match="context must be shaped like the states"):
        bad = BCConfig(epochs=1, hidden=8, chunk=1, context_swap=0.5)
        ConditionedPolicy(bad).fit(BCData([states], [actions], [cond], context=[context[:, :1]]))
    with pytest.raises(ValueError, match=r"context_swap is a share .* in \[0, 1\]"):
        BCConfig(context_swap=1.5)


def test_a_masked_condition_cannot_follow_what_it_does_not_read():
    """Condition 0 reads dims 0 and 1, condition 1 only dim 0; the action equals dim 1 for
    both: condition 0 follows it, condition 1 cannot, in torch, in the one-state numpy path
    and after saving."""
    rng = np.random.default_rng(0)
    states = rng.normal(size=(800, 2)).astype(np.float32)
    actions = states[:, 1:].copy()
    cond = np.eye(2, dtype=np.float32)[np.repeat([0, 1], 400)]
    masks = np.array([[1, 1], [1, 0]], dtype=np.float32)
    config = BCConfig(epochs=40, hidden=32, chunk=1, cosine=False, mask_context=True)
    policy = ConditionedPolicy(config).fit(BCData([states], [actions], [cond], input_masks=masks))
    probe = np.array([[0.0, -1.0], [0.0, 1.0]], dtype=np.float32)

    def slope(p: ConditionedPolicy, k: int) -> float:
        out = p.act(probe, np.eye(2)[[k, k]])[:, 0]
        one = [p.chunk_for(np.eye(2)[k])(x)[0, 0] for x in probe]
        np.testing.assert_allclose(one, out, atol=1e-5)
        return float(out[1] - out[0]) / 2

    entry, tensors = policy.to_saved()
    back = ConditionedPolicy.from_saved(json.loads(json.dumps(entry)), tensors)
    for p in (policy, back, policy.member(0)):
        assert slope(p, 0) > 0.8 and abs(slope(p, 1)) < 1e-6
    with pytest.raises(ValueError, match="input_masks must be 0/1"):
        ConditionedPolicy(config).fit(BCData([states], [actions], [cond], input_masks=masks[:1]))
    unmasked = ConditionedPolicy(replace(config, mask_context=False)).fit(
        BCData([states], [actions], [cond], input_masks=masks)
    )
    assert slope(unmasked, 1) > 0.8  # masks act only with mask_context


def test_fit_hierarchy_swaps_context_for_the_skill_policies_only():
    """Skill 0 moves dim 0 and skill 1 dim 1, so each is the other's context: the swap
    changes LOKI-O and LOKI-E, not flat BC (no skill), and not at all without a world."""
    obs, act, tasks = synthetic(n=2)
    scaler = TransitionScaler().fit(obs, act)
    data = SegmentedDemonstrations(obs, act, tasks, Segments([[30]] * 2, [[0, 1]] * 2, 2), np.eye(2), scaler)
    probe, cond = scaler.states(obs[0][:-1]), np.eye(2)[np.repeat([0, 1], 30)]

    def fitted(swap: float, world=(0, 1)):
        policy = BCConfig(epochs=3, hidden=32, context_swap=swap)
        config = HierarchyConfig(termination=FAST.termination, policy=policy)
        parts = fit_hierarchy(replace(data, world_features=world), config)
        return [
            p.act(probe, c)
            for p, c in (
                (parts.policy, cond),
                (parts.embedding_policy, cond),
                (parts.flat_bc, np.eye(2)[[0] * 60]),
            )
        ]

    real, swapped, unworldly = fitted(0.0), fitted(0.7), fitted(0.7, world=None)
    assert not np.allclose(real[0], swapped[0]) and not np.allclose(real[1], swapped[1])
    np.testing.assert_array_equal(real[2], swapped[2])
    np.testing.assert_array_equal(unworldly[0], fitted(0.0, world=None)[0])


def test_saving_never_replaces_what_is_not_a_library(tmp_path):
    library, _ = _library(tmp_path)
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a skill library and will not be replaced"):
        library.save(notes)
    assert (notes / "todo.txt").read_text() == "mine"
    a_file = tmp_path / "a_file"
    a_file.write_text("mine")
    with pytest.raises(ValueError, match="is not a folder"):
        library.save(a_file)
    assert a_file.read_text() == "mine"
    empty = tmp_path / "empty"
    empty.mkdir()
    library.save(empty)  # an empty folder, or a library, may be written
    library.save(empty)
    assert SkillLibrary.load(empty).skill_names == library.skill_names


def test_replacing_a_library_never_leaves_the_path_without_one(tmp_path, monkeypatch):
    """A failure right after the swap (removing the old folder) still leaves a whole library."""
    import skills.saving

    library, _ = _library(tmp_path)
    renames = []
    real_rename = Path.rename

    def rename(self, target):
        renames.append((self, target))
        if len(renames) == 2:  # the two-rename swap fails between its renames
            raise OSError("disk gone")
        return real_rename(self, target)

    monkeypatch.setattr(Path, "rename", rename)
    monkeypatch.setattr(skills.saving.shutil, "rmtree", lambda *a, **k: None)
    try:
        library.save(tmp_path / "lib")
    except OSError:
        pass
    assert SkillLibrary.load(tmp_path / "lib").skill_names == library.skill_names


def test_each_component_restores_itself_from_its_saved_entry():
    """to_saved -> JSON -> from_saved gives the same estimator, without the library around it."""
    obs, act, tasks = synthetic(n=4)
    scaler = TransitionScaler().fit(obs, act)
    segments = Segments([[30]] * 4, [[0, 1]] * 4, 2)
    emb = skill_embeddings([np.eye(2)] * 4, segments)
    moves = ActionPositions(dims=(0, 1), scale=0.5)
    data = SegmentedDemonstrations(
        obs, act, tasks, segments, emb, scaler, action_positions=moves, world_features=[1]
    )
    parts = fit_hierarchy(data, FAST)
    states = scaler.states(obs[0])
    for est in (parts.termination, parts.policy):
        entry, tensors = est.to_saved()
        back = type(est).from_saved(json.loads(json.dumps(entry)), tensors)
        if est is parts.termination:
            np.testing.assert_array_equal(back.probability(states, 1), est.probability(states, 1))
            np.testing.assert_array_equal(back.input_masks_, est.input_masks_)
        else:
            cond = np.eye(2, dtype=np.float32)[[1] * len(states)]
            np.testing.assert_array_equal(back.act(states, cond), est.act(states, cond))
            assert back.relative_
        assert back.config == est.config


def test_stage_3_trained_side_by_side_matches_one_after_the_other():
    """Every fit seeds itself: worker processes give the models the main process gives (up
    to torch's thread count changing the order of float sums)."""
    obs, act, tasks = synthetic(n=4)
    scaler = TransitionScaler().fit(obs, act)
    segments = Segments([[30]] * 4, [[0, 1]] * 4, 2)
    emb = skill_embeddings([np.eye(2)] * 4, segments)
    data = SegmentedDemonstrations(obs, act, tasks, segments, emb, scaler)
    here, side_by_side = fit_hierarchy(data, FAST), fit_hierarchy(data, FAST, n_jobs=2)
    states = scaler.states(obs[0])
    cond = np.eye(2, dtype=np.float32)[[1] * len(states)]
    for a, b in ((here.policy, side_by_side.policy), (here.flat_bc, side_by_side.flat_bc)):
        np.testing.assert_allclose(a.act(states, cond), b.act(states, cond), atol=1e-4)
    np.testing.assert_allclose(
        here.termination.probability(states, 1), side_by_side.termination.probability(states, 1), atol=1e-4
    )


@pytest.mark.parametrize("n_jobs", [0, -2, 1.5])
def test_fit_all_names_the_valid_n_jobs(n_jobs):
    with pytest.raises(ValueError, match="n_jobs must be None, -1 \\(all at once\\)"):
        fit_all({"a": lambda: 1, "b": lambda: 2}, n_jobs)


def test_fit_hierarchy_masks_what_other_skills_move_for_loki_o_only():
    """Skill 0 moves dim 0 and skill 1 dim 1: with `mask_context` LOKI-O's skill 0 does not
    read dim 1 and skill 1 not dim 0; the references read everything."""
    obs, act, tasks = synthetic(n=2)
    scaler = TransitionScaler().fit(obs, act)
    policy = BCConfig(epochs=2, hidden=16, mask_context=True)
    config = HierarchyConfig(termination=FAST.termination, policy=policy)
    data = SegmentedDemonstrations(
        obs, act, tasks, Segments([[30]] * 2, [[0, 1]] * 2, 2), np.eye(2), scaler, world_features=(0, 1)
    )
    parts = fit_hierarchy(data, config)
    np.testing.assert_array_equal(parts.policy.input_masks_, 1 - context_masks(parts.effects))
    world = scaler.kept_index((0, 1))
    assert parts.policy.input_masks_[0, world[1]] == 0 and parts.policy.input_masks_[1, world[0]] == 0
    assert parts.embedding_policy.input_masks_ is None and parts.flat_bc.input_masks_ is None


def test_members_fitted_apart_make_the_policy_fit_makes():
    obs, act, tasks = synthetic(n=2)
    scaler = TransitionScaler().fit(obs, act)
    states, acts = [scaler.states(o)[:-1] for o in obs], [scaler.actions(a) for a in act]
    cond = [np.eye(2, dtype=np.float32)[np.repeat([0, 1], [30, len(a) - 30])] for a in act]
    config = BCConfig(epochs=2, hidden=16, members=3)
    together = ConditionedPolicy(config, random_state=5).fit(BCData(states, acts, cond))
    runs = [
        ConditionedPolicy(replace(config, members=1), random_state=member_seed(5, i)).fit(
            BCData(states, acts, cond)
        )
        for i in range(3)
    ]
    apart = ConditionedPolicy.from_members(runs, config, random_state=5)
    np.testing.assert_array_equal(apart.act(states[0], cond[0]), together.act(states[0], cond[0]))
    with pytest.raises(ValueError, match="not member 1's seed"):
        ConditionedPolicy.from_members([runs[0], runs[0], runs[2]], config, random_state=5)


def test_event_weights_mark_the_jumps_and_the_steps_after():
    from skills.bc_training import EVENT_SPAN, event_weights

    actions = np.zeros((10, 2), dtype=np.float32)
    actions[5:, 1] = 3.0  # one dimension jumps by 3 standard deviations at step 5
    weights = event_weights(actions, 10.0)
    assert np.flatnonzero(weights > 1).tolist() == list(range(5, 5 + EVENT_SPAN))
    assert np.all(weights[weights > 1] == 11.0) and np.all(weights[weights == 1] == 1.0)
    assert np.all(event_weights(actions * 0.5, 10.0) == 1.0)  # a move of 1.5 is no event


def test_weighted_events_are_learnt_where_the_plain_likelihood_smooths_them_away():
    """One step in fifty asks for +2, every other for -1: the plain fit predicts the run's
    average there, the event-weighted one what the demonstrations did."""
    t = np.linspace(0.0, 1.0, 50, dtype=np.float32)
    states = [np.stack([t, t**2], axis=1) for _ in range(8)]
    actions = [np.where(np.arange(50) == 30, 2.0, -1.0).astype(np.float32)[:, None] for _ in range(8)]
    conditions = [np.ones((50, 1), dtype=np.float32) for _ in range(8)]
    config = BCConfig(hidden=64, layers=2, epochs=150, batch_size=64, lr=3e-3)
    predicted = {}
    for weight in (0.0, 30.0):
        policy = ConditionedPolicy(replace(config, event_weight=weight), random_state=0)
        policy.fit(BCData(states, actions, conditions))
        predicted[weight] = float(policy.act(states[0][30:31], conditions[0][30:31])[0, 0])
    assert predicted[30.0] > predicted[0.0] + 0.3, predicted
    with pytest.raises(ValueError, match="event_weight"):
        BCConfig(event_weight=-1.0)


def test_position_noise_teaches_the_policy_to_steer_back_to_the_demonstrations():
    """Every demonstration moves along x and holds its own y (spread 0.1): a plain policy
    holds whatever y it is at; trained on states moved off their y with the targets kept,
    it steers back towards where the demonstrations went (about half the offset here, the
    noise being as wide as the demonstrations' spread)."""
    rng = np.random.default_rng(0)
    states, actions = [], []
    for _ in range(40):
        x = np.linspace(-1.0, 1.0, 21, dtype=np.float32)
        y = np.full_like(x, rng.normal(0.0, 0.1))
        states.append(np.stack([x, y], axis=1))
        actions.append(np.tile(np.array([[0.1, 0.0]], dtype=np.float32), (21, 1)))
    cond = [np.ones((21, 1), dtype=np.float32)] * 40
    probe = np.array([[0.0, 0.2], [0.0, -0.2]], dtype=np.float32)  # 2 spreads beside them

    def steer(noise: float) -> np.ndarray:
        config = BCConfig(epochs=100, hidden=32, batch_size=64, chunk=1, cosine=True, position_noise=noise)
        policy = ConditionedPolicy(config).fit(BCData(states, actions, cond, states, position_columns=[0, 1]))
        return policy.act(probe, np.ones((2, 1)))[:, 1]

    assert np.abs(steer(0.0)).max() < 0.03
    back = steer(1.0)
    assert back[0] < -0.06 and back[1] > 0.06
    with pytest.raises(ValueError, match="position_noise needs positions"):
        ConditionedPolicy(BCConfig(epochs=1, hidden=8, chunk=1, position_noise=0.5)).fit(
            BCData(states, actions, cond)
        )
    with pytest.raises(ValueError, match="one state column per position"):
        bad = BCConfig(epochs=1, hidden=8, chunk=1, position_noise=0.5)
        ConditionedPolicy(bad).fit(BCData(states, actions, cond, states, position_columns=[0]))
    with pytest.raises(ValueError, match="position_noise is a share"):
        BCConfig(position_noise=-0.1)


def test_position_noise_keeps_the_targets_where_the_demonstration_went():
    """A perturbed state's relative targets move back by the offset: state + target, the
    absolute target, is unchanged (state units per position unit: 2)."""
    from skills.bc_training import Batch, PositionNoise

    x = torch.zeros((5, 3))
    target = torch.ones((5, 4, 2))
    noise = PositionNoise(
        np.array([0, 2]), np.array([2.0, 2.0], dtype=np.float32), np.array([0.5, 0.5], dtype=np.float32)
    )
    batch = noise(
        Batch(x, target, torch.ones((5, 1)), None, None), None, torch.arange(5), np.random.default_rng(0)
    )
    moved, corrected = batch.states, batch.targets
    offset = moved[:, [0, 2]] / 2
    assert offset.abs().min() > 0 and torch.all(moved[:, 1] == 0)
    torch.testing.assert_close(corrected + offset[:, None, :], target)


def test_a_new_augmentation_is_one_class_and_its_registration(monkeypatch):
    """A toy augmentation (every minibatch's first state dimension blanked) acts once it is
    in `AUGMENTATIONS`, without a branch in the training loop."""
    import skills.bc_training as bc

    class BlankFirst:
        calls = 0

        @classmethod
        def build(cls, config, steps, data):
            return cls()

        def __call__(self, batch, steps, idx, rng):
            BlankFirst.calls += 1
            states = batch.states.clone()
            states[:, 0] = 0.0
            return replace(batch, states=states)

    rng = np.random.default_rng(0)
    states = [rng.normal(size=(30, 3)).astype(np.float32) for _ in range(4)]
    actions = [s[:, :2] * 0.5 for s in states]  # the action reads the first dimension
    conds = [np.ones((30, 1), dtype=np.float32)] * 4
    config = BCConfig(epochs=20, hidden=16, layers=1, batch_size=32)
    plain = ConditionedPolicy(config).fit(BCData(states, actions, conds))
    monkeypatch.setattr(bc, "AUGMENTATIONS", [*bc.AUGMENTATIONS, BlankFirst])
    blanked = ConditionedPolicy(config).fit(BCData(states, actions, conds))
    assert BlankFirst.calls == 20 * 4  # every minibatch of every epoch
    probe = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], dtype=np.float32)
    one = np.ones((2, 1))
    assert np.ptp(plain.act(probe, one)[:, 0]) > 0.5 and np.ptp(blanked.act(probe, one)[:, 0]) < 0.2
