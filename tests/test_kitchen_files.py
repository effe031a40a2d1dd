"""Kitchen data and outputs checked before any work: bad ids, bad episodes, broken files, two writers."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import minari
import numpy as np
import pytest

from loki_gym.cli import main
from loki_gym.data.generate import GenerateConfig, generate
from loki_gym.data.load import DatasetError, load_trajectories
from loki_gym.kitchen_discovery import DiscoverConfig, DiscoveryError, DiscoveryOutput, discover
from skills.library import LibraryError
from tests.helpers import lock_held_elsewhere


@pytest.fixture
def one_episode(minari_root):
    """A fresh one-episode dataset a test may break."""
    dataset_id = "loki/test-breakable-v0"
    generate(
        GenerateConfig(tasks=("light switch",), episodes=1, seed=11, dataset_id=dataset_id), progress=False
    )
    return dataset_id


def _data_file(dataset_id: str) -> Path:
    return minari.storage.get_dataset_path(dataset_id) / "data" / "main_data.hdf5"


@pytest.mark.parametrize("bad", ["rel/noversion", "../../escape-v0", "/abs/name-v0", "a//b-v1", "name-v"])
def test_bad_dataset_ids_are_refused_before_any_work(bad, minari_root, capsys):
    with pytest.raises(DatasetError, match="is not valid: Minari ids are"):
        GenerateConfig(dataset_id=bad)
    with pytest.raises(DatasetError, match="is not valid"):
        DiscoverConfig(dataset_id=bad)
    with pytest.raises(SystemExit) as exit_:
        main(["generate", "--dataset-id", bad, "--episodes", "1", "--quiet"])
    assert exit_.value.code == 2
    assert "is not valid" in capsys.readouterr().err
    assert not (Path(minari_root).parent / "escape-v0").exists()


def test_nan_in_the_data_names_the_episode_the_array_and_the_step(one_episode, tmp_path):
    labels = "episode_0/infos/expert_action"  # what discovery reads: row t+1 labels action t
    with h5py.File(_data_file(one_episode), "r+") as f:
        kept = float(f[labels][8, 2])
        f[labels][8, 2] = np.nan
    with pytest.raises(
        DatasetError, match=r"episode 0: infos/expert_action hold NaN or inf from step 7 \(column 2"
    ):
        load_trajectories(one_episode)

    class MustNotTrain:
        def fit(self, *args):
            raise AssertionError("trained on data that was not checked")

    with pytest.raises(DatasetError, match="episode 0: infos/expert_action"):
        discover(
            DiscoverConfig(dataset_id=one_episode, test_fraction=0.0),
            tmp_path / "out",
            False,
            discovery=MustNotTrain(),
        )
    with h5py.File(_data_file(one_episode), "r+") as f:
        f[labels][8, 2] = kept
        f["episode_0/observations/observation"][3, 20] = np.inf
    with pytest.raises(
        DatasetError, match="episode 0: observations hold NaN or inf from step 3 \\(column 20"
    ):
        load_trajectories(one_episode)


@pytest.mark.parametrize("keep", [0, 0.5])
def test_a_truncated_data_file_is_named(one_episode, keep):
    path = _data_file(one_episode)
    path.write_bytes(path.read_bytes()[: int(keep * path.stat().st_size)])
    with pytest.raises(
        DatasetError, match=r"test-breakable-v0.* cannot be read .*make it again with `loki generate`"
    ):
        load_trajectories(one_episode)


def test_a_second_generate_of_one_id_is_refused_and_the_first_kept(one_episode):
    final = minari.storage.get_dataset_path(one_episode)
    other = GenerateConfig(tasks=("microwave",), episodes=1, seed=1, dataset_id=one_episode)
    before = _data_file(one_episode).read_bytes()
    with lock_held_elsewhere(final), pytest.raises(DatasetError, match="another process is writing it now"):
        generate(other, progress=False)
    assert _data_file(one_episode).read_bytes() == before
    stale = final.parent / f".{final.name}.staging-0123abcd"
    stale.mkdir()
    generate(other, progress=False)
    assert load_trajectories(one_episode)[0].task == "microwave"
    assert sorted(p.name for p in final.parent.iterdir() if one_episode.split("/")[1] in p.name) == [
        final.name
    ]


def test_discover_refuses_a_folder_it_did_not_write(tmp_path, capsys, monkeypatch):
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "todo.txt").write_text("mine")
    assert main(["discover", "--dataset-id", "loki/none-v0", "--out", str(notes), "--quiet"]) == 1
    assert "holds todo.txt but no discovery.json" in capsys.readouterr().err
    monkeypatch.chdir(notes)
    assert main(["discover", "--dataset-id", "loki/none-v0", "--out", ".", "--quiet", "--force"]) == 1
    assert "is the working directory" in capsys.readouterr().err
    assert (notes / "todo.txt").read_text() == "mine"


def _copy(tiny_discovery, tmp_path) -> Path:
    out = tmp_path / "output"
    shutil.copytree(tiny_discovery, out)
    return out


def test_every_file_of_a_discovery_output_is_checked(tiny_discovery, discovery_dataset, tmp_path):
    out = _copy(tiny_discovery, tmp_path)
    output = DiscoveryOutput.open(out, discovery_dataset)
    for name, read in (
        ("segments.json", output.segments),
        ("signals.npz", output.signals),
        ("library/manifest.json", output.library),
        ("references/references.json", output.references),
    ):
        original = (out / name).read_bytes()
        (out / name).write_bytes(original[: len(original) // 2])
        with pytest.raises(DiscoveryError, match=f"{name}: corrupted"):
            read()
        (out / name).unlink()
        with pytest.raises(DiscoveryError, match=f"{name}: missing"):
            read()
        (out / name).write_bytes(original)
    manifest = json.loads((out / "discovery.json").read_text())
    del manifest["files"]["library/manifest.json"]
    (out / "discovery.json").write_text(json.dumps(manifest))
    with pytest.raises(DiscoveryError, match="keeps no SHA-256 of library/manifest.json"):
        DiscoveryOutput.open(out).library()


def test_view_checks_the_discovery_output_before_the_replay_and_keeps_the_old_recording(
    tiny_discovery, discovery_dataset, tmp_path, monkeypatch
):
    import loki_gym.viz.dataset_view as view

    out = _copy(tiny_discovery, tmp_path)
    signals = out / "signals.npz"
    signals.write_bytes(signals.read_bytes()[:100])
    recording = tmp_path / "good.rrd"
    recording.write_bytes(b"RRF2 a good recording")
    monkeypatch.setattr(view, "make_kitchen", lambda **k: pytest.fail("replayed before checking"))
    with pytest.raises(DiscoveryError, match="signals.npz: corrupted"):
        view.record_episode(discovery_dataset, 0, recording, out)
    assert recording.read_bytes() == b"RRF2 a good recording"
    with pytest.raises(ValueError, match="must be a path ending in .rrd"):
        view.record_episode(discovery_dataset, 0, tmp_path / "notes.txt")


def test_a_library_with_nan_in_its_manifest_is_refused_by_loki_play(tiny_discovery, tmp_path, capsys):
    library = _copy(tiny_discovery, tmp_path) / "library"
    manifest = json.loads((library / "manifest.json").read_text())
    manifest["normalisation"]["obs_mean_"][0] = float("nan")
    (library / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(LibraryError, match="obs_mean_ must be a list of finite numbers"):
        from skills.library import SkillLibrary

        SkillLibrary.load(library)
    assert main(["play", manifest["tasks"][0], "--library", str(library)]) == 1
    assert "obs_mean_ must be a list of finite numbers" in capsys.readouterr().err


@pytest.mark.parametrize(
    "component, key, value, message",
    [
        ("policy", "hidden", 100_000, "the weights do not fit their description: .*size mismatch"),
        ("termination", "hidden", 100_000, "the weights do not fit their description: .*size mismatch"),
        ("policy", "members", 10**9, r"1000000000 members of \d+ hidden layers need"),
        ("termination", "layers", 10**9, "1000000000 hidden layers need"),
    ],
)
def test_sizes_edited_in_a_manifest_are_refused_before_anything_is_allocated(
    tiny_discovery, tmp_path, component, key, value, message
):
    import resource

    from skills.library import LibraryError, SkillLibrary

    library = _copy(tiny_discovery, tmp_path) / "library"
    manifest = json.loads((library / "manifest.json").read_text())
    manifest["components"][component]["config"][key] = value
    (library / "manifest.json").write_text(json.dumps(manifest))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(LibraryError, match=message):
        SkillLibrary.load(library)
    grown_mb = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    assert grown_mb < 200, f"{grown_mb:.0f} MB allocated from the edited manifest"
