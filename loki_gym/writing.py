"""Writes that never destroy a user's files, survive kills and second writers, and name a full disk.

The toolkit writes a folder beside its target and renames it into place (`skills.saving`);
the commands add what a shared machine needs: a lock beside the target that refuses a second
writer at once (`exclusive`), clean-up of what a killed writer left (`recover`), a free-space
check before long work (`claim`), an atomic exchange of an old folder with the new one
(`exchange`), and a guard that never replaces the working directory or the home folder.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import glob
import os
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from skills.saving import SavedFileError, beside, build_beside, check_kind, staging_path, swap_in

#: Free space a write must find before it starts (the kitchen's largest output is ~10 MB).
MIN_FREE_BYTES = 64 * 2**20
_held_locks: set[Path] = set()


def check_writable(
    out: Path,
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
) -> None:
    """Raise unless `out` may be written: free, an empty folder, or a folder of this `kind`
    (`skills.saving.check_kind`); anything else only with `force`, and never the working
    directory, one of its parents or the home folder."""
    out = Path(out).resolve()
    if not out.exists() and not out.is_symlink():
        return
    if Path.cwd().resolve().is_relative_to(out) or out == Path.home().resolve():
        raise error(f"{out}: is the working directory, a parent of it or the home folder; give a new path")
    if not force:
        check_kind(out, marker, kind, error, contents)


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
    lock = beside(out, "lock")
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
    need: int = MIN_FREE_BYTES,
) -> Iterator[Path]:
    """Hold `out`'s lock, clean what a killed writer left, and check that `out` may be
    written (`check_writable`) and that `need` bytes are free: the prologue of a write,
    which a caller holds over long work (training) so that a second writer or a full disk is
    refused before that work, not after. Yields `out`, resolved."""
    out = Path(out).resolve()
    with exclusive(out, error):
        recover(out)
        check_writable(out, marker, kind, error, contents, force)
        check_space(out, error, need)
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
        try:
            return build_beside(out, build, exchange)
        except (OSError, RuntimeError) as problem:  # torch reports a full disk as RuntimeError
            if _disk_full(problem, out.parent):
                raise error(f"{out}: no space left on its device; nothing was changed") from None
            raise


def _disk_full(problem: Exception, folder: Path) -> bool:
    return getattr(problem, "errno", None) == errno.ENOSPC or shutil.disk_usage(folder).free < 2**20


def exchange(a: Path, b: Path) -> None:
    """Swap two paths atomically (Linux `renameat2(RENAME_EXCHANGE)`); where the system has no
    such call, fall back to two renames (`skills.saving.swap_in`), after which `recover`
    restores `b` if cut between them."""
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is not None:
        at_fdcwd, rename_exchange = -100, 2
        if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.ENOSYS, errno.EINVAL, errno.EOPNOTSUPP):  # the file system cannot swap
            raise OSError(code, os.strerror(code), str(b))
    swap_in(a, b)
