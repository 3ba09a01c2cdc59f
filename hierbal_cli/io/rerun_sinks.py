"""Where a Rerun recording goes: an ``.rrd`` file written atomically, a viewer spawned here, a
viewer already running at a URL, any combination (the flags of Rerun's own examples:
``--rrd FILE``, ``--spawn``, ``--connect [URL]``).

:class:`RerunTargets` is checked before any work (a writable file, a well-formed URL that
answers); :func:`start_viewer` opens the spawned viewer once per command; :func:`open_stream`
gives a ``RecordingStream`` with one sink per target (a file is a temporary file beside it,
renamed once the recording is complete; a failure leaves nothing behind).
"""

from __future__ import annotations

import contextlib
import errno
import os
import resource
import socket
import sys
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from urllib.parse import urlsplit

from ..errors import OutputError
from .files import check_writable, signals_deferred, staged_file, target_of

#: Port of the viewer ``--spawn`` opens (Rerun's default: a viewer already there is reused).
SPAWN_PORT = 9876
#: Where ``--connect`` streams without a URL: a viewer started with ``rerun`` on this machine.
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
_SCHEMES = ("rerun", "rerun+http", "rerun+https")
#: How long the end of a recording may wait for a viewer to take the last data [s].
FLUSH_TIMEOUT = 30.0


@dataclass(frozen=True)
class RerunTargets:
    """``rrd``: a file; ``spawn``: a viewer opened here; ``connect``: the URL of a running viewer."""

    rrd: Path | None = None
    spawn: bool = False
    connect: str | None = None

    @property
    def live(self) -> bool:
        """Streamed to a viewer while it is produced."""
        return self.spawn or self.connect is not None

    def __bool__(self) -> bool:
        return self.rrd is not None or self.live

    def with_rrd(self, rrd: Path | None) -> RerunTargets:
        return replace(self, rrd=rrd)

    def urls(self) -> list[str]:
        """The viewers' gRPC URLs (the spawned one first), each once."""
        out = [f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"] if self.spawn else []
        if self.connect is not None and self.connect not in out:
            out.append(self.connect)
        return out

    def check(self) -> None:
        """Refuse, before any work, a file that cannot be written, a URL that is malformed or has no
        viewer behind it, and ``--spawn`` without a display."""
        check_writable(self.rrd)
        if self.connect is not None:
            check_url(self.connect)
        if (
            self.spawn
            and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        ):
            raise OutputError(
                "--spawn needs a display (DISPLAY is not set): stream to a viewer elsewhere "
                "with --connect URL, or write the recording with --rrd FILE"
            )


def check_url(url: str, timeout: float = 2.0) -> None:
    """A viewer's gRPC URL: ``rerun+http://HOST:PORT/proxy`` (or ``rerun://``, ``rerun+https://``)
    with something listening at HOST:PORT."""
    bad = OutputError(f"--connect {url!r} is not a viewer URL: give one like {DEFAULT_URL}")
    try:
        parts = urlsplit(url)
        port = parts.port  # a port out of range or not a number raises here
    except ValueError:
        raise bad from None
    if parts.scheme not in _SCHEMES or parts.path != "/proxy" or not parts.hostname:
        raise bad
    port = port or (443 if parts.scheme == "rerun+https" else 80)
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout):
            pass
    except UnicodeError:  # a host name IDNA cannot encode (a label over 63 characters)
        raise bad from None
    except OSError as exc:
        raise OutputError(
            f"--connect {url}: no viewer answers at {parts.hostname}:{port} ({exc.strerror or exc}): "
            f"start one with `rerun` (or use --spawn)"
        ) from None


def start_viewer(targets: RerunTargets) -> None:
    """Open the viewer of ``--spawn`` (detached: it stays open after the command) and wait until it
    accepts data; a viewer already listening on :data:`SPAWN_PORT` is used as it is."""
    if not targets.spawn:
        return
    with contextlib.suppress(OutputError):
        check_url(targets.urls()[0], timeout=0.5)
        return  # a viewer is already there
    from rerun.experimental import ViewerClient

    try:
        ViewerClient.spawn(port=SPAWN_PORT, hide_welcome_screen=True, detach_process=True)
    except (ConnectionError, RuntimeError, OSError) as exc:
        raise OutputError(
            f"--spawn: the Rerun viewer did not start ({exc}): open one with `rerun` and "
            f"use --connect, or write the recording with --rrd FILE"
        ) from None


