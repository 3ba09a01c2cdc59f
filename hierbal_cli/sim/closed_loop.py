"""Closed-loop simulation: controller at 1 kHz on a plant, with the paper's experiment profiles.

:func:`run_simulation` returns a :class:`SimResult`: time series (one row per control step) and the
summary metrics of ``hierbal simulate --json``. Nothing is written here; the CLI writes the outputs
(JSON, time series, ``.rrd``, plots) only after a run has succeeded, each atomically.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hierbal_cli.base.contract import STATUS_CODES  # the step's status codes (one source)

from ..arguments import array, choice, instance, integer, number, robot_model, shown
from ..control import CONTROLLER_BACKENDS, Controller, get_hierarchy
from ..errors import HierbalError, SimulationError
from .experiments import Profile, com_task, experiment_tasks, get_experiment, hand_task
from .plant_base import (
    MASS_SCALE_RANGE,
    MAX_COM_OFFSET,
    MAX_CONTACT_MU,
    MAX_GAIN_SCALE,
    MAX_JOINT_FRICTION,
)
from .pushes import Push, PushSchedule
from .rigid import PlantStep, RigidContactPlant

log = logging.getLogger(__name__)


PLANTS = ("rigid", "mujoco")

#: the longest closed-loop run [s]: its time series (~5 kB a step at 1 kHz) must fit in memory
MAX_DURATION = 600.0


@dataclass
class SimOptions:
    """Plant and run options. ``duration`` None = the experiment's full length.

    Model error and robustness options (the controller keeps the nominal model):

    - ``pushes``: :class:`~hierbal_cli.sim.pushes.Push` forces, added to the experiment's loads;
    - ``mass_scale``, ``com_offset`` (3,) [m, world axes at the stance]: the plant's masses and
      whole-body CoM (see :func:`~hierbal_cli.sim.plant_base.offset_com`);
    - ``contact_mu``: the ground's friction coefficient in the plant, for every contact (None: each
      contact's μ of the TOML; MuJoCo's contact friction, the rigid plant's slip check);
    - ``gain_scale_hands``, ``gain_scale_com``, ``gain_scale_posture``: the controller's stiffness
      (K, L) times the factor and its damping (D, B) times its square root, so that the damping
      ratio of each task stays; by task type (:data:`GAIN_SCALE_TASKS`): every frame task
      (``frame6d``, ``position3d``, ``orientation3d``), the ``com_frame`` task, the posture;
    - ``violation_is_fall``: the rigid plant cannot fall; with this, the first step whose contact
      wrench leaves the contact model (lift-off, slip, CoP outside) counts as the fall and ends
      the run (on MuJoCo the plant's own fall detection decides, and this also ends the run).
    """

    plant: str = "rigid"
    backend: str = "embedded"
    duration: float | None = None
    dt: float = 1e-3
    substeps: int = 1
    viscous_friction: float = 0.0
    coulomb_friction: float = 0.0
    mass_scale: float = 1.0
    inject_nan_at: float | None = None  # corrupt the measured state for one step (sensor fault)
    pushes: tuple[Push, ...] = ()
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    contact_mu: float | None = None
    gain_scale_hands: float = 1.0
    gain_scale_com: float = 1.0
    gain_scale_posture: float = 1.0
    violation_is_fall: bool = False

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["pushes"] = [p.as_dict() for p in self.pushes]
        d["com_offset"] = [float(x) for x in self.com_offset]
        return d

    def check(self) -> None:
        """Refuse options that cannot run, before the run starts (the plants check their own
        options, the friction and mass values, when they are built; push frames are checked
        against the model by :class:`~hierbal_cli.sim.pushes.PushSchedule`)."""
        choice(self.plant, PLANTS, "plant", SimulationError)
        choice(self.backend, CONTROLLER_BACKENDS, "backend", SimulationError)
        if self.duration is not None:
            number(
                self.duration, "duration", SimulationError, 0.0, MAX_DURATION, " s", open_lo=True
            )
        number(self.dt, "dt", SimulationError, 1e-5, 1e-2, " s")
        integer(self.substeps, "substeps", SimulationError, 1, 100)
        if self.inject_nan_at is not None:
            number(self.inject_nan_at, "inject_nan_at", SimulationError, 0.0, MAX_DURATION, " s")
        if not isinstance(self.pushes, (tuple, list)) or any(
            not isinstance(p, Push) for p in self.pushes
        ):
            raise SimulationError("SimOptions.pushes must be Push objects (see parse_push)")
        off = array(self.com_offset, (3,), "com_offset [m]", SimulationError)
        if np.abs(off).max() > MAX_COM_OFFSET:
            raise SimulationError(
                f"com_offset {shown(self.com_offset)} m: give each axis within ±{MAX_COM_OFFSET:g} m"
            )
        if not isinstance(self.mass_scale, dict):
            number(self.mass_scale, "mass_scale", SimulationError, *MASS_SCALE_RANGE)
        for key in ("viscous_friction", "coulomb_friction"):
            value = getattr(self, key)
            if not isinstance(value, (list, tuple, np.ndarray)):  # an array: the plant checks it
                number(value, key, SimulationError, 0.0, MAX_JOINT_FRICTION)
        if self.contact_mu is not None:
            number(
                self.contact_mu, "contact_mu", SimulationError, 0.0, MAX_CONTACT_MU, open_lo=True
            )
        for key in ("gain_scale_hands", "gain_scale_com", "gain_scale_posture"):
            number(getattr(self, key), key, SimulationError, 0.0, MAX_GAIN_SCALE, open_lo=True)
        if not isinstance(self.violation_is_fall, bool):
            raise SimulationError(
                f"violation_is_fall must be True or False, got {shown(self.violation_is_fall)}"
            )


@dataclass
class SimResult:
    """Time series (row k = control step k at time t[k]) and metrics of one run.

    The series follow the model's structure (``k`` contacts, ``T`` tasks; see :class:`_Recorder`
    for their definitions): ``t`` (N,); ``q`` (N, nq); ``tau`` (N, n); ``F_bal`` (N, n_force)
    commanded (per contact, declaration order); ``F_sole`` (N, k, 6) measured in the contact
    frames; ``cop_world`` (N, k, 3); ``s`` (N, T) and ``V`` (N, T) per task (declaration order);
    ``status`` (N,) codes of :data:`STATUS_CODES`; the hand task's (the first ``frame6d`` task,
    ``h`` frames) errors ``e_int`` (N, 6 h), ``hand_pos``/``hand_pos_d`` (N, h, 3) and
    ``hand_quat_d`` (N, h, 4); the ``com_frame`` task's errors ``e_c`` (N, 6), ``com_d`` (N, 3),
    ``hip_quat_d`` (N, 4); ``com`` (N, 3) the CoM; ``e_<task>`` the errors of every other
    non-posture task (:func:`task_error_keys`); ``violated`` (N,) contact-model violations of the
    plant; ``core_us``/``qp_us`` (N,) timings; ``push_force`` (N, 3) [N] the sum of the active
    pushes (world axes) and ``push_point`` (N, 3) [m] the world point where the (largest) one
    acts, zero rows when no push acts.
    """

    experiment: str
    hierarchy: str
    model: str
    options: dict
    series: dict[str, np.ndarray]
    metrics: dict[str, float] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    fell: bool = False
    time_of_fall: float | None = None
    fall_reason: str = ""
    description: str = ""
    joint_names: list[str] = field(default_factory=list)

    def summary(self) -> dict:
        return {
            "experiment": self.experiment,
            "hierarchy": self.hierarchy,
            "model": self.model,
            "description": self.description,
            "options": self.options,
            "metrics": self.metrics,
            **self.counts,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": self.wall_time_s,
            "realtime_factor": self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else None,
            "fell": self.fell,
            "time_of_fall": self.time_of_fall,
            "fall_reason": self.fall_reason,
            "pushes": list(self.options.get("pushes", [])),
        }


class Plant(Protocol):
    """The interface of both plants (rigid, MuJoCo), as the closed loop uses it."""

    @property
    def q(self) -> np.ndarray:
        """(nq,) configuration."""

    @property
    def v(self) -> np.ndarray:
        """(nv,) velocity."""

    @property
    def t(self) -> float:
        """s, time since the last reset."""

    def reset(self, q, v=None) -> None:
        """Start at ``q`` (and ``v``, default zero); the contacts are fixed where their frames are."""

    def step(self, tau, external=None) -> PlantStep:
        """Advance one control period with the joint torques ``tau`` and the external wrenches."""


def make_plant(robot, opts: SimOptions) -> Plant:
    """The plant of ``opts.plant`` for ``robot``, with the options' friction, mass error and sub-steps."""
    kw: dict[str, Any] = dict(
        dt=opts.dt,
        substeps=opts.substeps,
        viscous_friction=opts.viscous_friction,
        coulomb_friction=opts.coulomb_friction,
        mass_scale=opts.mass_scale,
        com_offset=opts.com_offset,
        friction=opts.contact_mu,
    )
    if opts.plant == "rigid":
        return RigidContactPlant(robot, **kw)
    if opts.plant == "mujoco":
        from .mujoco_plant import MujocoPlant

        return MujocoPlant(robot, **kw)
    raise SimulationError(f"unknown plant {shown(opts.plant)}: use one of {', '.join(PLANTS)}")


