"""What a sweep leaves for the user: ``report.md`` and ``report.json``, the polar plot of the
push limits, the survival heat maps and the worst case re-simulated as an ``.rrd``.

Everything is computed from the stored rows (:func:`~hierbal_cli.sweep.results.read_results`),
so a report can be rebuilt from a results folder at any time. For a bisection study each chain's
limit is its bracket after the stored runs (:func:`chain_limits`); a push-magnitude limit is put
beside the capture-point bound of the linear inverted pendulum (:mod:`.bound`) with their ratio.
"""

from __future__ import annotations

import io
import math
import os
import shutil
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import HierbalError, SweepError
from ..io.files import atomic_write_bytes, write_json
from ..io.recording import write_rrd
from .bound import StandingBound
from .results import as_columns
from .study import AXES
from .tasks import Plan, Task

#: m, a run that survives with a CoM error above this has sagged: not standing any more.
SAG_LIMIT = 0.1

_COLORS = {"int-over-com": "tab:blue", "com-over-int": "tab:red", "hro": "tab:green"}


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.4g}"


def chain_limits(plan: Plan, cols: dict) -> list[dict]:
    """Per chain of ``plan``: its fixed parameters, ``limit`` (the largest value survived, the
    surviving end if none), ``falls`` (the smallest that fell), ``runs`` stored, and
    ``censored``: "≥" when no run fell (the limit may be higher), "≤" when none survived."""
    fell = dict(zip(cols.get("key", []), cols.get("fell", [])))
    reason = dict(zip(cols.get("key", []), cols.get("fall_reason", [])))
    out = []
    for chain in plan.chains:
        state, runs, why = chain.start(), 0, ""
        while state.step < chain.steps and chain.task(state).key in fell:
            key = chain.task(state).key
            if fell[key]:
                why = reason.get(key, "")  # the last fall tried is the one nearest the limit
            state = state.after(bool(fell[key]))
            runs += 1
        censored = (
            "" if state.any_fell and state.any_survived else ("≥" if not state.any_fell else "≤")
        )
        out.append(
            {
                **dict(chain.base.params),
                "limit": state.survives,
                "falls": state.falls,
                "runs": runs,
                "complete": runs == chain.steps,
                "censored": censored if runs else "",
                "resolution": chain.resolution(),
                "why it fell": why,
            }
        )
    return out


def _limit_rows(plan: Plan, limits: list[dict], bound: StandingBound | None) -> list[dict]:
    """The limits with the capture-point bound and the ratio (push-magnitude bisections)."""
    rows = []
    for lim in limits:
        r = dict(lim)
        if plan.study.bisect_axis == "push.magnitude" and bound is not None:
            r["bound"] = bound.force(
                lim["push.azimuth"], lim["push.duration"], lim["push.elevation"]
            )
            r["ratio"] = lim["limit"] / r["bound"]
            r["impulse"] = lim["limit"] * lim["push.duration"]
            r["bound Ns"] = r["bound"] * lim["push.duration"]
            r["m ω d Ns"] = bound.short_impulse(lim["push.azimuth"], lim["push.elevation"])
        rows.append(r)
    return rows


def _group_axes(plan: Plan) -> list[str]:
    s = plan.study
    return [
        n
        for n in s.varied
        if n != "hierarchy" and n != s.bisect_axis and s.axes[n].mode != "random"
    ]


def _summary_rows(plan: Plan, cols: dict, hierarchy: str) -> list[dict]:
    """Per combination of the grid axes (random axes pooled): runs, the share survived, the
    median time of the falls, and over the runs survived the error maxima, the smallest CoP
    margin, the largest sole slide and the mean number of relaxed steps."""
    keys = _group_axes(plan)
    sel = np.flatnonzero(cols["hierarchy"] == hierarchy)
    groups = defaultdict(list)
    for i in sel:
        groups[tuple(cols[k][i] for k in keys)].append(i)
    out = []

    def worst(name, idx, fn, scale=1e3):
        return scale * float(fn(cols[name][idx])) if len(idx) else math.nan

    for combo, members in sorted(
        groups.items(), key=lambda kv: tuple((isinstance(x, str), x) for x in kv[0])
    ):
        idx = np.array(members)
        fell = cols["fell"][idx].astype(bool)
        up = idx[~fell]
        pushed = cols["push.magnitude"][idx].astype(float) > 0
        early = fell & pushed & (cols["time_of_fall"][idx] < cols["push.onset"][idx])
        sag = cols["com_pos_err_max"][up] > SAG_LIMIT
        out.append(
            {
                **dict(zip(keys, combo)),
                "runs": len(idx),
                "survived %": 100.0 * (1 - fell.mean()),
                "fell before the push": int(early.sum()),
                f"survived, CoM sag > {1e3 * SAG_LIMIT:g} mm": int(sag.sum()),
                "t fall median s": float(np.median(cols["time_of_fall"][idx][fell]))
                if fell.any()
                else math.nan,
                "CoM err max mm": worst("com_pos_err_max", up, np.nanmax),
                "hand err max mm": worst("hand_pos_err_max", up, np.nanmax),
                "CoP margin min mm": worst("cop_margin_min", up, np.nanmin),
                "sole slide max mm": worst("foot_slide_max", up, np.nanmax),
                "relaxed steps mean": worst("steps_relaxed", up, np.mean, 1.0),
            }
        )
    return out


