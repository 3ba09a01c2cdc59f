"""Writing outputs safely: every output of a command checked before any work, then written all
or nothing.

:class:`OutputPlan` is the whole life of a command's outputs:

1. ``plan.add(path, "--json", (".json",), stdout_ok=True)`` for each output, then
   ``plan.check()`` before the run. Refused, each with one :class:`OutputError` naming the option
   and the fix: the same file given to two outputs (also through a symlink or ``..``), an input of
   the command (the model TOML, its URDF, a study file) or a file inside a model's workspace, a
   file name with another suffix, something that is not a regular file (a folder, a device, a
   FIFO), a folder that does not exist or cannot be written (tried by creating a file there, so
   ``/proc`` or ``/sys`` are refused now, not after the run). A symlink stands for its target: the
   target is replaced and the link kept. ``-`` is standard output (where ``stdout_ok``).
2. After the run, ``with plan.staged() as stage:`` each writer writes to ``stage.path(target)``,
   a hidden file beside its target (``.<name>.hierbal-<pid>-<random>.tmp``), and
   ``stage.commit()`` renames them all into place: an existing output is replaced whole. The
   commit holds an exclusive lock on each target folder and blocks SIGINT/SIGTERM, so two runs
   writing the same paths never mix (the last to commit wins with all its files) and an interrupt
   cannot leave half a set. Leaving the ``with`` block any other way (an error, Ctrl-C, SIGTERM)
   removes the staged files: nothing is written. A run killed with SIGKILL can leave staged
   files; the next :meth:`OutputPlan.check` in that folder removes those of dead processes.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import re
import signal
import stat
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OutputError

STDOUT = "-"
_STAGED = re.compile(r"^\..+\.hierbal-(\d+)-[A-Za-z0-9_]+\.tmp$")


@dataclass(frozen=True)
class Target:
    """One planned output: the resolved file (None for standard output) and its option."""

    option: str
    path: Path | None  # None: standard output
    make_folder: bool = False  # its folder is created at the commit (a folder output)

    @property
    def stdout(self) -> bool:
        return self.path is None


def _nearest_dir(path: Path) -> Path:
    d = path.parent
    while not d.exists() and d != d.parent:
        d = d.parent
    return d


#: Longest file name the OS takes (NAME_MAX), and the longest an output may have: its staged file
#: adds ``.`` + ``.hierbal-<pid>-<random>.tmp`` (at most 64 bytes).
NAME_MAX = 255
MAX_OUTPUT_NAME = NAME_MAX - 64


def _resolved(path, option: str, folder: bool = False) -> Path:
    """The file (or folder) an output path stands for: absolute, through symlinks; or
    :class:`OutputError` for an empty path, a file name ending in ``/``, a name too long for its
    staged file, a deleted current folder, or a symlink loop."""
    text = os.fspath(path)
    shown = Path(text)
    if not str(text).strip():
        raise OutputError(f"{option}: an empty path: give a file name")
    if not folder and str(text).endswith(("/", "/.", "/..")):
        raise OutputError(f"{option} {text}: ends in a folder: give a file name")
    long = [
        c for c in shown.parts if len(os.fsencode(c)) > (NAME_MAX if folder else MAX_OUTPUT_NAME)
    ]
    if long:
        raise OutputError(
            f"{option} {text}: the name {long[0][:40]}... is too long (at most "
            f"{MAX_OUTPUT_NAME} bytes for a file, {NAME_MAX} for a folder): choose a shorter one"
        )
    try:
        real = Path(os.path.realpath(shown))
    except OSError:
        raise OutputError(
            f"{option} {text}: the current folder no longer exists: change to an existing folder "
            "or give an absolute path"
        ) from None
    if os.path.islink(real):  # realpath stops inside a loop
        raise OutputError(
            f"{option} {text}: a loop of symlinks: give a file name that leads somewhere"
        )
    return real


def _probe_writable(folder: Path, option: str, shown: Path) -> None:
    """Create and remove a file in ``folder``: the only test that /proc, read-only mounts and
    permissions all answer truthfully."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".hierbal-probe-", dir=str(folder))
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(
            f"{option} {shown}: cannot write in {folder} ({exc.strerror}): choose another path"
        ) from None


