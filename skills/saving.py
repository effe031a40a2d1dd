"""How fitted estimators and folders are written and read back, safely.

An estimator saves itself as a JSON entry (its constructor parameters and small fitted
values) plus a file of tensors (`torch.save` of a flat dict of tensors, read back with
`weights_only=True`, so loading never unpickles objects) or of arrays (`.npz` read with
`allow_pickle=False`). Every file's SHA-256 is kept in the JSON entry and checked on load.
A folder is built beside its target and swapped in whole (`write_folder`), under a lock
that keeps a second writer out, and never replaces anything that is not a folder of the
same kind unless forced.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import glob
import hashlib
import json
import os
import re
import shutil
import uuid
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


class SavedFileError(ValueError):
    """A saved file or folder that cannot be used; the message names the file."""


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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
        raise error(f"{path}: not a tensor file ({problem})") from None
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
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as problem:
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
    except RecursionError:
        raise error(f"{path}: nested too deeply to be a settings file") from None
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


#: Free space a write must find before it starts (the kitchen's largest output is ~10 MB).
MIN_FREE_BYTES = 64 * 2**20
_held_locks: set[Path] = set()
#: The hidden siblings a write makes beside its target (`_beside`): lock, staging, old copy.
_WRITE_IN_PROGRESS = re.compile(r"\..+\.(lock|staging-[0-9a-f]{8}|old-[0-9a-f]{8})")


def check_writable(
    out: Path,
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
) -> None:
    """Raise unless `out` is free, an empty folder, or a folder of this `kind` (it holds
    `marker`, and nothing outside `contents` when given): anything else there is the user's
    and is replaced only with `force`, never the working directory or one of its parents."""
    out = Path(out).resolve()
    if not out.exists() and not out.is_symlink():
        return
    if Path.cwd().resolve().is_relative_to(out) or out == Path.home().resolve():
        raise error(f"{out}: is the working directory, a parent of it or the home folder; give a new path")
    if force:
        return
    if not out.is_dir() or out.is_symlink():
        raise error(f"{out}: exists and is not a folder; give a new path, or remove it")
    entries = sorted(p.name for p in out.iterdir() if not _WRITE_IN_PROGRESS.fullmatch(p.name))
    if not entries:
        return
    if marker not in entries:
        raise error(
            f"{out}: holds {_listing(entries)} but no {marker}, so it is not a {kind} and will not be "
            f"replaced; give a new path, an empty folder or an existing {kind} folder"
        )
    foreign = sorted(set(entries) - contents) if contents is not None else []
    if foreign:
        raise error(
            f"{out}: a {kind}, but it also holds {_listing(foreign)}, which a {kind} never has; "
            "move them out, or give another path"
        )


def _listing(names: list[str], most: int = 5) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def check_space(path: Path, error: type[ValueError] = SavedFileError, need: int = MIN_FREE_BYTES) -> None:
    """Raise before any work when the file system holding `path` has less than `need` free."""
    folder = Path(path).resolve()
    while not folder.exists():
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if free < need:
        raise error(
            f"{path}: only {free / 2**20:.1f} MB free on its file system, {need / 2**20:.0f} MB needed; "
            "free some space or write elsewhere"
        )


def _beside(out: Path, role: str) -> Path:
    """A hidden sibling of `out` for its lock, staging and old copies."""
    return out.parent / f".{out.name}.{role}"


@contextmanager
def exclusive(out: Path, error: type[ValueError] = SavedFileError, reentrant: bool = True) -> Iterator[None]:
    """Hold the lock of `out` (a hidden file beside it, removed on release): a second writer of
    the same path, in any process, gets `error` at once instead of silently discarding the
    first one's work. Re-entrant within a process (a write inside a write of the same path),
    unless `reentrant` is False (two open recordings of one file in one process); a killed
    holder's lock is free again. Missing folders above `out` are made, and removed again if
    the write left them empty."""
    out = Path(out).resolve()
    if out in _held_locks:
        if not reentrant:
            raise error(f"{out}: this process is writing it already; write elsewhere")
        yield
        return
    lock = _beside(out, "lock")
    made: list[Path] = []  # removed again if the write leaves them empty
    while True:
        try:
            made += make_folders(out.parent)
            handle = open(lock, "a")  # noqa: SIM115 - held open for the whole write
        except OSError as problem:
            remove_empty(made)
            raise OSError(f"{out}: cannot write there ({problem.strerror or problem})") from None
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise error(
                f"{out}: another process is writing it now (it holds {lock}); wait for it to finish "
                "or write elsewhere"
            ) from None
        if lock.exists() and os.stat(lock).st_ino == os.fstat(handle.fileno()).st_ino:
            break
        handle.close()  # its holder removed that file as we opened it: lock the new one
    _held_locks.add(out)
    try:
        yield
    finally:
        _held_locks.discard(out)
        lock.unlink(missing_ok=True)
        handle.close()
        remove_empty(made)


def make_folders(folder: Path) -> list[Path]:
    """Make `folder` and its missing parents; return the folders it made, deepest first,
    for `remove_empty` (on failure it removes them itself)."""
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        remove_empty(made)
        raise
    return made


def remove_empty(folders: list[Path]) -> None:
    """Remove those of `folders` (deepest first) that are empty: made for a write that wrote nothing."""
    for folder in folders:
        with suppress(OSError):
            folder.rmdir()


def recover(out: Path) -> None:
    """Undo what a killed writer of `out` left (call with its lock held): the old copy is put
    back if the swap was cut between its two renames, and staging folders are removed."""
    out = Path(out).resolve()
    olds = sorted(out.parent.glob(f".{glob.escape(out.name)}.old-*"), key=lambda p: p.stat().st_mtime)
    if olds and not out.exists():
        olds.pop().rename(out)
    for leftover in [*olds, *out.parent.glob(f".{glob.escape(out.name)}.staging-*")]:
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)


def staging_path(out: Path) -> Path:
    """A new hidden path beside `out` to build it in (`recover` removes it if left behind)."""
    return _beside(Path(out).resolve(), f"staging-{uuid.uuid4().hex[:8]}")


@contextmanager
def staged_file(out: Path, error: type[ValueError] = SavedFileError) -> Iterator[Path]:
    """Yield a hidden path beside `out` to write the file in; it replaces `out` only when the
    block finishes, so a failure or a kill leaves the old `out` as it was."""
    out = Path(out).resolve()
    with exclusive(out, error):
        recover(out)
        staging = staging_path(out)
        try:
            yield staging
            os.replace(staging, out)
        finally:
            staging.unlink(missing_ok=True)


@contextmanager
def claim(
    out: Path,
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
) -> Iterator[Path]:
    """Hold `out`'s lock, clean what a killed writer left, and check that `out` may be
    written (`check_writable`) and that there is room: the prologue of a write, which a
    caller holds over long work (training) so that a second writer or a full disk is refused
    before that work, not after. Yields `out`, resolved."""
    out = Path(out).resolve()
    with exclusive(out, error):
        recover(out)
        check_writable(out, marker, kind, error, contents, force)
        check_space(out, error)
        yield out


def write_folder(
    out: Path,
    build: Callable[[Path], None],
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
) -> Path:
    """Build a folder with `build(staging)` beside `out`, then swap it into place whole: a
    failure leaves `out` as it was, and an existing folder is exchanged in one step, so that
    `out` is never missing. `out` must pass `check_writable` (else `error`); the write holds
    `out`'s lock, first cleans what a killed writer left, and names a full disk as such."""
    with claim(out, marker, kind, error, contents, force) as out:
        staging = staging_path(out)
        staging.mkdir(mode=0o755)
        try:
            try:
                build(staging)
            except (OSError, RuntimeError) as problem:  # torch reports a full disk as RuntimeError
                if _disk_full(problem, out.parent):
                    raise error(f"{out}: no space left on its device; nothing was changed") from None
                raise
            if not out.exists() and not out.is_symlink():
                staging.rename(out)
            elif not out.is_dir() or out.is_symlink():  # forced over a file
                out.unlink()
                staging.rename(out)
            else:
                exchange(staging, out)  # `staging` now holds the old folder
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out


def _disk_full(problem: Exception, folder: Path) -> bool:
    return getattr(problem, "errno", None) == errno.ENOSPC or shutil.disk_usage(folder).free < 2**20


def exchange(a: Path, b: Path) -> None:
    """Swap two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`); where the system has no
    such call, fall back to two renames, after which `recover` restores `b` if cut between them."""
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is not None:
        at_fdcwd, rename_exchange = -100, 2
        if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):  # the file system cannot swap
            raise OSError(code, os.strerror(code), str(b))
    old = _beside(b, f"old-{uuid.uuid4().hex[:8]}")
    b.rename(old)
    a.rename(b)
    old.rename(a)
