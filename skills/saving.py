"""How fitted estimators and folders are written and read back, safely.

An estimator saves itself as a JSON entry (its constructor parameters and small fitted
values) plus a file of tensors (`torch.save` of a flat dict of tensors, read back with
`weights_only=True`, so loading never unpickles objects) or of arrays (`.npz` read with
`allow_pickle=False`). Every file's SHA-256 is kept in the JSON entry and checked on load.
A folder is built beside its target and swapped in whole (`write_folder`), and never
replaces anything that is not a folder of the same kind.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch


class SavedFileError(ValueError):
    """A saved file or folder that cannot be used; the message names the file."""


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> str:
    """Save a flat dict of tensors; returns the file's SHA-256."""
    torch.save({k: v.detach().cpu() for k, v in tensors.items()}, path)
    return sha256(path)


def read_tensors(
    path: Path, digest: str, error: type[ValueError] = SavedFileError
) -> dict[str, torch.Tensor]:
    """Load tensors written by `write_tensors`, after checking the file against `digest`."""
    check_file(path, digest, error)
    try:
        return torch.load(path, weights_only=True, map_location="cpu")
    except Exception as problem:  # torch raises several types for a bad file
        raise error(f"{path}: not a tensor file ({problem})") from None


def write_arrays(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Save named arrays (`np.savez_compressed`); returns the file's SHA-256."""
    np.savez_compressed(path, **arrays)
    return sha256(path)


def read_arrays(path: Path, digest: str, error: type[ValueError] = SavedFileError) -> dict[str, np.ndarray]:
    """Load arrays written by `write_arrays` (no pickles), after checking `digest`."""
    check_file(path, digest, error)
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as problem:
        raise error(f"{path}: not an array file ({problem})") from None


def check_file(path: Path, digest: str, error: type[ValueError] = SavedFileError) -> None:
    if not path.is_file():
        raise error(f"{path}: missing (listed in its folder's manifest)")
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
    if not isinstance(content, dict):
        raise error(f"{path}: holds a JSON {type(content).__name__}, not an object")
    return content


def config_from(kind: type, values: dict, where: str, error: type[ValueError] = SavedFileError):
    """A config dataclass from saved values; unknown keys name `where`."""
    known = {f.name for f in fields(kind)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise error(
            f"{where}: {kind.__name__} has no settings {unknown} (it knows {sorted(known)}); "
            "was this written by a newer version?"
        )
    return kind(**values)


def check_writable(out: Path, marker: str, kind: str, error: type[ValueError] = SavedFileError) -> None:
    """Raise unless `out` is free, an empty folder, or a folder of this `kind` (it holds
    `marker`): anything else there is the user's and is never replaced."""
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir() or out.is_symlink():
        raise error(f"{out}: exists and is not a folder; give a new path or a {kind} folder")
    if not (out / marker).is_file() and any(out.iterdir()):
        raise error(
            f"{out}: holds files but no {marker}, so it is not a {kind} and will not be replaced; "
            f"give a new path, an empty folder or an existing {kind} folder"
        )


def write_folder(
    out: Path, build: Callable[[Path], None], marker: str, kind: str, error: type[ValueError] = SavedFileError
) -> Path:
    """Build a folder with `build(staging)` beside `out`, then swap it into place whole: a
    failure leaves `out` as it was, and an existing folder is exchanged in one step, so that
    `out` is never missing. `out` must pass `check_writable` (else `error`)."""
    out = Path(out).resolve()
    check_writable(out, marker, kind, error)
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    staging.chmod(0o755)
    try:
        build(staging)
        if not out.exists():
            staging.rename(out)
        else:
            _exchange(staging, out)  # `staging` now holds the old folder
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out


def _exchange(a: Path, b: Path) -> None:
    """Swap two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`); where the system has no
    such call, fall back to two renames, which leave a moment with neither."""
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is not None:
        at_fdcwd, rename_exchange = -100, 2
        if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
        errno = ctypes.get_errno()
        if errno not in (38, 22, 95):  # ENOSYS, EINVAL, EOPNOTSUPP: the file system cannot swap
            raise OSError(errno, os.strerror(errno), str(b))
    old = a.with_name(f"{a.name}-old")
    b.rename(old)
    a.rename(b)
    old.rename(a)
