"""Writes that never destroy a user's files, survive kills and second writers, and name a full disk.

The toolkit writes a folder beside its target and renames it into place (`skills.saving`);
the commands add what a shared machine needs: a lock beside the target that refuses a second
writer at once (`exclusive`), clean-up of what a killed writer left (`recover`), a free-space
check before long work (`claim`), an atomic exchange of an old folder with the new one
(`exchange`), a guard that never replaces what the project did not write, and the stamp
every output carries (`package_version`).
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
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from skills.saving import (
    SavedFileError,
    beside,
    build_beside,
    check_kind,
    refuse_link,
    staging_path,
    swap_in,
    target_path,
)

#: Free space a write must find before it starts (the kitchen's largest output is ~10 MB).
MIN_FREE_BYTES = 64 * 2**20
_held_locks: set[Path] = set()


def package_version() -> str:
    """The writer's stamp every output carries ("loki-gym X.Y.Z")."""
    try:
        return f"loki-gym {version('loki-gym')}"
    except PackageNotFoundError:
        return "loki-gym (not installed)"


#: System folders that a write never replaces, nor anything inside them.
SYSTEM_TREES = (
    "/bin", "/boot", "/dev", "/etc", "/lib", "/lib32", "/lib64", "/libx32", "/proc", "/sbin", "/snap",
    "/sys", "/usr", "/var/cache", "/var/lib", "/var/log", "/var/mail", "/var/spool",
)  # fmt: skip
#: Folders a write never replaces itself (what is inside them may be an output).
SYSTEM_FOLDERS = ("/", "/home", "/media", "/mnt", "/opt", "/root", "/run", "/srv", "/tmp", "/var", "/var/tmp")
#: What marks a source checkout, which `--force` never replaces.
CHECKOUT_MARKS = (".git", ".hg", ".svn")
#: How far into a folder `--force` looks for a checkout, and how many entries at most.
CHECKOUT_DEPTH, CHECKOUT_ENTRIES = 4, 20_000


def check_writable(
    out: Path,
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
    is_own: Callable[[Path], bool] | None = None,
) -> None:
    """Raise unless `out` may be written: free, an empty folder, or a folder of this `kind`
    (`skills.saving.check_kind`); another folder only with `force`. Never a link, the
    working directory or a parent of it, the home folder or a system folder; with `force`,
    never a folder inside one of home's dot-folders or one that holds a source checkout."""
    out = target_path(out, error)
    if out.is_symlink() or not out.exists():
        check_kind(out, marker, kind, error, contents, is_own)  # a link is refused there
        return
    refused = _never_replaced(out)
    if refused:
        raise error(f"{out}: is {refused}, which is never replaced, with --force or without; give a new path")
    try:
        check_kind(out, marker, kind, error, contents, is_own)
    except error:
        if not force or not out.is_dir():  # a file is never an output folder, forced or not
            raise
        refused = _kept_even_forced(out)
        if refused:
            raise error(
                f"{out}: is not a {kind} and {refused}, so even --force does not replace it"
            ) from None


def _never_replaced(out: Path) -> str:
    """Why `out` is never replaced, or "" (the working directory, home, system folders)."""
    if Path.cwd().resolve().is_relative_to(out):
        return "the working directory or a parent of it"
    if out == Path.home().resolve():
        return "the home folder"
    tree = _system_tree(out)
    if tree:
        return f"the system folder {tree} or inside it"
    if any(out == _real(folder) for folder in SYSTEM_FOLDERS):
        return "a system folder"
    return ""


def _kept_even_forced(out: Path) -> str:
    """Why `--force` still keeps `out`, or "": inside home's dot-folders, or a checkout."""
    home = Path.home().resolve()
    if out.is_relative_to(home) and out != home and out.relative_to(home).parts[0].startswith("."):
        return f"lies inside {home / out.relative_to(home).parts[0]}, a dot-folder of home"
    seen = 0
    for folder, names, files in os.walk(out):
        found = sorted(set(CHECKOUT_MARKS) & {*names, *files})
        if found:
            return f"holds a source checkout ({Path(folder) / found[0]})"
        seen += len(names) + len(files)
        if seen > CHECKOUT_ENTRIES:
            return f"holds more than {CHECKOUT_ENTRIES} entries, too many to check for a source checkout"
        if len(Path(folder).relative_to(out).parts) >= CHECKOUT_DEPTH:
            names.clear()
    return ""


def _real(folder: str) -> Path:
    return Path(folder).resolve()


def _system_tree(path: Path) -> str:
    """The system tree (`SYSTEM_TREES`) `path` is or lies in, or ""."""
    return next((t for t in SYSTEM_TREES if path.is_relative_to(_real(t)) or path.is_relative_to(t)), "")


#: The longest sibling a write makes beside its target (`.NAME.staging-0123abcd`).
SIBLING_EXTRA = len("..staging-0123abcd")


