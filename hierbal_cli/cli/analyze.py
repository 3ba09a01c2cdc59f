"""``hierbal analyze``: the theory of Sec. II checked numerically on the real model."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..analysis import MAX_SAMPLES, analyze
from ..errors import AnalysisError
from ..io.files import OutputPlan, write_json
from ..io.recording import record_analysis
from ..io.rerun_sinks import start_viewer
from ..model import load_model, workspace
from ..runtime import GeneratedLibrary
from ..sim import PLANTS
from .options import (
    NonEmptyPath,
    build_dir_option,
    check_outputs,
    hierarchy_option,
    int_range,
    json_option,
    model_hierarchy,
    model_option,
    rerun_targets,
    seed_option,
    viewer_options,
)


@click.command("analyze")
@model_option
@build_dir_option
@hierarchy_option
@click.option(
    "--samples",
    "n_samples",
    type=int_range(0, MAX_SAMPLES),
    default=100,
    show_default=True,
    help=f"Random configurations around the stance (plus the stance itself), 0 to {MAX_SAMPLES}.",
)
@seed_option
@click.option(
    "--closed-loop/--no-closed-loop",
    default=True,
    show_default=True,
    help="Also run the closed-loop checks (passivity, stability, decoupling in motion).",
)
@click.option(
    "--plant",
    type=click.Choice(list(PLANTS)),
    default="rigid",
    show_default=True,
    help="Plant of the decoupling-in-motion check (energy balance and linearisation use rigid contacts).",
)
@json_option
@click.option(
    "--rrd",
    type=NonEmptyPath(path_type=Path),
    default=None,
    help="Write the coupling matrix and the energy curves as a Rerun recording.",
)
@viewer_options
@click.pass_context
def command(
    ctx,
    model,
    build_dir,
    hierarchy,
    n_samples,
    seed,
    closed_loop,
    plant,
    json_path,
    rrd,
    spawn,
    connect,
):
    """Check projectors, bases, block-diagonal Λ, the force mapping of eq. (8), the reduced dynamics
    and the closed loop on MODEL, for any hierarchy it declares (-H). Prints a table; exits 1 if a check fails, 2 on bad input. With
    --spawn or --connect the coupling matrix and energy curves go to a viewer too.

    The outputs are checked before the checks run and written after them, both or neither.
    """
    if (
        not closed_loop
        and ctx.get_parameter_source("plant") is click.core.ParameterSource.COMMANDLINE
    ):
        raise AnalysisError(
            "--plant chooses the plant of the closed-loop checks, which --no-closed-loop leaves "
            "out: give one of the two"
        )
    plan = OutputPlan()
    json_t = plan.add(json_path, "--json", (".json",), stdout_ok=True)
    rrd_t = plan.add(rrd, "--rrd", (".rrd",))
    targets = rerun_targets(None, spawn, connect)
    robot = load_model(model)
    hierarchy = model_hierarchy(robot, hierarchy)
    ws = workspace(robot, build_dir)
    check_outputs(plan, robot, ws)
    lib = GeneratedLibrary(robot, ws=ws)
    start_viewer(targets)  # once the inputs are known to be good
    rep = analyze(
        robot, lib, hierarchy, n_samples=n_samples, seed=seed, closed_loop=closed_loop, plant=plant
    )
    if not ctx.obj.get("quiet") and not (json_t is not None and json_t.stdout):
        print_report(rep, robot, hierarchy, n_samples, seed)
    n_levels = len(robot.structure.hierarchy(hierarchy).levels)
    with plan.staged() as stage:
        if json_t:
            write_json(stage.path(json_t), rep.as_dict())
        if rrd_t or targets:
            record_analysis(
                targets.with_rrd(stage.path(rrd_t) if rrd_t else None),
                rep.coupling if rep.coupling is not None else np.zeros((n_levels, n_levels)),
                rep.coupling_levels or ["-"] * n_levels,
                rep.energy_curves,
                robot.name,
                hierarchy,
            )
        stage.commit()
    if not rep.passed:
        ctx.exit(1)


def print_report(rep, robot, hierarchy, n_samples, seed) -> None:
    """The table of checks, the force mapping and the coupling matrix."""
    click.echo(
        f"model {robot.name}, hierarchy {hierarchy}, {n_samples} samples + the stance, seed {seed}"
    )
    click.echo(f"{'check':78s} {'worst':>11s} {'tol':>9s}  pass")
    for c in rep.checks:
        if c.kind == "info":
            click.echo(f"{c.name[:78]:78s} {c.worst:11.3e} {'info':>9s}  -")
            continue
        tol = f"{'>=' if c.kind == 'min' else '<='}{c.tol:.2g}"
        click.echo(f"{c.name[:78]:78s} {c.worst:11.3e} {tol:>9s}  {'yes' if c.passed else 'NO'}")
    sing = [s["sample"] for s in rep.sample_info if s.get("singular")]
    click.echo(f"near-singular samples (excluded from the structural checks): {sing or 'none'}")
    if rep.nominal:
        click.echo(
            "force mapping Jbar^-T (J_r^aug)^T at the stance, block 2-norms "
            "(row: level reached, column: task of the wrench; levels "
            f"{', '.join(rep.nominal.get('levels', []))}):"
        )
        for row in rep.nominal["force_mapping_blocks"]:
            click.echo("   " + "  ".join(f"{x:9.3g}" for x in row))
    if rep.coupling is not None:
        click.echo(
            f"coupling matrix (response of row level to a pulse on column level), levels "
            f"{', '.join(rep.coupling_levels)}:"
        )
        for row in rep.coupling:
            click.echo("   " + "  ".join(f"{x:9.3g}" for x in row))
    for c in rep.checks:
        if c.detail:
            click.echo(f"- {c.name}: {c.detail}")
    click.echo(
        f"{'all checks passed' if rep.passed else 'SOME CHECKS FAILED'} in {rep.wall_time_s:.1f} s"
    )
