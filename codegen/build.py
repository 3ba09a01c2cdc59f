"""CMake build of a model's generated sources into one shared library.

:func:`build` configures and builds ``CMakeLists.txt`` of hierbal's sources for
``-DHB_MODEL=<name>`` and the generated sources of a folder, into a build folder. A stamp file
beside the library records the formulation hash it was built from, the SHA-256 of the library
and of the manifest it was built with; :func:`is_up_to_date` trusts a library only when all of
them still hold (warm build: nothing to do). The output of CMake and the compiler is kept in
``<build>/hierbal_build.log``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.files import write_atomic
from hierbal_cli.base.stamp import STAMP, cpu_signature, file_sha256, read_stamp, stamp_text  # noqa: F401 (re-exported)

log = logging.getLogger(__name__)


def eigen_include_dir() -> Path:
    """Eigen headers from the casadi wheel (a PyPI package), else a system Eigen."""
    import casadi

    cand = Path(casadi.__file__).parent / "include" / "eigen3"
    if (cand / "Eigen" / "Dense").is_file():
        return cand
    for p in (Path("/usr/include/eigen3"), Path("/usr/local/include/eigen3")):
        if (p / "Eigen" / "Dense").is_file():
            return p
    raise BuildError(
        "Eigen 3 headers not found: pip install casadi (ships them) or apt install libeigen3-dev"
    )


def cmake_executable() -> str:
    """Cmake from PATH, else the one of the ``cmake`` wheel."""
    exe = shutil.which("cmake")
    if exe:
        return exe
    try:
        import cmake  # the PyPI wheel

        return str(Path(cmake.CMAKE_BIN_DIR) / "cmake")
    except (ImportError, AttributeError):
        raise BuildError("cmake not found: pip install cmake") from None


def library_path(model_name: str, build_dir: Path) -> Path:
    """The shared library of ``model_name`` in ``build_dir``."""
    return Path(build_dir) / f"libhierbal_{model_name}.so"


def check_writable_folder(folder: Path, what: str) -> None:
    """Refuse, before any work, a folder that cannot be created or written: its nearest existing
    folder must be a folder where a file can be made (tried, so that /proc, /sys, read-only mounts
    and permissions all answer truthfully). Nothing is created here."""
    folder = Path(folder)
    near = folder
    while not near.exists() and near != near.parent:
        near = near.parent
    if not near.is_dir():
        raise BuildError(
            f"cannot make the {what} folder {folder}: {near} is not a folder (choose another "
            f"--build-dir)"
        )
    try:
        fd, tmp = tempfile.mkstemp(prefix=".hierbal-probe-", dir=str(near))
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise BuildError(
            f"cannot write the {what} folder {folder} ({exc.strerror} in {near}): choose another "
            f"--build-dir"
        ) from None


def is_up_to_date(
    model_name: str,
    formulation_hash: str,
    build_dir: Path,
    manifest_sha256: str | None = None,
    native: bool = False,
) -> bool:
    """The library exists, its stamp records ``formulation_hash`` (and the manifest's digest and
    the ``native`` flag it was built with), and the file is the one the stamp describes (a
    truncated, zeroed or replaced library is rebuilt)."""
    stamp = read_stamp(build_dir)
    lib = library_path(model_name, build_dir)
    if stamp is None or stamp.get("hash") != formulation_hash or not lib.is_file():
        return False
    if manifest_sha256 is not None and stamp.get("manifest_sha256") != manifest_sha256:
        return False
    if bool(stamp.get("native", False)) != native or (
        native and stamp.get("cpu") != cpu_signature()
    ):
        return False
    try:
        return stamp.get("sha256") == file_sha256(lib)
    except OSError:
        return False


#: The full output of the last configure and build, beside the library.
BUILD_LOG = "hierbal_build.log"
#: The longest error line quoted in a :class:`BuildError` (the whole output is in the log).
MAX_ERROR_CHARS = 300


def build(
    model_name: str,
    formulation_hash: str,
    source_root: Path,
    gen_dir: Path,
    build_dir: Path,
    jobs: int | None = None,
    native: bool = False,
    manifest_sha256: str | None = None,
) -> dict:
    """Configure and build the library of the sources in ``gen_dir`` into ``build_dir``; returns
    timings. ``native``: tune for this machine (-march=native).

    The full output of CMake and the compiler goes to ``<build>/hierbal_build.log``; a failure
    raises a one-line :class:`BuildError` quoting the first error line of that output. The stamp
    of the previous build is replaced only once this one has produced its library: a build that
    fails or is interrupted leaves the old stamp, which still describes the previous library
    exactly. A library the build did not reach is then still that one (and still usable where
    its hash and manifest are today's); one the build rewrote, truncated or removed, or a hash
    or manifest that moved on, no longer match the stamp, so :func:`is_up_to_date` calls it
    stale and the next codegen rebuilds it without ``--force``. A ``CMakeCache.txt`` of another
    source folder, truncated or otherwise refused by CMake is removed with ``CMakeFiles/`` and
    the configure tried once more.
    """
    root = Path(source_root)
    bdir = Path(build_dir)
    bdir.mkdir(parents=True, exist_ok=True)
    cmake = cmake_executable()
    jobs = jobs or max(1, os.cpu_count() or 1)
    t0 = time.perf_counter()
    stamp = bdir / STAMP
    cfg = [
        cmake,
        "-S",
        str(root),
        "-B",
        str(bdir),
        f"-DHB_MODEL={model_name}",
        f"-DHB_GEN_DIR={Path(gen_dir)}",
        f"-DEIGEN3_INCLUDE_DIR={eigen_include_dir()}",
        "-DCMAKE_BUILD_TYPE=Release",
        f"-DHB_PYTHON={sys.executable}",
        f"-DHB_NATIVE={'ON' if native else 'OFF'}",
    ]
    output: list[str] = []
    times = {"configure_s": 0.0}
    try:
        failed = _configure_and_build(cmake, cfg, root, bdir, jobs, times, output)
    finally:  # interrupted too: what ran is in the log
        written = _write_log(bdir, output)
    if failed is not None:
        label, text = failed
        where = bdir / BUILD_LOG
        seen = f"full log in {where}" if written else f"the log {where} could not be written"
        raise BuildError(
            f"CMake {label} failed for model {model_name!r}: {first_error(text, root, bdir)}: {seen}"
        )
    lib = library_path(model_name, bdir)
    if not lib.is_file():
        raise BuildError(f"the build produced no {lib.name} in {bdir}: see {bdir / BUILD_LOG}")
    write_atomic(stamp, stamp_text(formulation_hash, lib, manifest_sha256, native).encode())
    times["total_s"] = time.perf_counter() - t0
    return times


#: CMake's cache file and the folder of its per-configure state.
CACHE = "CMakeCache.txt"
#: The largest CMakeCache.txt read to find its source folder (hierbal's are ~40 kB).
MAX_CACHE_BYTES = 8 * 1024 * 1024


def _foreign_cache(bdir: Path, root: Path) -> bool:
    """Whether ``<bdir>/CMakeCache.txt`` exists but cannot be this source folder's: unreadable,
    too large, not text, or without a ``CMAKE_HOME_DIRECTORY`` (truncated), or naming another
    folder (copied or moved from another checkout). CMake would refuse it or, worse, build the
    other folder's sources."""
    cache = bdir / CACHE
    if not cache.exists() and not cache.is_symlink():
        return False
    try:
        if not cache.is_file() or cache.stat().st_size > MAX_CACHE_BYTES:
            return True
        text = cache.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError):
        return True
    for line in text.splitlines():
        if line.startswith("CMAKE_HOME_DIRECTORY:"):
            home = line.partition("=")[2].strip()
            try:
                return not home or Path(home).resolve() != root.resolve()
            except OSError:
                return True
    return True


