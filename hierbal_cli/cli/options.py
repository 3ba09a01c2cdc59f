"""Options shared by several subcommands, defined once (rasterio's ``rio`` style)."""

from __future__ import annotations

import contextlib
import logging
import math
import sys
from pathlib import Path
from typing import Any

import click

from hierbal_cli.base.structure import HIERARCHY_RE

from ..arguments import INTEGER_TEXT, NUMBER_TEXT
from ..control import CONTROLLER_BACKENDS
from ..errors import ControllerError
from ..io.files import OutputPlan
from ..io.plots import FORMATS
from ..io.rerun_sinks import DEFAULT_URL, RerunTargets
from ..model.resources import SOURCE_FOLDERS, chosen_folder, project_root
from ..sim import ALL_EXPERIMENTS, PLANTS, SimOptions
from ..sim.plant_base import MASS_SCALE_RANGE, MAX_JOINT_FRICTION


class FiniteFloat(click.ParamType):
    """A finite number in [lo, hi] (Click's FloatRange lets NaN through: NaN compares false)."""

    name = "number"

    def __init__(self, lo: float, hi: float, unit: str = ""):
        self.lo, self.hi, self.unit = lo, hi, unit

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not NUMBER_TEXT.fullmatch(value):
            self.fail(
                f"{value!r} is not a number: write it in ASCII digits, e.g. 0.5 or 1e-3", param, ctx
            )
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not (math.isfinite(x) and self.lo <= x <= self.hi):
            self.fail(
                f"{value!r} is not a finite number in [{self.lo:g}, {self.hi:g}]{self.unit}",
                param,
                ctx,
            )
        return x

    def __repr__(self) -> str:
        return f"FiniteFloat({self.lo}, {self.hi})"


class _IntRange(click.IntRange):
    """``click.IntRange`` of ASCII integers (Python's ``int`` also reads ``"١٢"`` and ``"1_0"``)."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not INTEGER_TEXT.fullmatch(value):
            self.fail(f"{value!r} is not an integer: write it in ASCII digits, e.g. 4", param, ctx)
        return super().convert(value, param, ctx)


def int_range(lo: int, hi: int) -> click.IntRange:
    """An integer range option type whose error is one line."""
    return _IntRange(lo, hi)


model_option = click.option(
    "--model",
    "-m",
    "model",
    default="talos",
    show_default=True,
    help="Model name (a TOML in models/) or the path of a model TOML.",
)


class NonEmptyPath(click.Path):
    """``click.Path`` that refuses an empty path (Click would read ``""`` as the current folder)."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("an empty path: give a file or folder name", param, ctx)
        if isinstance(value, str) and self.file_okay and value.endswith(("/", "/.", "/..")):
            self.fail(f"{value!r} ends in a folder: give a file name", param, ctx)
        return super().convert(value, param, ctx)


def _build_dir(_ctx, _param, value):
    """Absolute and checked now (a relative folder means the one the command started in, also for
    the sweep's workers)."""
    return None if value is None else chosen_folder(value, "--build-dir")


build_dir_option = click.option(
    "--build-dir",
    type=NonEmptyPath(file_okay=False, path_type=str),
    default=None,
    envvar="HIERBAL_BUILD_DIR",
    callback=_build_dir,
    help="Where generated sources and builds go (default: the checkout for shipped models, a per-user "
    "cache for other TOMLs; env HIERBAL_BUILD_DIR).",
)
json_option = click.option(
    "--json",
    "json_path",
    type=NonEmptyPath(path_type=Path, allow_dash=True),
    default=None,
    help="Write the results as JSON to this file (- for standard output).",
)


def check_outputs(plan: OutputPlan, robot, ws, *extra_inputs) -> None:
    """Check ``plan`` (see :class:`~hierbal_cli.io.files.OutputPlan`) before the run, with the
    model's TOML and URDF (and ``extra_inputs``) as inputs and its workspace protected."""
    plan.add_inputs(robot.config.toml_path, robot.config.urdf_path, *extra_inputs)
    plan.add_protected(ws.generated, ws.build, *(project_root() / d for d in SOURCE_FOLDERS))
    plan.check()


seed_option = click.option(
    "--seed",
    type=int_range(0, 2**32 - 1),
    default=0,
    show_default=True,
    help="Random seed (0 to 2^32 - 1).",
)


class HierarchyName(click.ParamType):
    """The name of a hierarchy (letters, digits, ``-`` and ``_``); whether the model declares it is
    checked once the model is loaded (:func:`model_hierarchy`)."""

    name = "name"

    def convert(self, value, param, ctx):
        if not isinstance(value, str) or not HIERARCHY_RE.fullmatch(value):
            self.fail(
                f"{value!r} is not a hierarchy name: lower-case letters, digits, '-' and '_', "
                "e.g. int-over-com",
                param,
                ctx,
            )
        return value


def model_hierarchy(robot, name: str | None) -> str:
    """The hierarchy ``name`` of the loaded model (None: its first), refused with one line naming
    the model's hierarchies."""
    names = robot.structure.hierarchy_names
    if name is None:
        return names[0]
    for h in robot.structure.hierarchies:
        if name in (h.name, h.c_name):
            return h.name
    raise ControllerError(
        f"unknown hierarchy {name!r} (-H): model {robot.name} declares {', '.join(names)}"
    )


def model_hierarchies(robot, names) -> list[str]:
    """The hierarchies ``names`` of the loaded model in the order given, each once (none given:
    all of the model's, in declaration order)."""
    if not names:
        return list(robot.structure.hierarchy_names)
    return list(dict.fromkeys(model_hierarchy(robot, n) for n in names))


