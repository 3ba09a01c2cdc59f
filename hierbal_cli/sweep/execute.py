"""Running a study's plan on Dask distributed: a local cluster or an existing one.

:func:`open_client` starts an embedded ``LocalCluster`` — one single-threaded worker process per
core, BLAS/OpenMP threads pinned to 1 — or connects to a running scheduler (``dask scheduler``
and ``dask worker`` started elsewhere). :func:`run_plan` registers :class:`RunnerPlugin` (each
worker loads the model and library once, and refuses a model whose hash differs from the
client's), submits one Dask task per run — the runs of a bisection chain as dependent tasks,
each taking the bracket its predecessor returns — and writes each row as its task finishes
(:class:`~hierbal_cli.sweep.results.ResultsWriter`).

Dask's own machinery gives the guarantees: a worker that dies has its running tasks
rescheduled on the others (and a finished result it held recomputed from the task graph if a
chain still needs it); a Dask future yields its result once, and the writer keeps one row per
key, so a row is never written twice.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import dask
from distributed import Client, LocalCluster, WorkerPlugin, as_completed, get_worker

from hierbal_cli.base.stamp import MAX_MANIFEST_BYTES, JsonFileError, read_json_file

from .. import __version__
from ..arguments import shown
from ..errors import HierbalError, SweepError
from ..io.files import write_json
from .results import ResultsWriter, clear_partial, read_results
from .runner import TaskRunner
from .tasks import BisectState, Plan

log = logging.getLogger(__name__)

#: Environment of the local worker processes: one thread per BLAS/OpenMP library.
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
#: Dask settings of the local cluster. The worker's statistical profiler samples the running
#: task's stack every 10 ms: ~8 % more CPU per run of the closed loop (measured with
#: ``hierbal bench --sweep``), for a dashboard page a sweep does not need; the event-loop tick
#: every 20 ms another ~2 %. Give a ``dask worker`` the same with the environment variables
#: ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s``.
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
}


class RunnerPlugin(WorkerPlugin):
    """Gives each worker its :class:`TaskRunner` (model and library loaded once per process,
    also on a worker that joins or restarts later). Named after the model hash and build folder:
    registering it again is a no-op, another model's runner is a plugin of its own."""

    idempotent = True

    def __init__(self, model: str, build_dir: str | None, model_hash: str):
        self.model, self.build_dir, self.model_hash = model, build_dir, model_hash
        self.name = f"hierbal-sweep-{model_hash[:16]}-{zlib.crc32(str(build_dir).encode()):08x}"
        self.runner = None

    def setup(self, worker) -> None:
        try:
            self.runner = TaskRunner(self.model, self.build_dir, self.model_hash)
        except HierbalError as exc:
            raise SweepError(f"worker {worker.address}: {exc}") from None


def register_runner(client: Client, model: str, build_dir, model_hash: str) -> RunnerPlugin:
    """Register the :class:`RunnerPlugin` of the model on every worker of ``client``'s cluster;
    a worker that cannot load the model (or has another hash) refuses it, and the plugin is
    removed again so that no later worker tries."""
    plugin = RunnerPlugin(model, None if build_dir is None else str(build_dir), model_hash)
    try:
        client.register_plugin(plugin, name=plugin.name)
    except SweepError:
        client.unregister_worker_plugin(plugin.name)
        raise
    return plugin


def _runner(plugin: str) -> TaskRunner:
    return get_worker().plugins[plugin].runner


def run_task(plugin: str, task) -> dict:
    """A Dask task: the row of one run, by the runner of the worker plugin named ``plugin``."""
    return _runner(plugin).run(task)


