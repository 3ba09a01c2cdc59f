"""Running a study's plan on Dask distributed: a local cluster or an existing one.

:func:`open_client` starts an embedded ``LocalCluster`` — one single-threaded worker process per
core, BLAS/OpenMP threads pinned to 1 — or connects to a running scheduler (by address or by the
scheduler file of ``dask scheduler --scheduler-file``). :func:`run_plan` registers
:class:`RunnerPlugin` and runs the plan as Dask tasks of several runs each.

- **Workers that can run say so.** The plugin loads the model and library once per worker
  process (also on a worker that joins or restarts later) and checks that the worker can write
  the output folder; only then does the worker advertise the Dask resource named after the
  plugin, which every task of the sweep requires. A worker that cannot (no build, another model
  hash, the folder not mounted) takes no task: it logs the reason as a Dask event, the client
  prints which worker and why, and its tasks go to the others; if no worker can run the study,
  the sweep stops with one error.
- **Batched tasks.** A Dask task is a whole bisection chain (its runs depend on each other) or a
  batch of grid runs sized from the measured run time (:data:`TASK_SECONDS` of runs per task,
  fewer near the end so that every worker keeps work), so that the scheduler sees a task every
  second per worker, not one per run.
- **Coarse grids.** A chain whose first steps are a coarse grid (``coarse`` on the bisection)
  has its grid runs batched like grid runs, all submitted at once; once the client knows the
  outcomes its first steps need (from the finished tasks, or stored), the rest of the chain is
  one task, submitted before any further grid batch. A chain keeps up to ``coarse − 1`` workers
  busy instead of one.
- **Workers write their rows.** A task writes its rows as one Parquet part file into the output
  folder itself (atomically) and returns only their keys and outcomes, so the rows never pass
  through the client; the output folder must be on storage that every worker mounts at the
  same path.
- **A bounded window.** The plan is a lazy sequence; tasks are submitted as earlier ones
  finish, at most :data:`WINDOW_PER_WORKER` per worker in flight, so the client's and the
  scheduler's memory does not grow with the study and the first run starts at once.

Dask's own machinery gives the guarantees: a worker that dies has its running tasks rescheduled
on the others; a task that Dask runs twice writes its rows twice, and the reader keeps one row
per key (:func:`~hierbal_cli.sweep.results.read_results`).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import signal
import socket
import time
import zlib
from collections import ChainMap
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import dask
from distributed import Client, LocalCluster, WorkerPlugin, get_worker, wait

from hierbal_cli.base.stamp import MAX_MANIFEST_BYTES, JsonFileError, read_json_file

from .. import __version__
from ..arguments import shown
from ..errors import HierbalError, ResultsWriteError, SweepError
from ..io.files import atomic_write_bytes, write_json
from .results import RESULTS, check_writable, clear_partial, read_results, write_part
from .runner import TaskRunner
from .tasks import BisectState, Chain, Plan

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


#: Dask event topic on which a worker that cannot run the study says why.
REFUSAL_TOPIC = "hierbal-sweep-refused"
#: s of runs per Dask task (a batch of grid runs): the scheduler's ~2 ms per task is then 0.2 %.
TASK_SECONDS = 1.0
#: The largest batch of grid runs per task.
MAX_BATCH = 256
#: Tasks in flight per worker (one running, the next ones ready).
WINDOW_PER_WORKER = 2
#: s between two looks at the cluster (workers that joined, refused or left) while waiting.
POLL_SECONDS = 1.0
#: s that a cluster with workers but none able to run the study is waited for.
NO_WORKER_GRACE_SECONDS = 30.0


class RunnerPlugin(WorkerPlugin):
    """Gives each worker its :class:`TaskRunner` (model and library loaded once per process,
    also on a worker that joins or restarts later) and the Dask resource :attr:`name` that the
    sweep's tasks require — only if the worker can run the study: a worker whose model, library
    or access to the output folder fails keeps the reason in :attr:`error`, logs it on
    :data:`REFUSAL_TOPIC` and takes no task. Named after the model hash, build folder and output
    folder: registering it again is a no-op."""

    idempotent = True

    def __init__(
        self,
        model: str,
        build_dir: str | None,
        model_hash: str,
        out_dir: str = "",
        runner_class: Callable[..., TaskRunner] = TaskRunner,
    ):
        self.model, self.build_dir, self.model_hash = model, build_dir, model_hash
        self.runner_class = runner_class
        self.out_dir = out_dir
        where = zlib.crc32(f"{build_dir}|{out_dir}".encode())
        self.name = f"hierbal-sweep-{model_hash[:16]}-{where:08x}"
        self.runner: TaskRunner | None = None
        self.error = ""

    async def setup(self, worker) -> None:
        with contextlib.suppress(ValueError):  # not the main thread: the nanny's signals rule
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the client's to handle
        try:
            self.runner = self.runner_class(self.model, self.build_dir, self.model_hash)
            if self.out_dir:
                check_writable(Path(self.out_dir))
        except HierbalError as exc:
            self.error = str(exc)
        except Exception as exc:  # noqa: BLE001 - any reason a worker cannot run is reported
            self.error = f"{type(exc).__name__}: {exc}"
        if self.error:
            self.runner = None
            worker.log_event(REFUSAL_TOPIC, {"worker": worker.address, "error": self.error})
        # none of the resource where the study cannot run (also a worker that could before)
        await worker.set_resources(**{self.name: 0 if self.error else worker.state.nthreads})


def register_runner(
    client: Client,
    model: str,
    build_dir,
    model_hash: str,
    out_dir="",
    runner_class: Callable[..., TaskRunner] = TaskRunner,
) -> RunnerPlugin:
    """Register the :class:`RunnerPlugin` of the model on every worker of ``client``'s cluster
    (and every worker that joins later); what each worker said is :func:`worker_states`'s."""
    plugin = RunnerPlugin(
        model, None if build_dir is None else str(build_dir), model_hash, str(out_dir), runner_class
    )
    client.register_plugin(plugin, name=plugin.name)
    return plugin


