"""Every command against bad files and settings, as an adversarial user tries them: each ends
in one line (exit 1, or 2 for usage) with no traceback, and no file changes anywhere."""

from __future__ import annotations

import hashlib
import io
import json
import math
import shutil
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from loki_gym.cli import main
from skills.saving import sha256

#: A name longer than any file system takes once the write's hidden siblings are added.
LONG = "x" * 245


def snapshot(root: Path) -> dict[str, str]:
    """Every path under `root` with its content's digest (a link: where it points)."""
    seen = {}
    for path in sorted(root.rglob("*")):
        if path.is_symlink():
            seen[str(path)] = "-> " + str(path.readlink())
        elif path.is_file():
            seen[str(path)] = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            seen[str(path)] = "dir"
    return seen


@pytest.fixture(scope="module")
def world(tmp_path_factory, small_dataset, tiny_discovery, minari_root):
    """A user's machine in a folder: a home with a dot-folder, a checkout, notes, and the
    bad libraries, datasets and discovery outputs every case reads."""
    root = tmp_path_factory.mktemp("world")
    home = root / "home"
    (home / ".ssh").mkdir(parents=True)
    (home / ".ssh" / "id_ed25519").write_text("secret")
    (root / "checkout" / ".git").mkdir(parents=True)
    (root / "checkout" / "main.py").write_text("print('mine')")
    (root / "notes.txt").write_text("mine")
    (root / "elsewhere").mkdir()
    (root / "elsewhere" / "keep.txt").write_text("mine")
    (root / "viewer.rrd").symlink_to(root / "notes.txt")
    (root / "loop").symlink_to(root / "loop")
    (root / "not-a-recording.rrd").write_text("mine")
    (root / "episode.rrd").write_bytes(b"RRF2 a recording")
    libraries(root / "libraries", tiny_discovery / "library")
    datasets(Path(minari_root), small_dataset)
    discoveries(root / "discoveries", tiny_discovery)
    users = Path(minari_root) / "loki" / "precious-v0"
    users.mkdir(parents=True, exist_ok=True)
    (users / "notes.txt").write_text("mine")
    (Path(minari_root) / "loki" / "plain-file-v0").write_text("mine")
    link = Path(minari_root) / "loki" / "link-v0"
    if not link.is_symlink():
        link.symlink_to(root / "elsewhere")
    return root


def _rehash(library: Path) -> None:
    manifest = json.loads((library / "manifest.json").read_text())
    for entry in manifest["components"].values():
        entry["sha256"] = sha256(library / entry["file"])
    (library / "manifest.json").write_text(json.dumps(manifest))


def _edit(library: Path, change) -> None:
    manifest = json.loads((library / "manifest.json").read_text())
    change(manifest)
    (library / "manifest.json").write_text(json.dumps(manifest))


def libraries(root: Path, good: Path) -> None:
    """One broken copy of `good` per way a library file can be wrong."""
    root.mkdir()

    def copy(name: str) -> Path:
        return Path(shutil.copytree(good, root / name))

    with open(copy("sparse-policy") / "policy.pt", "r+b") as f:
        f.truncate(300 * 2**20)  # 300 MB of nothing on disk
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**9, 7)}
    )
    bomb = copy("bomb-initiation")
    with zipfile.ZipFile(bomb / "initiation.npz", "w") as archive:
        archive.writestr("positions.npy", header.getvalue() + b"\0" * 64)
    _rehash(bomb)
    many = copy("many-starts")
    arrays = dict(np.load(good / "initiation.npz"))
    rows = 400_000
    arrays = {k: np.resize(v, (rows, *v.shape[1:])) for k, v in arrays.items()}
    np.savez_compressed(many / "initiation.npz", **arrays)
    _rehash(many)
    _edit(copy("components-list"), lambda m: m.update(components=list(m["components"].values())))
    _edit(
        copy("string-threshold"), lambda m: m["components"]["termination"]["config"].update(threshold="0.5")
    )
    _edit(copy("nan-decay"), lambda m: m["components"]["policy"]["config"].update(ensemble_decay=math.nan))
    _edit(copy("empty-sequence"), lambda m: m["canonical_sequences"].update({t: [] for t in m["tasks"][:1]}))
    huge = copy("huge-weights")
    tensors = torch.load(huge / "policy.pt", weights_only=True)
    torch.save({k: v * 1e30 if v.is_floating_point() else v for k, v in tensors.items()}, huge / "policy.pt")
    _rehash(huge)
    pickled = copy("pickled-policy")
    torch.save({"net": torch.nn.Linear(2, 2)}, pickled / "policy.pt")
    _rehash(pickled)