def check_path_length(out: str | os.PathLike, error: type[ValueError] = ValueError) -> Path:
    """Raise unless `out` and the hidden siblings a write makes beside it fit the file
    system's limits on a name and a path, and its folders resolve (no link loop): checked
    when the command is parsed, not after the work."""
    path = target_path(out, error)
    limit = os.pathconf(_existing(path.parent), "PC_NAME_MAX") - SIBLING_EXTRA
    if len(os.fsencode(path.name)) > limit:
        raise error(f"{out}: its name is {len(os.fsencode(path.name))} bytes, at most {limit} can be written")
    longest = os.pathconf(_existing(path.parent), "PC_PATH_MAX") - SIBLING_EXTRA - 1
    if len(os.fsencode(path)) > longest:
        raise error(
            f"{out}: the path is {len(os.fsencode(path))} bytes long, at most {longest} can be written"
        )
    return path


def _existing(folder: Path) -> Path:
    while not folder.exists():
        folder = folder.parent
    return folder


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
    out = target_path(out, error)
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
    out = target_path(out)
    olds = sorted(out.parent.glob(f".{glob.escape(out.name)}.old-*"), key=lambda p: p.stat().st_mtime)
    if olds and not out.exists() and not out.is_symlink():
        olds.pop().rename(out)
    for leftover in [*olds, *out.parent.glob(f".{glob.escape(out.name)}.staging-*")]:
        if leftover.is_dir() and not leftover.is_symlink():
            shutil.rmtree(leftover, ignore_errors=True)
        else:
            leftover.unlink(missing_ok=True)


@contextmanager
def scratch_beside(out: Path) -> Iterator[Path]:
    """A hidden folder beside `out` for work files, removed after the block; one a kill left
    is removed by the next write of `out` (`recover`), so nothing outlives a run elsewhere."""
    scratch = staging_path(out)
    scratch.mkdir()
    try:
        yield scratch
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def check_file_writable(
    out: Path, kind: str, magic: bytes | None = None, error: type[ValueError] = SavedFileError
) -> Path:
    """`out`, absolute, if a `kind` file may be written there: free, or a file of that kind
    (it starts with `magic`, when given). Never a link, a folder or a file inside a system
    folder. Returns the path, its folders' links resolved."""
    out = target_path(out, error)
    tree = _system_tree(out.parent)
    if tree:
        raise error(f"{out}: is inside the system folder {tree}, where nothing is written; give another path")
    refuse_link(out, error)
    if out.is_dir():
        raise error(f"{out}: is a folder; give the path of a {kind} file")
    if out.exists() and magic is not None:
        try:
            with open(out, "rb") as f:
                head = f.read(len(magic))
        except OSError as problem:
            raise error(f"{out}: cannot be read to check what it is ({problem.strerror})") from None
        if head != magic:
            raise error(
                f"{out}: exists and is not a {kind}, so it is not replaced; give a new path, or remove it"
            )
    return out


@contextmanager
def staged_file(
    out: Path, error: type[ValueError] = SavedFileError, kind: str = "file", magic: bytes | None = None
) -> Iterator[Path]:
    """Yield a hidden path beside `out` to write the file in; it replaces `out` only when the
    block finishes, so a failure or a kill leaves the old `out` as it was. `out` must pass
    `check_file_writable`, checked before anything is made."""
    out = check_file_writable(out, kind, magic, error)
    with exclusive(out, error):
        recover(out)
        check_file_writable(out, kind, magic, error)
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
    is_own: Callable[[Path], bool] | None = None,
) -> Iterator[Path]:
    """Check that `out` may be written (`check_writable`) and that `need` bytes are free,
    before anything is made; then hold `out`'s lock, clean what a killed writer left and
    check again: the prologue of a write, which a caller holds over long work (training) so
    that a second writer or a full disk is refused before that work, not after. Yields
    `out`, absolute."""
    out = target_path(out, error)
    check_writable(out, marker, kind, error, contents, force, is_own)
    check_space(out, error, need)
    with exclusive(out, error):
        recover(out)
        check_writable(out, marker, kind, error, contents, force, is_own)
        yield out


def write_folder(
    out: Path,
    build: Callable[[Path], None],
    marker: str,
    kind: str,
    error: type[ValueError] = SavedFileError,
    contents: set[str] | None = None,
    force: bool = False,
    is_own: Callable[[Path], bool] | None = None,
) -> Path:
    """Build a folder with `build(staging)` beside `out`, then swap it into place whole: a
    failure leaves `out` as it was, and an existing folder is exchanged in one step, so that
    `out` is never missing. `out` must pass `check_writable` (else `error`); the write holds
    `out`'s lock, first cleans what a killed writer left, and names a full disk as such."""
    with claim(out, marker, kind, error, contents, force, is_own=is_own) as out:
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