@contextlib.contextmanager
def open_stream(targets: RerunTargets, application_id: str, name: str) -> Iterator:
    """A ``RecordingStream`` (new recording id) writing to every target of ``targets``.

    The file is a temporary file next to ``targets.rrd``, renamed into place when the block ends
    without an exception; on an exception the streams are closed, the temporary file removed and
    the exception re-raised (``targets.rrd`` untouched). Rerun usage errors raise inside the block
    (strict mode). A viewer that does not take the data raises :class:`OutputError` at the end.
    """
    import rerun as rr
    from rerun.error_utils import catch_and_log_exceptions

    tmp = None
    rec = None
    done = False
    try:
        rrd = targets.rrd
        if rrd is not None:
            with signals_deferred():  # the file is known to the cleanup below as soon as it exists
                tmp = _temporary_file(Path(rrd))
        rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4(), default_enabled=True)
        if not rec.is_enabled():  # type: ignore[misc]  # rerun's stub: a module function set as a method
            raise OutputError("cannot record: Rerun logging is disabled (unset RERUN=off)")
        sinks = ([rr.FileSink(str(tmp))] if tmp else []) + [rr.GrpcSink(u) for u in targets.urls()]
        rec.set_sinks(*sinks)
        rec.send_recording_name(name)
        with catch_and_log_exceptions(context="hierbal recording", strict=True):
            yield rec
        _finish(rec, targets, tmp)
        if tmp is not None and rrd is not None:
            _rename(tmp, Path(rrd))
        done = True
    finally:
        if not done:
            if rec is not None:
                with contextlib.suppress(RuntimeError):
                    rec.disconnect()
            if tmp is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)


def _temporary_file(path: Path) -> str:
    check_writable(path)
    try:
        return str(staged_file(path))
    except OSError as exc:
        raise OutputError(
            f"cannot write {path}: {exc.strerror} (choose a writable folder)"
        ) from None


def _file_failure(tmp: str | None) -> str:
    """Why the SDK's file writer stopped (it only says that it did): the file size limit reached,
    or a full file system; else that it stopped."""
    if tmp is not None:
        with contextlib.suppress(OSError):
            limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
            if limit != resource.RLIM_INFINITY and os.path.getsize(tmp) >= limit:
                return f"{os.strerror(errno.EFBIG)} (the file size limit, ulimit -f)"
        with contextlib.suppress(OSError):
            st = os.statvfs(os.path.dirname(tmp) or ".")
            if st.f_bavail * st.f_frsize < 1 << 20:  # less than 1 MB left
                return os.strerror(errno.ENOSPC)
    return "the Rerun SDK stopped writing it"


def _finish(rec, targets: RerunTargets, tmp: str | None = None) -> None:
    """Wait for every sink to take the data, then close them (the file gets its footer). A viewer
    that is gone is an error (the SDK would only log that it dropped the data), and so is a file
    the SDK could not write (a full disk, ``ulimit -f``): each named, the file's by its path."""
    urls = targets.urls()
    try:
        for url in urls:
            try:
                check_url(url, timeout=1.0)
            except OutputError:
                raise OutputError(
                    f"the recording did not reach the viewer (nothing answers at {url} any more): "
                    f"check that it still runs at {', '.join(urls)}"
                ) from None
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as exc:
            # The SDK's file writer stops at the first failed write and says so ("File-writer
            # thread shut down prematurely"); without a viewer only the file can have failed.
            if targets.rrd is not None and (not urls or "file" in str(exc).lower()):
                raise OutputError(
                    f"cannot write {target_of(targets.rrd)}: {_file_failure(tmp)} ({exc}): no "
                    "output was written (free space on its file system, raise the file size "
                    "limit or choose another folder)"
                ) from None
            raise OutputError(
                f"the recording did not reach the viewer ({exc}): check that it still runs at "
                f"{', '.join(urls)}"
            ) from None
    finally:
        rec.disconnect()


def _rename(tmp: str, path: Path) -> None:
    if os.path.getsize(tmp) == 0:
        raise OutputError(f"cannot write {path}: the recording came out empty")
    try:
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror}") from None
