"""``hierbal bench --sweep``: the throughput of ``hierbal sweep`` on Dask against a plain loop.

The same runs (``n`` tasks: hip pushes of 60 N from spread directions, the model's hierarchies
in turn, ``duration`` seconds simulated each on the rigid plant, none falling, so every run is full
length) are made three ways, ``repeats`` times in turn:

- ``plain``: a :class:`~hierbal_cli.sweep.TaskRunner` in this process, one run after the other,
  nothing written;
- ``dask-1`` and ``dask-2``: :func:`~hierbal_cli.sweep.run_plan` on a ``LocalCluster`` of 1 and 2
  worker processes, rows written to a Parquet dataset by the workers as in a real sweep, the
  runs batched into Dask tasks as a sweep sizes them;
- ``dask-1/run`` and ``dask-2/run``: the same with one Dask task per run.

The clusters are started and their workers warmed (model and library loaded, one run each)
before the clock starts, so the times are those of the runs, their scheduling, transfer and
writing. Reported: the median time of each way, tasks per second, the speed-up from 1 to 2
workers, the overhead per task of one worker against the plain loop — in wall time; as Dask's own
gap per task (the sweep's wall time less the runs' own times that the rows record); and in CPU
time of every process involved (client, scheduler, nannies, workers), which other jobs on a
shared machine do not inflate — and the rate of no-op tasks through the same local cluster (the
scheduler's own cost).
"""

from __future__ import annotations

import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from ..sweep import (
    TaskRunner,
    build_plan,
    open_client,
    parse_study,
    prepare_output,
    read_results,
    run_plan,
)
from ..sweep.execute import register_runner
from ..sweep.results import RESULTS


def bench_study(n: int, duration: float, hierarchy_names) -> dict:
    """The benchmark's study as a parsed TOML: exactly ``n`` runs of ``duration`` s (the model's
    hierarchies ``hierarchy_names`` in turn when ``n`` is a multiple of their number, else the
    first alone)."""
    names = list(hierarchy_names)
    hierarchies = names if n % len(names) == 0 else names[:1]
    per = n // len(hierarchies)
    return {
        "study": {"name": "bench", "duration": duration},
        "axes": {
            "hierarchy": hierarchies,
            "push": {
                "magnitude": 60.0,
                "onset": min(0.5, duration / 2),
                "duration": min(0.1, duration / 4),
                "azimuth": {"start": 0.0, "stop": 360.0 * (per - 1) / per, "num": per},
            },
        },
    }


def _warm(plugin: str, task, dask_worker=None) -> int:
    """Run one task on a worker (``client.run``): its model, library and first run are paid."""
    dask_worker.plugins[plugin].runner.run(task)
    return os.getpid()


def _noop(i: int) -> int:
    return i


def scheduler_rate(workers: int = 2, n: int = 2000) -> float:
    """Tasks per second of ``n`` no-op tasks through a ``LocalCluster`` of ``workers`` processes
    (each result gathered by the client, as a sweep does): the scheduling cost alone."""
    with open_client(workers=workers) as client:
        client.wait_for_workers(workers, timeout=120)
        client.gather(client.map(_noop, range(50), pure=False))  # warm
        t0 = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        return n / (time.perf_counter() - t0)


