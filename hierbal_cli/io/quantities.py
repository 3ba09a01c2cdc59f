"""What the figures, the recordings and the report show of a run, in one place and in the units
they show it in: the task errors in mm and deg, the command input of each experiment, the
external loads (the experiment's hand loads and any pushes) and the paper's names of the
controllers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..control import HIERARCHIES, References
from ..sim import Profile, get_experiment

RAD2DEG = 180.0 / math.pi


@dataclass(frozen=True)
class Quantity:
    """A task error shown over time: the norms of ``series[source][:, cols]`` per column, times
    ``scale`` (m → mm, rad → deg). ``columns`` names the lines (right hand first: the evaluated one)."""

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


QUANTITIES: dict[str, Quantity] = {
    q.key: q
    for q in (
        Quantity(
            "hand_pos_err",
            "hand position error",
            "mm",
            1e3,
            "e_int",
            (slice(6, 9), slice(0, 3)),
            ("right", "left"),
        ),
        Quantity(
            "hand_rot_err",
            "hand orientation error",
            "deg",
            RAD2DEG,
            "e_int",
            (slice(9, 12), slice(3, 6)),
            ("right", "left"),
        ),
        Quantity("com_pos_err", "CoM position error", "mm", 1e3, "e_c", (slice(0, 3),), ("CoM",)),
        Quantity(
            "com_rot_err",
            "CoM-frame orientation error",
            "deg",
            RAD2DEG,
            "e_c",
            (slice(3, 6),),
            ("CoM frame",),
        ),
    )
}


def label_of(hierarchy: str) -> str:
    """The paper's name of a controller ("Int. over CoM", "CoM over Int.", "HRO")."""
    h = HIERARCHIES.get(hierarchy)
    return h.label if h is not None else hierarchy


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
    """The input the experiment changes (CoM height, CoM-frame yaw, right-hand height, hand load)
    at the series rows ``rows`` (default all), relative to t = 0, from the run's own references
    (or loads); None for an experiment without one."""
    S, name = res.series, res.experiment
    if len(S["t"]) == 0:
        return None
    rows = np.arange(len(S["t"])) if rows is None else np.asarray(rows, dtype=int)
    if name == "com-step":
        return Command("CoM height ref.", "mm", (S["com_d"][rows, 2] - S["com_d"][0, 2]) * 1e3)
    if name == "com-rotation":
        q = np.concatenate([S["hip_quat_d"][:1], S["hip_quat_d"][rows]])
        return Command("CoM-frame yaw ref.", "deg", _yaw_from(q)[1:] * RAD2DEG)
    if name in ("hand-step", "hand-sine"):
        dz = S["hand_pos_d"][rows, 1, 2] - S["hand_pos_d"][0, 1, 2]
        return Command("right-hand height ref.", "mm", dz * 1e3)
    loads = [ld for ld in external_loads(robot, res, rows) if ld.name == "load_hand_r"]
    if name == "hand-load":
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
    refs0 = References(
        hand_pos=S["hand_pos_d"][0],
        hand_quat=S["hand_quat_d"][0],
        com_pos=S["com_d"][0],
        hip_quat=S["hip_quat_d"][0],
        theta_d=np.asarray(S["q"][0, 7:]),
    )
    profile = Profile(get_experiment(res.experiment), robot, refs0, res.options.get("duration"))
    forces: dict[str, np.ndarray] = {}
    for i, t in enumerate(S["t"][rows]):
        for frame, wrench in (profile.external(float(t)) or {}).items():
            forces.setdefault(frame, np.zeros((rows.size, 3)))[i] = np.asarray(wrench, dtype=float)[
                :3
            ]
    hands = list(robot.config.hands)
    out = []
    for frame, f in forces.items():
        side = ("hand_l", "hand_r")[hands.index(frame)] if frame in hands else None
        point = S["hand_pos"][rows, hands.index(frame)] if side and "hand_pos" in S else None
        out.append(Load(f"load_{side or frame}", frame, f, point))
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
