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

    def kill_busiest(results):
        if killed:
            return
        busy = {w: len(ts) for w, ts in client2.processing().items()}
        victim = max(busy, key=busy.get)
        pid = client2.run(os.getpid, workers=[victim])[victim]
        killed.update(address=victim, pid=pid, in_flight=busy[victim])
        os.kill(pid, signal.SIGKILL)

    run = run_plan(plan, tmp_path, client2, h, stored, on_task=kill_busiest)
    assert killed and killed["in_flight"] > 0, killed
    assert run.failures == [] and run.done == plan.total == 24
    assert run.tasks == 8  # one Dask task per chain
    counts, fell = _rows(tmp_path)
    assert max(counts.values()) == 1, "a row was read twice"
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

    def stop_after_three_chains(results):
        seen.extend(k for k, *_ in results)
        if len(seen) == 9:
            raise _StopError

    with pytest.raises(_StopError):
        run_plan(
            plan,
            tmp_path,
            client2,
            h,
            prepare_output(tmp_path, plan, h, resume=False),
            on_task=stop_after_three_chains,
        )
    counts, _ = _rows(tmp_path)
    # what finished is stored, whole (a task still running when the client stopped may have
    # finished and written its rows too)
    assert set(seen) <= set(counts) and len(seen) == 9 and len(counts) % 3 == 0
    with pytest.raises(SweepError, match="pass --resume"):
        prepare_output(tmp_path, plan, h, resume=False)
    other = build_plan(parse_study({**CHAINS, "study": {"duration": 0.5}}), robot)
    with pytest.raises(SweepError, match="another study"):
        prepare_output(tmp_path, other, h, resume=True)

    stored = prepare_output(tmp_path, plan, h, resume=True)
    assert set(counts) <= set(stored)  # (a cancelled task that was running may write later)
    run = run_plan(plan, tmp_path, client2, h, stored)
    assert run.skipped == len(stored) and run.done == plan.total - len(stored)
    assert not run.failures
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
    assert set(t.column("hierbal_version").to_pylist()) == {"0.2.0"}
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
    # nothing left to run: no cluster is started, the report is made from the stored rows
    assert "8 runs, all stored" in res.output and "nothing left to run" in res.output
    assert "dashboard" not in res.output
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
        yield address, sched_file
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

    address, sched_file = scheduler_and_worker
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
    # the same cluster named by the file its scheduler wrote (as on SLURM with a shared home)
    res = CliRunner().invoke(
        cli,
        [
            "-q",
            "sweep",
            str(study),
            "--out",
            str(tmp_path / "o3"),
            "--scheduler-file",
            str(sched_file),
        ],
    )
    assert res.exit_code == 0, res.output
    assert read_results(tmp_path / "o3").num_rows == 3
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    res = CliRunner().invoke(
        cli, ["sweep", str(study), "--out", str(tmp_path / "o4"), "--scheduler-file", str(bad)]
    )
    assert res.exit_code == 2 and "names no scheduler address" in res.output
    assert not (tmp_path / "o4").exists()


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


LATE = {
    "study": {"name": "late", "duration": 0.3},
    "axes": {
        "hierarchy": ["int-over-com", "hro"],
        "push": {"magnitude": [0, 20, 40, 60], "onset": 0.1},
        "mass_scale": [0.9, 1.1],
    },
}