def task_error_keys(structure) -> dict[str, str]:
    """The series key of each non-posture task's errors ``e_t`` rows: ``e_int`` for the hand task
    (the first ``frame6d`` task, the paper's interaction), ``e_c`` for the ``com_frame`` task (the
    paper's frame C), ``e_<task>`` for every other (``e_task_<task>`` if that is taken)."""
    hand, com = hand_task(structure), com_task(structure)
    out: dict[str, str] = {}
    for t in structure.tasks:
        if t.type == "posture":
            continue
        if hand is not None and t.name == hand.name:
            out[t.name] = "e_int"
        elif com is not None and t.name == com.name:
            out[t.name] = "e_c"
        else:
            key = f"e_{t.name}"
            out[t.name] = key if key not in _Recorder.KEYS else f"e_task_{t.name}"
    return out


class _Recorder:
    """The time series and counters of one run, filled step by step (row k = control step k);
    logs the changes of the controller's status and of the plant's contact state (``-v``).

    The series are shaped by the model's structure, and keep the paper's names for the paper's
    tasks, which the recordings and figures read:

    * per contact (declaration order): ``F_bal`` its force variables (6 for a sole, 3 for a
      point), ``F_sole`` (6) and ``cop_world`` (3) the plant's measurement;
    * per task (declaration order): ``s``, ``V``;
    * the hand task (the first ``frame6d`` task: the paper's interaction, frames ``hand_l``,
      ``hand_r`` on Talos): its errors ``e_int`` (6 per frame: position, rotation), its frames'
      positions ``hand_pos`` and desired ``hand_pos_d``, ``hand_quat_d`` (one row per frame);
    * the ``com_frame`` task (the paper's frame C): ``e_c`` (6), ``com_d`` its desired CoM,
      ``hip_quat_d`` its desired orientation; ``com`` is the CoM of every model;
    * every other non-posture task: its errors ``e_<task>`` (:func:`task_error_keys`).

    A model without a hand or a ``com_frame`` task keeps those series with no columns. The
    series are kept whole for the outputs written after the run: :meth:`bytes_per_step`
    (1250 bytes for Talos, 1.25 MB per simulated second at 1 kHz; the velocities, which no output
    uses, are not kept)."""

    KEYS = (
        "t",
        "q",
        "tau",
        "F_bal",
        "F_sole",
        "cop_world",
        "s",
        "status",
        "e_int",
        "e_c",
        "hand_pos",
        "hand_pos_d",
        "hand_quat_d",
        "hip_quat_d",
        "com",
        "com_d",
        "V",
        "violated",
        "core_us",
        "qp_us",
        "push_force",
        "push_point",
    )

    def __init__(self, robot, N: int):
        nq, n, st = robot.nq, robot.n, robot.structure
        hand, com = hand_task(st), com_task(st)
        rows = st.task_row_slices()
        h = 0 if hand is None else hand.n_frames
        self._hand = None if hand is None else hand.name
        self._com = None if com is None else com.name
        self._e_hand = None if hand is None else rows[hand.name]
        self._e_com = None if com is None else rows[com.name]
        # the hand frames' columns of p_frames (a task's frames are consecutive there)
        f0 = 0 if hand is None else st.frame_index(hand.keys[0])
        self._hand_cols = slice(f0, f0 + h)
        self._errors = {
            key: rows[task]
            for task, key in task_error_keys(st).items()
            if key not in ("e_int", "e_c")
        }
        k = st.n_contacts
        shapes = {
            "q": (nq,),
            "tau": (n,),
            "F_bal": (st.n_force,),
            "F_sole": (k, 6),
            "cop_world": (k, 3),
            "s": (st.n_tasks,),
            "e_int": (6 * h,),
            "e_c": (0 if com is None else 6,),
            "hand_pos": (h, 3),
            "hand_pos_d": (h, 3),
            "hand_quat_d": (h, 4),
            "hip_quat_d": (0 if com is None else 4,),
            "com": (3,),
            "com_d": (0 if com is None else 3,),
            "V": (st.n_tasks,),
            "push_force": (3,),
            "push_point": (3,),
            **{key: (sl.stop - sl.start,) for key, sl in self._errors.items()},
        }
        dtypes = {"status": np.int8, "violated": bool}
        self.S = {
            key: np.zeros((N, *shapes.get(key, ())), dtype=dtypes.get(key, float))
            for key in (*self.KEYS, *self._errors)
        }
        self.counts = {
            "contact_violations": 0,
            "qp_relaxed_steps": 0,
            "qp_failures": 0,
            "nan_steps": 0,
            "singular_steps": 0,
            "torque_saturated_steps": 0,
            "recovered_steps": 0,
        }
        self._last_status, self._last_violated = "ok", False

    def record(self, k: int, t: float, q, res, ps, refs) -> None:
        S = self.S  # direct writes: this runs at 1 kHz
        S["t"][k], S["q"][k], S["tau"][k], S["F_bal"][k] = t, q, res.tau, res.F_bal
        S["F_sole"][k], S["cop_world"][k], S["s"][k] = ps.F_sole, ps.cop_world, res.s
        S["status"][k], S["com"][k] = STATUS_CODES[res.status], res.x_com
        e_t = res.e_t
        if self._hand is not None:
            S["e_int"][k], S["hand_pos"][k] = e_t[self._e_hand], res.p_frames[:, self._hand_cols].T
            S["hand_pos_d"][k] = refs.frames(self._hand, "pos")
            S["hand_quat_d"][k] = refs.frames(self._hand, "quat")
        if self._com is not None:
            S["e_c"][k] = e_t[self._e_com]
            S["hip_quat_d"][k] = refs.frames(self._com, "quat")[0]
            S["com_d"][k] = refs.frames(self._com, "pos")[0]
        for key, sl in self._errors.items():
            S[key][k] = e_t[sl]
        S["V"][k], S["violated"][k], S["core_us"][k], S["qp_us"][k] = (
            res.V,
            ps.violated,
            res.core_us,
            res.qp_us,
        )
        c, st = self.counts, res.status
        c["contact_violations"] += int(ps.violated)
        c["qp_relaxed_steps"] += int(
            st in ("relaxed", "recovered", "saturated") or bool(res.relaxed)
        )
        c["qp_failures"] += int(st in ("qp_fallback", "watchdog"))
        c["nan_steps"] += int(st == "bad_input")
        c["singular_steps"] += int(st == "singular")
        c["torque_saturated_steps"] += int(res.saturated)
        c["recovered_steps"] += int(st == "recovered")
        if st != self._last_status:
            log.info(
                "t = %.3f s: controller %s%s", t, st, f" ({res.message})" if res.message else ""
            )
            self._last_status = st
        if bool(ps.violated) != self._last_violated:
            self._last_violated = bool(ps.violated)
            log.info(
                "t = %.3f s: the contact wrench %s the contact model",
                t,
                "leaves" if ps.violated else "is back inside",
            )

    def bytes_per_step(self) -> int:
        """Memory of one row of the series [bytes]."""
        return sum(a[0].nbytes if a.ndim > 1 else a.itemsize for a in self.S.values())

    def trimmed(self, k_end: int) -> dict:
        return {key: val[:k_end] for key, val in self.S.items()}


