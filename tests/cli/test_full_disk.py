"""Outputs that cannot be written because the disk is full or the file size limit is reached: one
``Error:`` line naming the output and why, exit code 2, no file left behind (not even a staged
one). ``ulimit -f`` (RLIMIT_FSIZE, set in the child only) runs anywhere on Linux; the full file
system (a 1 MB tmpfs) needs root and skips without it."""

from __future__ import annotations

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


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MB tmpfs (root only), unmounted afterwards."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root and mount(8)")
    mnt = tmp_path / f"full-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


@pytest.mark.parametrize("output", ["run.rrd", "run.parquet"])
def test_a_full_disk_names_the_output_and_writes_nothing(tmp_path, full_disk, output):
    option = "--rrd" if output.endswith(".rrd") else "--timeseries"
    proc = _hierbal(
        [*SIM, "--duration", "5", "--json", str(full_disk / "run.json"), option, output],
        full_disk,
    )
    _one_error_line(proc, str(full_disk / output), "No space left on device")
    assert _left(full_disk) == []