def _plugin_error(name: str, dask_worker=None) -> str:
    plugin = dask_worker.plugins.get(name)
    return "the plugin is not set up yet" if plugin is None else plugin.error


def worker_states(client: Client, plugin: str) -> tuple[list[str], dict[str, str]]:
    """(workers that can run, {worker: why not}) among the workers connected now."""
    errors = client.run(_plugin_error, plugin, on_error="return")
    ready = [w for w, e in errors.items() if e == ""]
    refused = {w: (e if isinstance(e, str) else repr(e)) for w, e in errors.items() if e != ""}
    return ready, refused


def _runner(plugin: str) -> TaskRunner:
    runner = getattr(get_worker().plugins[plugin], "runner", None)
    if runner is None:  # the resource keeps such a worker from taking tasks: a guard only
        raise SweepError(f"worker {get_worker().address} cannot run the study")
    return runner


def _store(out_dir: str, rows: list[dict]):
    """Write a task's ``rows`` as one part file; return (key, fell, error, wall time [s]) per run,
    or the :class:`~hierbal_cli.errors.ResultsWriteError` of a part that could not be written (a
    value, not an exception: a full disk is an outcome the client stops on, not a task for the
    worker to log as failed)."""
    try:
        write_part(out_dir, rows)
    except ResultsWriteError as exc:
        return exc
    return [(r["key"], bool(r["fell"]), r["error"], float(r["wall_time_s"])) for r in rows]


def run_batch(plugin: str, out_dir: str, tasks) -> list[tuple[str, bool, str, float]]:
    """A Dask task: the runs of ``tasks``, their rows written as one part file into
    ``out_dir``; returns (key, fell, error, wall time [s]) per run."""
    runner = _runner(plugin)
    return _store(out_dir, [runner.run(t) for t in tasks])


def run_chain(plugin: str, out_dir: str, chain, state: BisectState) -> list[tuple]:
    """A Dask task: the runs of ``chain`` from ``state`` to its last step (each tries the
    midpoint of the bracket the previous ones left), written as one part file into ``out_dir``."""
    runner = _runner(plugin)
    rows = []
    while state.step < chain.steps:
        row, state = runner.bisect_step(chain, state)
        rows.append(row)
    return _store(out_dir, rows)