def _sensitivity_rows(plan: Plan, cols: dict, hierarchy: str) -> list[dict]:
    """Per random axis: the share of runs survived in the lower, middle and upper third of its
    samples (the other axes pooled), and the value range of each third."""
    sel = cols["hierarchy"] == hierarchy
    out = []
    for name in (n for n in plan.study.varied if plan.study.axes[n].mode == "random"):
        x, up = cols[name][sel].astype(float), ~cols["fell"][sel].astype(bool)
        edges = np.quantile(x, [0.0, 1 / 3, 2 / 3, 1.0]) if x.size else np.zeros(4)
        row: dict[str, str | float] = {"axis": name}
        for j, label in enumerate(("low", "middle", "high")):
            cell = (x >= edges[j]) & ((x < edges[j + 1]) if j < 2 else (x <= edges[j + 1]))
            row[f"{label} third"] = f"{edges[j]:.3g}..{edges[j + 1]:.3g}"
            row[f"survived % ({label})"] = (
                100.0 * float(up[cell].mean()) if cell.any() else math.nan
            )
        out.append(row)
    return out


def _table(rows: list[dict], columns: list[str]) -> list[str]:
    if not rows:
        return ["(no runs)"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c)) for c in columns) + " |")
    return lines


def _limit_table(plan: Plan, rows: list[dict]) -> list[str]:
    axis = plan.study.bisect_axis
    if axis is None:  # only a bisection study has limits
        raise SweepError("the study bisects no axis, so it has no limit table")
    cols = _group_axes(plan) + ["limit", "resolution", "runs"]
    if axis == "push.magnitude":
        cols += ["impulse", "bound", "ratio", "bound Ns", "m ω d Ns"]
    cols += ["why it fell"]
    shown = []
    for r in rows:
        r = dict(r)
        r["limit"] = f"{r['censored']}{r['limit']:.4g}"
        shown.append(r)
    unit = AXES[axis].unit
    head = [
        f"Largest {axis} survived [{unit}] (bisection from {plan.chains[0].survives:g} towards "
        f"{plan.chains[0].falls:g}, {plan.chains[0].steps} runs per chain)"
    ]
    if axis == "push.magnitude":
        head.append(
            "impulse = limit × push duration [Ns]; bound = the capture-point bound of standing "
            "balance without a step for a push of this duration [N] (bound Ns: × duration); "
            "ratio = limit / bound; m ω d = the bound of an instantaneous push [Ns], what one "
            "computes by hand"
            + "".join(
                f"; for {T:g} s the finite-duration bound is {100 * (x - 1):.0f} % above m ω d"
                for T, x in sorted(
                    {
                        (r["push.duration"], r["bound Ns"] / r["m ω d Ns"])
                        for r in rows
                        if "bound Ns" in r
                    }
                )[:1]
            )
            + "."
        )
    head.append(
        "why it fell: the fall reason of the run nearest above the limit (a sole that slid, the "
        "plant's fall, the contact model left)."
    )
    return head + [""] + _table(shown, cols)


