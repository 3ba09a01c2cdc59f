"""The hierarchical balancing controller (Sec. II-C to II-F) for one model and one hierarchy.

::

    from hierbal_cli import load_model, Controller
    robot = load_model("talos")
    ctrl = Controller(robot, hierarchy="int-over-com")   # backend="embedded": the C step
    refs = ctrl.references_at(robot.q0)        # desired = current pose, zero velocity
    res = ctrl.step(q, v, refs)                # res.tau (n,) joint torques, res.F_bal, res.qp, ...

One step:

1. the controller core computes the task wrenches of eq. (7) — one kernel per task type of the
   model's structure: Cartesian impedances of frames (``frame6d``, ``position3d``,
   ``orientation3d``) and of the CoM frame C (CoM position and hip orientation, unit-quaternion
   orientation potential), the joint impedance ``τ_pose`` — and the projected generalized forces
   ``N_i J_iᵀ F_i`` of eq. (10) over the hierarchy's levels;
2. the wrench-distribution QP (eqs. 11–16, soft constraints of Sec. II-E) chooses ``F_bal`` and one
   scale factor per task wrench;
3. ``τ = g_θ − Ξ_l F`` (eq. 17); for HRO the posture term of eq. (21) is added after the QP.

Backends (one step API, the same ladder and statuses):

* ``"embedded"`` (default): the whole step in the generated library (``<m>_hb_step``: core,
  DAQP with the friction pyramid, certificate, ladder), one ctypes call per step;
* ``"daqp"``: the core in the library, the QP, certificate and ladder in Python with the Python
  DAQP module — the same formulation term by term, the reference the embedded step is tested
  against (its answers agree to round-off);
* ``"clarabel"``: the same with the exact second-order friction cone (interior point).

The hierarchies differ only in data (the model TOML's ``[hierarchies.NAME]``, carried by
``robot.structure``): the levels, whether they are projected, the soft constraints and the task
the ladder protects. Pinocchio is not called in the step.

Threads: a :class:`Controller` may be shared between threads. Its calls that touch its C context
and buffers (:meth:`Controller.step`, :meth:`Controller.core`, :meth:`Controller.set_gains`,
:meth:`Controller.reset`) hold one lock from reading the inputs to copying the outputs out, so each
call returns its own answer; steps of one controller then run one at a time, in the order the
threads take the lock, and share its held torque and the QP's warm start. A lock costs ~0.1 µs
against a step of ~25 µs; threads that step in parallel use one controller each.

Never unsafe: a refused input, a singular hierarchy or a failed QP never give a NaN torque, and
``step`` raises only for wrong shapes or types. The step reports it in
:attr:`StepResult.status` and falls back:

* ``"bad_input"``: NaN/Inf, a value out of range, or a zero or non-unit quaternion (base or
  reference; within a tolerance it is normalised instead): the last valid torque is held (zero
  torque before any valid step);
* ``"singular"``: the hierarchy ``J_aug M⁻¹ J_augᵀ`` is not positive definite; this step uses the
  non-projected (HRO) mapping of the task wrenches through the same QP;
* ``"relaxed"``: the QP scaled lower task wrenches down (Sec. II-E);
* ``"saturated"``: the torque limits of joints that ``F_bal`` cannot reach (arms, torso) would make
  the QP give up the protected task's wrench (the CoM frame's in the paper's hierarchies); they are released in a second solve and the torque is saturated
  at the actuators instead — the arms give way, the balance is kept;
* ``"recovered"``: eqs. (11)–(16) were infeasible even with every task wrench given up (the model
  CoM outside the support, an unmodelled load); the balance recovery QP
  (:class:`hierbal_cli.qp.RecoveryQP`) keeps the contact model and the torque limits and misses
  eq. (11) by the least amount (reported);
* ``"qp_fallback"``: that failed too, or the answer failed certification; the last certified
  torque is held (see :meth:`hierbal_cli.qp.WrenchDistributionQP.solve`);
* ``"watchdog"``: more than the params field ``watchdog_steps`` steps in a row held the last
  torque (``bad_input``, ``qp_fallback``; 0, the default: never): the safe output, pure joint
  damping ``τ = −D_pose θ̇`` within ``tau_max`` (zero torque where ``v`` is refused), until a step
  is not held. The library's watchdog (``<m>_hb_step``), mirrored here for the Python backends;
  with the embedded backend the library counts the steps it is called for.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import replace
from typing import cast

import numpy as np

from hierbal_cli.base.contract import CONSTANTS, default_F_bal_d
from hierbal_cli.base.structure import surface_frame

from ..arguments import NotNumbers, choice, float_array, instance, number, robot_model
from ..errors import ControllerError, LibraryError
from ..qp import (
    QPParams,
    RecoveryQP,
    StagedProblem,
    WrenchDistributionQP,
    WrenchProblem,
    certificate_spec,
)
from ..runtime import GeneratedLibrary
from ..runtime.checks import checked
from ..runtime.contexts import CoreWorkspace
from ..runtime.params import params_refusal
from .embedded import embedded_result
from .hierarchy import get_hierarchy
from .ladder import python_ladder
from .params import qp_into, task_gains_into
from .references import References
from .result import StepResult

#: How the controller's step is computed; the first is the default: ``embedded`` (the whole step in
#: the generated library), ``daqp`` and ``clarabel`` (the core in the library, the QP in Python on
#: that solver, :data:`hierbal_cli.qp.QP_SOLVERS`).
CONTROLLER_BACKENDS: tuple[str, ...] = ("embedded", "daqp", "clarabel")


def _check_arguments(robot, backend, friction, lib, qp_params, qp_settings, gains) -> None:
    """The types and combinations of :class:`Controller`'s arguments (each refusal names the fix)."""
    robot_model(robot, ControllerError)
    choice(backend, CONTROLLER_BACKENDS, "backend", ControllerError)
    if friction is not None:
        choice(friction, ("cone", "pyramid"), "friction", ControllerError)
    if lib is not None:
        instance(
            lib, GeneratedLibrary, "lib", ControllerError, "load it with GeneratedLibrary(robot)"
        )
    if qp_params is not None:
        instance(
            qp_params,
            QPParams,
            "qp_params",
            ControllerError,
            "build it with QPParams.from_robot(robot)",
        )
    if qp_settings is not None:
        instance(
            qp_settings, dict, "qp_settings", ControllerError, "a dict of the backend's settings"
        )
    if gains is not None:
        instance(gains, Mapping, "gains", ControllerError, 'a mapping task -> {"K": ..., "D": ...}')
    if backend == "embedded" and friction not in (None, "pyramid"):
        raise ControllerError(
            "backend 'embedded' solves the friction pyramid: use backend='clarabel' for the cone"
        )
    if backend == "embedded" and qp_settings:
        raise ControllerError(
            "backend 'embedded' takes no qp_settings (its DAQP settings are the contract's)"
        )


