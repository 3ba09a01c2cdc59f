"""Files and folders of the code-generation stage that several processes may touch at once:
writes that are atomic and collision-free, and exclusive locks on the generated-sources and
build folders. Standard library only.

Two ``hierbal codegen`` of one model at once (two terminals, a test run beside a sweep) share
the folders; each write goes to a temporary file of a unique name in the target's folder and is
then renamed over the target (readers see the old bytes or the new, never half a file, and two
writers never write into one temporary file), and :func:`locked_folders` makes the second run
wait for the first, after which it finds everything up to date.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import logging
import os
import tempfile
from pathlib import Path

from .errors import BuildError

log = logging.getLogger(__name__)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a uniquely named temporary file in the same folder,
    renamed over ``path`` (the same file system, so the rename is atomic). The temporary file is
    removed if anything fails or the write is interrupted."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_if_changed(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` (atomically, :func:`write_atomic`) unless the file already holds
    exactly these bytes, so that an unchanged generated source keeps its time stamp and a warm
    build recompiles nothing. Returns whether the file was written."""
    data = text.encode()
    path = Path(path)
    try:
        if path.is_file() and path.read_bytes() == data:
            return False
    except OSError:
        pass
    write_atomic(path, data)
    return True


def _lock(folder: Path, what: str, shared: bool = False) -> int | None:
    """An exclusive (or ``shared``) ``flock`` on ``folder`` itself (its directory descriptor: no
    lock file that would lie among the generated sources); blocks while another process holds a
    conflicting one. Returns the descriptor, or None where the file system has no locks (then the
    run goes on unlocked)."""
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    try:
        fd = os.open(str(folder), os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except OSError as exc:
        raise BuildError(
            f"cannot open the {what} folder {folder} ({exc.strerror}): choose another --build-dir"
        ) from None
    try:
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            log.warning("a hierbal codegen is using the %s folder %s: waiting for it", what, folder)
            fcntl.flock(fd, mode)
    except OSError as exc:
        os.close(fd)
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            log.warning(
                "the %s folder %s cannot be locked (%s): two codegens at once could mix files",
                what,
                folder,
                exc.strerror,
            )
            return None
        raise BuildError(
            f"cannot lock the {what} folder {folder} ({exc.strerror}): choose another --build-dir"
        ) from None
    except BaseException:  # interrupted while waiting
        os.close(fd)
        raise
    return fd


@contextlib.contextmanager
def locked_folders(*folders: tuple[Path, str], shared: bool = False):
    """Hold an exclusive lock on each ``(folder, what)`` (existing folders) for the span of the
    block. A folder given twice is locked once (a second ``flock`` of it from this process would
    wait for the first forever), and the folders are locked in the order of their resolved paths,
    so that two runs locking the same folders can never each hold one and wait for the other."""
    unique: dict[str, tuple[Path, str]] = {}
    for folder, what in folders:
        unique.setdefault(str(Path(folder).resolve()), (Path(folder), what))
    fds: list[int] = []
    try:
        for key in sorted(unique):
            fd = _lock(*unique[key], shared=shared)
            if fd is not None:
                fds.append(fd)
        yield
    finally:
        for fd in reversed(fds):
            os.close(fd)  # closing the descriptor releases its lock


@contextlib.contextmanager
def reading_folders(*folders: tuple[Path, str]):
    """A shared lock on each existing ``(folder, what)`` for the span of the block: a reader of a
    model's generated sources and library waits while a codegen rewrites them (the codegen holds
    the exclusive locks, taken in the same order) and never reads half a build. A folder that does
    not exist, or cannot be opened or locked, is read unlocked (the reader's checks then speak)."""
    present = [(Path(f), w) for f, w in folders if Path(f).is_dir()]
    try:
        cm = locked_folders(*present, shared=True)
        cm.__enter__()
    except BuildError:
        cm = None
    try:
        yield
    finally:
        if cm is not None:
            cm.__exit__(None, None, None)
