"""``hierbal experiments``: all five experiments × the model's controllers, plots and the findings
report."""

from __future__ import annotations

from pathlib import Path

import click

from ..io.files import OutputPlan, write_bytes, write_json
from ..io.plots import plot_results
from ..io.recording import LiveRun, load_visual, record_runs
from ..io.report import report_json, report_text
from ..io.rerun_sinks import start_viewer
from ..model import load_model, workspace
from ..runtime import GeneratedLibrary
from ..sim import EXPERIMENTS
from ..sim.campaign import run_campaign
from .options import (
    FiniteFloat,
    NonEmptyPath,
    build_dir_option,
    check_outputs,
    format_option,
    hierarchies_option,
    model_hierarchies,
    model_option,
    plant_options,
    progress_runner,
    rerun_targets,
    sim_options,
    translucent_option,
    viewer_options,
)


@click.command("experiments")
@model_option
@build_dir_option
@click.option(
    "--out",
    "out_dir",
    type=NonEmptyPath(file_okay=False, path_type=Path),
    required=True,
    help="Output folder (created if missing): plots, report.md, report.json.",
)
@plant_options
@click.option(
    "--duration-scale",
    type=FiniteFloat(0.01, 1.0),
    default=1.0,
    show_default=True,
    help="Shorten every run by this factor (profiles compressed); 1 = the paper's lengths.",
)
@click.option(
    "--experiment",
    "-e",
    "only",
    multiple=True,
    type=click.Choice(list(EXPERIMENTS)),
    help="Run only these experiments (repeatable; default all five).",
)
@hierarchies_option
@click.option(
    "--rrd/--no-rrd",
    default=False,
    show_default=True,
    help="Also write one Rerun recording per experiment into --out, the controllers side by side.",
)
@viewer_options
@translucent_option
@format_option
@click.pass_context
def command(
    ctx,
    model,
    build_dir,
    out_dir,
    plant,
    backend,
    substeps,
    viscous_friction,
    coulomb_friction,
    mass_scale,
    duration_scale,
    only,
    hierarchies,
    rrd,
    spawn,
    connect,
    translucent,
    fig_format,
):
    """Run the paper's five experiments for the model's controllers (its hierarchies, or those of
    -H); write figures like Figs. 3–7 and a report of each finding with the measured figures. With ``--plant mujoco`` the rigid plant's
    runs are made too and both reported side by side. With --spawn or --connect each run is
    streamed to a viewer while it runs, then each experiment's runs side by side. Exits 1 if
    a run fails or the robot falls.

    Every file is checked before the first run and staged beside its place during the runs; they
    are all put in place at the end (the folder created then), or none if the command is stopped.
    """
    plants = [plant] if plant == "rigid" else [plant, "rigid"]
    names = list(dict.fromkeys(only)) or list(EXPERIMENTS)
    files = experiment_files(names, plants, plant, rrd, fig_format)
    plan = OutputPlan()
    targets = dict(zip(files, plan.add_folder(out_dir, "--out", files)))
    live = rerun_targets(None, spawn, connect)
    robot = load_model(model)
    hierarchies = model_hierarchies(robot, hierarchies)
    ws = workspace(robot, build_dir)
    check_outputs(plan, robot, ws)
    lib = GeneratedLibrary(robot, ws=ws)
    quiet = ctx.obj.get("quiet", False)
    visual = (
        load_visual(robot) if rrd or live.live else None
    )  # meshes loaded once for all recordings
    opacity = 0.45 if translucent else 1.0
    start_viewer(live)
    figures: dict[tuple[str, str], str] = {}
    options = {
        "viscous_friction": viscous_friction,
        "coulomb_friction": coulomb_friction,
        "mass_scale": mass_scale,
        "substeps": substeps,
        "duration_scale": duration_scale,
    }
    with plan.staged() as stage:

        def on_experiment(pl, name, runs):
            stem = name if pl == plant else f"{name}_{pl}"
            figures[(pl, name)] = f"{stem}.{fig_format}"
            plot_results(stage.path(targets[figures[(pl, name)]]), robot, runs, fmt=fig_format)
            if rrd or live.live:
                record_runs(
                    live.with_rrd(stage.path(targets[f"{stem}.rrd"]) if rrd else None),
                    robot,
                    runs,
                    visual=visual,
                    opacity=opacity,
                )

        def live_for(name, hierarchy, opts):
            return LiveRun(
                live, robot, name, hierarchy, opts.as_dict(), visual=visual, opacity=opacity
            )

        opts = sim_options(plant, backend, substeps, viscous_friction, coulomb_friction, mass_scale)
        camp = run_campaign(
            robot,
            lib,
            names,
            plants,
            opts,
            duration_scale,
            hierarchies=hierarchies,
            progress_for=lambda label: progress_runner(label, quiet),
            on_experiment=on_experiment,
            live_for=live_for if live.live else None,
        )
        text = report_text(robot, camp, backend, options, figures)
        write_bytes(stage.path(targets["report.md"]), text.encode())
        write_json(
            stage.path(targets["report.json"]), report_json(robot, camp, backend, options, figures)
        )
        stage.commit()
    if not quiet:
        click.echo(text)
    if camp.failures:
        click.echo("Error: " + "; ".join(camp.failures), err=True)
        ctx.exit(1)


def experiment_files(
    names: list[str], plants: list[str], main_plant: str, rrd: bool, fig_format: str
) -> list[str]:
    """The files ``hierbal experiments`` writes into its folder: a figure (and a recording) per
    experiment and plant (the second plant's with a ``_<plant>`` suffix), and the report."""
    files = []
    for pl in plants:
        for name in names:
            stem = name if pl == main_plant else f"{name}_{pl}"
            files += [f"{stem}.{fig_format}"] + ([f"{stem}.rrd"] if rrd else [])
    return files + ["report.md", "report.json"]