class Controller:
    """Hierarchical whole-body balancing controller for one robot and one hierarchy.

    Parameters
    ----------
    robot : RobotModel from :func:`hierbal_cli.model.load_model`
    hierarchy : the name of one of the model's hierarchies (``robot.structure.hierarchy_names``;
        the shipped models declare ``int-over-com``, ``com-over-int`` and ``hro``)
    backend : ``"embedded"`` (default: the whole step in C, DAQP, friction pyramid), ``"daqp"``
        (the Python reference of the same formulation) or ``"clarabel"`` (exact friction cone)
    friction : ``"cone"`` or ``"pyramid"`` (default: the backend's own; the embedded and DAQP
        steps solve the pyramid only)
    lib : a loaded :class:`GeneratedLibrary` (loaded from ``build/<model>`` when omitted)
    gains : optional overrides of the TOML's task gains, ``{task: {"K": ..., "D": ..., "L": ...,
        "B": ..., "e_max": ...}}`` (3 numbers per axis or one for all; the posture's per joint)
    qp_params : the QP's parameters (default ``QPParams.from_robot(robot, hierarchy)``)
    cond_min : conditioning of ``J_aug M⁻¹ J_augᵀ`` below which the hierarchy counts as singular
        (estimate of its reciprocal condition number in the 1-norm from its Cholesky factor;
        for HRO also of ``J_h J_hᵀ`` of eq. (21))
    """

    def __init__(
        self,
        robot,
        hierarchy: str = "int-over-com",
        backend: str = "embedded",
        friction: str | None = None,
        lib: GeneratedLibrary | None = None,
        gains: Mapping[str, Mapping[str, object]] | None = None,
        qp_params: QPParams | None = None,
        qp_settings=None,
        cond_min: float | None = None,
    ):
        _check_arguments(robot, backend, friction, lib, qp_params, qp_settings, gains)
        self._lock = threading.Lock()  # the C context, its buffers, the held torque, the QPs
        self.robot = robot
        self.structure = robot.structure
        self.backend = backend
        self.hierarchy = get_hierarchy(self.structure, hierarchy)
        self.lib = lib if lib is not None else GeneratedLibrary(robot)
        self.n, self.nv = robot.n, robot.nv
        self._q_shape, self._v_shape = (robot.nq,), (robot.nv,)
        con = self.lib.contract
        if con.structure != self.structure:
            raise LibraryError(
                "the library was generated for another structure of this model (contacts, tasks, "
                f"hierarchies): run `hierbal codegen --model {robot.config.rebuild_arg}`"
            )
        self._ref_off = con.offsets["ref"]
        self._ref_size = int(con.layouts["ref"]["size"])
        self._f_bal_d_slice = slice(self._ref_off["F_bal_d"][0], sum(self._ref_off["F_bal_d"]))
        self._param_off = con.offsets["params"]
        self._sl = con.slices("core")
        self._step_sl = con.slices("step")
        self._statuses = con.statuses
        self._qp_statuses = con.qp_statuses
        self._bad_messages = con.bad_input_messages
        self._protect = self.structure.task_index(self.hierarchy.protect)
        self.qp_params = qp_params or QPParams.from_robot(robot, hierarchy=self.hierarchy.name)
        r = con.param_ranges["cond_min"]
        self.cond_min = number(
            CONSTANTS["cond_min"] if cond_min is None else cond_min,
            "cond_min",
            ControllerError,
            r.lo,
            r.hi,
            open_lo=r.lo_open,
        )
        self._params = self.lib.params_default.copy()
        self._params_addr = self._params.ctypes.data
        self.F_bal_d = np.array(default_F_bal_d(self.structure.contacts, robot.mass))
        if References(self.structure, self.n).layout() != self._ref_off:
            raise LibraryError(
                "the library's reference layout differs from this hierbal: run `hierbal codegen`"
            )
        # Joints whose torque F_bal cannot change (arms, torso): when their limits would make the
        # QP give up the protected task's wrench (or fail), the step is solved again with those
        # limits released and the torque saturated afterwards.
        self.passive_rows = self.lib.passive_joints
        self._last_tau = np.zeros(self.n)
        self._held = 0  # steps in a row that held the last torque (the watchdog's count)
        self._ctx = None
        self._core_ws: CoreWorkspace | None = None
        if backend == "embedded":
            self.friction = "pyramid"
            self._spec = certificate_spec(StagedProblem(self.qp_params, "pyramid"))
            self._ctx = self.lib.step_context(self.hierarchy.name)
        else:
            self._setup_python_qp(backend, friction, qp_settings)
        params = self._params.copy()
        task_gains_into(params, self._param_off, self.structure, gains or {})
        self._commit(
            qp_into(
                params,
                self._param_off,
                self.structure,
                self.hierarchy,
                self.qp_params,
                self.cond_min,
            )
        )
        self._setup_result_fields()

    def _setup_python_qp(self, backend: str, friction: str | None, qp_settings) -> None:
        """The Python backends: the main and the released QP, the recovery, the core's workspace and
        the problem as fixed views into its output buffer."""
        self.qp = WrenchDistributionQP(
            self.qp_params, backend=backend, friction=friction, settings=qp_settings
        )
        self.friction = self.qp.friction
        released = self.qp_params.tau_max.copy()
        released[self.passive_rows] = CONSTANTS["released_tau"]
        self.qp_released = WrenchDistributionQP(
            replace(self.qp_params, tau_max=released),
            backend=backend,
            friction=friction,
            settings=qp_settings,
        )
        self._recovery = RecoveryQP(
            self.qp_params, backend="daqp" if backend == "daqp" else "clarabel"
        )
        self.ws = self.lib.workspace()  # own C context and output buffer
        self._core_ws = self.ws
        out, sl, nv, st = self.ws.out, self._sl, self.nv, self.structure
        nfr = len(st.frames)
        # World-from-contact rotations: the contacts' frames come first among the operational
        # frames, so the soles' are views into the core's output; a point contact's surface frame
        # is constant, and then the rotations are copied per step (_contact_rotations).
        R_all = out[sl["R_frames"]].reshape(nfr, 3, 3).transpose(0, 2, 1)
        self._points = [i for i, c in enumerate(st.contacts) if c.type != "surface6d"]
        if self._points:
            self._R_c = np.array(R_all[: st.n_contacts])
            self._R_all = R_all
            for i in self._points:
                self._R_c[i] = np.array(surface_frame(st.contacts[i].normal))
        else:
            self._R_c = R_all[: st.n_contacts]
        self._problem = WrenchProblem(
            out[sl["Xi_bal"]].reshape((nv, st.n_force), order="F"),  # J_bal^T
            out[sl["W"]].reshape((nv, st.n_tasks), order="F"),  # the projected task columns
            out[sl["g"]],
            self._R_c,
            out[sl["F_bal_d"]],
        )

    def _contact_rotations(self) -> None:
        """The sole rotations of this step into the problem, when a point contact makes them a
        copy."""
        if self._points:
            for i, c in enumerate(self.structure.contacts):
                if c.type == "surface6d":
                    self._R_c[i] = self._R_all[i]

    def _setup_result_fields(self) -> None:
        """StepResult fields: (start, stop, shape) in a snapshot. The Python backends copy the span
        of the core buffer after W/g/Xi; the embedded step copies its whole buffer."""
        kept = (
            "p_frames",
            "R_frames",
            "x_com",
            "xdot_t",
            "F_t",
            "tau_pose",
            "e_t",
            "V",
            "sat",
            "cond",
        )
        nfr = len(self.structure.frames)
        shapes = {"p_frames": (3, nfr), "R_frames": (3, 3 * nfr)}
        off0 = min(self._sl[k].start for k in kept)
        self._snap_slice = slice(off0, max(self._sl[k].stop for k in kept))
        self._snap_fields = {
            k: (self._sl[k].start - off0, self._sl[k].stop - off0, shapes.get(k)) for k in kept
        }
        core0 = self._step_sl["core"].start
        self._step_fields = {
            k: (core0 + self._sl[k].start, core0 + self._sl[k].stop, shapes.get(k)) for k in kept
        }
        self._o = {k: sl.start for k, sl in self._step_sl.items()}
        S = self._step_sl
        stages = self.lib.contract.timing_stages
        if stages[:3] != ("terms", "tasks", "hierarchy"):  # pragma: no cover - a contract mismatch
            raise LibraryError("the library's timing stages differ from this hierbal's")
        # The embedded result's slices and stages, looked up once.
        self._emb = (
            S["tau"],
            S["F_bal"],
            S["s"],
            S["t_us"],
            self._o["status"],
            self._o["saturated"],
            stages,
            (stages.index("qp"), stages.index("total")),
        )

    # ------------------------------------------------------------------ configuration

    @property
    def params(self) -> np.ndarray:
        """The run-time parameter buffer (read-only view; layout ``params`` of the manifest;
        change it with :meth:`set_gains` and :meth:`set_watchdog`)."""
        v = self._params.view()
        v.flags.writeable = False
        return v

    def _commit(self, params: np.ndarray) -> None:
        """Check a whole params vector as the library does and hand it over; a refusal raises
        :class:`ControllerError` naming it, and nothing changes."""
        why = params_refusal(self.lib.contract, params)
        if why is not None:
            raise ControllerError(why.message)
        with self._lock:
            self._params[:] = params  # in place: the buffer's address is handed to the core
            if self._ctx is not None:
                self._ctx.set_params(self._params)

    def set_watchdog(self, steps) -> None:
        """Set the watchdog (the params field ``watchdog_steps``): after more than ``steps`` steps
        in a row that held the last torque, the safe output (status ``watchdog``, see the module
        docstring); 0 turns it off. Checked against the field's range like every parameter; a
        refused value raises :class:`ControllerError` and nothing changes."""
        r = self.lib.contract.param_ranges["watchdog_steps"]
        n = number(steps, "watchdog_steps", ControllerError, r.lo, r.hi, open_lo=r.lo_open)
        params = self._params.copy()
        params[self._param_off["watchdog_steps"][0]] = n
        self._commit(params)

    def set_gains(self, gains: Mapping[str, Mapping[str, object]]) -> None:
        """Change task gains of eq. (7): ``{task: {"K": ..., "D": ..., "L": ..., "B": ...,
        "e_max": ...}}``, only what is given (3 numbers per axis or one for all, repeated for every
        frame of the task; the posture's K and D per joint or one). The whole buffer is checked as
        the library checks it (:func:`hierbal_cli.runtime.params.params_refusal`: the ranges of the
        model TOML's schema and the relations); a refused value raises :class:`ControllerError`
        naming it and its range, and nothing changes."""
        instance(gains, Mapping, "gains", ControllerError, 'a mapping task -> {"K": ..., "D": ...}')
        params = self._params.copy()
        task_gains_into(params, self._param_off, self.structure, gains)
        self._commit(params)

    def references_at(self, q) -> References:
        """References equal to the pose at ``q`` with zero velocities (theta_d = q's joints; the
        library's ``hb_references_at``)."""
        q = checked(q, (self.robot.nq,), "q")
        if not np.isfinite(q).all():
            raise ControllerError("q must be finite to take references at it (NaN/Inf given)")
        buf = self.lib.references_at(q)
        refs = References(self.structure, self.n)
        refs.buffer[:] = buf
        return refs

    def pack_references(self, refs: References) -> np.ndarray:
        """The core's reference buffer of ``refs`` (its own buffer; the default F_bal^d filled in)."""
        if not isinstance(refs, References):
            raise ControllerError(
                f"references must be a References object, got {type(refs).__name__}"
            )
        d = refs.__dict__
        buf = d.get("buffer")
        if (
            isinstance(buf, np.ndarray)
            and buf is d.get("_bound")
            and d.get("structure") is self.structure
        ):
            # The common case, checked cheaply: references of this model whose buffer is the
            # one they were built with (its size, layout and address fixed since).
            fast = cast(np.ndarray, buf)
            if d["F_bal_d_default"]:
                fast[self._f_bal_d_slice] = self.F_bal_d
            return fast
        # Everything the library will read through the buffer's address, checked (a References
        # built by hand or altered could point it at too small a buffer).
        n = d.get("n")
        if n != self.n or d.get("structure") != self.structure:
            raise ControllerError(
                f"references for another model ({n if isinstance(n, int) else '?'} joints): build "
                "them with references_at or References(robot.structure, robot.n)"
            )
        if not (
            isinstance(buf, np.ndarray)
            and buf.dtype == np.float64
            and buf.flags.c_contiguous
            and buf.size == self._ref_size
            and d.get("_address") == buf.ctypes.data
            and isinstance(d.get("_views"), dict)
        ):
            raise ControllerError(
                "references whose buffer was replaced or altered: build them with "
                "references_at or References(...), and change them through their fields"
            )
        if d.get("F_bal_d_default", False):
            buf[self._f_bal_d_slice] = self.F_bal_d
        return buf

    def core(self, q, v, refs) -> tuple[int, np.ndarray]:
        """The controller core alone at ``(q, v)``: task wrenches (eq. 7), projected columns
        (eq. 10), the HRO posture term (eq. 21), with the step's input checks. ``refs`` is a
        :class:`References` or a raw reference buffer. Returns (core code, the core buffer: layout
        ``core``, a new array)."""
        with self._lock:
            if self._core_ws is None:
                self._core_ws = self.lib.workspace()
            ref = self.pack_references(refs) if isinstance(refs, References) else refs
            st, out = self._core_ws.controller_core(q, v, ref, self._params, self.hierarchy.index)
            return st, out.copy()

    def reset(self) -> None:
        """Forget the held torque, the watchdog's count and the QP's working sets and last
        answers."""
        with self._lock:
            self._last_tau = np.zeros(self.n)
            self._held = 0
            if self._ctx is not None:
                self._ctx.reset()
            else:
                for qp in (self.qp, self.qp_released):
                    qp.reset()

    # ------------------------------------------------------------------ the step

    def _state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        if (
            type(q) is np.ndarray
            and type(v) is np.ndarray
            and q.dtype == np.float64
            and v.dtype == np.float64
            and q.shape == self._q_shape
            and v.shape == self._v_shape
        ):
            return q, v  # the hot path
        try:
            q, v = float_array(q), float_array(v)
        except NotNumbers as why:
            raise ControllerError(f"the state q, v must be arrays of numbers, got {why}") from None
        if q.shape != self._q_shape or v.shape != self._v_shape:
            raise ControllerError(
                f"state of shape q{q.shape}, v{v.shape}: expected q({self.robot.nq},), v({self.nv},)"
            )
        return q, v

    def step(self, q, v, refs: References) -> StepResult:
        """One control step at state ``(q, v)`` (Pinocchio coordinates). See the module docstring.

        Never raises: a state or references of the wrong type or shape, like a NaN, is a
        ``bad_input`` result holding the last torque, its message naming the problem. Safe to call
        from several threads (one at a time, see the module docstring)."""
        with self._lock:
            return self._step(q, v, refs)

    def _step(self, q, v, refs: References) -> StepResult:
        t0 = time.perf_counter()
        try:
            q, v = self._state(q, v)
            self.pack_references(refs)
        except ControllerError as exc:
            r = self._refused(str(exc), t0)
            return r if self._ctx is not None else self._watchdog(r, None)
        addr = refs._address
        if self._ctx is not None:
            self._ctx.step_raw(q, v, addr)
            return embedded_result(self, self._ctx.out)
        st, bad = self.ws.core_raw(q, v, addr, self._params_addr, self.hierarchy.index)
        t1 = time.perf_counter()
        if bad:
            return self._watchdog(self._bad_input_result(bad, t0, t1), v)
        status, message = "ok", ""
        if st != 0:
            # Singular hierarchy: the core mapped the task wrenches without projection (HRO).
            status, message = (
                "singular",
                self.lib.core_status_message(st) + "; non-projected (HRO) mapping used",
            )
        self._contact_rotations()
        return self._watchdog(python_ladder(self, st, status, message, t0, t1), v)

    def _watchdog(self, r: StepResult, v: np.ndarray | None) -> StepResult:
        """The watchdog of the embedded step (``csrc/hb_step.cpp``), for the Python backends: once
        more than ``watchdog_steps`` steps in a row held the last torque, ``τ = −D_pose θ̇``
        clipped to ``tau_max`` (zero where ``v`` is refused) and the status ``watchdog``. The held
        torque itself is kept for the next fault."""
        held = r.status in ("bad_input", "qp_fallback")
        self._held = self._held + 1 if held else 0
        off = self._param_off
        limit = float(self._params[off["watchdog_steps"][0]])
        if not held or limit <= 0.0 or self._held <= limit:
            return r
        posture = next(t for t in self.structure.tasks if t.type == "posture").name
        o = off[f"{posture}_D"][0]
        d_pose = self._params[o : o + self.n]
        tmax = self._params[off["tau_max"][0] : off["tau_max"][0] + self.n]
        if (
            v is not None
            and np.isfinite(v).all()
            and (np.abs(v) <= CONSTANTS["max_velocity"]).all()
        ):
            tau, what = -d_pose * v[6:], "joint damping"
        else:
            tau, what = np.zeros(self.n), "zero torque (v refused)"
        r.tau = np.minimum(tmax, np.maximum(-tmax, tau))
        r.message = (
            f"watchdog: {self._held} steps in a row held the last torque ({r.message}); {what}"
        )
        r.status = "watchdog"
        return r

    # ------------------------------------------------------------------ results

    def result(self, out, **kw) -> StepResult:
        """A :class:`StepResult` of a Python backend's step: one copy of the core buffer's span of
        outputs; the fields are views into it."""
        snap = out[self._snap_slice].copy()
        return StepResult(core=snap, fields=self._snap_fields, **kw)

    def _bad_input_result(self, bad: int, t0: float, t1: float) -> StepResult:
        st = self.structure
        return self.result(
            np.zeros(self.ws.out.size),
            tau=self._last_tau.copy(),
            F_bal=np.zeros(st.n_force),
            s=np.zeros(st.n_tasks),
            status="bad_input",
            message=f"{self._bad_messages[bad]}: holding the last torque",
            core_us=(t1 - t0) * 1e6,
            total_us=(time.perf_counter() - t0) * 1e6,
        )

    def _refused(self, why: str, t0: float) -> StepResult:
        """``bad_input`` for an input refused before the library is called (wrong type or shape)."""
        st = self.structure
        if self._ctx is not None:
            out, fields = self._ctx.out, self._step_fields
            tau = out[self._o["tau"] : self._o["F_bal"]].copy()  # the last torque the step returned
        else:
            out, fields, tau = (
                self.ws.out[self._snap_slice],
                self._snap_fields,
                self._last_tau.copy(),
            )
        us = (time.perf_counter() - t0) * 1e6
        return StepResult(
            tau=tau,
            F_bal=np.zeros(st.n_force),
            s=np.zeros(st.n_tasks),
            status="bad_input",
            message=f"{why}: holding the last torque",
            core=np.zeros(out.size),
            fields=fields,
            core_us=us,
            total_us=us,
        )