def datasets(minari_root: Path, good_id: str) -> None:
    """Copies of the small dataset, each wrong in one way."""
    good = minari_root / good_id
    for name in ("list-metadata", "bad-space", "success-no", "wild-actions"):
        if not (minari_root / "loki" / f"{name}-v0").exists():
            shutil.copytree(good, minari_root / "loki" / f"{name}-v0")

    def meta(name: str) -> Path:
        return minari_root / "loki" / f"{name}-v0" / "data" / "metadata.json"

    for name in ("bad-space", "success-no", "wild-actions"):
        content = json.loads(meta(name).read_text()) | {"dataset_id": f"loki/{name}-v0"}
        if name == "bad-space":
            content["observation_space"] = 5  # not a serialised space at all
        meta(name).write_text(json.dumps(content))
    meta("list-metadata").write_text("[1, 2]")
    with h5py.File(minari_root / "loki" / "success-no-v0" / "data" / "main_data.hdf5", "r+") as f:
        f["episode_0"].attrs["success"] = "no"
    with h5py.File(minari_root / "loki" / "wild-actions-v0" / "data" / "main_data.hdf5", "r+") as f:
        for episode in f.values():
            episode["actions"][...] = episode["actions"][...] * 50
            episode["infos"]["expert_action"][...] = episode["infos"]["expert_action"][...] * 50


def discoveries(root: Path, good: Path) -> None:
    """A discovery output whose segments were edited and re-hashed: a boundary of 1e12."""
    bad = Path(shutil.copytree(good, root / "huge-boundary"))
    segments = json.loads((bad / "segments.json").read_text())
    first = next(iter(segments.values()))
    first["boundaries"] = [10**12]
    (bad / "segments.json").write_text(json.dumps(segments))
    manifest = json.loads((bad / "discovery.json").read_text())
    manifest["files"]["segments.json"] = sha256(bad / "segments.json")
    (bad / "discovery.json").write_text(json.dumps(manifest))


