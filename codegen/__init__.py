"""Symbolic model (CasADi), C code generation and the CMake build of hierbal's embedded library.

Three steps that each run alone (acados style): :func:`hierbal_codegen.generate.generate` writes the
sources, :func:`hierbal_codegen.build.build` compiles them, :class:`hierbal_cli.runtime.GeneratedLibrary`
loads the library. :func:`run_codegen` runs the first two when needed. The package depends on
nothing of :mod:`hierbal_cli`: the robot is passed in, and so are the folders.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.files import locked_folders
from hierbal_cli.base.paths import project_root

log = logging.getLogger(__name__)


def run_codegen(
    robot,
    gen_dir: Path,
    build_dir: Path,
    source_root: Path | None = None,
    force: bool = False,
    jobs: int | None = None,
    native: bool = False,
) -> dict:
    """Generate (if needed) the sources of ``robot`` into ``gen_dir`` and build (if needed) its
    library into ``build_dir`` from hierbal's sources in ``source_root``.

    The sources are trusted as they are only if the manifest has today's formulation hash, every
    generated file still has the digest the manifest recorded, and the manifest is the one the
    library was built with; anything else (a corrupt or edited file, no build yet) regenerates
    them, which rewrites only the files whose bytes differ. The library is rebuilt unless its
    stamp records today's hash, this manifest and the file's own digest. Returns a report with
    the library path, the function names and the time of each step.

    Both folders are locked (exclusive ``flock``) for the whole run: a second codegen of the same
    folders waits for the first, then finds the sources and the library up to date, instead of
    writing files between the other's.
    """
    from . import build as _build

    gen_dir, build_dir = Path(gen_dir), Path(build_dir)
    folders = ((gen_dir, "generated sources"), (build_dir, "build"))
    for folder, what in folders:  # both checked before either is made
        if not folder.is_dir():
            _build.check_writable_folder(folder, what)
    for folder, what in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BuildError(
                f"cannot make the {what} folder {folder} ({exc.strerror}): choose another "
                f"--build-dir"
            ) from None
    with locked_folders(*folders):
        return _run_codegen(robot, gen_dir, build_dir, source_root, force, jobs, native)


def _run_codegen(
    robot,
    gen_dir: Path,
    build_dir: Path,
    source_root: Path | None,
    force: bool,
    jobs: int | None,
    native: bool,
) -> dict:
    """:func:`run_codegen` once both folders exist and are locked: whether the sources and the
    library are up to date is decided here, under the locks, so that a run that waited for
    another sees what that one left."""
    from . import build as _build
    from .generate import MANIFEST, formulation_hash, generate, read_manifest, sources_intact

    root = Path(source_root) if source_root else project_root()
    t0 = time.perf_counter()
    h = formulation_hash(robot, root)
    report = {
        "model": robot.name,
        "generated_dir": str(gen_dir),
        "build_dir": str(build_dir),
        "hash": h,
    }
    manifest = read_manifest(gen_dir)
    stamp = _build.read_stamp(build_dir)
    mpath = gen_dir / MANIFEST
    fresh = (
        not force
        and manifest is not None
        and manifest.get("hash") == h
        and stamp is not None
        and sources_intact(gen_dir, manifest)
        and stamp.get("manifest_sha256") == _build.file_sha256(mpath)
    )
    if not fresh:  # both folders are checked before anything is written to either
        _build.check_writable_folder(gen_dir, "generated sources")
    if (
        not fresh
        or force
        or not _build.is_up_to_date(robot.name, h, build_dir, _build.file_sha256(mpath), native)
    ):
        _build.check_writable_folder(build_dir, "build")
    if fresh:
        log.info("sources of %s in %s are up to date (hash %s)", robot.name, gen_dir, h[:12])
        report["codegen_s"] = 0.0
        report["generated"] = False
    else:
        why = (
            "--force"
            if force
            else "no manifest"
            if manifest is None
            else "formulation hash changed"
            if manifest.get("hash") != h
            else "not built yet"
            if stamp is None
            else "generated files differ from their manifest"
        )
        log.info("generating the sources of %s into %s (%s)", robot.name, gen_dir, why)
        t = time.perf_counter()
        before = (
            {p.name: p.read_bytes() for p in gen_dir.glob("*") if p.is_file()}
            if gen_dir.is_dir()
            else {}
        )
        manifest = generate(robot, gen_dir, root)
        after = {p.name: p.read_bytes() for p in gen_dir.glob("*") if p.is_file()}
        report["codegen_s"] = time.perf_counter() - t
        report["generated"] = before != after
        log.info(
            "%d files rewritten in %.2f s",
            sum(before.get(k) != v for k, v in after.items()),
            report["codegen_s"],
        )
    m_sha = _build.file_sha256(mpath)
    if force or not _build.is_up_to_date(robot.name, h, build_dir, m_sha, native):
        log.info("building %s into %s", robot.name, build_dir)
        report["build"] = _build.build(
            robot.name, h, root, gen_dir, build_dir, jobs=jobs, native=native, manifest_sha256=m_sha
        )
        report["built"] = True
    else:
        log.info("library %s is up to date", _build.library_path(robot.name, build_dir))
        report["build"] = {"total_s": 0.0}
        report["built"] = False
    report["library"] = str(_build.library_path(robot.name, build_dir))
    if manifest is None:  # fresh sources have one, and generate() returns it
        raise BuildError(
            f"no manifest in {gen_dir}: run `hierbal codegen --model {robot.name} --force`"
        )
    report["functions"] = [f["name"] for f in manifest["functions"]]
    report["total_s"] = time.perf_counter() - t0
    return report