#: The kinds of task each of :class:`SimOptions`' gain factors scales.
GAIN_SCALE_TASKS = {
    "gain_scale_hands": ("frame6d", "position3d", "orientation3d"),
    "gain_scale_com": ("com_frame",),
    "gain_scale_posture": ("posture",),
}


def scaled_gains(robot, opts: SimOptions) -> dict:
    """The controller's gain overrides of ``opts`` (keyword arguments of :class:`Controller`):
    ``{"gains": {task: {kind: values}}}`` with each task's stiffness (K, L) times its factor and
    its damping (D, B) times the factor's square root (the damping ratio stays).

    ``gain_scale_hands`` scales every frame task (``frame6d``, ``position3d``,
    ``orientation3d``: the paper's interaction), ``gain_scale_com`` the ``com_frame`` task and
    ``gain_scale_posture`` the posture (:data:`GAIN_SCALE_TASKS`); a task whose factor is 1 keeps
    the model TOML's gains (no override)."""
    factors = {
        "gain_scale_hands": opts.gain_scale_hands,
        "gain_scale_com": opts.gain_scale_com,
        "gain_scale_posture": opts.gain_scale_posture,
    }
    scale = {kind: factors[key] for key, kinds in GAIN_SCALE_TASKS.items() for kind in kinds}
    gains: dict[str, dict[str, tuple[float, ...]]] = {}
    for t in robot.structure.tasks:
        s = float(scale[t.type])
        if s == 1.0:
            continue
        r = math.sqrt(s)
        gains[t.name] = {
            kind: tuple(x * (s if kind in ("K", "L") else r) for x in values)
            for kind, values in t.gains.items()
        }
    return {"gains": gains}


