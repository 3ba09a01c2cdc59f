"""Rerun recordings of closed-loop runs and of the analysis, to files and to viewers.

:func:`record_runs` records one or several :class:`~hierbal_cli.sim.SimResult` (typically the
model's controllers on one experiment, side by side) after they ran; :func:`write_rrd` is the same
to one file. :class:`LiveRun` streams one run while it runs: it is the ``monitor`` of
:func:`~hierbal_cli.sim.run_simulation` and sends what the loop has produced twice a second of
wall time, decimated, so that streaming costs the loop nothing measurable. Both make the same
recording (the live one at lower rates):

- one ``sim_time`` timeline [s]; the 3D scene (:mod:`.rerun_scene`) every ``decimate_3d``-th
  control step (50 Hz), the robots' meshes stored once and drawn per run by instancing; the
  plots (:mod:`.rerun_plots`) at the full 1 kHz (torques at 250 Hz), in mm and deg, the QP
  status by name;
- an application id keyed by robot, experiment and controllers, with its blueprint
  (:mod:`.rerun_layout`), and a recording name saying what ran.

Targets (:class:`~.rerun_sinks.RerunTargets`): an ``.rrd`` file written atomically, a viewer
spawned here, a viewer at a URL, or several. :func:`record_analysis` records the analysis.
"""

from __future__ import annotations

import re
import time
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..arguments import shown
from ..errors import OutputError
from ..sim import SERIES_KEYS, get_experiment
from .quantities import hierarchy_index, label_of
from .rerun_layout import (
    analysis_application_id,
    analysis_blueprint,
    application_id,
    recording_name,
    simulation_blueprint,
)
from .rerun_plots import joint_palette, log_plots_block, log_plots_static, log_summary
from .rerun_scene import (
    FORCE_SCALE,
    ROBOT_SPACING,
    TIMELINE,
    Track,
    log_scene_block,
    log_scene_static,
)
from .rerun_sinks import RerunTargets, open_stream
from .visual import (
    MeshAsset,
    RobotVisual,
    VisualGeometry,
    load_visual,
    mesh_assets,
    quat_xyzw_from_rot,
)

if TYPE_CHECKING:
    import rerun as rr

    from ..model import RobotModel

__all__ = [
    "FORCE_SCALE",
    "HIERARCHY_COLORS",
    "LiveRun",
    "MeshAsset",
    "ROBOT_SPACING",
    "RerunTargets",
    "RobotVisual",
    "TIMELINE",
    "VisualGeometry",
    "load_visual",
    "quat_xyzw_from_rot",
    "record_analysis",
    "record_runs",
    "write_analysis_rrd",
    "write_rrd",
]

#: Colours of the controllers by their position among the model's hierarchies (matplotlib's
#: tab10, as in the figures: the paper's Int-over-CoM, CoM-over-Int, HRO blue, red, green).
HIERARCHY_COLORS = (
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (255, 127, 14),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
)
#: The series a recording draws (all the run keeps but the potentials, the timings and the pushes,
#: which it draws when they are there).
_REQUIRED = tuple(
    k for k in SERIES_KEYS if k not in ("V", "core_us", "qp_us", "push_force", "push_point")
)
#: Wall time between two sends of a live run [s]: a send costs ~30 ms whatever its length (one
#: chunk per entity), so that twice a second leaves the loop's real-time factor unchanged (com-rotation
#: at ~8x: 8.05x without, 8.09x with; tools/measure_streaming.py).
LIVE_PERIOD = 0.5
#: A live run's 3D scene and plots go out every LIVE_DECIMATE_3D-th / LIVE_DECIMATE_PLOTS-th control
#: step (25 Hz and 100 Hz of simulated time): what a viewer can show while the loop runs at ~8x
#: real time, at a small fraction of the loop's cost (a file gets the full rates).
LIVE_DECIMATE_3D = 40
LIVE_DECIMATE_PLOTS = 10


