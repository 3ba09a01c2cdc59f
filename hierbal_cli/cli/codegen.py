"""``hierbal codegen``: symbolic model → generated C → CMake library (+ manifest)."""

from __future__ import annotations

from pathlib import Path

import click

from hierbal_codegen import run_codegen

from ..io.files import OutputPlan, write_json
from ..model import load_model, workspace
from .options import build_dir_option, check_outputs, int_range, json_option, model_option


@click.command("codegen")
@model_option
@build_dir_option
@click.option("--force", is_flag=True, help="Regenerate and rebuild even if nothing changed.")
@click.option(
    "--native",
    is_flag=True,
    help="Tune the library for this machine (-march=native; default portable).",
)
@click.option(
    "--jobs",
    "-j",
    type=int_range(1, 256),
    default=None,
    help="Parallel compile jobs (default: all cores).",
)
@json_option
@click.pass_context
def command(
    ctx,
    model: str,
    build_dir: Path | None,
    force: bool,
    native: bool,
    jobs: int | None,
    json_path: Path | None,
):
    """Generate the C sources of MODEL and build its shared library.

    Nothing changed (URDF, TOML values, hierbal's sources) ⇒ nothing regenerated, nothing rebuilt;
    a corrupt or edited generated file, manifest or library is repaired.
    """
    plan = OutputPlan()
    json_t = plan.add(json_path, "--json", (".json",), stdout_ok=True)
    robot = load_model(model)
    ws = workspace(robot, build_dir)
    check_outputs(plan, robot, ws)
    report = run_codegen(
        robot, ws.generated, ws.build, ws.source_root, force=force, jobs=jobs, native=native
    )
    if not ctx.obj.get("quiet") and not (json_t is not None and json_t.stdout):
        state = "generated" if report["generated"] else "up to date"
        built = "built" if report["built"] else "up to date"
        click.echo(f"model      {robot.name} (nq={robot.nq}, nv={robot.nv})")
        click.echo(f"sources    {report['generated_dir']} ({state}, {report['codegen_s']:.2f} s)")
        click.echo(f"library    {report['library']} ({built}, {report['build']['total_s']:.2f} s)")
        click.echo(f"functions  {', '.join(report['functions'])}")
        click.echo(f"total      {report['total_s']:.2f} s")
    with plan.staged() as stage:
        if json_t:
            write_json(stage.path(json_t), report)
        stage.commit()
