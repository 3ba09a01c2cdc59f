"""``hierbal simulate``: one of the paper's experiments in closed loop with one controller."""

from __future__ import annotations

from pathlib import Path

import click

from ..io.files import OutputPlan, write_json
from ..io.plots import FORMATS, plot_results
from ..io.quantities import COUNTERS, quantities
from ..io.recording import LiveRun, load_visual, record_runs
from ..io.rerun_sinks import RerunTargets, start_viewer
from ..io.timeseries import write_timeseries
from ..model import load_model, workspace
from ..runtime import GeneratedLibrary
from ..sim import MAX_DURATION, get_experiment, parse_push, run_simulation
from .options import (
    FiniteFloat,
    NonEmptyPath,
    build_dir_option,
    check_outputs,
    experiment_choice,
    hierarchy_option,
    json_option,
    model_hierarchy,
    model_option,
    plant_options,
    progress_runner,
    rerun_targets,
    sim_options,
    translucent_option,
    viewer_options,
)


@click.command("simulate")
@model_option
@build_dir_option
@click.option(
    "--experiment",
    "-e",
    type=experiment_choice,
    required=True,
    help="Experiment of Sec. III (Figs. 3-7), or stand (no command).",
)
@hierarchy_option
@plant_options
@click.option(
    "--duration",
    type=FiniteFloat(0.01, MAX_DURATION, " s"),
    default=None,
    help=f"Simulated time [s], 0.01 to {MAX_DURATION:g} (default: the experiment's full length; "
    "shorter runs compress the profile).",
)
@click.option(
    "--inject-nan",
    "inject_nan_at",
    type=FiniteFloat(0.0, MAX_DURATION, " s"),
    default=None,
    hidden=True,
    help="Corrupt the measured state with NaN at this time (sensor-fault test).",
)
@click.option(
    "--push",
    "push_specs",
    multiple=True,
    metavar="FRAME,FX,FY,FZ,T0,DURATION",
    help="An external force [N, world axes] on a frame of the model from T0 for DURATION [s], "
    "added to the experiment's loads (repeatable), e.g. base_link,150,0,0,1.0,0.1.",
)
@json_option
@click.option(
    "--timeseries",
    type=NonEmptyPath(path_type=Path),
    default=None,
    help="Write the time series (.csv or .parquet).",
)
@click.option(
    "--rrd", type=NonEmptyPath(path_type=Path), default=None, help="Write a Rerun recording (.rrd)."
)
@viewer_options
@translucent_option
@click.option(
    "--plot",
    type=NonEmptyPath(path_type=Path),
    default=None,
    help="Write a figure of the evaluated errors (.png, .svg or .pdf).",
)
@click.pass_context
def command(
    ctx,
    model,
    build_dir,
    experiment,
    hierarchy,
    plant,
    backend,
    substeps,
    viscous_friction,
    coulomb_friction,
    mass_scale,
    duration,
    inject_nan_at,
    push_specs,
    json_path,
    timeseries,
    rrd,
    spawn,
    connect,
    translucent,
    plot,
):
    """Run EXPERIMENT with one controller in closed loop and print a summary.

    Every output is checked before the run and written after it, all of them or none; an
    existing file is replaced whole. With --spawn or --connect the run is streamed to a viewer
    while the loop runs (decimated: 3D at 25 Hz, plots at 100 Hz); --rrd gets the full rates
    after the run.
    """
    plan = OutputPlan()
    out = {
        "json": plan.add(json_path, "--json", (".json",), stdout_ok=True),
        "timeseries": plan.add(timeseries, "--timeseries", (".csv", ".parquet")),
        "rrd": plan.add(rrd, "--rrd", (".rrd",)),
        "plot": plan.add(plot, "--plot", tuple(f".{f}" for f in FORMATS)),
    }
    pushes = [parse_push(text) for text in push_specs]
    targets = rerun_targets(None, spawn, connect)
    robot = load_model(model)
    hierarchy = model_hierarchy(robot, hierarchy)
    ws = workspace(robot, build_dir)
    check_outputs(plan, robot, ws)
    lib = GeneratedLibrary(robot, ws=ws)
    opts = sim_options(
        plant,
        backend,
        substeps,
        viscous_friction,
        coulomb_friction,
        mass_scale,
        duration,
        inject_nan_at,
        pushes,
    )
    quiet = ctx.obj.get("quiet", False) or (out["json"] is not None and out["json"].stdout)
    opacity = 0.45 if translucent else 1.0
    visual = (
        load_visual(robot) if out["rrd"] or targets.live else None
    )  # a mesh that fails, before the run
    start_viewer(targets)
    with progress_runner(f"{experiment} / {hierarchy}", quiet) as progress:
        if targets.live:
            with LiveRun(
                targets,
                robot,
                experiment,
                hierarchy,
                opts.as_dict(),
                visual=visual,
                opacity=opacity,
            ) as live:
                result = run_simulation(
                    robot, experiment, hierarchy, opts, lib=lib, progress=progress, monitor=live
                )
                live.finish(result)
        else:
            result = run_simulation(robot, experiment, hierarchy, opts, lib=lib, progress=progress)
    exp = get_experiment(experiment)
    if not quiet:
        print_summary(result, exp, robot)
    with plan.staged() as stage:  # all outputs or none
        if out["json"]:
            write_json(stage.path(out["json"]), result.summary())
        if out["timeseries"]:
            write_timeseries(
                stage.path(out["timeseries"]),
                result,
                robot.structure,
                fmt=out["timeseries"].path.suffix.lower(),
            )
        if out["plot"]:
            plot_results(
                stage.path(out["plot"]),
                robot,
                [result],
                f"{exp.figure}: {result.description} ({robot.name}, {result.options['plant']} plant)",
                fmt=out["plot"].path.suffix.lstrip(".").lower(),
            )
        if out["rrd"]:
            record_runs(
                RerunTargets(rrd=stage.path(out["rrd"])),
                robot,
                [result],
                visual=visual,
                opacity=opacity,
            )
        stage.commit()


