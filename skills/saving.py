"""How fitted estimators and folders are written and read back.

An estimator saves itself as a JSON entry (its constructor parameters and small fitted
values) plus a file of tensors (`torch.save` of a flat dict of tensors, read back with
`weights_only=True`, so loading never unpickles objects) or of arrays (`.npz` read with
`allow_pickle=False`). Every file's SHA-256 is kept in the JSON entry and checked on load.
A folder is built beside its target and renamed into place whole (`write_folder`), and
never replaces anything that is not a folder of the same kind. (Locks against a second
writer, clean-up after a killed one and disk-space checks are the application's.)
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


class SavedFileError(ValueError):
    """A saved file or folder that cannot be used; the message names the file."""


#: The largest file a saved folder may hold (a library's largest is a few MB):
#: a bigger one is refused by its size, before it is hashed or read.
MAX_FILE_BYTES = 256 * 2**20


def sha256(path: Path) -> str:
    """The file's SHA-256, read in blocks (a large file never sits in memory whole)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> str:
    """Save a flat dict of tensors; returns the file's SHA-256."""
    import torch  # here, not at the top: reading and writing folders needs no torch

    torch.save({k: v.detach().cpu() for k, v in tensors.items()}, path)
    return sha256(path)


def read_tensors(
    path: Path, digest: str, error: type[ValueError] = SavedFileError
) -> dict[str, torch.Tensor]:
    """Load tensors written by `write_tensors`, after checking the file against `digest`."""
    import torch

    check_file(path, digest, error)
    try:
        tensors = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as problem:  # torch raises several types for a bad file
        # torch's message goes on to advise weights_only=False, which must never be followed here
        why = str(problem).split("\n")[0].split(". ")[0].strip()
        raise error(f"{path}: not a file of plain tensors ({why}); it is not loaded") from None
    if not isinstance(tensors, dict) or not all(isinstance(v, torch.Tensor) for v in tensors.values()):
        raise error(f"{path}: holds no flat dict of tensors")
    bad = sorted(k for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all())
    if bad:
        raise error(f"{path}: tensors {bad} hold NaN or inf")
    return tensors