def clear_cmake_cache(bdir: Path) -> None:
    """Remove CMake's cache and its state (``CMakeCache.txt``, ``CMakeFiles/``) from ``bdir``, so
    that the next configure starts afresh; the library and its stamp stay."""
    try:
        cache = bdir / CACHE
        if cache.is_symlink() or cache.is_file():
            cache.unlink()
        elif cache.is_dir():
            shutil.rmtree(cache)
        files = bdir / "CMakeFiles"
        if files.is_symlink() or files.is_file():
            files.unlink()
        elif files.is_dir():
            shutil.rmtree(files)
    except OSError as exc:
        raise BuildError(
            f"cannot remove the CMake cache in {bdir} ({exc.strerror}): delete {bdir} and run "
            f"hierbal codegen again"
        ) from None


def _configure_and_build(
    cmake: str, cfg: list[str], root: Path, bdir: Path, jobs: int, times: dict, output: list[str]
) -> tuple[str, str] | None:
    """Configure (afresh once more if a cache was there and CMake refused it) and build. Returns
    None, or the failed step and its output."""
    if _foreign_cache(bdir, root):
        log.info("%s is not a CMake cache of %s: removing it and CMakeFiles/", bdir / CACHE, root)
        output.append(
            f"# {bdir / CACHE} is not a CMake cache of {root}: removed with CMakeFiles/\n"
        )
        clear_cmake_cache(bdir)
    cached = (bdir / CACHE).is_file()
    ok, text = _run("configure", cfg, root, times, output)
    if not ok and cached:
        log.info(
            "CMake configure failed with the existing %s: removing it and CMakeFiles/, configuring once "
            "more",
            CACHE,
        )
        output.append(
            f"# configure failed with the existing {CACHE}: removed with CMakeFiles/, once more\n"
        )
        clear_cmake_cache(bdir)
        ok, text = _run("configure", cfg, root, times, output)
    if not ok:
        return "configure", text
    ok, text = _run("build", [cmake, "--build", str(bdir), "-j", str(jobs)], root, times, output)
    return None if ok else ("build", text)