def print_summary(result, exp, robot) -> None:
    """The run's errors of the model's tasks in the figures' units (mm, deg) and every counter of
    ``--json``."""
    m = result.metrics
    click.echo(f"experiment  {result.experiment} ({exp.figure}): {result.description}")
    click.echo(
        f"hierarchy   {result.hierarchy}   model {result.model}   plant {result.options['plant']}   "
        f"backend {result.options['backend']}"
    )
    click.echo(f"{'quantity':34s} {'max':>10s} {'rms':>10s} {'steady':>10s}")
    for key, q in quantities(robot.structure).items():
        if key + "_max" not in m:
            continue
        mark = " *" if exp.evaluated.startswith(key) else ""
        label = q.label + (f" ({q.columns[0]})" if key.startswith("hand") else "")
        click.echo(
            f"{label:34s} {m[key + '_max'] * q.scale:10.3f} {m[key + '_rms'] * q.scale:10.3f} "
            f"{m[key + '_steady'] * q.scale:10.3f}{mark}"
        )
    c = result.counts
    click.echo(
        ", ".join(f"{text} {c.get(key, 0)}" for key, text in COUNTERS)
        + (f", FELL at {result.time_of_fall:.3f} s" if result.fell else "")
    )
    for p in result.options.get("pushes", []):
        fx, fy, fz = p["force"]
        click.echo(
            f"push on {p['frame']}: ({fx:g}, {fy:g}, {fz:g}) N from {p['t0']:g} s for {p['duration']:g} s "
            f"({p['impulse']:.2f} Ns)"
        )
    rt = result.sim_time_s / result.wall_time_s if result.wall_time_s else float("nan")
    click.echo(
        f"simulated {result.sim_time_s:.2f} s in {result.wall_time_s:.2f} s ({rt:.1f}x real time); "
        f"* = evaluated in {exp.figure}"
    )
