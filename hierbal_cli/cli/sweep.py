"""``hierbal sweep``: a robustness study (pushes, model error, gains) on Dask distributed."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Any

import click

from .. import __version__
from ..errors import SweepError
from ..io.files import OutputPlan
from ..model import workspace
from ..sweep import (
    TaskRunner,
    build_plan,
    load_study,
    open_client,
    prepare_output,
    read_results,
    run_plan,
    standing_bound,
    write_report,
)
from .options import NonEmptyPath, build_dir_option, check_outputs, dask_logging, int_range


@contextlib.contextmanager
def _progress_bar(label: str, quiet: bool):
    """A ``progress(done, total)`` callback on a Click bar of the runs still to do (done/total,
    ETA); None when quiet."""
    if quiet:
        yield None
        return
    state: dict[str, Any] = {"bar": None, "first": None, "last": 0}

    def progress(done, total):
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
        n = done - state["first"]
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
def command(ctx, study_path, out_dir, scheduler, workers, resume, build_dir):
    """Run the study in STUDY.toml: one closed-loop run per point of its axes (grids, seeded random
    samples, bisections), each row written to --out as it finishes, then the report.

    A bad study file is refused before anything starts. A stopped run keeps what it wrote;
    --resume runs only what is missing.
    """
    if scheduler and workers:
        raise SweepError(
            "--workers sizes the local cluster; with --scheduler the cluster's own workers "
            "run the study: give one of the two"
        )
    outputs = OutputPlan(inputs=[study_path])
    outputs.add_folder(out_dir, "--out", ["study.json", "study.toml", "report.md", "report.json"])
    dask_logging()
    study = load_study(study_path)
    runner = TaskRunner(study.model, build_dir)  # the model and library, checked before any start
    check_outputs(outputs, runner.robot, workspace(runner.robot, build_dir))
    plan = build_plan(study, runner.robot)
    runner.check_gains(plan)
    stored = prepare_output(out_dir, plan, runner.model_hash, resume)
    quiet = ctx.obj.get("quiet", False)
    with open_client(scheduler, workers) as client:
        if not quiet:
            n = len(client.scheduler_info(n_workers=-1)["workers"])
            try:
                link = client.dashboard_link or "(none)"
            except KeyError:  # a scheduler started with --no-dashboard
                link = "(none)"
            click.echo(
                f"{plan.total} runs ({len(stored)} stored) on {n} Dask workers; dashboard {link}",
                err=True,
            )
        with _progress_bar(f"sweep {study.name}", quiet) as progress:
            run = run_plan(
                plan, out_dir, client, runner.model_hash, stored, build_dir, on_progress=progress
            )
    info = {
        "model_hash": runner.model_hash,
        "hierbal_version": __version__,
        "wall_time_s": run.wall_time_s,
        "workers": run.workers,
        "runs_done": run.done,
        "runs_skipped": run.skipped,
        "failures": run.failures,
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
            f"{len(run.failures)} runs failed (first: {run.failures[0]}): fix the cause and run "
            "again with --resume"
        )
