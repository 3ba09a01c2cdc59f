"""The paper's experiments (Sec. III, Figs. 3–7) as reference profiles and external loads.

Each experiment starts from the nominal stance in equilibrium (desired = current pose) and changes
one command input; what it evaluates and the paper's finding are data here, so the report and the
tests read them from one place. Amplitudes come from the model TOML's ``[experiments]`` (scaled to
the robot; the paper's TORO values are the defaults).

The experiments act on tasks by their type, so that they run on any model that has them
(:func:`experiment_tasks`):

* the CoM experiments (``com-step``, ``com-rotation``) on the model's ``com_frame`` task (the
  paper's frame C): its ``<task>_pos`` and ``<task>_quat`` / ``<task>_twist`` references;
* the hand experiments (``hand-step``, ``hand-sine``, ``hand-load``) on the frames of its first
  ``frame6d`` task (the paper's interaction task): every frame moves (``hand-step``) or is loaded
  (``hand-load``); ``hand-sine`` moves its first two frames in antiphase.

A model without the task an experiment needs (or, for ``hand-sine``, with a one-frame hand task)
refuses that experiment with one :class:`~hierbal_cli.errors.ExperimentError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hierbal_cli.base.structure import Structure, Task

from ..arguments import shown
from ..control.rotations import axis_angle_to_rot, quat_to_rot, rot_to_quat
from ..errors import ExperimentError

#: The paper's three controllers, which its findings (:attr:`Experiment.claims`) compare.
PAPER_HIERARCHIES = ("int-over-com", "com-over-int", "hro")


def ramp_hold_ramp(t: float, t0: float, T: float) -> float:
    """Envelope 0→1 over [t0, t0+T], 1 over [t0+T, t0+2T], 1→0 over [t0+2T, t0+3T]."""
    s = t - t0
    if s <= 0 or s >= 3 * T:
        return 0.0
    if s < T:
        return s / T
    if s < 2 * T:
        return 1.0
    return (3 * T - s) / T


@dataclass(frozen=True)
class Claim:
    """One checkable part of a finding: ``test(values)`` on a metric over the paper's three
    hierarchies (:data:`PAPER_HIERARCHIES`; a dict hierarchy → value); ``rule`` says the test,
    threshold included, in words."""

    text: str
    metric: str
    rule: str
    test: Callable[[dict[str, float]], bool]


def _claims(name: str) -> tuple[Claim, ...]:
    I, C, H = PAPER_HIERARCHIES
    if name == "com-step":
        return (
            Claim(
                "Int-over-CoM clearly smallest right-hand error",
                "hand_pos_err_max",
                "Int < 0.5 min(CoM, HRO)",
                lambda m: m[I] < 0.5 * min(m[C], m[H]),
            ),
            Claim(
                "CoM-over-Int worse than HRO but comparable",
                "hand_pos_err_max",
                "HRO < CoM < 3 HRO",
                lambda m: m[H] < m[C] < 3.0 * m[H],
            ),
        )
    if name == "com-rotation":
        return (
            Claim(
                "Int-over-CoM better than CoM-over-Int",
                "hand_pos_err_max",
                "Int < CoM",
                lambda m: m[I] < m[C],
            ),
            Claim(
                "HRO better than CoM-over-Int",
                "hand_pos_err_max",
                "HRO < CoM",
                lambda m: m[H] < m[C],
            ),
        )
    if name == "hand-step":
        return (
            Claim(
                "CoM-over-Int clearly smallest CoM position error",
                "com_pos_err_max",
                "CoM < 0.5 min(Int, HRO)",
                lambda m: m[C] < 0.5 * min(m[I], m[H]),
            ),
        )
    if name == "hand-sine":
        return (
            Claim(
                "CoM-over-Int best in CoM-frame position",
                "com_pos_err_max",
                "CoM < min(Int, HRO)",
                lambda m: m[C] < min(m[I], m[H]),
            ),
            Claim(
                "CoM-frame orientation about equal",
                "com_rot_err_max",
                "max < 2 min",
                lambda m: max(m.values()) < 2.0 * min(m.values()),
            ),
        )
    if name == "hand-load":
        return (
            Claim(
                "HRO and Int-over-CoM negligible steady-state CoM-frame deviation, CoM-over-Int large",
                "com_pos_err_steady",
                "max(Int, HRO) < 0.2 CoM",
                lambda m: max(m[I], m[H]) < 0.2 * m[C],
            ),
        )
    if name == "stand":
        return ()
    raise ExperimentError(f"no finding defined for {name}")


@dataclass(frozen=True)
class Experiment:
    """One experiment of Sec. III.

    ``evaluated`` names the metric the paper plots; ``finding`` is the paper's result in words and
    :attr:`claims` its checkable parts (each with its rule and threshold).
    """

    name: str
    figure: str
    description: str
    duration: float  # s, full length
    t_start: float  # s, when the command input starts
    evaluated: str  # metric key compared across hierarchies
    evaluated_also: tuple[str, ...]
    finding: str
    paper_setting: str  # "simulation" or "experiment" (real robot)

    @property
    def claims(self) -> tuple[Claim, ...]:
        return _claims(self.name)

    def check(self, metrics_by_hierarchy: dict[str, dict[str, float]]) -> list[tuple[Claim, bool]]:
        """Each claim with whether it holds, from ``{hierarchy: metrics}``. The claims compare the
        paper's three controllers (:data:`PAPER_HIERARCHIES`): without all three, or without the
        claim's metric (a model without the task it measures), there is nothing to check and the
        list is empty."""
        m_by_h = metrics_by_hierarchy
        if not all(h in m_by_h for h in PAPER_HIERARCHIES):
            return []
        out = []
        for c in self.claims:
            if not all(c.metric in m_by_h[h] for h in PAPER_HIERARCHIES):
                continue
            vals = {h: m_by_h[h][c.metric] for h in PAPER_HIERARCHIES}
            out.append((c, bool(c.test(vals))))
        return out


EXPERIMENTS: dict[str, Experiment] = {
    e.name: e
    for e in (
        Experiment(
            "com-step",
            "Fig. 3",
            "desired CoM +{com_step} m vertical step",
            3.0,
            0.5,
            "hand_pos_err_max",
            ("hand_rot_err_max",),
            "Int-over-CoM clearly smallest right-hand error; CoM-over-Int worse than HRO but comparable",
            "simulation",
        ),
        Experiment(
            "com-rotation",
            "Fig. 4",
            "CoM-frame rotation about the vertical axis, 0.5 Hz sine, amplitude ramped to "
            "{com_rotation_deg} deg in 5 s, held 5 s, ramped down 5 s",
            16.0,
            0.5,
            "hand_pos_err_max",
            ("hand_rot_err_max",),
            "Int-over-CoM and HRO smaller right-hand error than CoM-over-Int",
            "experiment",
        ),
        Experiment(
            "hand-step",
            "Fig. 5",
            "both desired hand positions +{hand_step} m vertical step",
            3.0,
            0.5,
            "com_pos_err_max",
            ("com_rot_err_max",),
            "CoM-over-Int clearly smallest CoM position error",
            "simulation",
        ),
        Experiment(
            "hand-sine",
            "Fig. 6",
            "hands up/down in antiphase, 0.6 Hz, {hand_sine} m, ramp/hold/ramp 5 s each",
            16.0,
            0.5,
            "com_pos_err_max",
            ("com_rot_err_max",),
            "CoM-over-Int best in CoM-frame position; orientation about equal",
            "experiment",
        ),
        Experiment(
            "hand-load",
            "Fig. 7",
            "{hand_load} kg attached to each hand (unmodelled external force)",
            5.0,
            0.5,
            "com_pos_err_steady",
            ("com_rot_err_steady",),
            "HRO and Int-over-CoM negligible steady-state CoM-frame deviation; CoM-over-Int large",
            "experiment",
        ),
    )
}


#: Standing still at the stance, no command: the baseline of push and model-error studies (not a
#: figure of the paper, so not part of :data:`EXPERIMENTS`, which ``hierbal experiments`` runs).
STAND = Experiment(
    "stand",
    "Standing",
    "stand at the stance, no command",
    3.0,
    0.0,
    "com_pos_err_max",
    ("com_rot_err_max",),
    "",
    "simulation",
)

#: Every experiment a run can use: the paper's five and ``stand``.
ALL_EXPERIMENTS: dict[str, Experiment] = {**EXPERIMENTS, STAND.name: STAND}


def get_experiment(name: str) -> Experiment:
    """The experiment called ``name``; refused if unknown."""
    if not isinstance(name, str) or name not in ALL_EXPERIMENTS:
        raise ExperimentError(
            f"unknown experiment {shown(name)}: use one of {', '.join(ALL_EXPERIMENTS)}"
        )
    return ALL_EXPERIMENTS[name]


#: What each experiment acts on: ``"com"`` the com_frame task, ``"hand"`` the first frame6d task
#: (``"hands"``: its first two frames), ``None`` nothing.
_NEEDS: dict[str, str | None] = {
    "com-step": "com",
    "com-rotation": "com",
    "hand-step": "hand",
    "hand-sine": "hands",
    "hand-load": "hand",
    "stand": None,
}


def com_task(structure: Structure) -> Task | None:
    """The model's ``com_frame`` task (the paper's frame C), or None."""
    return next((t for t in structure.tasks if t.type == "com_frame"), None)


def hand_task(structure: Structure) -> Task | None:
    """The model's first ``frame6d`` task (the paper's interaction task, the hands), or None."""
    return next((t for t in structure.tasks if t.type == "frame6d"), None)


def experiment_tasks(structure: Structure, name: str) -> tuple[Task | None, Task | None]:
    """``(com task, hand task)`` of ``structure`` (:func:`com_task`, :func:`hand_task`), after
    checking that the experiment ``name`` has the task it acts on (module docstring); refused
    with one :class:`ExperimentError` naming the task type it needs."""
    exp = get_experiment(name)
    com, hand = com_task(structure), hand_task(structure)
    need = _NEEDS[exp.name]
    tasks = ", ".join(f"{t.name} ({t.type})" for t in structure.tasks)
    if need == "com" and com is None:
        raise ExperimentError(
            f"experiment {exp.name} moves the CoM frame, and this model declares no com_frame task "
            f"(its tasks: {tasks}): declare one in the model TOML or pick another experiment"
        )
    if need in ("hand", "hands") and hand is None:
        raise ExperimentError(
            f"experiment {exp.name} acts on the hands, the frames of the first frame6d task, and "
            f"this model declares none (its tasks: {tasks}): declare one in the model TOML or pick "
            f"another experiment"
        )
    if need == "hands" and hand is not None and hand.n_frames < 2:
        raise ExperimentError(
            f"experiment {exp.name} moves two hands in antiphase, and the frame6d task "
            f"{hand.name!r} has one frame ({hand.frames[0]}): give it two frames or pick hand-step"
        )
    return com, hand


class Profile:
    """Time-varying references and external wrenches of one experiment for one robot."""

    def __init__(self, experiment: Experiment, robot, refs0, duration: float | None = None):
        self.exp = experiment
        self.robot = robot
        self.refs0 = refs0.copy()
        self.amp = dict(robot.config.experiments)
        self.duration = experiment.duration if duration is None else float(duration)
        # A shortened run compresses the profile (ramps scale with the duration).
        self.scale = self.duration / experiment.duration
        com, hand = experiment_tasks(robot.structure, experiment.name)
        #: the com_frame task and the hand task (first frame6d) the profile acts on (or None)
        self.com_task = None if com is None else com.name
        self.hand_task = None if hand is None else hand.name
        #: the frame names the hand loads act on (hand-load): the hand task's frames
        self.hand_frames: tuple[str, ...] = () if hand is None else tuple(hand.frames)
        self._R_hip0 = None if com is None else quat_to_rot(self.refs0.frames(com.name, "quat")[0])

    def description(self) -> str:
        return self.exp.description.format(**self.amp)

    def references(self, t: float, refs) -> None:
        """Write the references at time ``t`` into ``refs`` (in place): the com_frame task's
        ``_pos`` (com-step), ``_quat`` and the angular part of ``_twist`` (com-rotation); the hand
        task's ``_pos`` of every frame (hand-step), of its first two frames in antiphase with the
        vertical part of their ``_twist`` (hand-sine)."""
        e, r0, a = self.exp, self.refs0, self.amp
        ts = e.t_start * self.scale
        if e.name == "com-step":
            com = self.com_task
            pos = refs.frames(com, "pos")[0]
            pos[:] = r0.frames(com, "pos")[0] + (
                np.array([0.0, 0.0, a["com_step"]]) if t >= ts else 0.0
            )
        elif e.name == "com-rotation":
            T = 5.0 * self.scale
            f = 0.5
            A = np.deg2rad(a["com_rotation_deg"]) * ramp_hold_ramp(t, ts, T)
            w = 2 * np.pi * f
            ang = A * np.sin(w * (t - ts))
            dA = (np.deg2rad(a["com_rotation_deg"]) / T) * (
                1.0 if ts < t < ts + T else (-1.0 if ts + 2 * T < t < ts + 3 * T else 0.0)
            )
            omega = A * w * np.cos(w * (t - ts)) + dA * np.sin(w * (t - ts))
            R = axis_angle_to_rot([0, 0, 1], ang) @ self._R_hip0
            refs.frames(self.com_task, "quat")[0] = rot_to_quat(R)
            refs.frames(self.com_task, "twist")[0, 3:] = np.array([0.0, 0.0, omega])
        elif e.name == "hand-step":
            dz = a["hand_step"] if t >= ts else 0.0
            pos = refs.frames(self.hand_task, "pos")
            pos[:] = r0.frames(self.hand_task, "pos") + np.array([0.0, 0.0, dz])
        elif e.name == "hand-sine":
            T = 5.0 * self.scale
            w = 2 * np.pi * 0.6
            A = a["hand_sine"] * ramp_hold_ramp(t, ts, T)
            z = A * np.sin(w * (t - ts))
            dA = (a["hand_sine"] / T) * (
                1.0 if ts < t < ts + T else (-1.0 if ts + 2 * T < t < ts + 3 * T else 0.0)
            )
            zd = A * w * np.cos(w * (t - ts)) + dA * np.sin(w * (t - ts))
            pos, pos0 = refs.frames(self.hand_task, "pos"), r0.frames(self.hand_task, "pos")
            twist = refs.frames(self.hand_task, "twist")
            pos[0] = pos0[0] + np.array([0.0, 0.0, z])
            pos[1] = pos0[1] - np.array([0.0, 0.0, z])
            twist[0, 2] = zd
            twist[1, 2] = -zd

    def external(self, t: float) -> dict | None:
        """External wrenches at frames (world axes), or None: hand-load hangs its mass at every
        frame of the hand task."""
        if self.exp.name == "hand-load" and t >= self.exp.t_start * self.scale:
            f = np.array([0.0, 0.0, -self.amp["hand_load"] * 9.81, 0.0, 0.0, 0.0])
            return dict.fromkeys(self.hand_frames, f)
        return None
