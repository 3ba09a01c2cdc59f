"""The time series of a recording, logged block by block, in the figures' units:

``plots/<quantity>/<run>``   task errors at the full 1 kHz (:func:`~.quantities.quantities`): the
                             hand task's ``hand_pos_err`` [mm] and ``hand_rot_err`` [deg] (a line
                             per frame, the evaluated one first), ``com_pos_err`` [mm],
                             ``com_rot_err`` [deg], ``<task>_pos_err`` / ``_rot_err`` of the others
``plots/command/<run>``      the experiment's command input (the reference it changes)
``plots/relaxation/<run>``   QP scale factors s of every task's wrench (``s_<task>``)
``plots/normal_force/<run>`` every contact's normal force [N], measured (the commanded ones hidden)
``plots/qp_status/<run>/controller``  the step's status by name (a state change at each change)
``plots/qp_status/<run>/contact``     whether the plant's contact wrench is inside the contact model
``plots/torques/<run>``      joint torques [Nm], one series per joint, every ``TORQUE_DECIMATE``-th step
``info/summary``             every run's metrics in mm/deg and its counters (markdown)
"""

from __future__ import annotations

import colorsys

import numpy as np

from hierbal_cli.base.contract import STATUSES

from .quantities import COUNTERS, command_signal, format_metric, quantities
from .rerun_scene import TIMELINE, shade

#: The torques are plotted at 1 kHz / TORQUE_DECIMATE (250 Hz: far above their bandwidth).
TORQUE_DECIMATE = 4
#: Colour of each status of the step in the state timeline (green: all task wrenches applied).
STATUS_COLORS = {
    "ok": (60, 160, 60),
    "relaxed": (230, 170, 0),
    "singular": (70, 130, 230),
    "qp_fallback": (210, 30, 30),
    "bad_input": (150, 0, 0),
    "recovered": (170, 80, 200),
    "saturated": (240, 110, 20),
    "watchdog": (90, 90, 90),
}
_CONTACT_STATES = (
    ("inside", "contact wrench inside the contact model", (60, 160, 60)),
    ("violated", "contact wrench outside the contact model", (210, 30, 30)),
)


def joint_palette(n: int) -> list[tuple[int, int, int]]:
    """N distinct colours (HSV wheel)."""
    out = []
    for k in range(n):
        r, g, b = colorsys.hsv_to_rgb(k / max(n, 1), 0.75, 0.9)
        out.append((int(round(255 * r)), int(round(255 * g)), int(round(255 * b))))
    return out


def log_plots_static(rec, robot, tracks) -> None:
    """The series' names, colours and widths, and the state names of the status lanes."""
    import rerun as rr

    st = robot.structure
    Q = quantities(st)
    k = st.n_contacts
    for tr in tracks:
        c, lab = tr.color, tr.label

        def lines(columns, widths=(2.0, 1.0), c=c, lab=lab):
            names = [f"{lab} {col}" for col in columns] if len(columns) > 1 else [lab]
            return (
                names,
                shades(c, len(names)),
                [widths[min(i, len(widths) - 1)] for i in range(len(names))],
            )

        styles = {key: lines(q.columns) for key, q in Q.items()}
        styles["command"] = ([lab], [c], [1.5])
        styles["relaxation"] = lines([f"s_{t.name}" for t in st.tasks], (2.0, 1.5, 1.0))
        measured = shades(c, k)
        styles["normal_force"] = (
            [f"{lab} {x.name}" for x in st.contacts] + [f"{lab} {x.name} cmd" for x in st.contacts],
            measured + [shade(col, 0.3) for col in measured],
            [1.5] * (2 * k),
        )
        for key, (names, colors, widths) in styles.items():
            visible = [True] * k + [False] * k if key == "normal_force" else None
            rec.log(
                f"plots/{key}/{tr.name}",
                rr.SeriesLines(names=names, colors=colors, widths=widths, visible_series=visible),
                static=True,
            )
        joints = [j.removesuffix("_joint") for j in (tr.res.joint_names or robot.joint_names)]
        rec.log(
            f"plots/torques/{tr.name}",
            rr.SeriesLines(
                names=joints, colors=joint_palette(len(joints)), widths=[1.0] * len(joints)
            ),
            static=True,
        )
        rec.log(
            f"plots/qp_status/{tr.name}/controller",
            rr.StateConfiguration(
                values=[name for name, _ in STATUSES],
                labels=[f"{lab}: {name}" for name, _ in STATUSES],
                colors=[STATUS_COLORS.get(name, (128, 128, 128)) for name, _ in STATUSES],
            ),
            static=True,
        )
        rec.log(
            f"plots/qp_status/{tr.name}/contact",
            rr.StateConfiguration(
                values=[v for v, _, _ in _CONTACT_STATES],
                labels=[f"{lab}: {d}" for _, d, _ in _CONTACT_STATES],
                colors=[col for _, _, col in _CONTACT_STATES],
            ),
            static=True,
        )