def _cpu_seconds() -> float:
    """S of CPU (user + system, every thread) this process used so far."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _time_plain(runner: TaskRunner, tasks) -> tuple[float, float]:
    """(wall, CPU) seconds of the runs one after the other in this process."""
    t0, c0 = time.perf_counter(), _cpu_seconds()
    for task in tasks:
        runner.run(task)
    return time.perf_counter() - t0, _cpu_seconds() - c0


def _time_dask(
    plan, runner: TaskRunner, workers: int, build_dir, batch: int | None
) -> tuple[float, float, float, int]:
    """(wall, CPU, runs, tasks) of the sweep on a warmed ``LocalCluster``: CPU [s] of this
    process (client, scheduler, nannies) and of the worker processes; runs: the sum of the runs'
    own wall times on the workers (what the rows say), so that wall − runs / workers is Dask's
    share; tasks: the Dask tasks the runs took (``batch`` runs each, None: as a sweep sizes them)."""
    with open_client(workers=workers) as client, tempfile.TemporaryDirectory() as tmp:
        client.wait_for_workers(workers, timeout=120)
        results = Path(tmp).resolve() / RESULTS
        results.mkdir()
        plugin = register_runner(client, plan.study.model, build_dir, runner.model_hash, results)
        client.run(_warm, plugin.name, plan.tasks[0])
        stored = prepare_output(Path(tmp), plan, runner.model_hash, resume=False)
        w0, c0 = client.run(_cpu_seconds), _cpu_seconds()
        t0 = time.perf_counter()
        run = run_plan(plan, Path(tmp), client, runner.model_hash, stored, build_dir, batch=batch)
        elapsed = time.perf_counter() - t0
        cpu = (
            _cpu_seconds()
            - c0
            + sum(c - w0.get(w, 0.0) for w, c in client.run(_cpu_seconds).items())
        )
        runs = float(sum(read_results(Path(tmp)).column("wall_time_s").to_pylist()))
    if run.failures or run.done != plan.total:
        raise RuntimeError(f"the benchmark sweep did not finish: {run.failures[:1]}")
    return elapsed, cpu, runs, run.tasks


#: The ways of running the benchmark's runs: (name, workers, runs per task; None: batched).
WAYS = (
    ("plain", 0, None),
    ("dask-1", 1, None),
    ("dask-1/run", 1, 1),
    ("dask-2", 2, None),
    ("dask-2/run", 2, 1),
)


def bench_sweep(
    model: str = "talos",
    build_dir=None,
    n: int = 36,
    duration: float = 2.0,
    repeats: int = 3,
    progress=None,
) -> dict:
    """Times [s] of each way per repeat and the medians' figures (see the module docstring).
    ``progress(text)`` is told what runs next."""
    runner = TaskRunner(model, build_dir)
    names = runner.robot.structure.hierarchy_names
    plan = build_plan(parse_study(bench_study(n, duration, names)), runner.robot)
    runner.run(plan.tasks[0])
    times: dict[str, list[float]] = {w: [] for w, _, _ in WAYS}
    cpu: dict[str, list[float]] = {k: [] for k in times}
    gaps: dict[str, list[float]] = {k: [] for k in times if k != "plain"}
    tasks: dict[str, int] = {"plain": 0}
    loads = []
    for r in range(repeats):
        loads.append(os.getloadavg()[0])
        for way, workers, batch in WAYS:
            if progress:
                progress(f"repeat {r + 1}/{repeats}: {way}")
            if way == "plain":
                wall, c = _time_plain(runner, plan.tasks)
            else:
                wall, c, runs, tasks[way] = _time_dask(plan, runner, workers, build_dir, batch)
                gaps[way].append((wall - runs / workers) / len(plan.tasks))
            times[way].append(wall)
            cpu[way].append(c)
    med = {k: statistics.median(v) for k, v in times.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items()}
    rate = statistics.median(scheduler_rate() for _ in range(repeats))
    N = plan.total
    return {
        "tasks": N,
        "duration_s": duration,
        "repeats": repeats,
        "times_s": times,
        "median_s": med,
        "cpu_s": cpu,
        "median_cpu_s": med_cpu,
        "tasks_per_s": {k: N / v for k, v in med.items()},
        "speedup_1_to_2": med["dask-1"] / med["dask-2"],
        "overhead_per_task_ms": 1e3 * (med["dask-1"] - med["plain"]) / N,
        "overhead_pct": 100.0 * (med["dask-1"] / med["plain"] - 1.0),
        "cpu_overhead_per_task_ms": 1e3 * (med_cpu["dask-1"] - med_cpu["plain"]) / N,
        "cpu_overhead_pct": 100.0 * (med_cpu["dask-1"] / med_cpu["plain"] - 1.0),
        "dask_gap_per_task_ms": 1e3 * statistics.median(gaps["dask-1"]),
        "dask_gap_per_run_ms": {k: 1e3 * statistics.median(v) for k, v in gaps.items()},
        "dask_tasks": tasks,
        "dask_tasks_per_s": {k: n / med[k] for k, n in tasks.items() if n},
        # workers one scheduler can keep busy: its no-op task rate times a task's seconds of runs
        "workers_one_scheduler_feeds": {
            k: rate * (N / n) * (med["plain"] / N) for k, n in tasks.items() if n
        },
        "run_wall_ms": 1e3 * med["plain"] / N,
        "load_average_1min": loads,
        "cpus": os.cpu_count(),
        "noop_tasks_per_s": rate,
    }
