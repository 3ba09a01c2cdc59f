"""The CMake build under faults: a failed configure or compile is one ``BuildError`` line quoting
the first error, with the whole output in ``<build>/hierbal_build.log``; the previous stamp is
kept through a failed or interrupted build (the library is then stale, not unknown); a corrupt or
foreign ``CMakeCache.txt`` is removed and the configure retried; two codegens at once serialize.

Most tests build a one-file stand-in project (a ``CMakeLists.txt`` making
``libhierbal_<model>.so`` from one C file, a second or two) through :func:`hierbal_codegen.build.build`;
the concurrency test runs two real ``hierbal codegen`` into a temporary workspace.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.files import locked_folders, write_atomic, write_if_changed
from hierbal_cli.base.paths import project_root
from hierbal_cli.base.stamp import STAMP, read_stamp
from hierbal_codegen import build as cg_build

MODEL = "fake"
HASH, NEW_HASH = "a" * 64, "b" * 64

CMAKELISTS = """cmake_minimum_required(VERSION 3.16)
project(fake C)
set(HB_MODEL "fake" CACHE STRING "model")
if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/fail_configure")
  message(FATAL_ERROR "fail_configure is present: remove it")
endif()
add_library(hierbal_${HB_MODEL} SHARED lib.c)
set_target_properties(hierbal_${HB_MODEL} PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
"""
GOOD_C = "int hb_fake(void) { return 1; }\n"
BAD_C = "int hb_fake(void) { return 1 }\n"


@pytest.fixture
def project(tmp_path):
    """(source root, generated folder, build folder) of the stand-in project."""
    root = tmp_path / "root"
    root.mkdir()
    (root / "CMakeLists.txt").write_text(CMAKELISTS)
    (root / "lib.c").write_text(GOOD_C)
    gen = tmp_path / "gen"
    gen.mkdir()
    return root, gen, tmp_path / "build"


def build(project, h=HASH):
    root, gen, bdir = project
    return cg_build.build(MODEL, h, root, gen, bdir, jobs=1)


def one_line(exc: BuildError) -> str:
    msg = str(exc)
    assert "\n" not in msg and "\r" not in msg, msg
    return msg


# --------------------------------------------------------------------------- failures


def test_failed_compile_is_one_line_with_the_log_and_keeps_the_stamp(project):
    root, _, bdir = project
    build(project)
    stamp = (bdir / STAMP).read_bytes()
    lib = cg_build.library_path(MODEL, bdir)
    assert cg_build.is_up_to_date(MODEL, HASH, bdir)
    (root / "lib.c").write_text(BAD_C)
    with pytest.raises(BuildError) as info:
        build(project, NEW_HASH)
    msg = one_line(info.value)
    log = bdir / cg_build.BUILD_LOG
    assert msg.startswith("CMake build failed for model 'fake': lib.c:1:"), msg
    assert "error:" in msg and msg.endswith(f": full log in {log}"), msg
    assert "lib.c" in log.read_text() and "exit code" in log.read_text()
    # the previous stamp is kept: it still describes the untouched library, which is stale for the new hash
    assert (bdir / STAMP).read_bytes() == stamp and read_stamp(bdir) is not None
    assert cg_build.is_up_to_date(MODEL, HASH, bdir) and not cg_build.is_up_to_date(
        MODEL, NEW_HASH, bdir
    )
    # a library the build left truncated is stale even for the old hash, and rebuilt without --force
    lib.write_bytes(b"")
    assert not cg_build.is_up_to_date(MODEL, HASH, bdir)
    (root / "lib.c").write_text(GOOD_C)
    build(project, NEW_HASH)
    assert cg_build.is_up_to_date(MODEL, NEW_HASH, bdir) and lib.stat().st_size > 0


def test_failed_configure_is_one_line_with_cmakes_message(project):
    root, _, bdir = project
    build(project)  # a cache exists: the configure is tried twice, the second time afresh
    (root / "fail_configure").write_text("")
    with pytest.raises(BuildError) as info:
        build(project, NEW_HASH)
    msg = one_line(info.value)
    assert msg.startswith(
        "CMake configure failed for model 'fake': CMake Error at CMakeLists.txt:5: "
        "fail_configure is present: remove it: full log in "
    ), msg
    text = (bdir / cg_build.BUILD_LOG).read_text()
    assert text.count("-S") == 2 and "once more" in text
    assert read_stamp(bdir)["hash"] == HASH


def test_interrupted_build_keeps_the_previous_stamp(project, monkeypatch):
    _, _, bdir = project
    build(project)
    before = (bdir / STAMP).read_bytes()
    run = cg_build._run

    def interrupted(label, *args):
        if label == "build":
            raise KeyboardInterrupt
        return run(label, *args)

    monkeypatch.setattr(cg_build, "_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build(project, NEW_HASH)
    assert (bdir / STAMP).read_bytes() == before
    assert not cg_build.is_up_to_date(MODEL, NEW_HASH, bdir)
    assert (bdir / cg_build.BUILD_LOG).is_file()  # what ran before the interruption
    assert not [p for p in os.listdir(bdir) if p.endswith(".tmp")]


SLOW_STEP = """add_custom_target(slow ALL COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/slow.sh
  ${CMAKE_BINARY_DIR}/sleeper.pid)
"""


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, ended but not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").is_file(), reason="needs /proc (Linux)")
def test_sigterm_during_the_build_ends_its_process_group(project):
    """SIGTERM to a process building (the ``hierbal`` command's handlers installed) ends the
    build's children too: here a build step that would sleep 300 s, started by make under CMake."""
    root, gen, bdir = project
    (root / "CMakeLists.txt").write_text(CMAKELISTS + SLOW_STEP)
    (root / "slow.sh").write_text('echo $$ > "$1.tmp" && mv "$1.tmp" "$1"\nexec sleep 300\n')
    code = (
        "from hierbal_cli.cli.signals import install_handlers\n"
        "install_handlers()\n"
        "from hierbal_codegen import build as B\n"
        "try:\n"
        f"    B.build({MODEL!r}, {HASH!r}, {str(root)!r}, {str(gen)!r}, {str(bdir)!r}, jobs=1)\n"
        "except BaseException as exc:\n"
        "    print(type(exc).__name__, flush=True)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    pid_file = bdir / "sleeper.pid"
    t0 = time.monotonic()
    while not pid_file.is_file() and proc.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    assert pid_file.is_file(), proc.communicate(timeout=60)
    sleeper = int(pid_file.read_text())
    assert _alive(sleeper)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert out.strip() == "Interrupted", err
    t0 = time.monotonic()
    while _alive(sleeper) and time.monotonic() - t0 < 20:
        time.sleep(0.05)
    alive = _alive(sleeper)
    if alive:  # clean up before failing: the sleeper is this test's own
        os.kill(sleeper, signal.SIGKILL)
    assert not alive, "the build step outlived the interrupted build"


# --------------------------------------------------------------------------- CMakeCache.txt


def _corrupt(cache: Path, how: str, tmp: Path) -> None:
    text = cache.read_text()
    if how == "truncated":
        cache.write_text(text[: len(text) // 3])
    elif how == "binary":
        cache.write_bytes(b"\xff\xfe\x00" * 100)
    elif how == "other-source":  # copied from another checkout
        other = tmp / "other"
        other.mkdir()
        (other / "CMakeLists.txt").write_text(CMAKELISTS)
        lines = [
            f"CMAKE_HOME_DIRECTORY:INTERNAL={other}"
            if ln.startswith("CMAKE_HOME_DIRECTORY:")
            else ln
            for ln in text.splitlines()
        ]
        cache.write_text("\n".join(lines) + "\n")
    elif how == "other-generator":  # passes the source check, refused by CMake itself
        lines = [
            "CMAKE_GENERATOR:INTERNAL=Ninja Multi-Config"
            if ln.startswith("CMAKE_GENERATOR:")
            else ln
            for ln in text.splitlines()
        ]
        cache.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("how", ["truncated", "binary", "other-source", "other-generator"])
def test_corrupt_cmake_cache_is_repaired(project, tmp_path, how):
    root, _, bdir = project
    build(project)
    cache = bdir / cg_build.CACHE
    _corrupt(cache, how, tmp_path)
    cg_build.build(MODEL, NEW_HASH, root, project[1], bdir, jobs=1)
    assert cg_build.is_up_to_date(MODEL, NEW_HASH, bdir)
    home = [ln for ln in cache.read_text().splitlines() if ln.startswith("CMAKE_HOME_DIRECTORY:")]
    assert home == [f"CMAKE_HOME_DIRECTORY:INTERNAL={root}"]
    if how == "other-generator":
        assert "once more" in (bdir / cg_build.BUILD_LOG).read_text()


# --------------------------------------------------------------------------- files and locks


def test_atomic_writes_never_collide(tmp_path):
    """Four threads write one file 50 times each: every write lands whole, no temporary file stays."""
    target = tmp_path / "manifest.json"
    texts = [f'{{"writer": {i}, "pad": "{"x" * 10000}"}}\n' for i in range(4)]
    errors: list[BaseException] = []

    def writer(i):
        try:
            for _ in range(50):
                write_atomic(target, texts[i].encode())
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and target.read_text() in texts
    assert sorted(os.listdir(tmp_path)) == ["manifest.json"]
    assert not write_if_changed(target, target.read_text()) and write_if_changed(target, "{}\n")


def test_folder_locks_serialize_and_a_folder_twice_is_locked_once(tmp_path):
    a = tmp_path / "a"
    a.mkdir()
    order: list[str] = []

    def second():
        with locked_folders((a, "build")):
            order.append("second")

    with locked_folders((a, "build"), (a, "build")):  # would wait on itself forever if locked twice
        t = threading.Thread(target=second)
        t.start()
        t.join(0.5)
        order.append("first")
        assert t.is_alive()  # waits for the lock
    t.join(5)
    assert order == ["first", "second"]


def test_two_codegens_at_once_serialize(tmp_path):
    """Two ``hierbal codegen`` of one user TOML into one temporary workspace, started together:
    both succeed, one generates and builds, the other waits and finds both up to date; the
    library loads."""
    toml = tmp_path / "mine.toml"
    toml.write_text((project_root() / "models" / "talos.toml").read_text())
    env = {
        **os.environ,
        "HIERBAL_CACHE": str(tmp_path / "cache"),
        "HIERBAL_BUILD_DIR": str(tmp_path / "ws"),
        "PYTHONPATH": str(project_root()),
    }
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hierbal_cli.cli.entry",
                "codegen",
                "-m",
                str(toml),
                "-j",
                "2",
                "--json",
                str(tmp_path / f"r{i}.json"),
            ],
            env=env,
            cwd=str(tmp_path),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (_out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "Traceback" not in err
    reports = [json.loads((tmp_path / f"r{i}.json").read_text()) for i in range(2)]
    assert sorted(r["built"] for r in reports) == [False, True], reports
    assert sorted(r["generated"] for r in reports) == [False, True], reports
    assert reports[0]["library"] == reports[1]["library"]

    from hierbal_cli.model import load_model, workspace
    from hierbal_cli.runtime import GeneratedLibrary

    robot = load_model(toml)
    ws = workspace(robot, tmp_path / "ws")
    assert Path(reports[0]["library"]) == ws.library
    assert not [p for d in (ws.generated, ws.build) for p in os.listdir(d) if p.endswith(".tmp")]
    GeneratedLibrary(robot, ws=ws)  # checks the manifest, the stamp and the file, then loads it