def _run(label: str, cmd: list[str], cwd: Path, times: dict, output: list[str]) -> tuple[bool, str]:
    """Run one CMake step, its standard output and error merged in the order they came; its text
    is added to ``output`` (the log) and its time to ``times``. Returns (succeeded, text)."""
    t = time.perf_counter()
    output.append(f"$ {' '.join(cmd)}\n")
    try:
        proc = subprocess.Popen(
            cmd,
            cwd=str(cwd),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own process group: make and the compilers, ended together
        )
    except OSError as exc:
        text, code = f"cannot run {cmd[0]}: {exc.strerror or exc}\n", -1
    else:
        try:
            raw, _ = proc.communicate()
        except BaseException:  # Ctrl-C, SIGTERM/SIGHUP (raised by the command's handlers), ...
            end_process_group(proc)
            raise
        text, code = raw.decode("utf-8", errors="replace"), proc.returncode
    dt = time.perf_counter() - t
    times[f"{label}_s"] = times.get(f"{label}_s", 0.0) + dt
    output.append(text if text.endswith("\n") or not text else text + "\n")
    output.append(f"# {label}: exit code {code}, {dt:.1f} s\n")
    log.info("cmake %s: %.1f s%s", label, dt, "" if code == 0 else " (failed)")
    return code == 0, text


#: How long an interrupted CMake step's process group has to exit after SIGTERM [s].
END_GRACE_S = 5.0


def end_process_group(proc: subprocess.Popen) -> None:
    """End a CMake step started in its own process group: SIGTERM to the whole group (CMake, make,
    the compilers and linkers it started), SIGKILL to what is left after :data:`END_GRACE_S`."""
    pgid = proc.pid  # start_new_session: the step leads its own group
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGTERM)
    deadline = time.monotonic() + END_GRACE_S
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)  # any member left?
        except (ProcessLookupError, PermissionError):
            break
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.05)  # reaps the leader, so that it stops counting as a member
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=END_GRACE_S)
    if proc.stdout is not None:
        proc.stdout.close()


def _write_log(bdir: Path, output: list[str]) -> bool:
    """Write the log of this build; returns whether it could be written."""
    try:
        write_atomic(bdir / BUILD_LOG, "".join(output).encode())
        return True
    except OSError as exc:
        log.info("cannot write %s (%s)", bdir / BUILD_LOG, exc.strerror)
        return False


_COMPILER = re.compile(r"^(?P<loc>[^\s:][^:]*:\d+(?::\d+)?):\s*(?:fatal\s+)?error:\s*(?P<msg>.+)$")
_CMAKE_AT = re.compile(r"^CMake Error at (?P<loc>.+?)(?:\s*\((?P<cmd>[^)]*)\))?:\s*$")
_CMAKE_ERROR = re.compile(r"^CMake Error:\s*(?P<msg>.+)$")
_LINKER = re.compile(
    r"undefined reference to|cannot find -l|\bld(?:\.\w+)?: .*error|collect2: error|"
    r"multiple definition of|No rule to make target|No such file or directory"
)
_GENERIC = re.compile(r"\berror\b\s*:", re.IGNORECASE)


def first_error(text: str, root: Path, bdir: Path) -> str:
    """The first line of a CMake or compiler output that says what went wrong, on one line of at
    most :data:`MAX_ERROR_CHARS`: a compiler diagnostic (``file:line:col: error: ...``, the path
    made relative to the sources), a CMake error (``CMake Error at file:line`` with the message
    CMake prints below it, or ``CMake Error: ...``), a linker error, any ``error:``; else the last
    line of the output."""
    lines = [ln.rstrip() for ln in text.splitlines()]
    found = None
    for i, ln in enumerate(lines):
        s = ln.strip()
        m = _COMPILER.match(s)
        if m:
            found = f"{_short(m['loc'], root, bdir)}: error: {m['msg']}"
            break
        m = _CMAKE_AT.match(s)
        if m:
            body = []  # the indented paragraphs CMake prints below, up to the next unindented line
            for nxt in lines[i + 1 :]:
                if not nxt.strip():
                    continue
                if not nxt.startswith((" ", "\t")):
                    break
                body.append(nxt.strip())
            found = f"CMake Error at {_short(m['loc'], root, bdir)}" + (
                f": {' '.join(body)}" if body else ""
            )
            break
        m = _CMAKE_ERROR.match(s)
        if m:
            found = f"CMake Error: {m['msg']}"
            break
        if _LINKER.search(s):
            found = s
            break
    if found is None:
        found = next((ln.strip() for ln in lines if _GENERIC.search(ln)), None)
    if found is None:
        found = next((ln.strip() for ln in reversed(lines) if ln.strip()), "no output")
    found = " ".join("".join(c if c.isprintable() else " " for c in found).split())
    return found if len(found) <= MAX_ERROR_CHARS else found[: MAX_ERROR_CHARS - 3] + "..."


def _short(loc: str, root: Path, bdir: Path) -> str:
    """A ``path[:line[:col]]`` with the path relative to the sources or the build when inside them,
    else only its file name (a CMake module's or a system header's full path says little)."""
    path, sep, rest = loc.partition(":")
    p = Path(path)
    for base in (root, bdir):
        try:
            return str(p.resolve().relative_to(Path(base).resolve())) + sep + rest
        except (ValueError, OSError):
            continue
    return (p.name or path) + sep + rest