def cases(world: Path) -> dict[str, tuple[list[str], int, str]]:
    """name -> (argv, exit status, what the one line says)."""
    lib = world / "libraries"
    task = "light switch,slide cabinet"
    play = ["play", task, "--episodes", "1", "--library"]
    out = str(world / "new-out")
    return {
        "generate over a user's folder": (
            ["generate", "--dataset-id", "loki/precious-v0", "--episodes", "1", "--task", "microwave"],
            1,
            "holds notes.txt but no data",
        ),
        "generate --force over a plain file": (
            [
                "generate",
                "--dataset-id",
                "loki/plain-file-v0",
                "--episodes",
                "1",
                "--task",
                "microwave",
                "--force",
            ],
            1,
            "not a folder",
        ),
        "generate --force through a link": (
            ["generate", "--dataset-id", "loki/link-v0", "--episodes", "1", "--task", "microwave", "--force"],
            1,
            "symbolic link",
        ),
        "--save through a link": (
            [*play, str(lib / "nan-decay"), "--save", str(world / "viewer.rrd")],
            2,
            "link",
        ),
        "--save over another file": (
            ["play", "MKSH", "--save", str(world / "not-a-recording.rrd")],
            2,
            "not a",
        ),
        "--save viewer": (["play", "MKSH", "--save", "viewer"], 2, "does not end in .rrd"),
        "discover --force --out /etc": (["discover", "--force", "--out", "/etc"], 1, "system folder"),
        "discover --force --out ~/.ssh": (
            ["discover", "--force", "--out", str(world / "home" / ".ssh")],
            1,
            "dot-folder",
        ),
        "discover --force --out a checkout": (
            ["discover", "--force", "--out", str(world / "checkout")],
            1,
            "checkout",
        ),
        "discover --out a link loop": (
            ["discover", "--out", str(world / "loop" / "x")],
            2,
            "cannot be resolved",
        ),
        "run --out a 245-byte name": (["run", "--out", str(world / LONG)], 2, "its name is 245 bytes"),
        "train --out a 245-byte name": (["train", "--out", str(world / LONG)], 2, "its name is 245 bytes"),
        "discover --seed 2**32": (["discover", "--seed", "4294967296", "--out", out], 2, "--seed"),
        "discover --seed 1e23": (
            ["discover", "--seed", "99999999999999999999999", "--out", out],
            2,
            "--seed",
        ),
        "train --seed 2**40": (["train", "--seed", str(2**40), "--out", out], 2, "--seed"),
        "train --buffer-size 1e14": (
            ["train", "--buffer-size", "100000000000000", "--out", out],
            2,
            "--buffer-size",
        ),
        "train --n-envs 100000": (["train", "--n-envs", "100000", "--out", out], 2, "--n-envs"),
        "play --library ''": (["play", "MKSH", "--library", ""], 2, "an empty path"),
        "play --policy ''": (["play", "MKSH", "--policy", ""], 2, "an empty path"),
        "a 300 MB sparse policy.pt": ([*play, str(lib / "sparse-policy")], 1, "300 MB, more than"),
        "an initiation.npz that unpacks to 56 GB": ([*play, str(lib / "bomb-initiation")], 1, "unpacks to"),
        "an initiation.npz of 400k rows": ([*play, str(lib / "many-starts")], 1, "400000 starts"),
        "components a list": ([*play, str(lib / "components-list")], 1, "components is a JSON list"),
        "a string threshold": (
            [*play, str(lib / "string-threshold")],
            1,
            "threshold must be a finite number",
        ),
        "a NaN ensemble_decay": (
            [*play, str(lib / "nan-decay")],
            1,
            "ensemble_decay must be a finite number",
        ),
        "an empty canonical sequence": ([*play, str(lib / "empty-sequence")], 1, "are empty"),
        "weights that give inf": ([*play, str(lib / "huge-weights")], 1, "non-finite action"),
        "a pickled policy.pt": ([*play, str(lib / "pickled-policy")], 1, "not a file of plain tensors"),
        "metadata.json a list": (
            ["discover", "--dataset-id", "loki/list-metadata-v0", "--out", out],
            1,
            "JSON list",
        ),
        "a bad observation_space": (
            ["discover", "--dataset-id", "loki/bad-space-v0", "--out", out],
            1,
            "has observation_space 5, expected a str",
        ),
        "success 'no'": (
            ["discover", "--dataset-id", "loki/success-no-v0", "--out", out],
            1,
            "success is 'no'",
        ),
        "actions 50 times too big": (
            ["discover", "--dataset-id", "loki/wild-actions-v0", "--out", out],
            1,
            "leave the kitchen's action space",
        ),
        "view a tampered discovery": (
            [
                "view",
                "--dataset-id",
                "loki/test-discovery-v0",
                "--episode",
                "0",
                "--discovery",
                str(world / "discoveries" / "huge-boundary"),
                "--save",
                str(world / "new.rrd"),
            ],
            1,
            "boundaries must increase",
        ),  # fmt: skip
        "screenshot without Chromium": (
            ["screenshot", str(world / "episode.rrd"), str(world / "shot.png")],
            1,
            "no Chromium",
        ),
    }


CASES = list(cases(Path("/nowhere")))


@pytest.mark.parametrize("name", CASES)
def test_a_bad_input_ends_in_one_line_and_changes_nothing(
    name, world, minari_root, tmp_path, monkeypatch, capsys
):
    import loki_gym.viz.screenshot

    monkeypatch.setenv("HOME", str(world / "home"))
    monkeypatch.setenv("MPLCONFIGDIR", str(tmp_path))  # matplotlib's font cache is not the commands' write
    monkeypatch.setattr(loki_gym.viz.screenshot, "find_browser", lambda: None)
    argv, status, says = cases(world)[name]
    before = snapshot(world) | snapshot(Path(minari_root))  # the datasets too
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    error = capsys.readouterr().err
    assert "Traceback" not in error
    assert code == status, error
    last = error.strip().splitlines()[-1]
    assert last.startswith(f"loki {argv[0]}: error:") and says in last, last
    assert snapshot(world) | snapshot(Path(minari_root)) == before
