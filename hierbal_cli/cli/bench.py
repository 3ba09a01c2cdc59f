"""``hierbal bench``: generated C beside Pinocchio + NumPy, in one run."""

from __future__ import annotations

from pathlib import Path

import click

from ..io.files import OutputPlan, write_json
from ..model import load_model, workspace
from ..perf import bench
from ..perf.sweep_bench import bench_sweep
from ..runtime import GeneratedLibrary
from .options import (
    FiniteFloat,
    build_dir_option,
    check_outputs,
    dask_logging,
    hierarchy_option,
    int_range,
    json_option,
    model_hierarchy,
    model_option,
    seed_option,
)


@click.command("bench")
@model_option
@build_dir_option
@click.option(
    "--calls",
    "n_calls",
    type=int_range(100, 1_000_000),
    default=2000,
    show_default=True,
    help="Timed calls per row (100 to 1000000).",
)
@click.option(
    "--build/--no-build",
    "with_build",
    default=True,
    show_default=True,
    help="Also time a cold codegen + build (scratch copy) and a warm one.",
)
@click.option(
    "--controller/--no-controller",
    "with_controller",
    default=True,
    show_default=True,
    help="Also time the controller step (core, QP backends, whole step).",
)
@click.option(
    "--sim/--no-sim",
    "with_sim",
    default=True,
    show_default=True,
    help="Also time the closed loop per simulated second (both backends, both plants, recording on).",
)
@click.option(
    "--sweep",
    "sweep_tasks",
    type=int_range(3, 100_000),
    default=None,
    metavar="N",
    help="Instead: the throughput of `hierbal sweep` on N runs (plain loop, 1 and 2 Dask workers).",
)
@click.option(
    "--sweep-duration",
    type=FiniteFloat(0.2, 60.0, " s"),
    default=2.0,
    show_default=True,
    help="Simulated seconds per run of --sweep.",
)
@click.option(
    "--repeats",
    type=int_range(1, 100),
    default=3,
    show_default=True,
    help="Repeats of --sweep (medians), 1 to 100.",
)
@hierarchy_option
@seed_option
@json_option
@click.pass_context
def command(
    ctx,
    model: str,
    build_dir,
    n_calls: int,
    with_build: bool,
    with_controller: bool,
    with_sim: bool,
    sweep_tasks,
    sweep_duration: float,
    repeats: int,
    hierarchy: str | None,
    seed: int,
    json_path: Path | None,
):
    """Median and p95 µs per call of the generated model terms, projectors and controller step
    (with -H, default the model's first hierarchy; the embedded step's stages by its own clock),
    beside the same quantities from Pinocchio + NumPy; with --sweep N, the sweep's tasks per
    second, speed-up from 1 to 2 Dask workers and overhead per task against a plain loop."""
    plan = OutputPlan()
    json_t = plan.add(json_path, "--json", (".json",), stdout_ok=True)
    if sweep_tasks:
        plan.check()
        return _sweep(ctx, plan, json_t, model, build_dir, sweep_tasks, sweep_duration, repeats)
    robot = load_model(model)
    hierarchy = model_hierarchy(robot, hierarchy)
    ws = workspace(robot, build_dir)
    check_outputs(plan, robot, ws)
    lib = GeneratedLibrary(robot, ws=ws)
    rows = bench.bench_model(robot, lib, n_calls=n_calls, seed=seed)
    if with_controller:
        rows += bench.bench_controller(
            robot, lib, ws, n_calls=max(n_calls, 2000), hierarchy=hierarchy
        )
    if with_sim:
        rows += bench.bench_simulation(robot, lib, hierarchy=hierarchy)
        rows += bench.bench_c_loop(robot, lib, ws, hierarchy=hierarchy)
    if with_build:
        rows += bench.bench_build(robot)
    if not ctx.obj.get("quiet") and not (json_t is not None and json_t.stdout):
        click.echo(
            f"{'row':34s} {'median µs':>11s} {'p95 µs':>10s} {'p99 µs':>10s} {'max µs':>10s} "
            f"{'ref median':>11s} {'ref p95':>10s} {'speedup':>8s}"
        )
        for r in rows:
            ref_m = (
                f"{r.reference_median_us:11.1f}" if r.reference_median_us is not None else " " * 11
            )
            ref_p = f"{r.reference_p95_us:10.1f}" if r.reference_p95_us is not None else " " * 10
            sp = (
                f"{r.reference_median_us / r.median_us:7.1f}x" if r.reference_median_us else " " * 8
            )
            p99 = f"{r.p99_us:10.1f}" if r.p99_us is not None else " " * 10
            mx = f"{r.max_us:10.1f}" if r.max_us is not None else " " * 10
            click.echo(
                f"{r.name:34s} {r.median_us:11.1f} {r.p95_us:10.1f} {p99} {mx} {ref_m} {ref_p} {sp}  {r.note}"
            )
    with plan.staged() as stage:
        if json_t:
            write_json(
                stage.path(json_t),
                {"model": robot.name, "calls": n_calls, "rows": [r.as_dict() for r in rows]},
            )
        stage.commit()


def _sweep(ctx, plan, json_t, model, build_dir, n, duration, repeats) -> None:
    dask_logging()
    quiet = ctx.obj.get("quiet", False)
    echo = click.echo if not (json_t is not None and json_t.stdout) else (lambda *_a, **_k: None)
    r = bench_sweep(
        model,
        build_dir,
        n,
        duration,
        repeats,
        progress=None if quiet else (lambda text: click.echo(text, err=True)),
    )
    echo(
        f"{r['tasks']} runs of {r['duration_s']:g} s, medians of {r['repeats']} (load average "
        f"{', '.join(f'{x:.2f}' for x in r['load_average_1min'])}, {r['cpus']} CPUs)"
    )
    echo(
        f"{'way':10s} {'median s':>9s} {'runs/s':>8s} {'tasks':>6s} {'tasks/s':>8s} "
        f"{'gap ms/run':>10s} {'CPU s':>7s}   wall times s"
    )
    for way, t in r["median_s"].items():
        n = r["dask_tasks"].get(way, 0)
        gap = r["dask_gap_per_run_ms"].get(way)
        echo(
            f"{way:10s} {t:9.2f} {r['tasks_per_s'][way]:8.2f} {n or '-':>6} "
            f"{(n / t if n else 0):8.2f} {('-' if gap is None else f'{gap:.2f}'):>10s} "
            f"{r['median_cpu_s'][way]:7.2f}   " + " ".join(f"{x:.2f}" for x in r["times_s"][way])
        )
    echo(
        f"speed-up 1 -> 2 workers {r['speedup_1_to_2']:.2f}x; overhead of 1 worker against the plain "
        f"loop {r['overhead_per_task_ms']:.1f} ms per task wall ({r['overhead_pct']:.1f} % of "
        f"{r['run_wall_ms']:.0f} ms), {r['cpu_overhead_per_task_ms']:.1f} ms CPU "
        f"({r['cpu_overhead_pct']:.1f} %), of which Dask's own gap between runs "
        f"{r['dask_gap_per_task_ms']:.1f} ms; no-op tasks through 2 workers: {r['noop_tasks_per_s']:.0f}/s"
    )
    feeds = r["workers_one_scheduler_feeds"]
    echo(
        "workers one scheduler keeps busy at these runs (no-op rate x seconds of runs per task): "
        + ", ".join(f"{w} {x:.0f}" for w, x in feeds.items())
    )
    with plan.staged() as stage:
        if json_t:
            write_json(stage.path(json_t), r)
        stage.commit()