@dataclass
class _Run:
    """What one closed-loop run works with: controller, plant, profile and pushes."""

    ctrl: Controller
    plant: Plant
    profile: Profile
    pushes: PushSchedule
    N: int


def _setup(robot, exp, hier, opts: SimOptions, lib) -> _Run:
    """Check ``opts``, build the controller and the plant at the stance, the profile and pushes."""
    opts.check()
    schedule = PushSchedule(robot, opts.pushes)
    ctrl = Controller(robot, hier.name, backend=opts.backend, lib=lib, **scaled_gains(robot, opts))
    plant = make_plant(robot, opts)
    plant.reset(robot.q0)
    profile = Profile(exp, robot, ctrl.references_at(robot.q0), opts.duration)
    return _Run(ctrl, plant, profile, schedule, int(round(profile.duration / opts.dt)))


def _fall(plant, ps, opts: SimOptions, t: float) -> tuple[bool, float | None, str]:
    """Whether the run ends here: the plant fell, or (``violation_is_fall``) the contact model
    was left in this step. Returns (fell, time of fall [s], reason)."""
    if getattr(plant, "fell", False):
        return True, plant.time_of_fall, str(getattr(plant, "fall_reason", ""))
    if opts.violation_is_fall and ps.violated:
        what = [k for k in ("lift_off", "slip", "cop_outside") if ps.violations[k].any()]
        return True, t + opts.dt, "contact model left: " + ", ".join(what)
    return False, None, ""


