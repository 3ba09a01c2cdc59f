"""What the figures, the recordings and the report show of a run, in one place and in the units
they show it in: the task errors in mm and deg (of the model's tasks: the hand task, its first
``frame6d`` task, frame by frame; the ``com_frame`` task; every other non-posture task), the
command input of each experiment, the external loads (the experiment's hand loads and any pushes)
and the names of the controllers (the model's hierarchies' labels)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hierbal_cli.base.structure import Structure, Task

from ..control import References
from ..sim import SERIES_KEYS, Profile, get_experiment

RAD2DEG = 180.0 / math.pi


def hand_task(structure: Structure) -> Task | None:
    """The hand task of a run's series: the model's first ``frame6d`` task (the paper's
    interaction task), or None."""
    return next((t for t in structure.tasks if t.type == "frame6d"), None)


def com_task(structure: Structure) -> Task | None:
    """The model's ``com_frame`` task (the paper's frame C), or None."""
    return next((t for t in structure.tasks if t.type == "com_frame"), None)


def task_error_keys(structure: Structure) -> dict[str, str]:
    """The series key of each non-posture task's errors, as the closed loop records them:
    ``e_int`` for the hand task, ``e_c`` for the ``com_frame`` task, ``e_<task>`` for every
    other (``e_task_<task>`` where that would be another series' name)."""
    hand, com = hand_task(structure), com_task(structure)
    taken = set(SERIES_KEYS)
    out: dict[str, str] = {}
    for t in structure.tasks:
        if t.type == "posture":
            continue
        if t is hand:
            out[t.name] = "e_int"
        elif t is com:
            out[t.name] = "e_c"
        else:
            key = f"e_{t.name}"
            out[t.name] = f"e_task_{t.name}" if key in taken else key
    return out


@dataclass(frozen=True)
class Quantity:
    """A task error shown over time: the norms of ``series[source][:, sl]`` for each slice of
    ``slices``, times ``scale`` (m → mm, rad → deg). ``columns`` names the lines (for the hand
    task its frames' keys, the evaluated one first)."""

    key: str
    title: str
    unit: str
    scale: float
    source: str
    slices: tuple[slice, ...]
    columns: tuple[str, ...]

    @property
    def label(self) -> str:
        return f"{self.title} [{self.unit}]"

    def values(self, S: dict) -> np.ndarray:
        """(N, len(columns)) error norms in :attr:`unit`."""
        e = S[self.source]
        return (
            np.stack([np.linalg.norm(e[:, sl], axis=1) for sl in self.slices], axis=1) * self.scale
        )


def evaluated_frame(hand: Task) -> int:
    """The frame of the hand task the paper evaluates (the right hand, its second frame on Talos;
    the only one of a one-frame task), as the run's metrics take it."""
    return min(1, hand.n_frames - 1)


def error_rows(t: Task) -> list[tuple[slice | None, slice | None]]:
    """Per frame of a non-posture task, its (position, rotation) rows of the task's errors
    ``e_t`` (None where the kind has no such part): 6 per frame for ``frame6d`` and
    ``com_frame``, 3 for ``position3d`` (position) and ``orientation3d`` (rotation)."""
    out: list[tuple[slice | None, slice | None]] = []
    for f in range(max(1, t.n_frames)):
        if t.type in ("frame6d", "com_frame"):
            out.append((slice(6 * f, 6 * f + 3), slice(6 * f + 3, 6 * f + 6)))
        elif t.type == "position3d":
            out.append((slice(3 * f, 3 * f + 3), None))
        else:
            out.append((None, slice(3 * f, 3 * f + 3)))
    return out


def quantities(structure: Structure) -> dict[str, Quantity]:
    """The task errors of a model's runs, keyed as the run's metrics: ``hand_pos_err`` and
    ``hand_rot_err`` (the hand task, a line per frame, the evaluated frame first), ``com_pos_err``
    and ``com_rot_err`` (the ``com_frame`` task), ``<task>_pos_err`` / ``<task>_rot_err`` of every
    other non-posture task (a line per frame)."""
    hand, com = hand_task(structure), com_task(structure)
    keys = task_error_keys(structure)
    out: dict[str, Quantity] = {}
    if hand is not None:
        r = evaluated_frame(hand)
        order = [r] + [f for f in range(hand.n_frames) if f != r]
        rows = error_rows(hand)
        cols = tuple(hand.keys[f] for f in order)
        for part, (what, unit, scale) in enumerate(
            (("position", "mm", 1e3), ("orientation", "deg", RAD2DEG))
        ):
            key = ("hand_pos_err", "hand_rot_err")[part]
            sls = tuple(sl for sl in (rows[f][part] for f in order) if sl is not None)
            out[key] = Quantity(key, f"hand {what} error", unit, scale, "e_int", sls, cols)
    if com is not None:
        out["com_pos_err"] = Quantity(
            "com_pos_err", "CoM position error", "mm", 1e3, "e_c", (slice(0, 3),), ("CoM",)
        )
        out["com_rot_err"] = Quantity(
            "com_rot_err",
            "CoM-frame orientation error",
            "deg",
            RAD2DEG,
            "e_c",
            (slice(3, 6),),
            ("CoM frame",),
        )
    for t in structure.tasks:
        if t.type == "posture" or t in (hand, com):
            continue
        rows = error_rows(t)
        cols = t.keys or (t.name,)
        for part, (tag, what, unit, scale) in enumerate(
            (("pos", "position", "mm", 1e3), ("rot", "orientation", "deg", RAD2DEG))
        ):
            sls = tuple(sl for sl in (r[part] for r in rows) if sl is not None)
            if len(sls) == len(rows):
                key = f"{t.name}_{tag}_err"
                out[key] = Quantity(
                    key, f"{t.name} {what} error", unit, scale, keys[t.name], sls, cols
                )
    return out


def hierarchy_index(robot, hierarchy: str) -> int:
    """The position of a hierarchy among the model's (its colour in figures and recordings)."""
    for i, h in enumerate(robot.structure.hierarchies):
        if hierarchy in (h.name, h.c_name):
            return i
    return len(robot.structure.hierarchies)


def label_of(robot, hierarchy: str) -> str:
    """The name of a controller in figures and reports: its hierarchy's ``label`` in the model
    TOML ("Int. over CoM", "CoM over Int.", "HRO" for the paper's), else its name."""
    for h in robot.structure.hierarchies:
        if hierarchy in (h.name, h.c_name):
            return h.label or h.name
    return hierarchy


def metric_display(key: str, value: float) -> tuple[float, str]:
    """A metric of :func:`~hierbal_cli.sim.closed_loop.metrics` (SI units) in the figures' units:
    ``*_pos_*`` in mm, ``*_rot_*`` in deg."""
    if "_rot_" in key:
        return value * RAD2DEG, "deg"
    if "_pos_" in key:
        return value * 1e3, "mm"
    return value, ""


def format_metric(key: str, value: float) -> str:
    """A metric in its display unit (mm, deg, ...), three decimals."""
    v, unit = metric_display(key, value)
    return f"{v:.3f} {unit}".rstrip()


#: The counters of a run, as in ``--json``, with their names in the summary.
COUNTERS = (
    ("contact_violations", "contact violations"),
    ("qp_relaxed_steps", "QP relaxed steps"),
    ("qp_failures", "QP failures"),
    ("nan_steps", "refused inputs"),
    ("singular_steps", "singular steps"),
    ("torque_saturated_steps", "torque-saturated steps"),
    ("recovered_steps", "recovered steps"),
)


@dataclass(frozen=True)
class Command:
    """The command input of an experiment over time, relative to its value at t = 0."""

    label: str
    unit: str
    values: np.ndarray  # (N,)


def command_signal(robot, res, rows: np.ndarray | None = None) -> Command | None:
    """The input the experiment changes (CoM height, CoM-frame yaw, the evaluated hand's height,
    hand load) at the series rows ``rows`` (default all), relative to t = 0, from the run's own
    references (or loads); None for an experiment without one."""
    S, name = res.series, res.experiment
    if len(S["t"]) == 0:
        return None
    rows = np.arange(len(S["t"])) if rows is None else np.asarray(rows, dtype=int)
    hand = hand_task(robot.structure)
    if name == "com-step":
        return Command("CoM height ref.", "mm", (S["com_d"][rows, 2] - S["com_d"][0, 2]) * 1e3)
    if name == "com-rotation":
        q = np.concatenate([S["hip_quat_d"][:1], S["hip_quat_d"][rows]])
        return Command("CoM-frame yaw ref.", "deg", _yaw_from(q)[1:] * RAD2DEG)
    if hand is None:
        return None
    r = evaluated_frame(hand)
    if name in ("hand-step", "hand-sine"):
        dz = S["hand_pos_d"][rows, r, 2] - S["hand_pos_d"][0, r, 2]
        return Command(f"{hand.keys[r]} height ref.", "mm", dz * 1e3)
    if name == "hand-load":
        loads = [ld for ld in external_loads(robot, res, rows) if ld.name == f"load_{hand.keys[r]}"]
        f = loads[0].force if loads else np.zeros((rows.size, 3))
        return Command("load per hand", "N", np.linalg.norm(f, axis=1))
    return None


def _yaw_from(quat_xyzw: np.ndarray) -> np.ndarray:
    """Signed angle [rad] about world z of each rotation relative to the first, ``q ⊗ q0⁻¹``."""
    q = np.asarray(quat_xyzw, dtype=float)
    x0, y0, z0, w0 = -q[0, 0], -q[0, 1], -q[0, 2], q[0, 3]  # the conjugate of q0
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    rx = w * x0 + x * w0 + y * z0 - z * y0
    ry = w * y0 - x * z0 + y * w0 + z * x0
    rz = w * z0 + x * y0 - y * x0 + z * w0
    rw = w * w0 - x * x0 - y * y0 - z * z0
    return np.arctan2(2.0 * (rw * rz + rx * ry), 1.0 - 2.0 * (ry * ry + rz * rz))


@dataclass(frozen=True)
class Load:
    """An external force on the robot over time: ``force`` (N, 3) [N, world axes] at ``frame``'s
    origin or, if ``point`` is given, at ``point`` (N, 3) [m, world]."""

    name: str
    frame: str | None
    force: np.ndarray
    point: np.ndarray | None = None


def external_loads(robot, res, rows: np.ndarray | None = None) -> list[Load]:
    """The external forces of a run at the series rows ``rows`` (default all): the experiment's own
    loads (the hand loads of Fig. 7) re-evaluated from its profile, and the pushes recorded in
    ``series["push_force"]``/``["push_point"]`` if the run has them. Loads that are zero at every
    one of these rows are left out."""
    S = res.series
    rows = np.arange(len(S["t"])) if rows is None else np.asarray(rows, dtype=int)
    if len(S["t"]) == 0 or rows.size == 0:
        return []
    st = robot.structure
    hand, com = hand_task(st), com_task(st)
    refs0 = References(st, robot.n)  # the run's initial references of the tasks it recorded
    if hand is not None:
        refs0.frames(hand.name, "pos")[:] = S["hand_pos_d"][0]
        refs0.frames(hand.name, "quat")[:] = S["hand_quat_d"][0]
    if com is not None:
        refs0.frames(com.name, "pos")[0] = S["com_d"][0]
        refs0.frames(com.name, "quat")[0] = S["hip_quat_d"][0]
    posture = next(t for t in st.tasks if t.type == "posture")
    refs0.frames(posture.name, "theta_d")[0] = np.asarray(S["q"][0, 7:])
    profile = Profile(get_experiment(res.experiment), robot, refs0, res.options.get("duration"))
    forces: dict[str, np.ndarray] = {}
    for i, t in enumerate(S["t"][rows]):
        for frame, wrench in (profile.external(float(t)) or {}).items():
            forces.setdefault(frame, np.zeros((rows.size, 3)))[i] = np.asarray(wrench, dtype=float)[
                :3
            ]
    out = []
    for frame, f in forces.items():
        if hand is not None and frame in hand.frames:  # a hand load: at the hand frame's key
            k = hand.frames.index(frame)
            point = S["hand_pos"][rows, k] if "hand_pos" in S else None
            out.append(Load(f"load_{hand.keys[k]}", frame, f, point))
        else:
            out.append(Load(f"load_{frame}", frame, f, None))
    if "push_force" in S and "push_point" in S:
        out.append(
            Load(
                "push",
                None,
                np.asarray(S["push_force"][rows], dtype=float),
                np.asarray(S["push_point"][rows], dtype=float),
            )
        )
    return [ld for ld in out if np.any(ld.force != 0.0)]


def evaluated_quantities(experiment: str) -> tuple[str, str]:
    """The two error quantities an experiment's figure shows (the paper's Figs. 3–7): the hands'
    for the CoM experiments, the CoM frame's for the hand experiments."""
    if get_experiment(experiment).evaluated.startswith("hand"):
        return ("hand_pos_err", "hand_rot_err")
    return ("com_pos_err", "com_rot_err")


def experiment_title(res) -> str:
    """``"Fig. 3: desired CoM +0.05 m vertical step"``."""
    return f"{get_experiment(res.experiment).figure}: {res.description}"
