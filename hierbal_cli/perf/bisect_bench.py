"""The parallelism of a bisection study on many workers: plain chains against a coarse grid.

A chain's runs depend on each other, so a plain bisection study keeps at most as many workers
busy as it has chains (72 in ``studies/push_recovery.toml``). This measures how a study is
scheduled on ``workers`` Dask workers without the machines they need: an in-process
``LocalCluster`` of single-threaded workers whose runs are stand-ins (:class:`SleepRunner`: each
sleeps the time a run of its plant takes and falls above a push limit of its own chain), while
the plan, the client's window, the scheduler, the part files and the report's limits are the
real ones. Per way (the study as given, and with a coarse grid of ``coarse`` cells on its
bisection) it reports the wall time, the runs, the Dask tasks, the most and the mean tasks in
flight and the workers' use (the runs' sleep over wall time × workers)::

    python tools/measure_bisection.py studies/push_recovery.toml --workers 100 --coarse 8
"""

from __future__ import annotations

import dataclasses
import functools
import os
import socket
import tempfile
import time
import zlib
from pathlib import Path

from distributed import Client, LocalCluster

from ..model import load_model
from ..sweep import Study, TaskRunner, build_plan, chain_limits, prepare_output, read_results
from ..sweep.execute import run_plan
from ..sweep.results import as_columns

#: s of wall time of a 2 s run per plant, as measured on this project's machine (rigid: the
#: README's benchmark; MuJoCo: the README's bisection note).
RUN_SECONDS = {"rigid": 0.19, "mujoco": 0.5}


class SleepRunner(TaskRunner):
    """A stand-in for :class:`~hierbal_cli.sweep.TaskRunner` that makes no closed-loop run: a run
    sleeps ``scale ×`` :data:`RUN_SECONDS` of its plant and falls when its push is above its
    chain's limit, 100 to 245 N in steps of 5 N, fixed by the chain's parameters (a hash, so the
    same on every worker). Its rows have the real schema (metrics NaN)."""

    def __init__(self, model, build_dir=None, model_hash=None, scale: float = 1.0):
        del model, build_dir  # nothing to load
        self.model_hash = model_hash or ""
        self.scale = float(scale)
        self.where = f"{socket.gethostname()}:{os.getpid()}"

    @staticmethod
    def limit(task) -> float:
        """N, the largest push that the runs of ``task``'s chain survive."""
        fixed = repr([(n, v) for n, v in task.params if n != "push.magnitude"])
        return 5.0 * (20 + zlib.crc32(fixed.encode()) % 30)

    def run(self, task) -> dict:
        seconds = self.scale * RUN_SECONDS.get(str(task["plant"]), 0.2)
        time.sleep(seconds)
        fell = float(task["push.magnitude"]) > self.limit(task)
        row = self.row(task, None)
        row.update(fell=fell, fall_reason="push" if fell else "", error="", wall_time_s=seconds)
        return row


def with_coarse(study: Study, coarse: int) -> Study:
    """``study`` with a coarse grid of ``coarse`` cells on its bisected axis (0: none)."""
    axis = study.bisect_axis
    if axis is None:
        raise ValueError("the study bisects no axis")
    axes = {**study.axes, axis: dataclasses.replace(study.axes[axis], coarse=coarse)}
    return dataclasses.replace(study, axes=axes)


def run_way(study: Study, robot, workers: int, scale: float, out_dir: Path) -> dict:
    """The study's plan on an in-process cluster of ``workers`` with :class:`SleepRunner` runs,
    stored into ``out_dir``: its figures and the chains' limits."""
    plan = build_plan(study, robot)
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=False,
            dashboard_address=None,
            memory_limit=0,  # one process: the per-worker share of memory means nothing here
        ) as cluster,
        Client(cluster, timeout="300s") as client,
    ):
        client.wait_for_workers(workers, timeout=300)
        stored = prepare_output(out_dir, plan, "sleep-stand-in", resume=False)
        run = run_plan(
            plan,
            out_dir,
            client,
            "sleep-stand-in",
            stored,
            runner_class=functools.partial(SleepRunner, scale=scale),
        )
    table = read_results(out_dir)
    slept = float(sum(table.column("wall_time_s").to_pylist()))
    limits = chain_limits(plan, as_columns(table))
    return {
        "coarse": study.axes[study.bisect_axis or ""].coarse if study.bisect_axis else 0,
        "chains": len(plan.chains),
        "runs": run.done,
        "runs_planned": plan.total,
        "failures": run.failures,
        "dask_tasks": run.tasks,
        "wall_s": run.wall_time_s,
        "peak_in_flight": run.peak_in_flight,
        "mean_in_flight": run.mean_in_flight,
        "worker_use": slept / (run.wall_time_s * workers),
        "limits": [lim["limit"] for lim in limits],
    }


def bench_bisection(
    study: Study, workers: int = 100, coarse: int = 8, scale: float = 1.0, progress=None
) -> dict:
    """Both ways of ``study`` (as given, then with ``coarse`` cells) on ``workers`` stand-in
    workers (see the module docstring), and whether their limits are the same."""
    robot = load_model(study.model)
    ways = {}
    for label, s in (
        ("plain", with_coarse(study, 0)),
        (f"coarse={coarse}", with_coarse(study, coarse)),
    ):
        if progress:
            progress(f"{label} on {workers} workers")
        with tempfile.TemporaryDirectory() as tmp:
            ways[label] = run_way(s, robot, workers, scale, Path(tmp) / "out")
    plain, grid = ways["plain"], ways[f"coarse={coarse}"]
    return {
        "workers": workers,
        "scale": scale,
        "ways": ways,
        "same_limits": plain["limits"] == grid["limits"],
    }