def _tracks(robot, results) -> list[Track]:
    """One track per result: a unique entity-safe name (the hierarchy, plus the experiment if
    repeated), the hierarchy's label, a colour (its hierarchy's, unless another track has it), a
    place along y."""
    names, used, colors = [], set(), []
    hier = [r.hierarchy for r in results]
    for r in results:
        base = r.hierarchy if hier.count(r.hierarchy) == 1 else f"{r.hierarchy}_{r.experiment}"
        name, i = re.sub(r"[^A-Za-z0-9_.-]", "_", base), 1
        while name in used:
            name, i = f"{base}_{i}", i + 1
        used.add(name)
        names.append(name)
        k = hierarchy_index(robot, r.hierarchy)
        free = [c for c in HIERARCHY_COLORS if c not in colors] or list(HIERARCHY_COLORS)
        own = HIERARCHY_COLORS[k % len(HIERARCHY_COLORS)]
        colors.append(own if own not in colors else free[0])
    n = len(results)
    return [
        Track(name, label_of(robot, r.hierarchy), color, (i - 0.5 * (n - 1)) * ROBOT_SPACING, r)
        for i, (r, name, color) in enumerate(zip(results, names, colors))
    ]


def _check_results(robot, results) -> None:
    if not results:
        raise OutputError("no simulation results to record: run a simulation first")
    for r in results:
        if r.model != robot.name:
            raise OutputError(
                f"result {r.hierarchy}/{r.experiment} is of model {r.model!r}, not "
                f"{robot.name!r}: record the results of one model together"
            )
        missing = [k for k in _REQUIRED if k not in r.series]
        if missing:
            raise OutputError(
                f"result {r.hierarchy}/{r.experiment} lacks series {missing}: "
                f"record a SimResult from run_simulation"
            )
        q = r.series["q"]
        if q.ndim != 2 or q.shape[1] != robot.nq or len(q) != len(r.series["t"]):
            raise OutputError(
                f"result {r.hierarchy}/{r.experiment} has q of shape {q.shape}, model "
                f"{robot.name} needs (N, {robot.nq}): record results of the same model"
            )


def _visual_of(robot, visual: RobotVisual | None) -> RobotVisual:
    """``visual``, or the robot's loaded now (~0.6 s: a caller with several recordings loads it
    once, before its runs, and passes it)."""
    return load_visual(robot) if visual is None else visual