def run_nodes(plugin: str, out_dir: str, nodes) -> list[tuple]:
    """A Dask task: the coarse-grid runs ``nodes`` ((chain, state) each, independent runs of
    the states a chain's first steps could reach), written as one part file into ``out_dir``."""
    runner = _runner(plugin)
    return _store(out_dir, [runner.bisect_step(chain, state)[0] for chain, state in nodes])


def scheduler_file_address(path) -> str:
    """The scheduler address in a ``dask scheduler --scheduler-file`` JSON file."""
    path = Path(path)
    try:
        info = read_json_file(path, MAX_MANIFEST_BYTES)
    except JsonFileError as why:
        raise SweepError(
            f"--scheduler-file {path}: {why}: give the file that `dask scheduler "
            "--scheduler-file` wrote"
        ) from None
    if not isinstance(info, dict) or not isinstance(info.get("address"), str):
        raise SweepError(
            f"--scheduler-file {path} names no scheduler address: give the file that "
            "`dask scheduler --scheduler-file` wrote"
        )
    return info["address"]


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the local cluster starts its processes: they inherit it, so Ctrl-C
    reaches the client alone (which stops the cluster) instead of printing a traceback per
    worker process."""
    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def open_client(
    scheduler: str | None = None,
    workers: int | None = None,
    dashboard: str = ":0",
    scheduler_file=None,
):
    """A Dask client: on the scheduler at ``scheduler`` (``tcp://host:8786``) or named by
    ``scheduler_file``, else on a new ``LocalCluster`` of ``workers`` single-threaded processes
    (default: one per core, with :data:`THREAD_ENV` and :data:`WORKER_CONFIG`), closed on exit."""
    if scheduler_file is not None:
        scheduler = scheduler_file_address(scheduler_file)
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
    with contextlib.ExitStack() as stack:
        stack.enter_context(dask.config.set(WORKER_CONFIG))
        with _sigint_ignored():
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=dashboard,
                    env=THREAD_ENV,
                    silence_logs=logging.ERROR,
                )
            )
        client = stack.enter_context(Client(cluster))
        yield client


#: The lock file of an output folder, held (``flock``) by the sweep that writes into it.
LOCK = ".sweep.lock"


@contextlib.contextmanager
def output_lock(out_dir: Path):
    """Hold ``out_dir`` for one sweep, from the check of its results to its report: a second
    sweep into the same folder (the same study or another) is refused while this one runs. The
    folder is created if needed (and removed again on the way out if nothing but the lock went
    into it). An ``flock`` is released by the kernel when the process dies, so a killed sweep
    leaves no stale lock."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"--out {out_dir} is a file: give a folder")
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(out_dir / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise SweepError(
            f"cannot create {out_dir / LOCK} ({exc.strerror}): choose another --out"
        ) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.read(fd, 200).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise SweepError(
            f"{out_dir} is in use by another sweep ({holder}): wait for it to end or choose "
            "another --out"
        ) from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        yield out_dir
    finally:
        if created and {p.name for p in out_dir.iterdir()} == {LOCK}:
            with contextlib.suppress(OSError):
                os.unlink(out_dir / LOCK)
                out_dir.rmdir()
        os.close(fd)


def prepare_output(
    out_dir: Path | str, plan: Plan, model_hash: str, resume: bool
) -> dict[str, bool]:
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


def stored_text(out_dir: Path, runs: int) -> str:
    """What is kept of a sweep stopped by a write that failed: the ``runs`` stored."""
    where = Path(out_dir) / RESULTS
    if not runs:
        return f"no run is stored in {where} yet"
    return f"the {runs} runs stored in {where} are kept (one part file per finished task)"


def _start_output(out_dir: Path, plan: Plan, model_hash: str, stored) -> None:
    """Create ``out_dir`` with ``study.json`` (the parsed study, its hash, the model hash, the
    hierbal version) and a copy of the study file; remove a killed writer's temporary files."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(
            f"cannot create {out_dir} ({exc.strerror}): choose another --out"
        ) from None
    clear_partial(out_dir)
    try:
        (out_dir / RESULTS).mkdir(exist_ok=True)
    except OSError as exc:
        raise SweepError(
            f"cannot create {out_dir / RESULTS} ({exc.strerror}): choose another --out"
        ) from None
    doc = {
        "study": plan.study.as_dict(),
        "study_hash": plan.study.hash,
        "model_hash": model_hash,
        "hierbal_version": __version__,
        "runs": plan.total,
    }
    for name in ("study.json", "study.toml"):
        try:
            if name == "study.json":
                write_json(out_dir / name, doc)
            elif plan.study.source and Path(plan.study.source).is_file():
                atomic_write_bytes(out_dir / name, Path(plan.study.source).read_bytes())
        except OSError as exc:
            raise SweepError(
                f"cannot write {out_dir / name} ({exc.strerror or exc}): no run started; "
                f"{stored_text(out_dir, len(stored))}: free space or choose another --out"
            ) from None


@dataclass
class SweepRun:
    """What :func:`run_plan` did: runs done now, skipped (stored before), failed (with why), the
    Dask tasks it took, the workers that refused the study (with why), and the most and the
    mean (over the sweep's time) of its tasks in flight (submitted, not finished)."""

    total: int
    done: int = 0
    skipped: int = 0
    failures: list[str] = field(default_factory=list)
    failed_runs: int = 0
    wall_time_s: float = 0.0
    workers: int = 0
    tasks: int = 0
    refused: dict[str, str] = field(default_factory=dict)
    peak_in_flight: int = 0
    mean_in_flight: float = 0.0


class _Units:
    """The Dask tasks still to run, made lazily: :meth:`next` gives (function, arguments, runs,
    key) or None when nothing can be submitted before more results are in.

    A plain chain is replayed from its stored runs and its rest is one task. A chain with a
    coarse grid first has the runs of its grid that are not stored batched with those of the
    next chains; it waits until the runs of its first ``levels`` steps are known (stored, or
    reported by :meth:`record`), and its rest is then one task, submitted before any further
    batch of grid runs (it is on the study's critical path). Grid runs not stored go in batches
    of ``size()`` runs (asked for anew before each batch)."""

    def __init__(self, plan: Plan, stored: dict[str, bool], size):
        self.plan, self.stored, self.size = plan, stored, size
        self.waiting: dict[str, Chain] = {}  # chains whose coarse grid is not all known yet
        self.watched: set[str] = set()  # the keys of their grid runs
        self.outcomes: dict[str, bool] = {}  # those of them reported in this sweep
        self._source = self._generate()
        self.exhausted = False
        self._changed = False  # a chain may be ready: outcomes or chains came in since a look

    def record(self, results) -> None:
        """Keep the outcomes of the waiting chains' grid runs among ``results`` (key, fell, ...)."""
        for key, fell, *_ in results:
            if key in self.watched:
                self.outcomes[key] = bool(fell)
                self._changed = True

    def next(self):
        while True:
            unit = self._ready()
            if unit is not None or self.exhausted:
                return unit
            item = next(self._source, None)
            if item is None:
                self.exhausted = True
            elif isinstance(item, Chain):
                self.waiting[item.id] = item
                self.watched.update(item.task(st).key for st in item.coarse_states())
                self._changed = True
            else:
                return item

    def _ready(self):
        """The rest of the first waiting chain whose grid runs are known (chains with nothing
        left are dropped on the way); None if there is none."""
        if not self._changed:
            return None
        for cid, chain in list(self.waiting.items()):
            unit = self._resume_chain(chain)
            if unit is False:
                continue
            del self.waiting[cid]
            for st in chain.coarse_states():
                key = chain.task(st).key
                self.watched.discard(key)
                self.outcomes.pop(key, None)
            if unit is not None:
                return unit
        self._changed = False
        return None

    def blocked(self) -> list[Chain]:
        """Once nothing is in flight and :meth:`next` gives None: the chains that wait for
        grid runs that failed (dropped: they cannot go on)."""
        chains = list(self.waiting.values())
        self.waiting.clear()
        self.watched.clear()
        self.outcomes.clear()
        return chains

    def _resume_chain(self, chain: Chain):
        """The task of the rest of ``chain``, None when nothing is left of it, False while the
        runs of its coarse grid are not all known."""
        known = ChainMap(self.outcomes, self.stored)
        state = chain.replay(known)
        if state.step < chain.levels:
            return False
        if state.step >= chain.steps:
            return None
        return run_chain, (chain, state), chain.steps - state.step, f"chain-{chain.id}"

    def _generate(self):
        """Units of the plan in order, and (for coarse grids) each chain once its grid runs are
        in a unit given before."""
        batch: list = []
        for chain in self.plan.chains:
            if not chain.levels:
                state = chain.replay(self.stored)
                if state.step < chain.steps:
                    yield run_chain, (chain, state), chain.steps - state.step, f"chain-{chain.id}"
                continue
            yield chain  # waits before any of its grid runs is submitted
            for st in chain.coarse_states():
                if chain.task(st).key in self.stored:
                    continue
                batch.append((chain, st))
                if len(batch) >= self.size():
                    c, first = batch[0]
                    yield run_nodes, (tuple(batch),), len(batch), f"nodes-{c.task(first).key}"
                    batch = []
        if batch:
            c, first = batch[0]
            yield run_nodes, (tuple(batch),), len(batch), f"nodes-{c.task(first).key}"
            batch = []
        for task in self.plan.tasks:
            if self.stored and task.key in self.stored:
                continue
            batch.append(task)
            if len(batch) >= self.size():
                yield run_batch, (tuple(batch),), len(batch), f"batch-{batch[0].key}"
                batch = []
        if batch:
            yield run_batch, (tuple(batch),), len(batch), f"batch-{batch[0].key}"


class _Cluster:
    """What the client knows of the cluster's workers: which can run (they hold the plugin's
    resource), which refused (their events) and since when none can run."""

    def __init__(self, client: Client, plugin: str, on_warning):
        self.client, self.plugin, self.warn = client, plugin, on_warning or (lambda _text: None)
        self.refused: dict[str, str] = {}
        self.ready: list[str] = []
        self.workers: list[str] = []
        self._events = 0
        self._none_since: float | None = None
        self._waiting_told = False

    def look(self) -> None:
        """Update from the scheduler; raise a SweepError when no worker can run the study."""
        events = self.client.get_events(REFUSAL_TOPIC)
        for _, msg in events[self._events :]:
            if msg["worker"] not in self.refused:
                self.refused[msg["worker"]] = msg["error"]
                self.warn(
                    f"worker {msg['worker']} cannot run the study ({msg['error']}): it takes no "
                    "task, the others run them"
                )
        self._events = len(events)
        info = self.client.scheduler_info(n_workers=-1)["workers"]
        self.workers = list(info)
        self.ready = [
            a for a, w in info.items() if (w.get("resources") or {}).get(self.plugin, 0) > 0
        ]
        if self.ready:
            self._none_since = None
            return
        if not self.workers:
            if not self._waiting_told:
                self.warn("no Dask worker is connected: waiting for workers")
                self._waiting_told = True
            return
        now = time.monotonic()
        self._none_since = self._none_since or now
        if all(w in self.refused for w in self.workers) or (
            now - self._none_since > NO_WORKER_GRACE_SECONDS
        ):
            why = "; ".join(f"worker {w}: {e}" for w, e in self.refused.items()) or (
                f"no worker set the study up within {NO_WORKER_GRACE_SECONDS:g} s"
            )
            raise SweepError(
                f"no Dask worker can run the study ({why}): give every worker the same hierbal, "
                "model files and build, and the output folder at the same path"
            )


def _batch_size(mean_run_s: float | None, remaining: int, workers: int) -> int:
    """Runs per grid task: :data:`TASK_SECONDS` of runs at the mean run time measured so far
    (one run until a run was measured), at most a share of the remaining runs that leaves every
    worker :data:`WINDOW_PER_WORKER` tasks."""
    if not mean_run_s:
        return 1
    n = int(TASK_SECONDS / max(mean_run_s, 1e-6))
    share = remaining // (WINDOW_PER_WORKER * max(workers, 1))
    return max(1, min(n, MAX_BATCH, share))


def run_plan(
    plan: Plan,
    out_dir: Path | str,
    client: Client,
    model_hash: str,
    stored: dict[str, bool],
    build_dir=None,
    on_progress=None,
    on_task=None,
    on_warning=None,
    batch: int | None = None,
    runner_class: Callable[..., TaskRunner] = TaskRunner,
) -> SweepRun:
    """Run the plan's runs that are not ``stored`` (:func:`prepare_output`) on ``client``'s
    cluster; each task writes its rows into ``out_dir`` itself.

    ``on_progress(done, total, failed)`` after each task (and once at the start);
    ``on_task(results)`` with each finished task's (key, fell, error, wall time) per run;
    ``on_warning(text)`` for a worker that refused the study or a cluster without workers.
    ``batch``: runs per grid task (default: sized from the measured run time); ``runner_class``:
    what makes the runs on each worker (a stand-in that only sleeps measures the scheduling of a
    study on many workers, :mod:`hierbal_cli.perf.bisect_bench`). Failed tasks (an
    exception other than a fall, a task that killed workers repeatedly) are reported in
    :attr:`SweepRun.failures`, not raised; a cluster where no worker can run the study raises.
    """
    out_dir = Path(out_dir).resolve()
    _start_output(out_dir, plan, model_hash, stored)
    plugin = register_runner(
        client, plan.study.model, build_dir, model_hash, out_dir / RESULTS, runner_class
    )
    cluster = _Cluster(client, plugin.name, on_warning)
    run = SweepRun(total=plan.total, skipped=len(stored))
    try:
        ready, refused = worker_states(client, plugin.name)
        for w, why in refused.items():
            if w not in cluster.refused:
                cluster.refused[w] = why
                cluster.warn(f"worker {w} cannot run the study ({why}): it takes no task")
        cluster.look()
    except SweepError:
        client.unregister_worker_plugin(plugin.name)
        raise
    t0 = time.perf_counter()
    submitted = run.skipped
    run_times: list[float] = []

    def size() -> int:
        if batch:
            return batch
        mean = sum(run_times) / len(run_times) if run_times else None
        return _batch_size(mean, run.total - submitted, len(cluster.ready))

    units = _Units(plan, stored, size)
    in_flight: dict = {}

    def top_up() -> None:
        nonlocal submitted
        while len(in_flight) < WINDOW_PER_WORKER * max(1, len(cluster.ready)):
            unit = units.next()
            if unit is None:
                return
            fn, args, runs, key = unit
            fut = client.submit(
                fn,
                plugin.name,
                str(out_dir),
                *args,
                key=key,
                pure=False,
                resources={plugin.name: 1},
            )
            in_flight[fut] = runs
            submitted += runs
            run.tasks += 1
            run.peak_in_flight = max(run.peak_in_flight, len(in_flight))

    if on_progress:
        on_progress(run.skipped, run.total, 0)
    last_look = last_count = t0_in_flight = time.monotonic()
    in_flight_s = 0.0  # the integral of the tasks in flight over the sweep's time [s]
    try:
        top_up()
        while in_flight:
            try:
                finished = wait(
                    list(in_flight), timeout=POLL_SECONDS, return_when="FIRST_COMPLETED"
                ).done
            except TimeoutError:
                finished = set()
            now = time.monotonic()
            in_flight_s += len(in_flight) * (now - last_count)
            last_count = now
            for fut in finished:
                runs = in_flight.pop(fut)
                if fut.status != "finished":
                    run.failures.append(f"{fut.key}: {fut.exception()!r}")
                    run.failed_runs += runs
                elif isinstance(results := fut.result(), ResultsWriteError):  # a full disk
                    raise SweepError(
                        f"{results}; {stored_text(out_dir, run.skipped + run.done)}: free space "
                        "and run again with --resume"
                    )
                else:
                    run.done += len(results)
                    run_times.extend(r[3] for r in results)
                    units.record(results)
                    if on_task:
                        on_task(results)
                fut.release()
                if on_progress:
                    on_progress(run.skipped + run.done, run.total, run.failed_runs)
            if not finished or time.monotonic() - last_look >= POLL_SECONDS:
                cluster.look()
                last_look = time.monotonic()
            top_up()
            if not in_flight:
                for chain in units.blocked():  # its grid runs failed: the rest cannot run
                    run.failed_runs += chain.steps - chain.levels
    finally:
        if in_flight:
            client.cancel(list(in_flight))
        run.wall_time_s = time.perf_counter() - t0
        run.mean_in_flight = in_flight_s / max(time.monotonic() - t0_in_flight, 1e-9)
        run.workers = len(cluster.ready)
        run.refused = dict(cluster.refused)
        with contextlib.suppress(Exception):  # a long-lived cluster keeps no runner per sweep
            client.unregister_worker_plugin(plugin.name)
    return run