hierarchy_option = click.option(
    "--hierarchy",
    "-H",
    type=HierarchyName(),
    default=None,
    help="Controller variant: one of the model's hierarchies (the model TOML's [hierarchies.NAME]; "
    "default its first, int-over-com for the shipped models).",
)
hierarchies_option = click.option(
    "--hierarchy",
    "-H",
    "hierarchies",
    type=HierarchyName(),
    multiple=True,
    help="Run only these of the model's hierarchies (repeatable; default all it declares).",
)
experiment_choice = click.Choice(list(ALL_EXPERIMENTS))


def viewer_options(f):
    """``--spawn`` and ``--connect [URL]``: stream the recording to a viewer while it is made (with
    ``--rrd``, which each command defines, the flags combine)."""
    opts = [
        click.option(
            "--spawn",
            is_flag=True,
            help="Open a Rerun viewer (or use the one on port 9876) and stream to it live.",
        ),
        click.option(
            "--connect",
            "connect",
            is_flag=False,
            flag_value=DEFAULT_URL,
            default=None,
            metavar="[URL]",
            help=f"Stream live to a running Rerun viewer (default {DEFAULT_URL}).",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


translucent_option = click.option(
    "--translucent",
    is_flag=True,
    help="Draw the robots' meshes translucent in the recording (the CoM and frames show through).",
)
format_option = click.option(
    "--format",
    "fig_format",
    type=click.Choice(FORMATS),
    default=FORMATS[0],
    show_default=True,
    help="Figure format (svg and pdf for print).",
)


def rerun_targets(rrd: Path | None, spawn: bool, connect: str | None) -> RerunTargets:
    """The recording's targets, checked (file writable, viewer reachable, display for --spawn).
    The commands give ``rrd=None`` here and plan their ``--rrd`` file with their other outputs."""
    targets = RerunTargets(rrd=rrd, spawn=spawn, connect=connect)
    targets.check()
    return targets


def plant_options(f):
    """Options shared by simulate, experiments and analyze."""
    opts = [
        click.option(
            "--plant",
            type=click.Choice(list(PLANTS)),
            default="rigid",
            show_default=True,
            help="rigid: Pinocchio rigid 6D contacts; mujoco: unilateral frictional contacts.",
        ),
        click.option(
            "--backend",
            type=click.Choice(list(CONTROLLER_BACKENDS)),
            default=CONTROLLER_BACKENDS[0],
            show_default=True,
            help="embedded: the whole step in C (DAQP, friction pyramid); daqp: the same formulation "
            "in Python (reference); clarabel: exact friction cone (Python).",
        ),
        click.option(
            "--substeps",
            type=int_range(1, 100),
            default=1,
            show_default=True,
            help="Plant sub-steps per 1 kHz control step (1 to 100).",
        ),
        click.option(
            "--viscous-friction",
            type=FiniteFloat(0.0, MAX_JOINT_FRICTION),
            default=0.0,
            show_default=True,
            help=f"Plant joint viscous friction [Nms/rad] (0 to {MAX_JOINT_FRICTION:g}).",
        ),
        click.option(
            "--coulomb-friction",
            type=FiniteFloat(0.0, MAX_JOINT_FRICTION),
            default=0.0,
            show_default=True,
            help=f"Plant joint Coulomb friction [Nm] (0 to {MAX_JOINT_FRICTION:g}).",
        ),
        click.option(
            "--mass-scale",
            type=FiniteFloat(*MASS_SCALE_RANGE),
            default=1.0,
            show_default=True,
            help="Model mismatch: the plant's link masses scaled by this factor "
            f"({MASS_SCALE_RANGE[0]:g} to {MASS_SCALE_RANGE[1]:g}).",
        ),
    ]
    for o in reversed(opts):
        f = o(f)
    return f


def sim_options(
    plant,
    backend,
    substeps,
    viscous_friction,
    coulomb_friction,
    mass_scale,
    duration=None,
    inject_nan_at=None,
    pushes=(),
):
    """The :class:`~hierbal_cli.sim.SimOptions` of the simulation options shared by the commands."""
    return SimOptions(
        plant=plant,
        backend=backend,
        duration=duration,
        substeps=substeps,
        viscous_friction=viscous_friction,
        coulomb_friction=coulomb_friction,
        mass_scale=mass_scale,
        inject_nan_at=inject_nan_at,
        pushes=tuple(pushes),
    )


@contextlib.contextmanager
def progress_runner(label: str, quiet: bool):
    """A context manager yielding a ``progress(k, N)`` callback that drives a Click progress bar
    (None when ``quiet``: ``-q`` silences the bars)."""
    if quiet:
        yield None
        return
    state: dict[str, Any] = {"bar": None, "last": 0}

    def progress(k, N):
        if state["bar"] is None:
            state["bar"] = click.progressbar(length=N, label=label, file=sys.stderr)
            state["bar"].__enter__()
        state["bar"].update(k - state["last"])
        state["last"] = k

    try:
        yield progress
    finally:
        if state["bar"] is not None:
            state["bar"].__exit__(None, None, None)


def dask_logging() -> None:
    """Dask's loggers at WARNING (its INFO lines only with ``-vv``), whatever the order in which
    Dask and the CLI set up logging."""
    verbose2 = logging.getLogger().level <= logging.DEBUG
    logging.getLogger("distributed").setLevel(logging.INFO if verbose2 else logging.WARNING)