def _compare_table(plan: Plan, rows: list[dict]) -> list[str]:
    """The controllers side by side: the limit of each hierarchy per point of the other grid
    axes, the best one, and whether the spread is within the bisection's resolution."""
    hierarchies = list(plan.study.axes["hierarchy"].values)
    if len(hierarchies) < 2 or not rows:
        return []
    keys = _group_axes(plan)
    by: defaultdict[tuple, dict] = defaultdict(dict)
    for r in rows:
        by[tuple(r[k] for k in keys)][r["hierarchy"]] = r
    res = max(r["resolution"] for r in rows)
    table = []
    for combo, per in sorted(
        by.items(), key=lambda kv: tuple((isinstance(x, str), x) for x in kv[0])
    ):
        row = dict(zip(keys, combo))
        lim = {h: per[h]["limit"] for h in hierarchies if h in per}
        for h in hierarchies:
            row[h] = f"{per[h]['censored']}{per[h]['limit']:.4g}" if h in per else "-"
        spread = max(lim.values()) - min(lim.values()) if lim else math.nan
        top = max(lim.values()) if lim else math.nan
        best = " = ".join(h for h in lim if top - lim[h] <= res)  # the best, within resolution
        row["best"] = best if spread > res else "within resolution"
        row["spread"] = spread
        table.append(row)
    axis = plan.study.bisect_axis
    if axis is None:  # no chains, no limits to compare
        return []
    return [
        f"## Controllers side by side: largest {axis} survived [{AXES[axis].unit}]",
        "",
        f"Resolution {res:.3g} {AXES[axis].unit} (the bisection's last bracket): a spread of one "
        "resolution or less between controllers is within the resolution (no controller is "
        "better there).",
        "",
        *_table(table, [*keys, *hierarchies, "spread", "best"]),
        "",
    ]


def _markdown(
    plan: Plan, cols: dict, limit_rows: list[dict], bound, run_info: dict, figures: list[str]
) -> str:
    s = plan.study
    lines = (
        [f"# Sweep {s.name}", ""]
        + ([s.description, ""] if s.description else [])
        + [
            f"Model {s.model} (hash {run_info['model_hash'][:12]}), hierbal {run_info['hierbal_version']}, "
            f"{s.duration:g} s per run; {len(cols['key'])} of {plan.total} runs stored; varied: "
            f"{', '.join(s.varied) or '(nothing)'}.",
            "",
        ]
    )
    if bound is not None:
        lines += [
            f"Capture-point bound: CoM height {bound.height:.3f} m, ω = {bound.omega:.3f} 1/s, mass "
            f"{bound.mass:.2f} kg, support polygon (x, y) [m] "
            + ", ".join(f"({x:.3f}, {y:.3f})" for x, y in bound.polygon)
            + f", CoM ground projection ({bound.com[0]:.3f}, {bound.com[1]:.3f}).",
            "",
        ]
    if plan.chains:
        lines += _compare_table(plan, limit_rows)
    for h in s.axes["hierarchy"].values:
        lines += [f"## {h}", ""]
        if plan.chains:
            lines += _limit_table(plan, [r for r in limit_rows if r["hierarchy"] == h]) + [""]
        rows = _summary_rows(plan, cols, h)
        if plan.chains:
            lines += [
                "Every run of the chains (the bisection's steps); errors, margins and slides of the runs "
                "survived:",
                "",
            ]
        lines += _table(rows, list(rows[0]) if rows else []) + [""]
        sens = _sensitivity_rows(plan, cols, h)
        if sens:
            lines += [
                "Survival against each random axis (its samples in thirds, the other axes pooled):",
                "",
            ]
            lines += _table(sens, list(sens[0])) + [""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _savefig(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def plot_polar(path: Path, plan: Plan, limit_rows: list[dict], bound: StandingBound | None) -> bool:
    """Largest push survived against direction, one curve per hierarchy (and plant), the worst
    over the other axes; the capture-point bound dashed. False when the study has no such limit."""
    if plan.study.bisect_axis != "push.magnitude" or "push.azimuth" not in plan.study.varied:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6.5, 6.5))
    ax = fig.add_subplot(projection="polar")
    curves: defaultdict[tuple[str, str], defaultdict[float, list[float]]] = defaultdict(
        lambda: defaultdict(list)
    )
    for r in limit_rows:
        curves[(r["hierarchy"], r["plant"])][r["push.azimuth"]].append(r["limit"])
    styles = ["-", "--", ":", "-."]
    plants = sorted({p for _, p in curves})
    for (h, p), by_az in sorted(curves.items()):
        az = np.array(sorted(by_az))
        lim = np.array([min(by_az[a]) for a in az])
        th = np.radians(np.append(az, az[0]))
        ax.plot(
            th,
            np.append(lim, lim[0]),
            styles[plants.index(p) % 4],
            marker="o",
            ms=3,
            color=_COLORS.get(h),
            label=f"{h} ({p})",
        )
    if bound is not None:
        T = min(r["push.duration"] for r in limit_rows)
        az = np.arange(0.0, 361.0, 2.0)
        ax.plot(
            np.radians(az),
            [bound.force(a, T) for a in az],
            "k--",
            lw=1,
            label=f"capture-point bound ({T:g} s)",
        )
    ax.set_title(f"{plan.study.name}: largest push survived [N] against direction", fontsize=10)
    ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.18), fontsize=8, ncol=2)
    fig.tight_layout()
    _savefig(fig, path)
    return True


