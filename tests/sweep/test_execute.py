"""Sweeps on Dask: a LocalCluster of 2 worker processes with one killed by its PID mid-sweep,
an interrupted run resumed, the command end to end, and a scheduler and a worker started as
separate processes on loopback. The runs are short (0.3–0.6 s simulated) to keep this quick."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
from click.testing import CliRunner

from hierbal_cli.errors import SweepError
from hierbal_cli.sweep import (
    build_plan,
    open_client,
    parse_study,
    prepare_output,
    read_results,
    run_plan,
)

CHAINS = {
    "study": {"name": "chains", "duration": 0.6},
    "axes": {
        "hierarchy": ["int-over-com", "hro"],
        "push": {
            "azimuth": [0, 90, 180, 270],
            "onset": 0.2,
            "magnitude": {"bisect": [0, 600], "steps": 3},
        },
    },
}
GRID = {
    "study": {"name": "grid", "duration": 0.3},
    "axes": {
        "hierarchy": ["int-over-com", "com-over-int"],
        "push": {"magnitude": [0, 60], "onset": 0.1},
        "mass_scale": [0.9, 1.1],
    },
}


@pytest.fixture(scope="module")
def client2():
    with open_client(workers=2) as client:
        client.wait_for_workers(2, timeout=60)
        yield client


def _expected_keys(plan, cols_fell) -> set[str]:
    """The keys a complete run of ``plan`` stores (chains replayed from the stored outcomes)."""
    keys = {t.key for t in plan.tasks}
    for c in plan.chains:
        state = c.start()
        while state.step < c.steps:
            key = c.task(state).key
            keys.add(key)
            state = state.after(bool(cols_fell[key]))
    return keys


def _rows(out) -> tuple[Counter, dict]:
    t = read_results(out)
    keys = t.column("key").to_pylist()
    return Counter(keys), dict(zip(keys, t.column("fell").to_pylist()))


def test_killed_worker_loses_no_row_and_duplicates_none(tmp_path, robot, client2):
    plan = build_plan(parse_study(CHAINS), robot)
    h = robot.content_hash()
    stored = prepare_output(tmp_path, plan, h, resume=False)
    killed = {}

    def kill_busiest(row):
        if killed:
            return
        busy = {w: len(ts) for w, ts in client2.processing().items()}
        victim = max(busy, key=busy.get)
        pid = client2.run(os.getpid, workers=[victim])[victim]
        killed.update(address=victim, pid=pid, in_flight=busy[victim])
        os.kill(pid, signal.SIGKILL)

    run = run_plan(plan, tmp_path, client2, h, stored, on_row=kill_busiest)
    assert killed and killed["in_flight"] > 0, killed
    assert run.failures == [] and run.done == plan.total == 24
    counts, fell = _rows(tmp_path)
    assert max(counts.values()) == 1, "a row was written twice"
    assert set(counts) == _expected_keys(plan, fell), "a row is missing"
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)
    client2.wait_for_workers(2, timeout=60)  # the nanny restarted it


class _StopError(Exception):
    pass


def test_resume_after_an_interrupted_run(tmp_path, robot, client2):
    plan = build_plan(parse_study(CHAINS), robot)
    h = robot.content_hash()
    seen = []

    def stop_after_seven(row):
        seen.append(row["key"])
        if len(seen) == 7:
            raise _StopError

    with pytest.raises(_StopError):
        run_plan(
            plan,
            tmp_path,
            client2,
            h,
            prepare_output(tmp_path, plan, h, resume=False),
            on_row=stop_after_seven,
        )
    counts, _ = _rows(tmp_path)
    assert sorted(counts) == sorted(seen) and len(seen) == 7  # what finished is stored, whole
    with pytest.raises(SweepError, match="pass --resume"):
        prepare_output(tmp_path, plan, h, resume=False)
    other = build_plan(parse_study({**CHAINS, "study": {"duration": 0.5}}), robot)
    with pytest.raises(SweepError, match="another study"):
        prepare_output(tmp_path, other, h, resume=True)

    stored = prepare_output(tmp_path, plan, h, resume=True)
    assert set(stored) == set(seen)
    run = run_plan(plan, tmp_path, client2, h, stored)
    assert run.skipped == 7 and run.done == plan.total - 7 and not run.failures
    counts, fell = _rows(tmp_path)
    assert max(counts.values()) == 1 and set(counts) == _expected_keys(plan, fell)


def test_sweep_command_end_to_end_and_resume(tmp_path):
    from hierbal_cli.cli.main import cli

    study = tmp_path / "grid.toml"
    study.write_text(
        '[study]\nname = "grid"\nduration = 0.3\n[axes]\nhierarchy = ["int-over-com", "hro"]\n'
        "push.magnitude = [0, 60]\npush.onset = 0.1\nmass_scale = [0.9, 1.1]\n"
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["-q", "sweep", str(study), "--out", str(out), "--workers", "2"])
    assert res.exit_code == 0, res.output
    t = read_results(out)
    assert t.num_rows == 8 and len(set(t.column("key").to_pylist())) == 8
    assert set(t.column("hierbal_version").to_pylist()) == {"0.1.0"}
    for f in ("report.md", "report.json", "heatmap.png", "worst.rrd", "study.toml", "study.json"):
        assert (out / f).is_file(), f
    text = (out / "report.md").read_text()
    assert "## int-over-com" in text and "## hro" in text
    res = CliRunner().invoke(cli, ["-q", "sweep", str(study), "--out", str(out)])
    assert res.exit_code == 2 and "--resume" in res.output
    res = CliRunner().invoke(
        cli, ["sweep", str(study), "--out", str(out), "--workers", "1", "--resume"]
    )
    assert res.exit_code == 0, res.output
    assert "8 runs (8 stored)" in res.output and "dashboard http" in res.output
    assert read_results(out).num_rows == 8
    assert json.loads((out / "report.json").read_text())["runs_done"] == 0
    (out / "study.json").unlink()  # results whose study cannot be told are not continued
    res = CliRunner().invoke(cli, ["-q", "sweep", str(study), "--out", str(out), "--resume"])
    assert res.exit_code == 2 and "holds 8 results but no study.json" in res.stderr, res.output


def _dask(*args) -> list[str]:
    return [str(Path(sys.executable).parent / "dask"), *args]


@pytest.fixture
def scheduler_and_worker(tmp_path):
    """``dask scheduler`` and ``dask worker`` as processes of their own, on loopback."""
    sched_file = tmp_path / "scheduler.json"
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    procs = [
        subprocess.Popen(
            _dask(
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ),
            cwd=tmp_path,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        procs.append(
            subprocess.Popen(
                _dask(
                    "worker",
                    "--scheduler-file",
                    str(sched_file),
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                ),
                cwd=tmp_path,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        yield address
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_sweep_on_a_separate_scheduler_and_worker(tmp_path, scheduler_and_worker):
    from distributed import Client

    from hierbal_cli.cli.main import cli

    address = scheduler_and_worker
    assert address.startswith("tcp://127.0.0.1:")
    with Client(address, timeout="30s") as c:
        c.wait_for_workers(1, timeout=60)
    study = tmp_path / "grid.toml"
    study.write_text(
        '[study]\nduration = 0.3\n[axes]\nhierarchy = ["int-over-com", "com-over-int", "hro"]\n'
        "push.magnitude = 40\npush.onset = 0.1\n"
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["sweep", str(study), "--out", str(out), "--scheduler", address])
    assert res.exit_code == 0, res.output
    assert "3 runs (0 stored) on 1 Dask workers; dashboard" in res.output
    t = read_results(out)
    assert t.num_rows == 3 and len(set(t.column("worker").to_pylist())) == 1
    assert str(os.getpid()) not in t.column("worker").to_pylist()[0]  # run in the worker process
    res = CliRunner().invoke(
        cli,
        [
            "sweep",
            str(study),
            "--out",
            str(tmp_path / "o2"),
            "--scheduler",
            address,
            "--workers",
            "2",
        ],
    )
    assert res.exit_code == 2 and "give one of the two" in res.output


def test_worker_with_another_model_hash_refused(tmp_path, robot, client2):
    plan = build_plan(parse_study(GRID), robot)
    stored = prepare_output(tmp_path, plan, "0" * 64, resume=False)
    with pytest.raises(
        SweepError, match="install the same hierbal and model files on every worker"
    ):
        run_plan(plan, tmp_path, client2, "0" * 64, stored)
    assert read_results(tmp_path).num_rows == 0
    assert not any(
        name.startswith("hierbal-sweep-000000")
        for name in client2.run(lambda dask_worker: list(dask_worker.plugins)).popitem()[1]
    )
