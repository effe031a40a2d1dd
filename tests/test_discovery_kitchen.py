"""`loki discover` on generated kitchen data: the output format, and that it never reads truth."""

from __future__ import annotations

import json

import numpy as np

from loki_gym.data.load import load_trajectories
from loki_gym.kitchen_discovery import DiscoverConfig, discover
from skills.library import SkillLibrary
from tests.helpers import strip_annotations, tiny_recipe


def test_segments_json_format(discovery_dataset, tmp_path):
    out = tmp_path / "run"
    model, _, library = discover(
        DiscoverConfig(dataset_id=discovery_dataset, seed=1),
        out,
        progress=False,
        recipe=tiny_recipe(),
    )
    segments = json.loads((out / "segments.json").read_text())
    manifest = json.loads((out / "library" / "manifest.json").read_text())
    recorded = json.loads((out / "discovery.json").read_text())
    assert recorded["dataset_id"] == discovery_dataset
    assert sorted(recorded["train_episodes"] + recorded["test_episodes"]) == list(range(6))
    assert sorted(p.name for p in out.iterdir()) == [
        "discovery.json",
        "library",
        "references",
        "segments.json",
        "signals.npz",
    ]
    assert sorted(segments, key=int) == [str(i) for i in range(6)]
    assert {v["split"] for v in segments.values()} == {"train", "test"}
    for entry in segments.values():
        assert len(entry["skills"]) == len(entry["boundaries"]) + 1
        assert all(0 < b for b in entry["boundaries"]) and entry["boundaries"] == sorted(entry["boundaries"])
        assert entry["skills"] == manifest["canonical_sequences"][entry["task"]]
    assert set(manifest["canonical_sequences"]) == {
        "light switch,slide cabinet",
        "light switch,bottom burner",
    }
    assert manifest["env_id"] == "FrankaKitchen-v1" and len(manifest["skills"]) == library.n_skills
    loaded = SkillLibrary.load(out / "library")
    first = load_trajectories(discovery_dataset)[0].observations[0]
    np.testing.assert_array_equal(loaded.act(first, 0), library.act(first, 0))


def test_discovery_gives_the_same_result_without_annotations(discovery_dataset, tmp_path):
    strip_annotations(discovery_dataset, "loki/test-discovery-stripped-v0")
    _, with_truth, _ = discover(
        DiscoverConfig(dataset_id=discovery_dataset, seed=2),
        tmp_path / "a",
        False,
        tiny_recipe(),
    )
    _, without, _ = discover(
        DiscoverConfig(dataset_id="loki/test-discovery-stripped-v0", seed=2),
        tmp_path / "b",
        False,
        tiny_recipe(),
    )
    assert with_truth == without


def test_discover_refuses_a_folder_that_is_not_a_library_before_training(discovery_dataset, tmp_path):
    import pytest

    from loki_gym.kitchen_discovery import DiscoveryError

    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    with pytest.raises(DiscoveryError, match="not a discovery output"):
        discover(DiscoverConfig(dataset_id=discovery_dataset, seed=0), notes, False, tiny_recipe())
    assert [p.name for p in notes.iterdir()] == ["todo.txt"]


def test_segmentation_scores_train_the_vq_baseline_for_the_epochs_asked(monkeypatch):
    from loki_gym import evaluate

    made = []

    class Stop(Exception):
        pass

    class Spy:
        def __init__(self, **kwargs):
            made.append(kwargs)
            raise Stop

    for name in ("PeltBaseline", "FixedChunkBaseline"):
        monkeypatch.setattr(evaluate, name, lambda **_: _Fits())
    monkeypatch.setattr(evaluate, "EVQVAESegmenter", Spy)
    monkeypatch.setattr(evaluate, "hungarian_accuracy", lambda *_: (1.0, None))
    monkeypatch.setattr(evaluate, "canonical_correct", lambda *_: {})
    try:
        evaluate.segmentation_scores(_Library(), {}, [], [], {}, seed=0, vq_epochs=3)
    except Stop:
        pass
    assert made and made[0]["epochs"] == 3


class _Fits:
    def fit(self, *_):
        return self

    def segment(self, *_):
        return [], []


class _Library:
    canonical_sequences: dict = {}


def test_discover_names_the_valid_reference_policies_before_training(discovery_dataset, tmp_path):
    import pytest

    with pytest.raises(ValueError, match=r"\['LOKI-E'\] are not.*'embedding_policy', 'flat_bc'"):
        discover(DiscoverConfig(dataset_id=discovery_dataset), tmp_path / "x", False, references=["LOKI-E"])
    assert not (tmp_path / "x").exists()