def run_simulation(
    robot,
    experiment: str,
    hierarchy: str,
    opts: SimOptions | None = None,
    lib=None,
    progress=None,
    monitor=None,
) -> SimResult:
    """Run one experiment with one hierarchy: ``hierarchy`` any the model declares
    (``robot.structure.hierarchy_names``), ``experiment`` one of :data:`ALL_EXPERIMENTS
    <hierbal_cli.sim.experiments.ALL_EXPERIMENTS>` that the model has the task for
    (:func:`~hierbal_cli.sim.experiments.experiment_tasks`). ``progress(k, N)`` is called every 100 steps, and
    ``monitor(series, n)`` too, with the series being filled and ``n`` the rows filled so far (a
    live view of the run; once more at the end).

    One loop on purpose: the 1 kHz closed loop whose steps share the controller, plant and
    recorder state."""
    robot_model(robot, SimulationError)
    opts = SimOptions() if opts is None else instance(opts, SimOptions, "opts", SimulationError)
    for name, cb in (("progress", progress), ("monitor", monitor)):
        if cb is not None and not callable(cb):
            raise SimulationError(f"{name} must be a function (or None), got {type(cb).__name__}")
    exp = get_experiment(experiment)
    hier = get_hierarchy(robot.structure, hierarchy)  # any the model declares
    experiment_tasks(robot.structure, exp.name)  # the tasks it acts on: refused before the run
    run = _setup(robot, exp, hier, opts, lib)
    ctrl, plant, profile, pushes, N = run.ctrl, run.plant, run.profile, run.pushes, run.N
    refs = ctrl.references_at(robot.q0)
    rec = _Recorder(robot, N)
    fell, t_fall, fall_reason, k_end = False, None, "", N
    nan_step = None if opts.inject_nan_at is None else int(round(opts.inject_nan_at / opts.dt))
    wall0 = time.perf_counter()
    for k in range(N):
        t = k * opts.dt
        profile.references(t, refs)
        q_true, v = plant.q, plant.v
        q = q_true
        if k == nan_step:
            q = q_true.copy()
            q[7] = np.nan  # the measured state is corrupted, the stored one is the plant's
        res = ctrl.step(q, v, refs)
        try:
            ps = plant.step(res.tau, pushes.external(t, profile.external(t)))
        except HierbalError as exc:
            raise SimulationError(
                f"the plant could not be stepped at t = {t:.3f} s ({exc}): the run was stopped"
            ) from None
        rec.record(k, t, q_true, res, ps, refs)
        if pushes.pushes:
            rec.S["push_force"][k], rec.S["push_point"][k] = pushes.force_and_point(t, q_true)
        if progress is not None and k % 100 == 0:
            progress(k, N)
        if monitor is not None and k % 100 == 0:
            monitor(rec.S, k + 1)
        fell, t_fall, fall_reason = _fall(plant, ps, opts, t)
        if fell:
            k_end = k + 1
            log.info("t = %.3f s: the robot fell (%s)", t, fall_reason)
            break
    if monitor is not None:
        monitor(rec.S, k_end)
    wall = time.perf_counter() - wall0
    S = rec.trimmed(k_end)
    out = SimResult(
        experiment=exp.name,
        hierarchy=hier.name,
        model=robot.name,
        options=opts.as_dict(),
        series=S,
        counts=rec.counts,
        sim_time_s=k_end * opts.dt,
        wall_time_s=wall,
        fell=fell,
        time_of_fall=t_fall,
        fall_reason=fall_reason,
        description=profile.description(),
        joint_names=list(robot.joint_names),
    )
    out.metrics = metrics(S, exp.t_start * profile.scale, robot.structure)
    if progress is not None:
        progress(N, N)
    return out