#: Runs per heat-map cell that a binned (random) axis aims at: one run per cell is noise.
RUNS_PER_CELL = 10


def _bins(values: np.ndarray, n_max: int = 12, others: int = 1) -> tuple[np.ndarray, list[str]]:
    """Cell index per value and the cell labels: the distinct values (at most ``n_max``), else
    bins of equal counts (quantiles), as many as keep ~:data:`RUNS_PER_CELL` runs per cell
    when the other axis has ``others`` cells (2 to 8 bins)."""
    if values.dtype.kind in "OUS" or len(np.unique(values)) <= n_max:
        uniq = sorted(set(values.tolist()), key=lambda v: (isinstance(v, str), v))
        index = {v: i for i, v in enumerate(uniq)}
        return np.array([index[v] for v in values.tolist()]), [_fmt(v) for v in uniq]
    k = int(np.clip(len(values) // (RUNS_PER_CELL * max(others, 1)), 2, 8))
    edges = np.quantile(values.astype(float), np.linspace(0.0, 1.0, k + 1))
    idx = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, k - 1)
    return idx, [f"{edges[i]:.3g}..{edges[i + 1]:.3g}" for i in range(k)]


def _axis_label(name: str) -> str:
    unit = AXES[name].unit
    return f"{name} [{unit}]" if unit and unit != "-" else name


def plot_heatmaps(path: Path, plan: Plan, cols: dict, limit_rows: list[dict]) -> bool:
    """One panel per hierarchy (titled with the paper's name) over the study's two heat-map
    axes, all panels on one colour scale, each cell's value written in it: the share of runs
    survived [%], or for a bisection study whose bisected axis is not one of the two, the mean
    limit [its unit]. A random axis is binned in equal-count bins that keep several runs per cell."""
    if plan.study.heatmap is None or not len(cols["key"]):
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a, b = plan.study.heatmap
    bisect = plan.study.bisect_axis
    use_limits = bool(plan.chains) and bisect is not None and bisect not in (a, b)
    if use_limits and bisect is not None:  # one value per chain: its limit
        data = {k: np.array([r[k] for r in limit_rows]) for k in (a, b, "hierarchy")}
        values = np.array([r["limit"] for r in limit_rows], dtype=float)
        label = f"mean largest {_axis_label(bisect)}"
    else:  # one value per run: survived or not
        data, values = cols, 100.0 * (1.0 - cols["fell"].astype(float))
        label = "survived [%]"
    panels = [None] if "hierarchy" in (a, b) else list(plan.study.axes["hierarchy"].values)
    n_b = len(np.unique(np.asarray(data[b]))) if np.asarray(data[b]).dtype.kind in "OUS" else 1
    ia, la = _bins(np.asarray(data[a]), others=min(n_b, 12) * len(panels))
    ib, lb = _bins(np.asarray(data[b]), others=len(la) * len(panels))
    grids = []
    for h in panels:
        sel = np.ones(len(values), bool) if h is None else np.asarray(data["hierarchy"]) == h
        grid = np.full((len(lb), len(la)), np.nan)
        for j in range(len(lb)):
            for i in range(len(la)):
                cell = sel & (ia == i) & (ib == j)
                if cell.any():
                    grid[j, i] = np.mean(values[cell])
        grids.append(grid)
    finite = np.concatenate([g[np.isfinite(g)] for g in grids])
    vmin, vmax = (
        (float(finite.min()), float(finite.max())) if use_limits and finite.size else (0.0, 100.0)
    )
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.2 * len(panels) + 1, 3.8), squeeze=False, layout="constrained"
    )
    for ax, h, grid in zip(axes[0], panels, grids):
        im = ax.imshow(
            grid,
            origin="lower",
            aspect="auto",
            cmap="viridis" if use_limits else "RdYlGn",
            vmin=vmin,
            vmax=vmax,
        )
        for j in range(len(lb)):
            for i in range(len(la)):
                if np.isfinite(grid[j, i]):
                    ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(la)), la, rotation=60, fontsize=7)
        ax.set_yticks(range(len(lb)), lb, fontsize=7)
        ax.set_xlabel(_axis_label(a))
        ax.set_ylabel(_axis_label(b))
        ax.set_title("all" if h is None else plan.labels.get(h, h), fontsize=9)
    fig.colorbar(im, ax=list(axes[0]), label=label)
    _savefig(fig, path)
    return True


