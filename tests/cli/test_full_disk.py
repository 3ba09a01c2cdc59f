"""Outputs that cannot be written because the disk is full or the file size limit is reached: one
``Error:`` line naming the output and why, exit code 2, no file left behind (not even a staged
one); a sweep also says which of its results are kept (its part files, by design). ``ulimit -f``
(RLIMIT_FSIZE, set in the child only, inherited by a sweep's worker processes) runs anywhere on
Linux; the full file system (a tmpfs) needs root and skips without it."""

from __future__ import annotations

import contextlib
import os
import resource
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.usefixtures("lib"),  # the library is built before any process starts
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="RLIMIT_FSIZE/tmpfs: Linux"),
]


def _hierbal(args, cwd: Path, fsize: int | None = None) -> subprocess.CompletedProcess:
    def limit():
        if fsize is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    env = dict(os.environ, MPLCONFIGDIR=str(cwd / ".mpl"))
    env.pop("RUST_LOG", None)  # the user's default: Rerun's own log lines off
    return subprocess.run(
        [sys.executable, "-m", "hierbal_cli.cli.entry", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        preexec_fn=limit,
        timeout=600,
    )


def _left(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if not n.startswith(".mpl"))


def _one_error_line(proc: subprocess.CompletedProcess, *words: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("Error: cannot write "), lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert proc.stdout == ""
    return lines[0]


SIM = ["-q", "simulate", "-e", "com-step", "--duration", "0.2"]


def test_a_recording_over_the_file_size_limit_names_the_file_not_a_viewer(tmp_path):
    proc = _hierbal([*SIM, "--rrd", "run.rrd"], tmp_path, fsize=64 * 1024)
    line = _one_error_line(
        proc, str(tmp_path / "run.rrd"), "File too large", "no output was written"
    )
    assert "viewer" not in line
    assert _left(tmp_path) == []


def test_a_time_series_over_the_file_size_limit_names_its_path(tmp_path):
    """The JSON (a few kB) fits, the CSV (200 rows of ~150 columns) does not: neither is written."""
    proc = _hierbal(
        [*SIM, "--json", "run.json", "--timeseries", "run.csv"], tmp_path, fsize=32 * 1024
    )
    _one_error_line(proc, str(tmp_path / "run.csv"), "File too large", "no output was written")
    assert _left(tmp_path) == []


def test_analyze_over_the_file_size_limit_names_its_path(tmp_path):
    proc = _hierbal(
        ["-q", "analyze", "-H", "int-over-com", "--samples", "1", "--json", "a.json"],
        tmp_path,
        fsize=256,
    )
    _one_error_line(proc, str(tmp_path / "a.json"), "no output was written")
    assert _left(tmp_path) == []


@contextlib.contextmanager
def _tmpfs(tmp_path: Path, size: str):
    """A tmpfs of ``size`` (root only), unmounted afterwards."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    mnt = tmp_path / f"full-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MB tmpfs (root only), unmounted afterwards."""
    with _tmpfs(tmp_path, "1m") as mnt:
        yield mnt


@pytest.fixture
def small_disk(tmp_path):
    """A 64 MB tmpfs (root only), unmounted afterwards."""
    with _tmpfs(tmp_path, "64m") as mnt:
        yield mnt


def _fill(folder: Path, leave: int) -> None:
    """Fill the file system of ``folder`` up to ``leave`` bytes free."""
    st = os.statvfs(folder)
    free = st.f_bavail * st.f_frsize
    with open(folder / "filler", "wb") as fh:
        fh.write(b"\0" * max(0, free - leave))


@pytest.mark.parametrize("output", ["run.rrd", "run.parquet"])
def test_a_full_disk_names_the_output_and_writes_nothing(tmp_path, full_disk, output):
    option = "--rrd" if output.endswith(".rrd") else "--timeseries"
    proc = _hierbal(
        [*SIM, "--duration", "5", "--json", str(full_disk / "run.json"), option, output],
        full_disk,
    )
    _one_error_line(proc, str(full_disk / output), "No space left on device")
    assert _left(full_disk) == []


#: A sweep of 8 short grid runs (one part per task), with a heat map in its report.
SWEEP_STUDY = (
    '[study]\nname = "disk"\nduration = 0.3\n[axes]\nhierarchy = ["int-over-com", "hro"]\n'
    "push.magnitude = [0, 40]\npush.onset = 0.1\nmass_scale = [0.9, 1.1]\n"
    '[report]\nheatmap = ["push.magnitude", "mass_scale"]\n'
)


def _sweep(cwd: Path, out: Path, *extra: str, fsize: int | None = None):
    (cwd / "study.toml").write_text(SWEEP_STUDY)
    return _hierbal(
        ["-q", "sweep", "study.toml", "--out", str(out), "--workers", "1", *extra], cwd, fsize
    )


def _parts(out: Path) -> list[str]:
    return sorted(p.name for p in (out / "results").iterdir())


def test_a_sweep_over_the_file_size_limit_names_the_part_and_stops(tmp_path):
    """The limit lets study.json through (3.5 kB) and no part file (~20 kB): the first task's part
    fails, the sweep stops at once with one line naming it and what is stored, no report."""
    out = tmp_path / "out"
    proc = _sweep(tmp_path, out, fsize=8 * 1024)
    _one_error_line(
        proc, str(out / "results" / "part-"), "File too large", "no run is stored", "--resume"
    )
    assert _parts(out) == []  # nothing half-written
    assert (out / "study.json").is_file() and not (out / "report.md").exists()


def test_a_sweep_report_over_the_file_size_limit_keeps_the_runs_and_the_old_report(tmp_path):
    """Every run stored, the report rewritten by --resume under a limit that its heat map
    exceeds: one line naming the heat map and the runs kept; the report made before is as it
    was, no staging folder is left."""
    out = tmp_path / "out"
    first = _sweep(tmp_path, out)
    assert first.returncode == 0, first.stderr
    before = {n: (out / n).read_bytes() for n in ("report.md", "heatmap.png")}
    parts = _parts(out)
    proc = _sweep(tmp_path, out, "--resume", fsize=8 * 1024)
    _one_error_line(
        proc,
        str(out / "heatmap.png"),
        "File too large",
        "the report is not written",
        f"the 8 runs stored in {out / 'results'} are kept",
        "--resume",
    )
    assert {n: (out / n).read_bytes() for n in before} == before
    assert _parts(out) == parts and not [p for p in os.listdir(out) if p.startswith(".report")]


def test_a_full_disk_stops_the_sweep_at_the_part_it_cannot_write(tmp_path, full_disk):
    """Room for the lock, study.json and study.toml, none for a part: ENOSPC named, exit 2."""
    _fill(full_disk, 16 * 1024)
    out = full_disk / "out"
    proc = _sweep(tmp_path, out)
    _one_error_line(
        proc,
        str(out / "results" / "part-"),
        "No space left on device",
        "no run is stored",
        "--resume",
    )
    assert _parts(out) == [] and not (out / "report.md").exists()


def test_a_full_disk_at_the_report_keeps_every_run(tmp_path, small_disk):
    out = small_disk / "out"
    first = _sweep(tmp_path, out)
    assert first.returncode == 0, first.stderr
    (out / "report.md").unlink()
    parts = _parts(out)
    _fill(small_disk, 4 * 1024)
    proc = _sweep(tmp_path, out, "--resume")
    _one_error_line(
        proc,
        "No space left on device",
        "the report is not written",
        f"the 8 runs stored in {out / 'results'} are kept",
    )
    assert _parts(out) == parts and not (out / "report.md").exists()
    (small_disk / "filler").unlink()  # space again: --resume writes the report alone
    again = _sweep(tmp_path, out, "--resume")
    assert again.returncode == 0, again.stderr
    assert (out / "report.md").is_file() and _parts(out) == parts
