"""What an adversarial user meets: nothing of theirs replaced, a bad setting refused at parse
time, one line instead of a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

import loki_gym.writing
from loki_gym.cli import main
from loki_gym.writing import check_file_writable, check_writable, claim
from skills.saving import SavedFileError


def _usage(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    return capsys.readouterr().err


def _notes(folder: Path) -> Path:
    folder.mkdir(parents=True)
    (folder / "notes.txt").write_text("mine")
    return folder


@pytest.mark.parametrize("what", ["folder", "file", "link"])
def test_generate_never_replaces_what_it_did_not_write(what, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets"))
    target = tmp_path / "datasets" / "loki" / "precious-v0"
    outside = _notes(tmp_path / "elsewhere")
    if what == "folder":
        _notes(target)
    elif what == "file":
        target.parent.mkdir(parents=True)
        target.write_text("mine")
    else:
        target.parent.mkdir(parents=True)
        target.symlink_to(outside)
    argv = ["generate", "--dataset-id", "loki/precious-v0", "--episodes", "1", "--task", "MKSH", "--quiet"]
    assert main(argv) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "error:" in error
    assert (outside / "notes.txt").read_text() == "mine"
    assert (target / "notes.txt").read_text() == "mine" if what != "file" else target.read_text() == "mine"


def test_save_never_follows_a_link_or_replaces_another_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "notes.txt").write_text("mine")
    Path("v.rrd").symlink_to(tmp_path / "notes.txt")
    assert "is a symbolic link" in _usage(["play", "MKSH", "--save", "v.rrd"], capsys)
    Path("w.rrd").write_text("not a recording")
    assert "is not a rerun recording" in _usage(["play", "MKSH", "--save", "w.rrd"], capsys)
    assert "does not end in .rrd" in _usage(["play", "MKSH", "--save", "viewer"], capsys)
    assert (tmp_path / "notes.txt").read_text() == "mine" and Path("w.rrd").read_text() == "not a recording"


def test_force_still_keeps_system_folders_home_dot_folders_and_checkouts(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    ssh = _notes(tmp_path / "home" / ".ssh")
    checkout = _notes(tmp_path / "project")
    (checkout / "src" / ".git").mkdir(parents=True)
    kept = {
        Path("/etc"): "system folder /etc",
        Path("/usr/lib"): "system folder /(usr|lib)",
        Path("/opt"): "a system folder",
        tmp_path / "home": "the home folder",
        ssh: "a dot-folder of home",
        checkout: "holds a source checkout",
    }
    for folder, why in kept.items():
        with pytest.raises(SavedFileError, match=why):
            check_writable(folder, "marker.json", "thing", force=True)
    link = tmp_path / "link"
    link.symlink_to(checkout)
    with pytest.raises(SavedFileError, match="is a symbolic link"):
        check_writable(link, "marker.json", "thing", force=True)
    check_writable(_notes(tmp_path / "plain"), "marker.json", "thing", force=True)  # the user's to force
    assert (ssh / "notes.txt").read_text() == "mine" and (checkout / "notes.txt").read_text() == "mine"


def test_a_refused_output_is_refused_before_any_lock_or_folder_is_made(tmp_path, monkeypatch):
    def no_lock(*args, **kwargs):
        raise AssertionError("a lock was taken for a refused output")

    monkeypatch.setattr(loki_gym.writing, "exclusive", no_lock)
    notes = _notes(tmp_path / "notes")
    with pytest.raises(SavedFileError, match="no marker.json"), claim(notes, "marker.json", "thing"):
        pass
    with (
        pytest.raises(SavedFileError, match="system folder /etc"),
        claim(Path("/etc"), "m", "thing", force=True),
    ):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes"]


def test_a_file_is_replaced_only_if_it_is_of_its_kind(tmp_path):
    png = tmp_path / "shot.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\nrest")
    assert check_file_writable(png, "PNG image", b"\x89PNG") == png
    png.write_text("my notes")
    with pytest.raises(SavedFileError, match="exists and is not a PNG image"):
        check_file_writable(png, "PNG image", b"\x89PNG")
    with pytest.raises(SavedFileError, match="inside the system folder /etc"):
        check_file_writable("/etc/loki.png", "PNG image", b"\x89PNG")


@pytest.mark.parametrize("option", [["discover", "--out"], ["run", "--out"], ["train", "--out"]])
def test_out_paths_that_cannot_be_written_are_usage_errors(option, tmp_path, capsys):
    too_long = str(tmp_path / ("x" * 245))
    assert "its name is 245 bytes, at most 237" in _usage([*option, too_long], capsys)
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    assert "cannot be resolved" in _usage([*option, str(loop / "out")], capsys)
    assert "an empty path" in _usage([*option, ""], capsys)


@pytest.mark.parametrize("argv", [["play", "MKSH", "--library", ""], ["play", "MKSH", "--policy", ""]])
def test_empty_paths_are_not_taken_for_the_default(argv, capsys):
    assert "an empty path" in _usage(argv, capsys)


def test_loki_generate_refuses_a_foreign_dataset_even_at_an_id_of_ours(tmp_path, monkeypatch):
    folder = tmp_path / "d"
    (folder / "data").mkdir(parents=True)
    (folder / "data" / "metadata.json").write_text('{"author": ["someone else"]}')
    from loki_gym.data.generate import DATASET_FILES, written_here

    assert not written_here(folder)
    with pytest.raises(SavedFileError, match="not one this project writes"):
        check_writable(folder, "data", "Minari dataset", contents=DATASET_FILES, is_own=written_here)
    (folder / "data" / "metadata.json").write_text('{"author": ["loki-gym"]}')
    check_writable(folder, "data", "Minari dataset", contents=DATASET_FILES, is_own=written_here)
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(SavedFileError, match="also holds notes.txt"):
        check_writable(folder, "data", "Minari dataset", contents=DATASET_FILES, is_own=written_here)
