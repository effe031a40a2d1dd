"""Minari round trip, replay, ground truth, the D4RL-style derivation, and bad datasets."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import minari
import numpy as np
import pytest
from minari.data_collector.episode_buffer import EpisodeBuffer

from loki_gym.backends import Backend
from loki_gym.data import generate as gen
from loki_gym.data.load import DatasetError, actions_taken, load_trajectories, load_truth, open_dataset
from loki_gym.kitchen import SUBTASKS, make_kitchen
from tests.helpers import strip_annotations


def test_minari_round_trip(small_dataset):
    dataset = minari.load_dataset(small_dataset)
    assert dataset.total_episodes == 2
    assert dataset.spec.env_spec.id == "FrankaKitchen-v1"
    assert dataset.storage.metadata["handover"] == "rest"
    assert "(handover rest)" in dataset.storage.metadata["description"]
    meta = list(dataset.storage.get_episode_metadata([0, 1]))
    assert [m["options"]["task"] for m in meta] == ["MKSH", "kettle,microwave,top burner,light switch"]
    assert [m["seed"] for m in meta] == [7, 7 + gen.SEED_STRIDE]
    episode = dataset[0]
    n = len(episode.actions)
    assert episode.observations["observation"].shape == (n + 1, 59)
    assert episode.actions.shape == (n, 9)
    assert episode.infos["subtask_index"].shape == (n + 1,)
    assert episode.infos["completed"].shape == (n + 1, len(SUBTASKS))
    assert bool(episode.terminations[-1]) and not episode.truncations.any()


def test_loader_returns_arrays_and_weak_labels_only(small_dataset):
    trajectories = load_trajectories(small_dataset)
    assert [t.task for t in trajectories] == ["MKSH", "kettle,microwave,top burner,light switch"]
    for t in trajectories:
        assert t.observations.shape == (len(t) + 1, 59) and t.actions.shape == (len(t), 9)
        assert not hasattr(t, "infos")
    assert [t.task for t in load_trajectories(small_dataset, tasks=["MKSH"])] == ["MKSH"]


def test_replaying_recorded_actions_reproduces_the_completions(small_dataset):
    dataset = minari.load_dataset(small_dataset)
    truth = load_truth(small_dataset)
    env = make_kitchen()
    try:
        for episode_id, meta in zip(
            dataset.episode_indices,
            dataset.storage.get_episode_metadata(dataset.episode_indices),
            strict=True,
        ):
            episode = dataset[int(episode_id)]
            obs, _ = env.reset(seed=meta["seed"])
            np.testing.assert_allclose(obs["observation"], episode.observations["observation"][0])
            completions = {}
            for t, action in enumerate(episode.actions, start=1):
                obs, *_, info = env.step(action)
                for name in info["episode_task_completions"]:
                    completions.setdefault(name, t)
            np.testing.assert_allclose(obs["observation"], episode.observations["observation"][-1])
            expected = truth[int(episode_id)].completion_steps
            assert {k: completions[k] for k in expected} == expected
    finally:
        env.close()


@pytest.fixture(scope="module")
def dart_dataset(minari_root) -> str:
    """One MKSH episode recorded DART-style (noise on what is sent, the expert's label kept)
    and straight on from one subtask to the next, as people record."""
    from loki_gym.experts.task import DemoConfig

    dataset_id = "loki/test-dart-v0"
    demo = DemoConfig(perturb_start=4, perturb_actions=0.1, handover="direct")
    gen.generate(
        gen.GenerateConfig(tasks=("MKSH",), episodes=1, seed=3, dataset_id=dataset_id, demo=demo), False
    )
    return dataset_id


def test_a_dart_dataset_replays_from_its_actions_and_trains_on_the_expert_labels(dart_dataset):
    """As Minari and D4RL mean them, `actions` are what the env received: replayed from the
    episode's seed they reproduce every observation exactly; what behaviour cloning gets is
    the expert's own action, kept in infos and named by the dataset's metadata."""
    dataset = minari.load_dataset(dart_dataset)
    metadata = dataset.storage.metadata
    assert metadata["action_labels"] == "infos/expert_action"
    assert metadata["handover"] == "direct" and "(handover direct)" in metadata["description"]
    assert "`actions` are the actions sent to the env" in metadata["description"]
    assert "infos['expert_action']" in metadata["description"]
    (trajectory,) = load_trajectories(dart_dataset)
    episode = dataset[0]
    env = make_kitchen(max_steps=len(episode.actions) + 1)
    try:
        obs, _ = env.reset(seed=list(dataset.storage.get_episode_metadata([0]))[0]["seed"])
        replayed = [obs["observation"]]
        for action in episode.actions:
            obs, *_ = env.step(action)
            replayed.append(obs["observation"])
    finally:
        env.close()
    np.testing.assert_array_equal(np.stack(replayed), episode.observations["observation"])
    labels = episode.infos["expert_action"][1:]
    np.testing.assert_array_equal(trajectory.actions, labels)
    assert np.abs(labels - episode.actions)[:, :7].max() > 0.05  # the noise is on what was sent
    np.testing.assert_array_equal(actions_taken(dart_dataset, 0), episode.actions)


def test_discovery_takes_the_hand_over_rule_from_how_the_data_was_recorded(dart_dataset, small_dataset):
    from loki_gym.data.generate import GenerateConfig, style_config
    from loki_gym.data.load import recorded_style
    from loki_gym.experts.task import DemoConfig
    from loki_gym.recipe import KITCHEN
    from loki_gym.recording_styles import DIRECT, REST, recording_style

    assert recorded_style(dart_dataset) is DIRECT and recorded_style(small_dataset) is REST
    assert KITCHEN.for_style(REST) == KITCHEN  # the main job's recipe is the kitchen recipe
    assert KITCHEN.for_style(DIRECT).refinement.handover == "approach"
    assert KITCHEN.for_style(DIRECT).policy.position_noise > 0
    assert KITCHEN.for_style(DIRECT).stage1 == KITCHEN.stage1  # nothing else changes
    assert style_config(REST) == GenerateConfig()  # the main job's data
    direct = style_config(DIRECT)
    assert (direct.dataset_id, direct.demo.handover) == (DIRECT.dataset_id, "direct")
    with pytest.raises(ValueError, match=r"'sideways' is not one of \['direct', 'rest'\]"):
        recording_style("sideways")
    with pytest.raises(ValueError, match="'sideways' is not one of"):
        DemoConfig(handover="sideways")


def test_a_new_recording_style_is_one_class_and_its_registration(monkeypatch):
    """A toy style (hold the hand still after every subtask) reaches the experts, the
    dataset's description and the recipe without another module knowing its name."""
    from loki_gym.data.generate import GenerateConfig, describe
    from loki_gym.experts.task import DemoConfig, run_episode
    from loki_gym.kitchen import make_kitchen
    from loki_gym.recipe import KITCHEN
    from loki_gym.recording_styles import STYLES, RecipeRules, RecordingStyle, register

    class Linger(RecordingStyle):
        def after_subtask(self, experts, scene, motion, rng):
            return experts.hold(scene, 30, 1.0)

    monkeypatch.setattr("loki_gym.recording_styles.STYLES", dict(STYLES))
    rules = RecipeRules(split_at="approach", position_noise=0.01)
    linger = register(Linger("linger", "loki/linger-v1", 2, "The hand lingers.", rules))
    with pytest.raises(ValueError, match="registered already"):
        register(linger)
    demo = DemoConfig(handover="linger")
    assert "The hand lingers." in describe(GenerateConfig(episodes=1, demo=demo))
    assert KITCHEN.for_style(linger).policy.position_noise == 0.01
    env = make_kitchen()
    try:
        lingered = run_episode(env, ["microwave"], 0, demo)
        rested = run_episode(env, ["microwave"], 0, DemoConfig())
    finally:
        env.close()
    assert lingered.success and len(lingered.actions) > 0
    tail = np.asarray([o["observation"][:9] for o in lingered.observations[-20:]])
    assert np.abs(np.diff(tail, axis=0)).max() < 0.02  # it held still at the end
    assert len(lingered.actions) != len(rested.actions)


def test_a_dataset_of_the_earlier_layout_is_read_as_it_was_written(dart_dataset):
    """loki-gym's datasets from before kept the labels in `actions` and what was sent in
    infos["executed_action"]: the loader still trains on the labels and replays what was sent."""
    source = minari.load_dataset(dart_dataset)
    episode = source[0]
    meta = list(source.storage.get_episode_metadata([0]))[0]
    labels = episode.infos["expert_action"]
    infos = {k: v for k, v in episode.infos.items() if k != "expert_action"}
    sent = np.zeros_like(labels)
    sent[1:] = episode.actions
    buffer = EpisodeBuffer(
        id=0,
        seed=meta["seed"],
        options=meta["options"],
        observations=episode.observations,
        actions=labels[1:],
        rewards=list(episode.rewards),
        terminations=list(episode.terminations),
        truncations=list(episode.truncations),
        infos=infos | {"executed_action": sent},
    )
    env = make_kitchen(max_steps=len(labels))
    try:
        minari.create_dataset_from_buffers("loki/test-earlier-v0", [buffer], env=env)
    finally:
        env.close()
    (trajectory,) = load_trajectories("loki/test-earlier-v0")
    np.testing.assert_array_equal(trajectory.actions, labels[1:])
    np.testing.assert_array_equal(actions_taken("loki/test-earlier-v0", 0), episode.actions)


def test_truth_boundaries_follow_the_expert_switches(small_dataset):
    truth = load_truth(small_dataset)[0]
    assert truth.subtasks == ("microwave", "kettle", "light switch", "hinge cabinet")
    bounds = truth.boundaries()
    assert len(bounds) == 4  # perturbed start -> microwave, then three switches
    steps = [truth.completion_steps[n] for n in truth.subtasks]
    assert steps == sorted(steps)
    for done, start_next in zip(steps[:-1], bounds[1:], strict=True):
        assert done <= start_next  # each subtask is done before the next expert starts
    assert truth.switches() == bounds[1:]  # where one skill should end: not the start's end


def test_d4rl_style_data_derives_labels_and_completions(small_dataset):
    strip_annotations(small_dataset, "loki/test-stripped-v0")
    stripped = load_trajectories("loki/test-stripped-v0")
    assert [t.task for t in stripped] == [t.task for t in load_trajectories(small_dataset)]
    with_gt, derived = load_truth(small_dataset), load_truth("loki/test-stripped-v0")
    for i in with_gt:
        assert derived[i].subtask_index is None
        assert derived[i].completion_steps == with_gt[i].completion_steps
        assert derived[i].subtasks == with_gt[i].subtasks
        assert len(derived[i].boundaries()) == 3


def test_unknown_dataset_id_is_named(minari_root):
    with pytest.raises(DatasetError, match="no Minari dataset 'loki/nothing-v0'"):
        load_trajectories("loki/nothing-v0")


def test_non_kitchen_dataset_is_refused(minari_root):
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    observations, actions = [obs], []
    for _ in range(3):
        obs, *_ = env.step(0)
        observations.append(obs)
        actions.append(0)
    buffer = EpisodeBuffer(
        id=0,
        observations=np.stack(observations),
        actions=np.array(actions),
        rewards=[1.0] * 3,
        terminations=[False] * 3,
        truncations=[False, False, True],
        infos={},
    )
    minari.create_dataset_from_buffers("other/cartpole-v0", [buffer], env=env)
    with pytest.raises(DatasetError, match="'other/cartpole-v0' is not a kitchen dataset"):
        open_dataset("other/cartpole-v0")


def test_a_failed_write_leaves_nothing_behind(small_dataset, monkeypatch):
    root = Path(os.environ["MINARI_DATASETS_PATH"])
    before = minari.load_dataset(small_dataset).total_steps

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(gen.minari, "create_dataset_from_buffers", boom)
    with pytest.raises(OSError, match="disk full"):
        gen.generate(gen.GenerateConfig(tasks=("light switch",), episodes=1, dataset_id=small_dataset), False)
    assert minari.load_dataset(small_dataset).total_steps == before  # the old dataset is intact
    assert not [p for p in root.iterdir() if p.name.startswith(".staging")]


def test_keep_failures_marks_them_and_the_loader_skips_them(minari_root):
    from loki_gym.experts.task import DemoConfig

    config = gen.GenerateConfig(
        tasks=("light switch",),
        episodes=1,
        dataset_id="loki/test-failures-v0",
        keep_failures=True,
        demo=DemoConfig(max_steps=15),  # too short to finish: the attempt fails
    )
    summary = gen.generate(config, progress=False)
    assert summary.kept == 1 and summary.successes_by_subtask["light switch"] == 0
    dataset = minari.load_dataset("loki/test-failures-v0")
    meta = next(iter(dataset.storage.get_episode_metadata([0])))
    assert meta["success"] is False or meta["success"] == 0
    assert bool(dataset[0].truncations[-1]) and not dataset[0].terminations.any()
    with pytest.raises(DatasetError, match="no episodes"):
        load_trajectories("loki/test-failures-v0")
    assert len(load_trajectories("loki/test-failures-v0", successful_only=False)) == 1


def test_importing_loki_gym_changes_nothing_process_wide():
    """No silenced stderr, no warnings filter: the process is the user's."""
    import subprocess
    import sys

    code = (  # torch, scipy and numpy add filters of their own on import; none may be loki-gym's
        "import sys, warnings; err = sys.stderr; import loki_gym, loki_gym.envs; "
        "assert sys.stderr is err; "
        "assert not [f for f in warnings.filters if f[1] and 'share an object' in f[1].pattern]"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_recipe_table_in_the_docs_is_the_recipe():
    """docs/method.md shows the recipe's departures from the toolkit's defaults, as generated."""
    from pathlib import Path

    from loki_gym.recipe import deviations_table

    text = (Path(__file__).resolve().parent.parent / "docs" / "method.md").read_text()
    start = text.index("<!-- recipe table")
    table = text[text.index("\n", start) + 1 : text.index("<!-- end of recipe table")].strip()
    assert table == deviations_table()


def test_the_dataset_does_not_depend_on_the_number_of_workers(minari_root):
    config = gen.GenerateConfig(
        tasks=("light switch", "microwave"), episodes=2, dataset_id="loki/test-workers-v0"
    )
    actions = []
    for workers in (1, 2):
        gen.generate(config, progress=False, backend=Backend(workers=workers))
        dataset = minari.load_dataset(config.dataset_id)
        actions.append([ep.actions for ep in dataset.iterate_episodes()])
    assert len(actions[0]) == len(actions[1]) == 4
    for one, two in zip(*actions, strict=True):
        np.testing.assert_array_equal(one, two)