def metrics(S: dict, t_start: float, structure=None) -> dict[str, float]:
    """Error metrics of a run, from the command start on.

    ``hand_pos_err`` / ``hand_rot_err``: the evaluated hand, the second frame of the hand task
    (the right hand; its only frame if it has one), ``hand_l_pos_err`` its first frame;
    ``com_pos_err`` / ``com_rot_err``: the ``com_frame`` task; ``<task>_pos_err`` /
    ``<task>_rot_err``: every other non-posture task with a position (orientation) part, the
    largest over its frames. A model without a hand or ``com_frame`` task has no such metrics.
    ``structure`` (the model's) names the other tasks; without it, only the hand's and the CoM's.

    ``*_max`` the largest norm, ``*_rms`` its RMS, ``*_steady`` the mean over the last second
    (steady state).
    """
    t = S["t"]
    sel = t >= t_start
    last = t >= (t[-1] - 1.0) if len(t) else sel
    nrm = lambda a: np.linalg.norm(a, axis=1)  # noqa: E731
    series = {}
    e_int, e_c = S["e_int"], S["e_c"]
    if e_int.shape[1]:
        r = 6 * min(1, e_int.shape[1] // 6 - 1)  # the evaluated (right) hand's rows
        series["hand_pos_err"] = nrm(e_int[:, r : r + 3])
        series["hand_rot_err"] = nrm(e_int[:, r + 3 : r + 6])
        series["hand_l_pos_err"] = nrm(e_int[:, 0:3])
    if e_c.shape[1]:
        series["com_pos_err"] = nrm(e_c[:, 0:3])
        series["com_rot_err"] = nrm(e_c[:, 3:6])
    if structure is not None:
        for task, key in task_error_keys(structure).items():
            if key in ("e_int", "e_c"):
                continue
            tt = structure.task(task)
            e = S[key].reshape(len(t), max(1, tt.n_frames), -1)  # (N, frames, rows per frame)
            parts = {"frame6d": ("pos", "rot"), "position3d": ("pos",), "orientation3d": ("rot",)}
            for j, part in enumerate(parts.get(tt.type, ("pos", "rot"))):
                series[f"{task}_{part}_err"] = np.linalg.norm(
                    e[:, :, 3 * j : 3 * j + 3], axis=2
                ).max(axis=1, initial=0.0)
    out = {}
    for key, val in series.items():
        v = val[sel] if sel.any() else val
        out[f"{key}_max"] = float(np.max(v)) if v.size else 0.0
        out[f"{key}_rms"] = float(np.sqrt(np.mean(v**2))) if v.size else 0.0
        out[f"{key}_steady"] = float(np.mean(val[last])) if last.any() else 0.0
    return out


#: The series a run keeps (:attr:`SimResult.series`), in their order.
SERIES_KEYS: tuple[str, ...] = _Recorder.KEYS