def write_arrays(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Save named arrays (`np.savez_compressed`); returns the file's SHA-256."""
    np.savez_compressed(path, **arrays)
    return sha256(path)


def read_arrays(path: Path, digest: str, error: type[ValueError] = SavedFileError) -> dict[str, np.ndarray]:
    """Load arrays written by `write_arrays` (no pickles), after checking `digest`."""
    check_file(path, digest, error)
    try:
        with zipfile.ZipFile(path) as archive:
            for member in archive.infolist():  # each array's size from its header, before it is unpacked
                with archive.open(member) as f:
                    shape, dtype = _array_header(f)
                size = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
                if size > MAX_FILE_BYTES:
                    raise error(
                        f"{path}: array {member.filename} of shape {shape} unpacks to {size / 2**20:.0f} MB, "
                        f"more than the {MAX_FILE_BYTES // 2**20} MB a saved array may be"
                    )
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as problem:
        if isinstance(problem, error):
            raise
        raise error(f"{path}: not an array file ({problem})") from None


def _array_header(f) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype an .npy stream declares, read from its header alone."""
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise ValueError(f"an .npy format version {version} this reader does not know")
    return shape, dtype


def check_file(path: Path, digest: str, error: type[ValueError] = SavedFileError) -> None:
    """Raise unless `path` is a file of at most `MAX_FILE_BYTES` with this SHA-256 (the size
    is looked at first, so a huge file costs nothing)."""
    if not path.is_file():
        raise error(f"{path}: missing (listed in its folder's manifest)")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise error(
            f"{path}: {size / 2**20:.0f} MB, more than the {MAX_FILE_BYTES // 2**20} MB a saved file may be"
        )
    if sha256(path) != digest:
        raise error(f"{path}: corrupted (its SHA-256 differs from the one in its folder's manifest)")


def read_json(path: Path, error: type[ValueError] = SavedFileError) -> dict:
    """A JSON object from `path`; a missing, truncated or non-object file names the file."""
    if not path.is_file():
        raise error(f"{path}: missing")
    try:
        content = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as problem:
        raise error(f"{path}: not valid JSON ({problem})") from None
    except RecursionError:
        raise error(f"{path}: nested too deeply to be a settings file") from None
    if not isinstance(content, dict):
        raise error(f"{path}: holds a JSON {type(content).__name__}, not an object")
    return content


def config_from(kind: type, values: dict, where: str, error: type[ValueError] = SavedFileError):
    """A config dataclass from saved values, each checked against its field's default type
    (the schema is the dataclass itself: a bool, an integer, a finite number or a string);
    unknown keys and wrong types name `where`, and the config's own checks run too."""
    if not isinstance(values, dict):
        raise error(f"{where}: holds a {type(values).__name__}, not an object of settings")
    known = {f.name: f for f in fields(kind)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise error(
            f"{where}: {kind.__name__} has no settings {unknown} (it knows {sorted(known)}); "
            "was this written by a newer version?"
        )
    for name, value in values.items():
        wrong = _saved_type_error(known[name].default, value)
        if wrong:
            raise error(f"{where}: {name} must be {wrong}, got {value!r}")
    try:
        return kind(**values)
    except (TypeError, ValueError) as problem:
        raise error(f"{where}: {problem}") from None


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and bool(np.isfinite(value))


#: A saved setting's type, from its field's default (bool before int: a bool is an int).
_SAVED_TYPES = (
    (bool, "true or false", lambda v: isinstance(v, bool)),
    (int, "an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    (float, "a finite number", _is_number),
    (str, "a string", lambda v: isinstance(v, str)),
)


def _saved_type_error(default, value) -> str:
    """What `value` should be, if it is not of its field's `default`'s type; else ""."""
    for kind, described, matches in _SAVED_TYPES:
        if isinstance(default, kind):
            return "" if matches(value) else described
    return ""


#: The hidden siblings a write makes beside its target (`beside`): lock, staging, old copy.
WRITE_IN_PROGRESS = re.compile(r"\..+\.(lock|staging-[0-9a-f]{8}|old-[0-9a-f]{8})")


def beside(out: Path, role: str) -> Path:
    """A hidden sibling of `out` for its lock, staging and old copies."""
    return out.parent / f".{out.name}.{role}"


def staging_path(out: Path) -> Path:
    """A new hidden path beside `out` to build it in."""
    return beside(target_path(out), f"staging-{uuid.uuid4().hex[:8]}")


def target_path(out: str | os.PathLike, error: type[ValueError] = SavedFileError) -> Path:
    """`out` made absolute, the links among its folders resolved but not `out` itself: a
    write replaces what is at the path, never what a link there points at."""
    absolute = Path(os.path.abspath(out))
    if not absolute.name:
        return absolute  # the root
    try:
        return absolute.parent.resolve() / absolute.name
    except (RuntimeError, OSError) as problem:  # a symlink loop (RuntimeError before Python 3.13)
        raise error(
            f"{out}: its folder cannot be resolved ({problem}); give a path without a link loop"
        ) from None


def refuse_link(out: Path, error: type[ValueError] = SavedFileError) -> None:
    """Raise if `out` is a symbolic link: a write never replaces a link or what it points at."""
    if out.is_symlink():
        raise error(
            f"{out}: is a symbolic link (to {os.readlink(out)}); a write never replaces a link or what it "
            "points at; give the real path, or remove the link"
        )


def check_kind(
    out: Path,
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    is_own: Callable[[Path], bool] | None = None,
) -> None:
    """Raise unless `out` is free, an empty folder, or a folder of this `kind` (it holds
    `marker`, nothing outside `contents` when given, and passes `is_own` when given):
    anything else there is the user's. A link is never followed, so never replaced."""
    out = target_path(out, error)
    refuse_link(out, error)
    if not out.exists():
        return
    if not out.is_dir():
        raise error(f"{out}: exists and is not a folder; give a new path, or remove it")
    entries = sorted(p.name for p in out.iterdir() if not WRITE_IN_PROGRESS.fullmatch(p.name))
    if not entries:
        return
    if marker not in entries:
        raise error(
            f"{out}: holds {listing(entries)} but no {marker}, so it is not a {kind} and will not be "
            f"replaced; give a new path, an empty folder or an existing {kind} folder"
        )
    foreign = sorted(set(entries) - contents) if contents is not None else []
    if foreign:
        raise error(
            f"{out}: a {kind}, but it also holds {listing(foreign)}, which a {kind} never has; "
            "move them out, or give another path"
        )
    if is_own is not None and not is_own(out):
        raise error(
            f"{out}: holds a {marker}, but not one this project writes, so it is not its {kind} and will "
            "not be replaced; give a new path"
        )


def listing(names: list[str], most: int = 5) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def swap_in(staging: Path, out: Path) -> None:
    """Put the folder `staging` at `out`, moving an existing folder there to `staging`: two
    renames, the old folder put back if the second fails."""
    old = beside(out, f"old-{uuid.uuid4().hex[:8]}")
    out.rename(old)
    try:
        staging.rename(out)
    except OSError:
        old.rename(out)
        raise
    old.rename(staging)


def write_folder(
    out: Path,
    build: Callable[[Path], None],
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
) -> Path:
    """Build a folder with `build(staging)` beside `out`, then move it into place whole
    (`build_beside`); `out` must pass `check_kind` (else `error`). Returns `out`, resolved."""
    out = target_path(out, error)
    check_kind(out, marker, kind, error, contents)
    return build_beside(out, build)


def build_beside(
    out: Path, build: Callable[[Path], None], swap: Callable[[Path, Path], None] = swap_in
) -> Path:
    """`build(staging)` in a hidden folder beside `out`, then that folder moved to `out`: a
    failure leaves `out` as it was; an existing folder is exchanged by `swap(staging, out)`
    and removed, a file there replaced. A link at `out` is refused: callers check first."""
    out = target_path(out)
    if out.is_symlink():
        raise SavedFileError(f"{out}: is a symbolic link; a write never replaces a link")
    staging = staging_path(out)
    staging.mkdir(mode=0o755)
    try:
        build(staging)
        if not out.exists():
            staging.rename(out)
        elif not out.is_dir():
            out.unlink()
            staging.rename(out)
        else:
            swap(staging, out)  # `staging` now holds the old folder
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out
