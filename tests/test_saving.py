"""Writes that never destroy a user's files, survive kills and second writers, and name a full disk."""

from __future__ import annotations

import errno
from pathlib import Path

import numpy as np
import pytest
import torch

import loki_gym.writing
import skills.saving
from loki_gym.writing import check_writable, exclusive, recover, write_folder
from skills.saving import SavedFileError, read_arrays, read_tensors, write_arrays, write_tensors
from tests.helpers import lock_held_elsewhere


def _build(folder: Path) -> None:
    (folder / "marker.json").write_text("{}")
    (folder / "data.bin").write_bytes(b"new")


def _notes(tmp_path: Path, n: int = 7) -> Path:
    notes = tmp_path / "notes"
    notes.mkdir()
    for i in range(n):
        (notes / f"note{i}.txt").write_text(f"mine {i}")
    return notes


def test_a_folder_of_other_files_is_named_and_kept_unless_forced(tmp_path):
    notes = _notes(tmp_path)
    with pytest.raises(SavedFileError, match=r"holds note0.txt, .*note4.txt and 2 more but no marker.json"):
        write_folder(notes, _build, "marker.json", "thing")
    assert sorted(p.name for p in notes.iterdir()) == [f"note{i}.txt" for i in range(7)]
    write_folder(notes, _build, "marker.json", "thing", force=True)
    assert sorted(p.name for p in notes.iterdir()) == ["data.bin", "marker.json"]


def test_an_output_holding_files_it_never_writes_is_kept(tmp_path):
    out = tmp_path / "out"
    write_folder(out, _build, "marker.json", "thing", contents={"marker.json", "data.bin"})
    (out / "my-analysis.ipynb").write_text("mine")
    with pytest.raises(SavedFileError, match="also holds my-analysis.ipynb, which a thing never has"):
        write_folder(out, _build, "marker.json", "thing", contents={"marker.json", "data.bin"})
    assert (out / "my-analysis.ipynb").read_text() == "mine"


def test_the_working_directory_and_its_parents_are_never_replaced(tmp_path, monkeypatch):
    here = _notes(tmp_path, 1)
    monkeypatch.chdir(here)
    for target in (Path("."), tmp_path):
        with pytest.raises(SavedFileError, match="is the working directory or a parent of it"):
            write_folder(target, _build, "marker.json", "thing", force=True)
    assert (here / "note0.txt").read_text() == "mine 0"
    a_file = tmp_path / "a_file"
    a_file.write_text("mine")
    with pytest.raises(SavedFileError, match="exists and is not a folder"):
        check_writable(a_file, "marker.json", "thing")
    assert a_file.read_text() == "mine"


def test_a_second_writer_in_another_process_gets_a_clear_error(tmp_path):
    out = tmp_path / "out"
    with lock_held_elsewhere(out):
        with pytest.raises(SavedFileError, match="another process is writing it now"):
            write_folder(out, _build, "marker.json", "thing")
        assert not out.exists()
    write_folder(out, _build, "marker.json", "thing")  # the lock died with its holder
    assert (out / "data.bin").read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no lock file left


def test_the_lock_is_reentrant_within_a_process(tmp_path):
    out = tmp_path / "out"
    with exclusive(out), exclusive(out):
        write_folder(out, _build, "marker.json", "thing")
    assert (out / "marker.json").is_file()


def test_what_a_killed_writer_left_is_cleaned_and_the_old_copy_restored(tmp_path):
    out = tmp_path / "out"
    write_folder(out, _build, "marker.json", "thing")
    stale = tmp_path / ".out.staging-0123abcd"
    stale.mkdir()
    (stale / "half.bin").write_bytes(b"half")
    write_folder(out, _build, "marker.json", "thing")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    # killed between the two renames of a swap on a file system without an atomic exchange
    out.rename(tmp_path / ".out.old-89abcdef")
    recover(out)
    assert (out / "data.bin").read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_full_disk_is_named_before_any_work_and_while_writing(tmp_path, monkeypatch):
    out = tmp_path / "out"
    write_folder(out, _build, "marker.json", "thing")
    real = loki_gym.writing.shutil.disk_usage
    monkeypatch.setattr(loki_gym.writing.shutil, "disk_usage", lambda p: real(p)._replace(free=2**20))
    built = []
    with pytest.raises(SavedFileError, match=r"out: only 1.0 MB free on its file system, 64 MB needed"):
        write_folder(out, lambda f: built.append(f), "marker.json", "thing")
    assert not built
    monkeypatch.setattr(loki_gym.writing.shutil, "disk_usage", real)

    def full(folder: Path) -> None:
        (folder / "marker.json").write_text("{}")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(SavedFileError, match="out: no space left on its device; nothing was changed"):
        write_folder(out, full, "marker.json", "thing")
    assert (out / "data.bin").read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_weights_and_arrays_with_nan_or_truncated_are_refused(tmp_path):
    path = tmp_path / "w.pt"
    digest = write_tensors(path, {"a": torch.tensor([1.0, float("nan")]), "b": torch.zeros(2)})
    with pytest.raises(SavedFileError, match=r"w.pt: tensors \['a'\] hold NaN or inf"):
        read_tensors(path, digest)
    arrays = tmp_path / "a.npz"
    write_arrays(arrays, {"x": np.arange(1000.0)})
    arrays.write_bytes(arrays.read_bytes()[:100])
    with pytest.raises(SavedFileError, match=r"a.npz: corrupted"):
        read_arrays(arrays, "0" * 64)
    with pytest.raises(SavedFileError, match=r"a.npz: not an array file"):
        read_arrays(arrays, skills.saving.sha256(arrays))