def _grid(lo: int, hi: int, d: int) -> np.ndarray:
    """The rows in ``[lo, hi)`` that are multiples of ``d`` (one grid across blocks)."""
    return np.arange(-(-lo // d) * d, hi, d)


def log_plots_block(
    rec, robot, tracks, k0: int, k1: int, n_rows: list[int], decimate: int = 1
) -> None:
    """Rows ``[k0, k1)`` of every track's series (a track with fewer rows stops at its last),
    every ``decimate``-th row (the status at every row: only its changes are logged)."""
    for tr, n in zip(tracks, n_rows):
        lo, hi = k0, min(k1, n)
        if hi > lo:
            _log_track_rows(rec, robot, tr, lo, hi, decimate)


def _log_track_rows(rec, robot, tr, lo: int, hi: int, decimate: int) -> None:
    import rerun as rr

    S = tr.series
    rows = _grid(lo, hi, decimate)
    if rows.size == 0:
        rows = np.arange(lo, lo)
    times = rr.TimeColumn(TIMELINE, duration=S["t"][rows])

    def send(key, values, at=times):
        values = np.asarray(values, dtype=float).reshape(len(values), -1)
        rec.send_columns(
            f"plots/{key}/{tr.name}",
            indexes=[at],
            columns=rr.Scalars.columns(scalars=values),
            strict=True,
        )

    if rows.size:
        st = robot.structure
        Q = quantities(st)
        view = {k: S[k][rows] for k in {q.source for q in Q.values()}}
        for key, q in Q.items():
            send(key, q.values(view))
        cmd = command_signal(robot, tr.res, rows)
        if cmd is not None:
            send("command", cmd.values)
        send("relaxation", S["s"][rows])
        # the normal force of each contact: measured (its frame's z), then commanded (world z)
        normal = [S["F_sole"][rows, i, 2] for i in range(st.n_contacts)]
        normal += [S["F_bal"][rows, sl.start + 2] for sl in st.force_slices()]
        send("normal_force", np.column_stack(normal))
    tk = _grid(lo, hi, max(TORQUE_DECIMATE, decimate))
    if tk.size:
        send("torques", S["tau"][tk], at=rr.TimeColumn(TIMELINE, duration=S["t"][tk]))
    names = [name for name, _ in STATUSES]
    _send_changes(
        rec,
        f"plots/qp_status/{tr.name}/controller",
        S["t"],
        S["status"],
        lo,
        hi,
        lambda c: names[int(c)] if 0 <= int(c) < len(names) else f"code {int(c)}",
    )
    _send_changes(
        rec,
        f"plots/qp_status/{tr.name}/contact",
        S["t"],
        S["violated"],
        lo,
        hi,
        lambda v: "violated" if v else "inside",
    )


def _send_changes(rec, ent: str, t, codes, lo: int, hi: int, name_of) -> None:
    """One state change at ``lo`` (if the run starts there) and at each row where ``codes``
    changes in ``[lo, hi)``."""
    import rerun as rr

    c = np.asarray(codes[max(lo - 1, 0) : hi])
    changed = np.flatnonzero(c[1:] != c[:-1]) + 1
    idx = (changed + max(lo - 1, 0)).tolist()
    if lo == 0:
        idx = [0] + [i for i in idx if i != 0]
    if not idx:
        return
    rec.send_columns(
        ent,
        indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(t)[idx])],
        columns=rr.StateChange.columns(state=[name_of(codes[i]) for i in idx]),
        strict=True,
    )


def shades(color, k: int) -> list:
    """``k`` shades of ``color``: itself, then lighter and darker in turn."""
    steps = (0.0, 0.45, -0.35, 0.25, -0.2, 0.6)
    return [shade(color, steps[i % len(steps)]) if i else color for i in range(k)]


def summary_markdown(tracks, robot_name: str) -> str:
    """Every run's metrics (mm, deg) and counters, and what the 3D scene draws."""
    results = [tr.res for tr in tracks]
    head = [
        f"**{r.experiment}** / {tr.label}: {r.description} (plant {r.options.get('plant', '?')}, "
        f"backend {r.options.get('backend', '?')}"
        + (f", fell at {r.time_of_fall:.3f} s" if r.fell else "")
        + ")"
        for tr, r in zip(tracks, results)
    ]
    lines = [
        "| metric | " + " | ".join(tr.label for tr in tracks) + " |",
        "|---|" + "---|" * len(tracks),
    ]
    for k in sorted({k for r in results for k in r.metrics}):
        vals = [r.metrics.get(k) for r in results]
        lines.append(
            f"| {k} | " + " | ".join("" if v is None else format_metric(k, v) for v in vals) + " |"
        )
    for key, text in COUNTERS:
        lines.append(
            f"| {text} | " + " | ".join(str(r.counts.get(key, "")) for r in results) + " |"
        )
    rt = [f"{r.sim_time_s / r.wall_time_s:.1f}x" if r.wall_time_s else "" for r in results]
    lines.append("| real-time factor | " + " | ".join(rt) + " |")
    legend = (
        "**Scene** (" + robot_name + "): orange sphere = CoM, green = its reference, with their "
        "floor projections and the plumb line; coloured outline on the floor = support polygon, "
        "white dot = net CoP; thick arrows = measured contact forces rising to their CoPs, thin "
        "light arrows = commanded F_bal (drawn 4 cm outside the contact); purple arrows = external "
        "loads (hand loads, pushes), labelled in N; axes = the tasks' frames and the CoM frame "
        "(large: actual, small: desired)."
    )
    return "\n\n".join(head) + "\n\n" + "\n".join(lines) + "\n\n" + legend + "\n"


def log_summary(rec, tracks, robot_name: str) -> None:
    """Log the run's summary table as a static text document."""
    import rerun as rr

    rec.log(
        "info/summary",
        rr.TextDocument(summary_markdown(tracks, robot_name), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