@dataclass
class _SimRecorder:
    """What one recording of ``tracks`` logs: :meth:`begin` the static part and the blueprint,
    :meth:`block` rows ``[k0, k1)`` of every run, :meth:`end` the summary."""

    rec: rr.RecordingStream
    robot: RobotModel
    visual: RobotVisual
    tracks: list[Track]
    decimate_3d: int = 20
    opacity: float = 1.0
    decimate_plots: int = 1
    assets: tuple = field(default=(), init=False)

    def begin(self) -> None:
        self.assets = mesh_assets(self.visual)
        self.rec.send_blueprint(simulation_blueprint(self.robot, self.tracks))
        log_scene_static(self.rec, self.assets, self.tracks, self.robot.structure, self.opacity)
        log_plots_static(self.rec, self.robot, self.tracks)

    def block(self, k0: int, k1: int, n_rows: list[int]) -> None:
        d = self.decimate_3d
        rows = np.arange(-(-k0 // d) * d, k1, d)
        log_scene_block(self.rec, self.robot, self.visual, self.assets, self.tracks, rows, n_rows)
        log_plots_block(self.rec, self.robot, self.tracks, k0, k1, n_rows, self.decimate_plots)

    def end(self) -> None:
        log_summary(self.rec, self.tracks, self.robot.name)


def _check_options(opacity, **decimations) -> None:
    for key, d in decimations.items():
        if not (isinstance(d, (int, np.integer)) and d >= 1):
            raise OutputError(f"{key} must be a positive integer, got {shown(d)}")
    if not 0.0 < float(opacity) <= 1.0:
        raise OutputError(f"the mesh opacity must be in (0, 1], got {shown(opacity)}")


def record_runs(
    targets: RerunTargets,
    robot,
    results,
    decimate_3d: int = 20,
    visual: RobotVisual | None = None,
    opacity: float = 1.0,
) -> None:
    """Record the simulation ``results`` of one experiment of ``robot`` to ``targets``.

    ``results``: :class:`~hierbal_cli.sim.SimResult` of the same model and experiment (one robot
    per result, side by side, their series overlaid). ``decimate_3d``: the 3D scene gets every
    n-th control step (20 → 50 Hz at 1 kHz). ``visual``: a :func:`load_visual` result to reuse.
    ``opacity``: of the meshes (< 1: translucent, the CoM and the frames show through). Raises
    :class:`OutputError` for an unwritable path or a viewer that does not answer; nothing is
    left behind on failure.
    """
    results = list(results)
    _check_options(opacity, decimate_3d=decimate_3d)
    targets.check()
    _check_results(robot, results)
    visual = _visual_of(robot, visual)
    tracks = _tracks(robot, results)
    experiments = ", ".join(dict.fromkeys(r.experiment for r in results))
    app = application_id(robot.name, experiments, [tr.name for tr in tracks])
    with open_stream(targets, app, recording_name(robot.name, tracks)) as rec:
        sim = _SimRecorder(rec, robot, visual, tracks, decimate_3d, opacity)
        sim.begin()
        n_rows = [len(r.series["t"]) for r in results]
        sim.block(0, max(n_rows), n_rows)
        sim.end()


def write_rrd(
    path,
    robot,
    results,
    decimate_3d: int = 20,
    visual: RobotVisual | None = None,
    opacity: float = 1.0,
) -> None:
    """:func:`record_runs` to the file ``path`` only (written atomically)."""
    record_runs(RerunTargets(rrd=Path(path)), robot, results, decimate_3d, visual, opacity)


@dataclass
class _RunInProgress:
    """The attributes of a SimResult that a run in progress already has."""

    experiment: str
    hierarchy: str
    model: str
    options: dict
    series: dict
    joint_names: list[str]
    description: str = ""


class LiveRun:
    """A run's recording streamed to the viewers of ``targets`` while it runs: use it as the
    ``monitor`` of :func:`~hierbal_cli.sim.run_simulation` inside a ``with`` block, then
    :meth:`finish` it::

        with LiveRun(targets, robot, "com-step", "hro", opts.as_dict()) as live:
            result = run_simulation(robot, "com-step", "hro", opts, monitor=live)
            live.finish(result)

    Every :data:`LIVE_PERIOD` of wall time it logs the rows the loop has filled since the last
    send, decimated (the 3D scene at 25 Hz, the plots at 100 Hz of simulated time), so that a
    viewer follows the run and the loop keeps its pace. A file target is not written here: record
    the finished run with :func:`record_runs` (full rates).
    """

    def __init__(
        self,
        targets: RerunTargets,
        robot,
        experiment: str,
        hierarchy: str,
        options: dict,
        visual: RobotVisual | None = None,
        opacity: float = 1.0,
        period: float = LIVE_PERIOD,
        decimate_3d: int = LIVE_DECIMATE_3D,
        decimate_plots: int = LIVE_DECIMATE_PLOTS,
    ):
        _check_options(opacity, decimate_3d=decimate_3d, decimate_plots=decimate_plots)
        self.targets = targets.with_rrd(None)
        self.targets.check()
        self.robot, self.period = robot, float(period)
        self.visual = _visual_of(robot, visual)
        self._rates, self._opacity = (decimate_3d, decimate_plots), opacity
        self._info = (experiment, hierarchy, dict(options))
        self._stream: AbstractContextManager[rr.RecordingStream] | None = None
        self._sim: _SimRecorder | None = None
        self._sent, self._last = 0, 0.0

    def __enter__(self) -> LiveRun:
        experiment, hierarchy, options = self._info
        exp = get_experiment(experiment)
        try:
            description = exp.description.format(**self.robot.config.experiments)
        except (KeyError, IndexError):
            description = exp.description
        run = _RunInProgress(
            experiment,
            hierarchy,
            self.robot.name,
            options,
            {},
            list(self.robot.joint_names),
            description,
        )
        tracks = _tracks(self.robot, [run])
        app = application_id(self.robot.name, experiment, [tracks[0].name])
        stream = open_stream(self.targets, app, recording_name(self.robot.name, tracks, live=True))
        self._stream = stream
        rec = stream.__enter__()
        try:
            self._sim = _SimRecorder(
                rec, self.robot, self.visual, tracks, self._rates[0], self._opacity, self._rates[1]
            )
            self._sim.begin()
        except BaseException as exc:
            stream.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._last = time.perf_counter()
        return self

    def __call__(self, series: dict, n: int) -> None:
        """The loop has filled the first ``n`` rows of ``series``: send them if it is time."""
        now = time.perf_counter()
        if now - self._last >= self.period and n > self._sent:
            self._send(series, n)
            self._last = time.perf_counter()

    def _recorder(self) -> _SimRecorder:
        if self._sim is None:
            raise OutputError("a LiveRun sends only inside its `with` block: enter it first")
        return self._sim

    def _send(self, series: dict, n: int) -> None:
        sim = self._recorder()
        track = sim.tracks[0]
        track.res.series = series
        sim.block(self._sent, n, [n])
        self._sent = n

    def finish(self, result) -> None:
        """The run is over: send its last rows and its summary."""
        sim = self._recorder()
        track = sim.tracks[0]
        n = len(result.series["t"])
        if n > self._sent:
            self._send(result.series, n)
        track.res = result
        sim.end()

    def __exit__(self, exc_type, exc, tb):
        if self._stream is None:  # __enter__ failed before the stream opened
            return None
        return self._stream.__exit__(exc_type, exc, tb)


def record_analysis(
    targets: RerunTargets,
    coupling: np.ndarray,
    level_names: list[str],
    energy: dict[str, tuple[np.ndarray, np.ndarray]],
    robot_name: str = "robot",
    hierarchy: str = "",
) -> None:
    """Record the analysis to ``targets``.

    ``coupling (L, L)``: the response of each level (row) to a pulse on each level (column),
    relative to its response to its own pulse, shown as a tensor on the fixed range [0, 1] (1:
    as large as the level's own response; larger values saturate), in decades on [-8, 0], and as
    a markdown table; ``level_names`` its L labels. ``energy``: name → ``(t (K,) [s], E (K,) [J])``
    curves, plotted on ``sim_time`` under ``energy/<name>``.
    """
    C, curves = _check_analysis(coupling, level_names, energy)
    targets.check()
    app = analysis_application_id(robot_name, hierarchy)
    with open_stream(targets, app, f"{robot_name} analyze {hierarchy}".strip()) as rec:
        import rerun as rr

        rec.send_blueprint(analysis_blueprint(robot_name, hierarchy))
        dims = ["level", "coupled level"]
        rec.log(
            "analysis/coupling", rr.Tensor(C, dim_names=dims, value_range=(0.0, 1.0)), static=True
        )
        log10 = np.log10(np.maximum(np.abs(C), 1e-12))
        rec.log(
            "analysis/coupling_log10",
            rr.Tensor(log10, dim_names=dims, value_range=(-8.0, 0.0)),
            static=True,
        )
        names = [str(s) for s in level_names]
        head = "| | " + " | ".join(names) + " |\n|---|" + "---|" * len(names) + "\n"
        rows = "".join(
            f"| **{a}** | " + " | ".join(f"{v:.3g}" for v in C[i]) + " |\n"
            for i, a in enumerate(names)
        )
        rec.log(
            "analysis/coupling_table",
            rr.TextDocument(
                "Response of each level (row) to a pulse on each level (column), relative to its response "
                "to its own pulse\n\n" + head + rows,
                media_type=rr.MediaType.MARKDOWN,
            ),
            static=True,
        )
        palette = joint_palette(max(len(curves), 1))
        for k, (ent, (label, t, E)) in enumerate(curves.items()):
            rec.log(
                f"energy/{ent}",
                rr.SeriesLines(names=[label], colors=[palette[k]], widths=[1.5]),
                static=True,
            )
            if t.size:
                rec.send_columns(
                    f"energy/{ent}",
                    indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                    columns=rr.Scalars.columns(scalars=E),
                    strict=True,
                )


def _check_analysis(coupling, level_names, energy):
    C = np.asarray(coupling, dtype=float)
    if C.ndim != 2 or C.shape[0] != C.shape[1] or C.shape[0] != len(level_names):
        raise OutputError(
            f"coupling must be a square (L, L) matrix with L = {len(level_names)} level "
            f"names, got shape {C.shape}"
        )
    curves = {}
    for name, pair in energy.items():
        t, E = (np.asarray(a, dtype=float).reshape(-1) for a in pair)
        if t.shape != E.shape:
            raise OutputError(
                f"energy curve {name!r}: t and E differ in length ({t.size} vs {E.size})"
            )
        curves[re.sub(r"[^A-Za-z0-9_.-]", "_", str(name))] = (str(name), t, E)
    return C, curves


def write_analysis_rrd(
    path,
    coupling: np.ndarray,
    level_names: list[str],
    energy: dict[str, tuple[np.ndarray, np.ndarray]],
    robot_name: str = "robot",
    hierarchy: str = "",
) -> None:
    """:func:`record_analysis` to the file ``path`` only (written atomically)."""
    record_analysis(
        RerunTargets(rrd=Path(path)), coupling, level_names, energy, robot_name, hierarchy
    )