def test_late_worker_without_the_build_takes_no_task(tmp_path, robot):
    """A worker that joins mid-sweep without the build (its $HIERBAL_BUILD_DIR is empty) takes no
    task: the client names it and why, and the worker that can run makes every run."""
    from hierbal_cli.sweep.execute import REFUSAL_TOPIC

    plan = build_plan(parse_study(LATE), robot)
    h = robot.content_hash()
    late, warnings = {}, []
    with open_client(workers=1) as client:
        client.wait_for_workers(1, timeout=60)
        good = next(iter(client.scheduler_info(n_workers=-1)["workers"]))

        def start_late_worker(results):
            if late:
                return
            env = {**os.environ, "HIERBAL_BUILD_DIR": str(tmp_path / "no-build")}
            late["proc"] = subprocess.Popen(
                _dask(
                    "worker",
                    client.scheduler.address,
                    "--nthreads",
                    "1",
                    "--host",
                    "127.0.0.1",
                    "--no-dashboard",
                ),
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            deadline = time.monotonic() + 120
            while not client.get_events(REFUSAL_TOPIC) and time.monotonic() < deadline:
                time.sleep(0.2)

        try:
            stored = prepare_output(tmp_path, plan, h, resume=False)
            run = run_plan(
                plan,
                tmp_path,
                client,
                h,
                stored,
                on_task=start_late_worker,
                on_warning=warnings.append,
                batch=1,
            )
            joined = set(client.scheduler_info(n_workers=-1)["workers"]) - {good}
        finally:
            late["proc"].terminate()
            late["proc"].wait(timeout=30)
    assert run.failures == [] and run.done == plan.total == 16
    (bad,) = run.refused
    assert bad in joined and "not built" in run.refused[bad] and "no-build" in run.refused[bad]
    assert any(bad in w and "not built" in w and "takes no task" in w for w in warnings), warnings
    t = read_results(tmp_path)
    assert t.num_rows == 16 and len(set(t.column("worker").to_pylist())) == 1


def test_study_at_the_size_cap_starts_at_once_with_bounded_memory(tmp_path, robot, client2):
    """A million random runs: the plan is lazy and the client keeps a window of tasks in flight,
    so the first task finishes while a handful of tasks were ever submitted, and the client's
    memory stays far from what a million task objects would take."""
    import psutil

    from hierbal_cli.sweep.execute import WINDOW_PER_WORKER

    proc = psutil.Process()
    rss0 = proc.memory_info().rss
    t0 = time.monotonic()
    raw = {
        "study": {"name": "cap", "duration": 0.05, "samples": 1_000_000},
        "axes": {"mass_scale": {"uniform": [0.9, 1.1]}},
    }
    plan = build_plan(parse_study(raw), robot)
    assert plan.total == len(plan.tasks) == 1_000_000
    h = robot.content_hash()
    seen = {}

    def first_task(results):
        seen["scheduler_tasks"] = client2.run_on_scheduler(
            lambda dask_scheduler: len(dask_scheduler.tasks)
        )
        seen["rss"] = proc.memory_info().rss
        seen["first_s"] = time.monotonic() - t0
        raise _StopError

    with pytest.raises(_StopError):
        run_plan(
            plan, tmp_path, client2, h, prepare_output(tmp_path, plan, h, False), on_task=first_task
        )
    assert seen["scheduler_tasks"] <= WINDOW_PER_WORKER * 2 + 1
    assert seen["rss"] - rss0 < 300e6, (seen["rss"] - rss0) / 1e6
    print(f"first task of the capped study done {seen['first_s']:.1f} s after its parse")
    assert 1 <= read_results(tmp_path).num_rows <= 2 * WINDOW_PER_WORKER


def test_reader_keeps_one_row_per_key_and_refuses_foreign_parts(tmp_path, robot, client2):
    import shutil

    import pyarrow as pa
    import pyarrow.parquet as pq

    plan = build_plan(parse_study(GRID), robot)
    h = robot.content_hash()
    run_plan(plan, tmp_path, client2, h, prepare_output(tmp_path, plan, h, False))
    parts = sorted((tmp_path / "results").glob("part-*.parquet"))
    assert read_results(tmp_path).num_rows == 8
    shutil.copyfile(parts[0], tmp_path / "results" / "part-copy.parquet")  # a part copied twice
    t = read_results(tmp_path)
    assert t.num_rows == 8 and len(set(t.column("key").to_pylist())) == 8
    pq.write_table(pa.table({"key": ["x"]}), tmp_path / "results" / "part-foreign.parquet")
    with pytest.raises(SweepError, match="part-foreign.parquet is not a part of this hierbal"):
        read_results(tmp_path)


def test_two_sweeps_into_one_folder_refused(tmp_path):
    """While a sweep holds its --out folder, a second one (the same study or another) is refused
    with one line, before it reads or writes anything there."""
    from hierbal_cli.cli.main import cli
    from hierbal_cli.sweep import output_lock

    study = tmp_path / "grid.toml"
    study.write_text(
        "[study]\nduration = 0.3\n[axes]\npush.magnitude = [0, 40]\npush.onset = 0.1\n"
    )
    out = tmp_path / "out"
    with output_lock(out):
        for extra in ([], ["--resume"]):
            res = CliRunner().invoke(cli, ["sweep", str(study), "--out", str(out), *extra])
            assert res.exit_code == 2, res.output
            lines = [line for line in res.output.splitlines() if line.strip()]
            assert len(lines) == 1 and "is in use by another sweep" in lines[0], res.output
            assert f"pid {os.getpid()}" in lines[0]
        assert sorted(p.name for p in out.iterdir()) == [".sweep.lock"]
    res = CliRunner().invoke(cli, ["-q", "sweep", str(study), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 0, res.output  # the lock is released with its holder
    assert read_results(out).num_rows == 2


def test_progress_lines_without_a_terminal(capsys):
    """Standard error not a terminal (a batch log): a line per interval and one at the end, with
    done/total, the failed runs and the ETA."""
    from hierbal_cli.cli.sweep import _progress

    with _progress("sweep grid", quiet=False, interval=0.0) as progress:
        progress(2, 10, 0)
        progress(6, 10, 1)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("sweep grid: 2/10 runs, 0 failed")
    assert lines[1].startswith("sweep grid: 6/10 runs, 1 failed") and "ETA" in lines[1]
    assert len(lines) == 3 and lines[2].startswith("sweep grid: 6/10 runs, 1 failed")  # at the end
    with _progress("sweep grid", quiet=True) as progress:
        assert progress is None


def test_ctrl_c_is_one_error_line_and_keeps_the_parts(tmp_path):
    """SIGINT to the whole process group (what a terminal's Ctrl-C does, workers included): one
    ``Error:`` line, no worker traceback, the parts written so far kept for --resume."""
    study = tmp_path / "long.toml"
    study.write_text(
        '[study]\nduration = 1.0\n[axes]\nhierarchy = ["int-over-com", "hro"]\n'
        "push.magnitude = [0, 20, 40, 60, 80, 100]\npush.onset = 0.1\nmass_scale = [0.9, 1.1]\n"
    )
    out = tmp_path / "out"
    p = subprocess.Popen(
        [sys.executable, "-m", "hierbal_cli.cli.entry", "sweep", str(study), "--out", str(out)]
        + ["--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not list(out.glob("results/part-*.parquet")):
            time.sleep(0.2)
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 128 + signal.SIGINT, err
    errors = [line for line in err.splitlines() if line.startswith("Error:")]
    assert len(errors) == 1 and "--resume" in errors[0], err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert len(err.splitlines()) <= 6, err  # the start line, a few progress lines, the error
    assert 1 <= read_results(out).num_rows < 24
    assert not (out / "report.md").exists() and not (out / "heatmap.png").exists()