def worst_row(plan: Plan, cols: dict) -> int | None:
    """Index of the worst run: the weakest bisected value that fell (bisection studies), else
    the earliest fall, else the largest CoM error; None without runs."""
    n = len(cols["key"])
    if not n:
        return None
    fell = cols["fell"].astype(bool)
    axis = plan.study.bisect_axis
    if fell.any():
        score = cols[axis] if axis else cols["time_of_fall"]
        order = np.where(fell, np.nan_to_num(score.astype(float), nan=np.inf), np.inf)
        if axis and plan.chains[0].falls < plan.chains[0].survives:
            order = np.where(fell, -score.astype(float), np.inf)
        return int(np.argmin(order))
    return int(np.nanargmax(cols["com_pos_err_max"]))


def task_of_row(cols: dict, i: int) -> Task:
    """The task that row ``i`` ran (its parameters back from the columns; the key is checked)."""
    params = tuple(
        (n, (str(cols[n][i]) if AXES[n].kind != "float" else float(cols[n][i]))) for n in AXES
    )
    task = Task(
        params,
        str(cols["model"][i]),
        float(cols["duration"][i]),
        float(cols["max_foot_slide"][i]),
        str(cols["chain"][i]),
        int(cols["step"][i]),
    )
    if task.key != cols["key"][i]:
        raise SweepError(
            f"row {cols['key'][i]} does not match its parameters: the results folder was edited"
        )
    return task


def write_report(
    out_dir: Path,
    plan: Plan,
    table,
    run_info: dict,
    bound: StandingBound | None = None,
    runner=None,
) -> Path:
    """Write ``report.md``, ``report.json``, ``polar.png``, ``heatmap.png`` and (with a
    ``runner``) ``worst.rrd`` into ``out_dir`` from the stored rows ``table``.

    Everything is made in a hidden staging folder of ``out_dir`` first and moved into place only
    when all of it is made, ``report.md`` last, so that a stop while the report is made (Ctrl-C,
    a full disk) leaves the previous report or none, never figures without their report."""
    out_dir = Path(out_dir)
    stage = out_dir / f".report-{os.getpid()}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    try:
        made = _make_report(stage, plan, table, run_info, bound, runner)
        for name in sorted(made, key=lambda n: n == "report.md"):
            os.replace(stage / name, out_dir / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return out_dir / "report.md"


def _make_report(out_dir: Path, plan, table, run_info, bound, runner) -> list[str]:
    """The report's files, written into ``out_dir``; returns their names."""
    cols = as_columns(table)
    limits = _limit_rows(plan, chain_limits(plan, cols), bound) if plan.chains else []
    figures = [
        f
        for f, made in (
            ("polar.png", plot_polar(out_dir / "polar.png", plan, limits, bound)),
            ("heatmap.png", plot_heatmaps(out_dir / "heatmap.png", plan, cols, limits)),
        )
        if made
    ]
    worst = worst_row(plan, cols)
    info = dict(run_info)
    rrd = []
    if worst is not None:
        task = task_of_row(cols, worst)
        info["worst"] = {
            "key": task.key,
            "params": dict(task.params),
            "fell": bool(cols["fell"][worst]),
            "time_of_fall": cols["time_of_fall"][worst],
            "fall_reason": cols["fall_reason"][worst],
        }
        if runner is not None:
            why = _write_worst_rrd(out_dir / "worst.rrd", runner, task)
            info["worst"]["rrd"] = why or "worst.rrd"
            rrd = [] if why else ["worst.rrd"]
    text = _markdown(plan, cols, limits, bound, info, figures)
    if worst is not None:
        w = info["worst"]
        text += (
            f"\nWorst case (`worst.rrd`{'' if runner else ', not re-simulated'}): run {w['key']}, "
            + ", ".join(f"{n} = {_fmt(w['params'][n])}" for n in plan.study.varied)
            + (
                f"; fell at {w['time_of_fall']:.3f} s ({w['fall_reason']})"
                if w["fell"]
                else "; survived"
            )
            + ".\n"
        )
    write_json(out_dir / "report.json", {"study": plan.study.as_dict(), **info, "limits": limits})
    atomic_write_bytes(out_dir / "report.md", text.encode())
    return [*figures, *rrd, "report.json", "report.md"]


def _write_worst_rrd(path: Path, runner, task: Task) -> str:
    """Re-simulate ``task`` and record it; returns "" or why it could not be recorded."""
    try:
        res = runner.simulate(task)
    except HierbalError as exc:
        return f"the re-simulation failed: {exc}"
    write_rrd(path, runner.robot, [res])
    return ""
