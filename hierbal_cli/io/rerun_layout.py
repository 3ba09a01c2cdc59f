"""Names and blueprints of the recordings.

The Rerun viewer keeps one blueprint per application id, and a recording's blueprint refers to
its entity paths (the runs' names) and carries its titles. So the application id is keyed by
everything the blueprint depends on: the robot, the experiment and the controllers recorded
(``"hierbal talos com-step - int-over-com com-over-int hro"``; Rerun allows letters, digits,
spaces, ``-`` and ``_`` in an application id). Two recordings share an
application id only if their blueprints are the same, and opening one after another always
shows the right titles and filled views. The recording name says what was run and how.
"""

from __future__ import annotations

import re
from typing import Literal

from .quantities import evaluated_quantities, experiment_title, quantities
from .rerun_scene import ROBOT_SPACING, TIMELINE


def _app_safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9 _-]", "-", str(text))


def application_id(robot_name: str, experiment: str, runs) -> str:
    """``runs``: the tracks' entity names (the hierarchies)."""
    return _app_safe(f"hierbal {robot_name} {experiment} - {' '.join(runs)}")


def recording_name(robot_name: str, tracks, live: bool = False) -> str:
    """``"talos com-step: Int. over CoM, HRO (rigid plant, embedded QP)"``, `` (live)`` while
    streamed during the run."""
    opts = tracks[0].res.options
    name = (
        f"{robot_name} {tracks[0].res.experiment}: {', '.join(tr.label for tr in tracks)} "
        f"({opts.get('plant', '?')} plant, {opts.get('backend', '?')} QP)"
    )
    return name + (" (live)" if live else "")


def analysis_application_id(robot_name: str, hierarchy: str) -> str:
    """The Rerun application id of an ``analyze`` recording (one blueprint per robot and hierarchy)."""
    return _app_safe(f"hierbal {robot_name} analyze {hierarchy}".strip())


#: A corner of a plot for its legend (rerun's Corner2D names).
Corner = Literal["LeftBottom", "LeftTop", "RightBottom", "RightTop"]


def _series_view(key: str, name: str, legend: Corner | None = None, y_range=None):
    """A time-series view of ``plots/<key>``: legend in a corner off the curves, or hidden."""
    import rerun.blueprint as rrb

    legend_arch = (
        rrb.archetypes.PlotLegend(legend, visible=True)
        if legend
        else rrb.archetypes.PlotLegend(visible=False)
    )
    axis = rrb.archetypes.ScalarAxis(range=y_range, zoom_lock=True) if y_range else None
    return rrb.TimeSeriesView(
        origin=f"plots/{key}", name=name, plot_legend=legend_arch, axis_y=axis
    )


def simulation_blueprint(robot, tracks):
    """The 3D scene (and the balance seen from above) beside the experiment's command and its two
    evaluated errors; below them the QP (scale factors on a fixed [0, 1.05] axis and the status by
    name), the other errors, the sole forces, the torques of each run and the summary as tabs.
    The runs' colours name them (labels above the robots), so the error plots carry no legend over
    the curves."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            _scene_column(robot, tracks), _plot_column(robot, tracks), column_shares=[3, 2]
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


def _scene_column(robot, tracks):
    """The robots from the front right, and the floor overlays from above (robots left to right as
    in the scene; every contact's CoP)."""
    import rerun.blueprint as rrb

    half = 0.5 * (len(tracks) - 1) * ROBOT_SPACING
    eye = rrb.archetypes.EyeControls3D(
        position=[1.8 + 0.75 * half, -1.25 - 0.85 * half, 1.55],
        look_target=[0.0, 0.0, 0.72],
        eye_up=[0.0, 0.0, 1.0],
    )
    scene = rrb.Spatial3DView(
        origin="world",
        name=f"{robot.name}: {experiment_title(tracks[0].res)}",
        eye_controls=eye,
        line_grid=rrb.archetypes.LineGrid3D(visible=True, spacing=0.25),
    )
    floor = rrb.Spatial3DView(
        origin="world",
        name="balance from above: support polygon, CoM projection (orange), net CoP (white)",
        contents=[
            f"+ world/{tr.name}/{part}"
            for tr in tracks
            for part in (
                "support/**",
                "com/ground",
                "com/ground_desired",
                *(f"contacts/{c.name}/cop" for c in robot.structure.contacts),
            )
        ],
        eye_controls=rrb.archetypes.EyeControls3D(
            position=[0.01, 0.0, 0.35 + 0.25 * half],
            look_target=[0.01, 0.0, 0.0],
            eye_up=[-1.0, 0.0, 0.0],
        ),
        line_grid=rrb.archetypes.LineGrid3D(visible=True, spacing=0.05),
    )
    return rrb.Vertical(scene, floor, row_shares=[3, 1])


def _plot_column(robot, tracks):
    import rerun.blueprint as rrb

    Q = quantities(robot.structure)
    shown = [k for k in evaluated_quantities(tracks[0].res.experiment) if k in Q]
    others = [k for k in Q if k not in shown]

    def title(key):
        q = Q[key]
        return q.label + (f" ({', '.join(q.columns)})" if len(q.columns) > 1 else "")

    qp = rrb.Vertical(
        _series_view(
            "relaxation",
            "QP scale factors s (1 = task wrench applied in full)",
            "LeftBottom",
            (0.0, 1.05),
        ),
        rrb.StateTimelineView(origin="plots/qp_status", name="controller status / contact model"),
        name="QP",
    )
    tabs = rrb.Tabs(
        qp,
        rrb.Vertical(*[_series_view(k, title(k)) for k in others], name="other errors"),
        _series_view("normal_force", "contact normal forces [N]", "LeftBottom"),
        *[
            rrb.TimeSeriesView(
                origin=f"plots/torques/{tr.name}",
                name=f"torques {tr.label} [Nm]",
                plot_legend=rrb.archetypes.PlotLegend(visible=False),
            )
            for tr in tracks
        ],
        rrb.TextDocumentView(origin="info/summary", name="summary"),
        active_tab=0,
    )
    return rrb.Vertical(
        _series_view("command", "command input (reference)"),
        *[_series_view(k, title(k)) for k in shown],
        tabs,
        row_shares=[0.7, *([1.0] * len(shown)), 1.9],
    )


def analysis_blueprint(robot_name: str, hierarchy: str):
    """The coupling matrix (linear on [0, 1] and in decades) and its table beside the energy."""
    import rerun.blueprint as rrb

    title = f"{robot_name}, {hierarchy}"
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.TensorView(origin="analysis/coupling", name=f"coupling {title} (0 to 1)"),
                    rrb.TensorView(
                        origin="analysis/coupling_log10", name="log10 coupling (-8 to 0)"
                    ),
                ),
                rrb.TextDocumentView(origin="analysis/coupling_table", name="coupling table"),
            ),
            rrb.TimeSeriesView(
                origin="energy",
                name="energy [J]",
                plot_legend=rrb.archetypes.PlotLegend("RightTop", visible=True),
            ),
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
