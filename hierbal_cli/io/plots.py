"""Figures of runs like the paper's Figs. 3–7, written atomically as PNG (200 dpi), SVG or PDF.

One panel with the experiment's command input (the reference it changes, or the hand load), then
the two evaluated errors with the controllers overlaid under the paper's names; a dashed line
where the command starts, pushes shaded, a cross where a robot fell; the legend in a row below
the panels and the title wrapped, both outside the axes.
"""

from __future__ import annotations

import io
import textwrap
from pathlib import Path

import numpy as np

from ..errors import OutputError
from ..sim import get_experiment
from .files import atomic_write_bytes
from .quantities import (
    command_signal,
    evaluated_quantities,
    hierarchy_index,
    label_of,
    quantities,
)

#: Figure formats (the first is the default).
FORMATS = ("png", "svg", "pdf")
#: Resolution of raster figures [dpi].
DPI = 200
#: Colours of the controllers by their position among the model's hierarchies (as in the
#: recordings; the paper's Int-over-CoM, CoM-over-Int, HRO: blue, red, green).
COLORS = ("tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink")


def color_of(robot, hierarchy: str) -> str:
    """The colour of a controller in the figures."""
    return COLORS[hierarchy_index(robot, hierarchy) % len(COLORS)]


_TITLE_WIDTH = 95  # characters per title line


def plot_keys(experiment, structure) -> tuple[str, ...]:
    """The error quantities an experiment's figure shows (the two it evaluates that the model
    has tasks for)."""
    have = quantities(structure)
    return tuple(k for k in evaluated_quantities(experiment.name) if k in have)


def figure_format(path: Path, fmt: str | None = None) -> str:
    """``fmt``, or the one the file name ends with; refused unless one of :data:`FORMATS`."""
    fmt = (fmt or Path(path).suffix.lstrip(".") or FORMATS[0]).lower()
    if fmt not in FORMATS:
        raise OutputError(f"cannot write a figure as {fmt!r} ({path}): use .png, .svg or .pdf")
    return fmt


def make_figure(robot, results: list, title: str):
    """The matplotlib Figure of ``results`` (runs of one experiment, one per controller)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res0 = results[0]
    Q = quantities(robot.structure)
    keys = plot_keys(get_experiment(res0.experiment), robot.structure)
    cmd = command_signal(robot, res0)
    heights = ([0.55] if cmd is not None else []) + [1.0] * len(keys)
    fig, grid = plt.subplots(
        len(heights),
        1,
        figsize=(7.5, 1.1 + 2.2 * sum(heights)),
        sharex=True,
        squeeze=False,
        layout="constrained",
        gridspec_kw={"height_ratios": heights},
    )
    axes = list(grid[:, 0])
    if cmd is not None:
        _command_panel(axes.pop(0), res0, cmd)
    for ax, key in zip(axes, keys):
        q = Q[key]
        for r in results:
            ax.plot(
                r.series["t"],
                q.values(r.series)[:, 0],
                color=color_of(robot, r.hierarchy),
                lw=1.3,
                label=label_of(robot, r.hierarchy),
            )
            if r.fell and r.time_of_fall is not None and len(r.series["t"]):
                ax.plot(
                    [r.time_of_fall],
                    [q.values(r.series)[-1, 0]],
                    "x",
                    color=color_of(robot, r.hierarchy),
                    ms=8,
                    mew=2,
                )
        frame = f" ({q.columns[0]})" if key.startswith("hand") else ""
        ax.set_ylabel(f"{q.title}{frame}\n[{q.unit}]", fontsize=9)
        ax.set_ylim(bottom=0.0)
    all_axes = fig.axes
    for ax in all_axes:
        _marks(ax, res0, results)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
    all_axes[-1].set_xlabel("time [s]")
    handles, labels = all_axes[-1].get_legend_handles_labels()
    extra = [h for h in all_axes[0].get_legend_handles_labels()[0] if h.get_label() not in labels]
    fig.legend(
        handles + extra,
        labels + [h.get_label() for h in extra],
        loc="outside lower center",
        ncol=min(len(handles) + len(extra), 5),
        fontsize=8,
        frameon=False,
    )
    fig.suptitle("\n".join(textwrap.wrap(title, _TITLE_WIDTH)), fontsize=10)
    return fig


def _command_panel(ax, res, cmd) -> None:
    ax.plot(res.series["t"], cmd.values, color="0.25", lw=1.3, label="command input")
    ax.set_ylabel(f"{cmd.label}\n[{cmd.unit}]", fontsize=8)


def _marks(ax, res0, results) -> None:
    """A dashed line where the command starts; pushes shaded."""
    exp = get_experiment(res0.experiment)
    duration = res0.options.get("duration")
    t0 = exp.t_start * (1.0 if duration is None else duration / exp.duration)
    ax.axvline(t0, color="0.45", ls="--", lw=0.9, label="command starts")
    for r in results:
        f = r.series.get("push_force")
        if f is None or not len(f):
            continue
        on = np.linalg.norm(f, axis=1) > 0
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(int), 0]))
        t = r.series["t"]
        for a, b in zip(edges[::2], edges[1::2]):
            ax.axvspan(
                t[a],
                t[min(b, len(t) - 1)],
                color="tab:purple",
                alpha=0.12,
                lw=0,
                label="push" if a == edges[0] else None,
            )
        break


def save_figure(fig, path: Path, fmt: str | None = None) -> None:
    """Write ``fig`` to ``path`` atomically in ``fmt`` (default: from the suffix)."""
    import matplotlib.pyplot as plt

    fmt = figure_format(path, fmt)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=fmt, dpi=DPI)
    finally:
        plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())


def plot_results(
    path: Path, robot, results: list, title: str | None = None, fmt: str | None = None
) -> None:
    """The figure of ``results`` (one experiment) to ``path``, like Figs. 3–7."""
    results = list(results)
    if not results:
        raise OutputError("no simulation results to plot: run a simulation first")
    figure_format(path, fmt)
    res0 = results[0]
    if title is None:
        exp = get_experiment(res0.experiment)
        title = f"{exp.figure}: {res0.description} ({robot.name}, {res0.options.get('plant', '?')} plant)"
    save_figure(make_figure(robot, results, title), path, fmt)
