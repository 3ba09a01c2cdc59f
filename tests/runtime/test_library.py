"""Loading the generated library: stale, corrupt or foreign libraries and manifests are refused
before any call, with the command that rebuilds them; loading needs neither CasADi nor the sources."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hierbal_cli.base.files import locked_folders
from hierbal_cli.base.paths import project_root
from hierbal_cli.errors import LibraryError
from hierbal_cli.model import workspace
from hierbal_cli.runtime import STAMP, GeneratedLibrary, file_sha256

# ----------------------------------------------------------------------------- refusals


def _copy_gen(robot, tmp_path, edit=None, raw: bytes | None = None) -> Path:
    gen = tmp_path / "gen"
    shutil.copytree(project_root() / "generated" / robot.name, gen)
    if raw is not None:
        (gen / "manifest.json").write_bytes(raw)
    elif edit is not None:
        man = json.loads((gen / "manifest.json").read_text())
        edit(man)
        (gen / "manifest.json").write_text(json.dumps(man))
    return gen


def test_stale_model_refused(robot, lib, tmp_path):
    gen = _copy_gen(robot, tmp_path, lambda m: m.update(model_hash="0" * 64))
    with pytest.raises(LibraryError, match=r"stale.*hierbal codegen --model talos"):
        GeneratedLibrary(robot, gen_dir=gen, lib_path=lib.lib_path)


def test_manifest_of_other_sources_refused(robot, lib, tmp_path):
    gen = _copy_gen(robot, tmp_path, lambda m: m.update(hash="0" * 64))
    with pytest.raises(
        LibraryError, match=r"built from other sources.*hierbal codegen --model talos"
    ):
        GeneratedLibrary(robot, gen_dir=gen, lib_path=lib.lib_path)


def test_other_dimensions_refused(robot, lib, tmp_path):
    gen = _copy_gen(robot, tmp_path, lambda m: m.update(nv=33))
    with pytest.raises(LibraryError, match="nv=33"):
        GeneratedLibrary(robot, gen_dir=gen, lib_path=lib.lib_path)


@pytest.mark.parametrize(
    "raw",
    [b"\xff\xfe not utf-8", b"[]", b"null", b"{}", b'{"model": "talos"}', b"{trunc"],
    ids=["not-utf8", "list", "null", "empty", "incomplete", "truncated"],
)
def test_corrupt_manifest_refused(robot, lib, tmp_path, raw):
    gen = _copy_gen(robot, tmp_path, raw=raw)
    with pytest.raises(
        LibraryError, match=r"(corrupt|another hierbal).*hierbal codegen --model talos"
    ):
        GeneratedLibrary(robot, gen_dir=gen, lib_path=lib.lib_path)


def test_manifest_with_wrong_buffer_size_refused(robot, lib, tmp_path):
    """A manifest whose layouts disagree with the library is refused before any buffer is used
    (it used to give a double free)."""

    def edit(m):
        m["layouts"]["step"]["size"] -= 10

    gen = _copy_gen(robot, tmp_path, edit)
    stamp = json.loads((lib.lib_path.parent / STAMP).read_text())
    stamp["manifest_sha256"] = file_sha256(
        gen / "manifest.json"
    )  # as if built from the edited manifest
    bdir = tmp_path / "build"
    bdir.mkdir()
    shutil.copy2(lib.lib_path, bdir / lib.lib_path.name)
    (bdir / STAMP).write_text(json.dumps(stamp))
    with pytest.raises(LibraryError, match="layouts differ from this hierbal.s contract"):
        GeneratedLibrary(robot, gen_dir=gen, lib_path=bdir / lib.lib_path.name)


def _broken_library(lib, tmp_path, how: str) -> Path:
    bdir = tmp_path / "build"
    bdir.mkdir()
    target = bdir / lib.lib_path.name
    data = lib.lib_path.read_bytes()
    if how == "truncated":
        target.write_bytes(data[: len(data) // 3])
    elif how == "zeroed":
        target.write_bytes(data[:4096] + bytes(len(data) - 8192) + data[-4096:])
    elif how == "empty":
        target.write_bytes(b"")
    elif how == "foreign":
        shutil.copy2(
            next(
                p
                for p in (Path("/lib/x86_64-linux-gnu/libm.so.6"), Path("/usr/lib/libm.so.6"))
                if p.exists()
            ),
            target,
        )
    shutil.copy2(lib.lib_path.parent / STAMP, bdir / STAMP)
    return target


@pytest.mark.parametrize("how", ["truncated", "zeroed", "empty", "foreign"])
def test_corrupt_library_refused_before_loading(robot, lib, tmp_path, how):
    """Refused by its SHA-256 against the build stamp, before dlopen (a truncated .so used to
    give a bus error)."""
    target = _broken_library(lib, tmp_path, how)
    with pytest.raises(
        LibraryError, match="corrupt or was replaced.*hierbal codegen --model talos"
    ):
        GeneratedLibrary(robot, lib_path=target)


def test_foreign_library_with_forged_stamp_refused(robot, lib, tmp_path):
    """A loadable library that is not hierbal's is refused by its missing symbols, not a crash."""
    target = _broken_library(lib, tmp_path, "foreign")
    stamp = json.loads((target.parent / STAMP).read_text())
    stamp["sha256"] = file_sha256(target)
    (target.parent / STAMP).write_text(json.dumps(stamp))
    with pytest.raises(LibraryError, match="lacks talos_hb_casadi_int_size"):
        GeneratedLibrary(robot, lib_path=target)


def test_missing_library_refused(robot, tmp_path):
    with pytest.raises(LibraryError, match="not built"):
        GeneratedLibrary(robot, lib_path=tmp_path / "libhierbal_talos.so")
    with pytest.raises(LibraryError, match="no generated code"):
        GeneratedLibrary(robot, gen_dir=tmp_path)


def test_loading_needs_no_casadi_and_hashes_no_sources(robot, lib, tmp_path):
    """A library plus its manifest load and step with CasADi unavailable and hierbal's codegen
    modules (the sources that are hashed) never imported."""
    code = f"""
import sys
sys.modules['casadi'] = None  # any import of CasADi fails
import numpy as np
from hierbal_cli.model import load_model
from hierbal_cli.runtime import GeneratedLibrary
from hierbal_cli.control import Controller
robot = load_model('talos')
lib = GeneratedLibrary(robot, gen_dir={str(lib.gen_dir)!r}, lib_path={str(lib.lib_path)!r})
c = Controller(robot, 'int-over-com', lib=lib)
r = c.step(robot.q0, np.zeros(robot.nv), c.references_at(robot.q0))
assert r.status == 'ok', r.message
bad = [m for m in ('hierbal_codegen.generate', 'hierbal_codegen.symbolic', 'hierbal_codegen.build') if m in sys.modules]
assert not bad, bad
print('ok')
"""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, cwd=str(tmp_path)
    )
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]
    assert np.isfinite(1.0)


def test_loading_waits_for_a_codegen_in_progress(robot, lib):
    """A codegen holds exclusive locks on the generated and build folders; a library loaded
    meanwhile waits for them (and never reads half a build)."""
    ws = workspace(robot)
    loaded = threading.Event()
    with locked_folders((ws.generated, "generated-sources"), (ws.build, "build")):
        t = threading.Thread(
            target=lambda: (GeneratedLibrary(robot, ws=ws), loaded.set()), daemon=True
        )
        t.start()
        time.sleep(0.5)
        assert not loaded.is_set()
    t.join(30)
    assert loaded.is_set()
