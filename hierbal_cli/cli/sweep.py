"""``hierbal sweep``: a robustness study (pushes, model error, gains) on Dask distributed."""

from __future__ import annotations

import contextlib
import sys
import time
from pathlib import Path

import click

from .. import __version__
from ..errors import SweepError
from ..io.files import OutputPlan
from ..model import workspace
from ..sweep import (
    SweepRun,
    TaskRunner,
    build_plan,
    load_study,
    open_client,
    output_lock,
    prepare_output,
    read_results,
    run_plan,
    standing_bound,
    write_report,
)
from ..sweep.execute import scheduler_file_address
from .options import NonEmptyPath, build_dir_option, check_outputs, dask_logging, int_range

#: s between two progress lines when standard error is not a terminal (a batch log).
PROGRESS_LINE_SECONDS = 5.0


def _eta(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


@contextlib.contextmanager
def _progress(label: str, quiet: bool, interval: float | None = None):
    """A ``progress(done, total, failed)`` callback: on a terminal a Click bar of the runs still
    to do (done/total, ETA); otherwise (a batch log: SLURM, ``nohup``) one line every
    ``interval`` seconds (:data:`PROGRESS_LINE_SECONDS`) and at the end, with done/total, the
    failed runs, the rate and the ETA. None when quiet."""
    if quiet:
        yield None
        return
    if interval is None and sys.stderr.isatty():
        with _progress_bar(label) as bar:
            yield bar
        return
    every = PROGRESS_LINE_SECONDS if interval is None else interval
    state: dict = {"t0": None, "first": 0, "next": 0.0, "last": None}

    def line(done, total, failed) -> None:
        now = time.monotonic()
        made = done - state["first"]
        rate = made / max(now - state["t0"], 1e-9)
        left = total - done - failed
        eta = f", ETA {_eta(left / rate)}" if rate > 0 and left > 0 else ""
        click.echo(
            f"{label}: {done}/{total} runs, {failed} failed, {rate:.2f} runs/s{eta}", err=True
        )

    def progress(done, total, failed=0):
        now = time.monotonic()
        if state["t0"] is None:
            state.update(t0=now, first=done, next=now + every)
            line(done, total, failed)
        elif now >= state["next"]:
            state["next"] = now + every
            line(done, total, failed)
        state["last"] = (done, total, failed)

    try:
        yield progress
    finally:
        if state["last"] is not None:
            line(*state["last"])


@contextlib.contextmanager
def _progress_bar(label: str):
    state: dict = {"bar": None, "first": None, "last": 0}

    def progress(done, total, failed=0):
        if state["bar"] is None:
            state["first"] = done
            state["bar"] = click.progressbar(
                length=max(total - done, 1),
                label=label,
                show_pos=True,
                show_eta=True,
                file=sys.stderr,
            )
            state["bar"].__enter__()
        n = done + failed - state["first"]
        state["bar"].update(n - state["last"])
        state["last"] = n

    try:
        yield progress
    finally:
        if state["bar"] is not None:
            state["bar"].__exit__(None, None, None)


@click.command("sweep")
@click.argument(
    "study_path", metavar="STUDY.toml", type=NonEmptyPath(dir_okay=False, path_type=Path)
)
@click.option(
    "--out",
    "out_dir",
    type=NonEmptyPath(file_okay=False, path_type=Path),
    required=True,
    help="Results folder: results/ (Parquet, one row per run), report.md, plots, worst.rrd.",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="Run on an existing Dask cluster (tcp://host:8786); default: a local cluster.",
)
@click.option(
    "--scheduler-file",
    type=NonEmptyPath(dir_okay=False, path_type=Path),
    default=None,
    help="Run on the Dask cluster whose scheduler wrote this file (dask scheduler "
    "--scheduler-file, dask-jobqueue, a shared home on SLURM).",
)
@click.option(
    "--workers",
    type=int_range(1, 256),
    default=None,
    help="Worker processes of the local cluster, 1 to 256 (default: one per core).",
)
@click.option(
    "--resume", is_flag=True, help="Continue the results in --out: skip the runs stored there."
)
@build_dir_option
@click.pass_context
def command(ctx, study_path, out_dir, scheduler, scheduler_file, workers, resume, build_dir):
    """Run the study in STUDY.toml: one closed-loop run per point of its axes (grids, seeded random
    samples, bisections), each row written to --out as it finishes, then the report.

    A bad study file is refused before anything starts. A stopped run keeps what it wrote;
    --resume runs only what is missing. One sweep at a time writes into a folder.
    """
    if scheduler and scheduler_file:
        raise SweepError("--scheduler and --scheduler-file both name a scheduler: give one")
    if (scheduler or scheduler_file) and workers:
        raise SweepError(
            "--workers sizes the local cluster; with --scheduler the cluster's own workers "
            "run the study: give one of the two"
        )
    if scheduler_file is not None:  # its address, before anything starts
        scheduler, scheduler_file = scheduler_file_address(scheduler_file), None
    outputs = OutputPlan(inputs=[study_path])
    outputs.add_folder(out_dir, "--out", ["study.json", "study.toml", "report.md", "report.json"])
    dask_logging()
    study = load_study(study_path)
    runner = TaskRunner(study.model, build_dir)  # the model and library, checked before any start
    check_outputs(outputs, runner.robot, workspace(runner.robot, build_dir))
    plan = build_plan(study, runner.robot)
    runner.check_gains(plan)
    quiet = ctx.obj.get("quiet", False)

    def say(text: str) -> None:
        if not quiet:
            click.echo(text, err=True)

    with output_lock(out_dir):
        stored = prepare_output(out_dir, plan, runner.model_hash, resume)
        if len(stored) >= plan.total:
            say(f"{plan.total} runs, all stored in {out_dir}: nothing left to run")
            run = SweepRun(total=plan.total, skipped=len(stored))
        else:
            run = _run(
                plan,
                out_dir,
                runner,
                stored,
                build_dir,
                scheduler,
                scheduler_file,
                workers,
                say,
                quiet,
            )
        info = {
            "model_hash": runner.model_hash,
            "hierbal_version": __version__,
            "wall_time_s": run.wall_time_s,
            "workers": run.workers,
            "dask_tasks": run.tasks,
            "dask_tasks_in_flight": {"most": run.peak_in_flight, "mean": run.mean_in_flight},
            "runs_done": run.done,
            "runs_skipped": run.skipped,
            "failures": run.failures,
            "workers_refused": run.refused,
        }
        report = write_report(
            out_dir, plan, read_results(out_dir), info, standing_bound(runner.robot), runner
        )
    if not quiet:
        click.echo(
            f"{run.done} runs in {run.wall_time_s:.1f} s ({run.skipped} stored before); report {report}"
        )
    if run.failures:
        raise SweepError(
            f"{run.failed_runs} runs failed in {len(run.failures)} tasks (first: "
            f"{run.failures[0]}): fix the cause and run again with --resume"
        )


def _run(plan, out_dir, runner, stored, build_dir, scheduler, scheduler_file, workers, say, quiet):
    with open_client(scheduler, workers, scheduler_file=scheduler_file) as client:
        n = len(client.scheduler_info(n_workers=-1)["workers"])
        try:
            link = client.dashboard_link or "(none)"
        except KeyError:  # a scheduler started with --no-dashboard
            link = "(none)"
        say(f"{plan.total} runs ({len(stored)} stored) on {n} Dask workers; dashboard {link}")
        with _progress(f"sweep {plan.study.name}", quiet) as progress:
            return run_plan(
                plan,
                out_dir,
                client,
                runner.model_hash,
                stored,
                build_dir,
                on_progress=progress,
                on_warning=say,
            )
