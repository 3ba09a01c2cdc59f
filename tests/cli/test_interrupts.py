"""Signals and concurrent runs, with real processes: SIGINT, SIGTERM and SIGKILL during the run
and during the write phase leave no output (and no visible staged file); two runs writing the same
files leave the set of one of them, whole."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("lib")  # the library is built before any process starts

STAGED = ".hierbal-"


def _start(args, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, MPLCONFIGDIR=str(cwd / ".mpl"), PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "hierbal_cli.cli.entry", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(proc: subprocess.Popen, stream: str, words: str, timeout: float = 120.0) -> None:
    """Read ``stream`` of ``proc`` until a line holds ``words``."""
    fh = getattr(proc, stream)
    t0 = time.monotonic()
    buf = ""
    while time.monotonic() - t0 < timeout:
        ch = fh.read(1)
        if not ch:
            break
        buf += ch
        if words in buf:
            return
    raise AssertionError(f"{words!r} never came on {stream}: {buf[-400:]!r}")


def _outputs(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if not n.startswith(".mpl"))


SIMULATE = [
    "simulate",
    "-e",
    "com-step",
    "--json",
    "run.json",
    "--timeseries",
    "run.csv",
    "--plot",
    "run.png",
    "--rrd",
    "run.rrd",
]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_run_writes_nothing(tmp_path, sig):
    proc = _start([*SIMULATE, "--duration", "300"], tmp_path)
    _wait_for(proc, "stderr", "com-step / int-over-com")  # the progress bar: the run has begun
    time.sleep(0.5)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    lines = [ln for ln in err.splitlines() if ln.strip() and "com-step / int-over-com" not in ln]
    assert lines == [f"Error: interrupted by {signal.Signals(sig).name}: no output was written"], (
        err
    )
    assert _outputs(tmp_path) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_the_write_phase_writes_nothing(tmp_path, sig):
    """The summary is printed right before the outputs are written (the recording takes seconds)."""
    proc = _start([*SIMULATE, "--duration", "20"], tmp_path)
    _wait_for(proc, "stdout", "real time")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, err
    assert (
        err.strip().splitlines()[-1]
        == f"Error: interrupted by {signal.Signals(sig).name}: no output was written"
    )
    assert _outputs(tmp_path) == []  # no staged (hidden) file either


def test_sigkill_leaves_no_output_and_its_staged_files_go_with_the_next_run(tmp_path):
    proc = _start([*SIMULATE, "--duration", "300"], tmp_path)
    _wait_for(proc, "stderr", "com-step / int-over-com")
    proc.kill()
    proc.wait(timeout=30)
    assert _outputs(tmp_path) == []
    proc = _start([*SIMULATE, "--duration", "20"], tmp_path)
    _wait_for(proc, "stdout", "real time")
    time.sleep(0.3)  # inside the write phase: the staged files exist
    proc.kill()
    proc.wait(timeout=30)
    left = _outputs(tmp_path)
    assert all(n.startswith(".") and STAGED in n for n in left), left  # only hidden staged files
    done = _start(
        ["-q", "simulate", "-e", "com-step", "--duration", "0.05", "--json", "run.json"], tmp_path
    )
    _, err = done.communicate(timeout=120)
    assert done.returncode == 0, err
    assert _outputs(tmp_path) == ["run.json"]  # the killed run's staged files are gone


def test_two_runs_on_the_same_files_leave_one_run_whole(tmp_path):
    """Different lengths: the JSON's simulated time must match the time series' rows."""
    a = _start(
        [
            "-q",
            "simulate",
            "-e",
            "com-step",
            "--duration",
            "1.0",
            "--json",
            "run.json",
            "--timeseries",
            "run.csv",
        ],
        tmp_path,
    )
    b = _start(
        [
            "-q",
            "simulate",
            "-e",
            "com-step",
            "--duration",
            "1.5",
            "--json",
            "run.json",
            "--timeseries",
            "run.csv",
        ],
        tmp_path,
    )
    for p in (a, b):
        _, err = p.communicate(timeout=240)
        assert p.returncode == 0, err
    summary = json.loads((tmp_path / "run.json").read_text())
    rows = len((tmp_path / "run.csv").read_text().splitlines()) - 1
    assert rows == round(summary["sim_time_s"] / 1e-3), (rows, summary["sim_time_s"])
    assert _outputs(tmp_path) == ["run.csv", "run.json"]


def test_experiments_killed_during_the_runs_leave_no_report(tmp_path):
    proc = _start(
        [
            "experiments",
            "--out",
            "out",
            "-e",
            "com-step",
            "-e",
            "hand-step",
            "--duration-scale",
            "0.3",
        ],
        tmp_path,
    )
    _wait_for(proc, "stderr", "hand-step")  # the first experiment's plot is staged by now
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert _outputs(tmp_path) == []  # no folder, no plot, no staged file