def staged_file(target: Path, folder: Path | None = None) -> Path:
    """A new, empty hidden file for ``target``, in ``folder`` (default: beside it), named
    ``.<name>.hierbal-<pid>-<random>.tmp`` so that :func:`remove_stale_staged` can tell the
    leftovers of a killed run by their PID; its mode is ``0666 & ~umask``, as for any new file."""
    target = Path(target)
    folder = (
        Path(folder) if folder is not None else (target.parent if str(target.parent) else Path("."))
    )
    fd, tmp = tempfile.mkstemp(
        prefix=f".{target.name}.hierbal-{os.getpid()}-", suffix=".tmp", dir=str(folder)
    )
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600
    return Path(tmp)


def remove_stale_staged(folder: Path) -> None:
    """Remove the staged files that runs killed with SIGKILL left in ``folder``."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        m = _STAGED.match(name)
        if not m:
            continue
        pid = int(m.group(1))
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(folder, name))
        except PermissionError:
            pass


class OutputPlan:
    """The outputs of one command (see the module docstring).

    ``inputs``: files the command reads (refused as outputs); ``protected``: folders no output may
    go into (a model's generated sources and build).
    """

    def __init__(self, inputs=(), protected=()):
        self.inputs: list[Path] = []
        self.protected: list[Path] = []
        self.targets: list[Target] = []
        self._shown: dict[Target, Path] = {}  # the path as the user wrote it, for messages
        self.add_inputs(*inputs)
        self.add_protected(*protected)

    def add_inputs(self, *paths) -> None:
        """Files the command reads: refused as outputs."""
        self.inputs += [Path(p) for p in paths if p is not None]

    def add_protected(self, *folders) -> None:
        """Folders no output may go into."""
        self.protected += [Path(os.path.realpath(p)) for p in folders if p is not None]

    def add(
        self, path, option: str, suffixes: tuple[str, ...], stdout_ok: bool = False
    ) -> Target | None:
        """Plan one output (None: not asked for). Checks its name now; the rest in :meth:`check`."""
        if path is None:
            return None
        if str(path) == STDOUT:
            if not stdout_ok:
                raise OutputError(
                    f"{option} -: standard output is not possible here: give a file name"
                )
            if any(t.stdout for t in self.targets):
                raise OutputError(
                    f"{option} -: standard output is taken by another option: give a file name"
                )
            t = Target(option, None)
            self.targets.append(t)
            return t
        real = _resolved(path, option)  # a symlink stands for its target
        shown = Path(path)
        if shown.suffix.lower() not in suffixes:
            raise OutputError(
                f"{option} {shown}: use a file name ending in {' or '.join(suffixes)}"
            )
        t = Target(option, real)
        self.targets.append(t)
        self._shown[t] = shown
        return t

    def add_folder(self, folder, option: str, names: list[str]) -> list[Target]:
        """Plan files ``names`` inside ``folder`` (created at the commit if missing)."""
        base = _resolved(folder, option, folder=True)
        if base.exists() and not base.is_dir():
            raise OutputError(f"{option} {folder}: it is a file, not a folder: choose a folder")
        out = []
        for n in names:
            t = Target(option, base / n, make_folder=True)
            self.targets.append(t)
            self._shown[t] = Path(folder) / n
            out.append(t)
        return out

    def check(self) -> None:
        """Everything that can be known before the run (see the module docstring)."""
        try:
            self._check()
        except OSError as exc:  # a path the OS will not look at (too long, no permission to look)
            where = f" ({exc.filename})" if exc.filename else ""
            raise OutputError(
                f"cannot check an output path{where}: {exc.strerror}: choose another path"
            ) from None

    def _check(self) -> None:
        shown = self._shown
        seen: dict[Path, Target] = {}
        inputs = [Path(os.path.realpath(p)) for p in self.inputs]
        for t in self.targets:
            p = t.path
            if p is None:  # standard output
                continue
            s = shown.get(t, p)
            if p in seen:
                raise OutputError(
                    f"{t.option} {s} is also the file of {seen[p].option}: give each output its own file"
                )
            seen[p] = t
            if p in inputs or any(
                p.exists() and q.exists() and os.path.samefile(p, q) for q in inputs
            ):
                raise OutputError(
                    f"{t.option} {s} is an input of this command: choose another file"
                )
            if any(p == d or d in p.parents for d in self.protected):
                raise OutputError(
                    f"{t.option} {s} is inside hierbal's sources or a model's generated files: choose another folder"
                )
            if p.exists():
                mode = os.stat(p).st_mode
                if stat.S_ISDIR(mode):
                    raise OutputError(f"{t.option} {s} is a folder: give a file name")
                if not stat.S_ISREG(mode):
                    raise OutputError(
                        f"{t.option} {s} is not a regular file (a device or a pipe): choose a file"
                    )
            folder = _nearest_dir(p)
            if not folder.is_dir():
                raise OutputError(
                    f"{t.option} {s}: {folder} is a file, not a folder: choose another path"
                )
            if folder != p.parent and not t.make_folder:
                raise OutputError(
                    f"{t.option} {s}: folder {p.parent} does not exist: create it first"
                )
            _probe_writable(folder, t.option, s)
            remove_stale_staged(folder)

    @contextlib.contextmanager
    def staged(self):
        """The writers' block: a write that fails (a full disk, ``ulimit -f``, a quota) is one
        :class:`OutputError` naming the output being written; every staged file is removed."""
        stage = _Stage()
        try:
            yield stage
        except OSError as exc:
            raise stage.write_error(exc) from None
        finally:
            stage.discard()


_DEFERRED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
_COMMITTED = False


def forget_outputs_written() -> None:
    """A new command starts (several run in one process under tests and the Python API)."""
    global _COMMITTED
    _COMMITTED = False


def outputs_written() -> bool:
    """Whether a commit of this process has put its files in place (for the message of a signal
    that arrives during or after it)."""
    return _COMMITTED


@contextlib.contextmanager
def signals_deferred():
    """SIGINT, SIGTERM and SIGHUP arriving inside the block are acted on when it ends (by the
    handler that was in place). Python runs signal handlers in the main thread between bytecodes,
    so swapping the handlers is what defers them (a signal mask would not: another thread of the
    process would take the signal). Off the main thread nothing is deferred (handlers cannot be
    set there, and none run there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = {s: signal.signal(s, lambda signum, _frame: pending.append(signum)) for s in _DEFERRED}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if pending:
            signum = pending[0]
            handler = old[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)


def _write_stdout(data: bytes) -> None:
    try:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    except (
        OSError,
        ValueError,
        AttributeError,
    ) as exc:  # a full disk, a closed pipe, no stdout at all
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "it is closed"
        raise OutputError(
            f"cannot write to standard output ({why}): give a file name instead of -"
        ) from None


class _Stage:
    def __init__(self):
        self._files: list[tuple[str, Path]] = []  # (staged file, target)
        self._stdout: io.BytesIO | None = None
        self._writing: Path | None = None

    def path(self, target: Target) -> Path | io.BytesIO:
        """Where a writer writes ``target`` for now: a hidden file beside it (or a buffer for
        standard output)."""
        path = target.path
        if path is None:  # standard output
            self._stdout = io.BytesIO()
            return self._stdout
        self._writing = target.path  # writers write what they were just handed
        with (
            signals_deferred()
        ):  # a signal between the file's creation and its entry would leave it
            tmp = staged_file(path, _nearest_dir(path))
            self._files.append((str(tmp), path))
        return tmp

    def write_error(self, exc: OSError) -> OutputError:
        """The one-line error of a failed write: the output it was for (the target of a staged
        file named in ``exc``, else the output being written) and why."""
        names = [exc.filename, exc.filename2]
        path = next((target_of(n) for n in names if n is not None and _is_staged(Path(n))), None)
        path = path or self._writing or next((n for n in names if n is not None), None)
        where = f" {path}" if path is not None else ""
        return OutputError(
            f"cannot write{where}: {exc.strerror or exc}: no output was written (free space on its "
            "file system, raise the file size limit or choose another folder)"
        )

    def commit(self) -> None:
        """Rename every staged file into place under the folders' locks, signals deferred."""
        folders = sorted({str(t.parent) for _, t in self._files})
        locks = []
        with signals_deferred():
            if self._stdout is not None:  # first: if standard output fails, no file is replaced
                _write_stdout(self._stdout.getvalue())
                self._stdout = None
            try:
                for f in folders:
                    os.makedirs(f, exist_ok=True)
                    fd = os.open(f, os.O_RDONLY)
                    fcntl.flock(fd, fcntl.LOCK_EX)
                    locks.append(fd)
                for tmp, target in self._files:
                    os.replace(tmp, target)
                self._files.clear()
            except OSError as exc:
                raise OutputError(
                    f"cannot write {exc.filename2 or exc.filename}: {exc.strerror}"
                ) from None
            finally:
                for fd in locks:
                    os.close(fd)
            global _COMMITTED
            _COMMITTED = True

    def discard(self) -> None:
        for tmp, _ in self._files:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        self._files.clear()


def check_writable(path, option: str = "output") -> None:
    """The early check of one output file written by a library function on its own (not through a
    plan): a regular file or nothing, in a folder where a file can be created."""
    if path is None:
        return
    plan = OutputPlan()
    t = Target(option, _resolved(path, option))
    plan.targets.append(t)
    plan._shown[t] = Path(path)
    plan.check()


# ------------------------------------------------------------------------------ writers


def write_bytes(dest, data: bytes) -> None:
    """Write ``data`` to a staged file (a path) or a buffer (standard output)."""
    if isinstance(dest, io.BytesIO):
        dest.write(data)
        return
    with open(dest, "wb") as fh:
        fh.write(data)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write one file through a temporary file in the same folder and a rename; a staged file of
    a plan (already temporary) is written directly."""
    path = Path(path)
    if _is_staged(path):
        write_bytes(path, data)
        return
    tmp = None
    try:
        with signals_deferred():
            tmp = staged_file(path)
        write_bytes(tmp, data)
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise


@contextlib.contextmanager
def staged_writer(path: Path):
    """The file a writer that writes on its own (a path, not bytes) writes for ``path``: a staged
    file of a plan is written directly; any other path through a staged file beside it, renamed
    into place when the block ends without an exception and removed otherwise."""
    path = Path(path)
    if _is_staged(path):
        yield path
        return
    tmp = None
    try:
        with signals_deferred():
            tmp = staged_file(path)
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise


def json_bytes(obj) -> bytes:
    """The JSON text of ``obj`` (indented, NumPy values converted), as bytes with a final newline."""
    return (json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n").encode()


def write_json(dest, obj) -> None:
    """JSON of ``obj`` to a staged file, a buffer, or (a plain path) atomically."""
    if isinstance(dest, io.BytesIO):
        write_bytes(dest, json_bytes(obj))
    else:
        atomic_write_bytes(Path(dest), json_bytes(obj))


def _is_staged(p: Path) -> bool:
    return bool(_STAGED.match(Path(p).name))


def target_of(path) -> Path:
    """The output a staged file (``.<name>.hierbal-<pid>-<random>.tmp``, possibly staged again by
    a writer of its own) stands for; any other path as it is."""
    p = Path(path)
    while _is_staged(p):
        p = p.with_name(p.name[1:].rsplit(".hierbal-", 1)[0])
    return p


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")