def run_bisect_step(plugin: str, chain, previous) -> tuple[dict, BisectState]:
    """A Dask task: one run of a chain; ``previous`` is the bracket to start from or the
    (row, bracket) that the chain's previous run returned."""
    state = previous if isinstance(previous, BisectState) else previous[1]
    return _runner(plugin).bisect_step(chain, state)


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None, dashboard: str = ":0"):
    """A Dask client: on the scheduler at ``scheduler`` (``tcp://host:8786``), else on a new
    ``LocalCluster`` of ``workers`` single-threaded processes (default: one per core, with
    :data:`THREAD_ENV` and :data:`WORKER_CONFIG`), closed on exit."""
    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except ValueError as exc:
            raise SweepError(
                f"--scheduler {shown(scheduler)} is not a Dask address ({exc}): give one like "
                "tcp://host:8786"
            ) from None
        except (OSError, TimeoutError) as exc:
            raise SweepError(
                f"cannot connect to the Dask scheduler at {scheduler} ({exc}): start it with "
                "`dask scheduler` or check the address"
            ) from None
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with (
        dask.config.set(WORKER_CONFIG),
        LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=dashboard,
            env=THREAD_ENV,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def prepare_output(out_dir: Path, plan: Plan, model_hash: str, resume: bool) -> dict[str, bool]:
    """Check ``out_dir`` before anything starts (nothing is written here); return the stored
    rows' ``{key: fell}`` (empty unless resuming). A folder with results is continued only with
    ``resume`` and the same study and model."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"--out {out_dir} is a file: give a folder")
    parent = (
        out_dir if out_dir.is_dir() else next((p for p in out_dir.parents if p.is_dir()), Path("."))
    )
    if not os.access(parent, os.W_OK):
        raise SweepError(f"cannot write into {parent}: choose another --out")
    stored = read_results(out_dir) if out_dir.is_dir() else None
    if stored is not None and stored.num_rows and not resume:
        raise SweepError(
            f"{out_dir} already holds {stored.num_rows} results: pass --resume to continue "
            "them or choose another --out"
        )
    old = out_dir / "study.json"
    if stored is not None and stored.num_rows and not old.is_file():
        raise SweepError(
            f"{out_dir} holds {stored.num_rows} results but no study.json, so their study cannot be "
            "told: choose another --out"
        )
    if resume and old.is_file():
        try:
            prev = read_json_file(old, MAX_MANIFEST_BYTES)
        except JsonFileError as why:
            raise SweepError(
                f"{old} is corrupt ({why}): choose another --out, or remove it to start "
                "the study anew"
            ) from None
        if not isinstance(prev, dict):
            raise SweepError(f"{old} is corrupt (not a JSON object): choose another --out")
        if prev.get("study_hash") != plan.study.hash:
            raise SweepError(
                f"{out_dir} holds the results of another study: resume with the same study file "
                "or choose another --out"
            )
        if prev.get("model_hash") != model_hash:
            raise SweepError(
                f"{out_dir} was run with another version of model {plan.study.model!r}: "
                "choose another --out"
            )
    if stored is None or not stored.num_rows:
        return {}
    return dict(zip(stored.column("key").to_pylist(), stored.column("fell").to_pylist()))


def _start_output(out_dir: Path, plan: Plan, model_hash: str) -> None:
    """Create ``out_dir`` with ``study.json`` (the parsed study, its hash, the model hash, the
    hierbal version) and a copy of the study file; remove a killed writer's temporary files."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(
            f"cannot create {out_dir} ({exc.strerror}): choose another --out"
        ) from None
    clear_partial(out_dir)
    write_json(
        out_dir / "study.json",
        {
            "study": plan.study.as_dict(),
            "study_hash": plan.study.hash,
            "model_hash": model_hash,
            "hierbal_version": __version__,
            "runs": plan.total,
        },
    )
    if plan.study.source and Path(plan.study.source).is_file():
        shutil.copyfile(plan.study.source, out_dir / "study.toml")


@dataclass
class SweepRun:
    """What :func:`run_plan` did: runs done now, skipped (stored before), failed (with why)."""

    total: int
    done: int = 0
    skipped: int = 0
    failures: list[str] = field(default_factory=list)
    wall_time_s: float = 0.0
    workers: int = 0


def _submit(client: Client, plugin: str, plan: Plan, stored: dict[str, bool]) -> tuple[list, int]:
    """Submit the runs not stored yet; returns (futures, runs skipped). A chain is replayed from
    its stored runs and submitted from the first missing one, each run depending on the last."""
    futures, skipped = [], 0
    for task in plan.tasks:
        if task.key in stored:
            skipped += 1
            continue
        futures.append(client.submit(run_task, plugin, task, key=f"run-{task.key}", pure=False))
    for chain in plan.chains:
        state = chain.start()
        while state.step < chain.steps and chain.task(state).key in stored:
            state = state.after(bool(stored[chain.task(state).key]))
            skipped += 1
        previous = state
        for k in range(state.step, chain.steps):
            previous = client.submit(
                run_bisect_step, plugin, chain, previous, key=f"bisect-{chain.id}-{k}", pure=False
            )
            futures.append(previous)
    return futures, skipped


def run_plan(
    plan: Plan,
    out_dir: Path,
    client: Client,
    model_hash: str,
    stored: dict[str, bool],
    build_dir=None,
    on_progress=None,
    on_row=None,
) -> SweepRun:
    """Run the plan's runs that are not ``stored`` (:func:`prepare_output`) on ``client``'s
    cluster, writing each row into ``out_dir`` as it finishes.

    ``on_progress(done, total)`` after each run (and once at the start); ``on_row(row)`` after
    each row is buffered. Failed tasks (an exception other than a fall, a task that killed
    workers repeatedly) are reported in :attr:`SweepRun.failures`, not raised.
    """
    plugin = register_runner(client, plan.study.model, build_dir, model_hash)
    _start_output(Path(out_dir), plan, model_hash)
    writer = ResultsWriter(out_dir, set(stored))
    run = SweepRun(total=plan.total, workers=len(client.scheduler_info(n_workers=-1)["workers"]))
    t0 = time.perf_counter()
    futures, run.skipped = _submit(client, plugin.name, plan, stored)
    if on_progress:
        on_progress(run.skipped, run.total)
    try:
        for fut in as_completed(futures):
            if fut.status != "finished":
                run.failures.append(f"{fut.key}: {fut.exception()!r}")
                continue
            res = fut.result()
            row = res[0] if isinstance(res, tuple) else res
            if writer.add(row) and on_row:
                on_row(row)
            fut.release()
            run.done += 1
            if on_progress:
                on_progress(run.skipped + run.done, run.total)
    finally:
        client.cancel([f for f in futures if not f.done()])
        writer.flush()
        run.wall_time_s = time.perf_counter() - t0
    return run
