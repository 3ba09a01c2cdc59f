"""The hierarchical balancing controller (Sec. II-C to II-F) for one model and one hierarchy.

::

    from hierbal_cli import load_model, Controller
    robot = load_model("talos")
    ctrl = Controller(robot, hierarchy="int-over-com")   # backend="embedded": the C step
    refs = ctrl.references_at(robot.q0)        # desired = current pose, zero velocity
    res = ctrl.step(q, v, refs)                # res.tau (n,) joint torques, res.F_bal, res.qp, ...

One step:

1. the controller core computes the task wrenches of eq. (7) — Cartesian impedances of the hands
   and of the CoM frame C (CoM position and hip orientation, unit-quaternion orientation
   potential), the joint impedance ``τ_pose`` — and the projected generalized forces
   ``N_k J_kᵀ F_k`` of eq. (10) for the hierarchy's level order;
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

The three hierarchies differ only in data (:data:`HIERARCHIES`, from ``hierbal_cli/base/contract.py``): the
level order and whether the lower levels are projected. Pinocchio is not called in the step.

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
  the QP give up the CoM wrench; they are released in a second solve and the torque is saturated
  at the actuators instead — the arms give way, the balance is kept;
* ``"recovered"``: eqs. (11)–(16) were infeasible even with every task wrench given up (the model
  CoM outside the support, an unmodelled load); the balance recovery QP
  (:class:`hierbal_cli.qp.RecoveryQP`) keeps the contact model and the torque limits and misses
  eq. (11) by the least amount (reported);
* ``"qp_fallback"``: that failed too, or the answer failed certification; the last certified
  torque is held (see :meth:`hierbal_cli.qp.WrenchDistributionQP.solve`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np

from hierbal_cli.base.contract import CONSTANTS

from ..arguments import NotNumbers, choice, float_array, instance, number, robot_model, shown
from ..errors import ControllerError, LibraryError
from ..qp import (
    RELAXED_TOL,
    TASKS,
    QPParams,
    QPResult,
    RecoveryQP,
    WrenchDistributionQP,
    WrenchProblem,
    certificate_spec,
    default_F_bal_d,
)
from ..runtime import GeneratedLibrary
from ..runtime.checks import checked
from ..runtime.contexts import CoreWorkspace
from ..runtime.params import params_refusal
from .hierarchy import get_hierarchy
from .references import References
from .result import StepResult
from .rotations import rot_to_quat

#: How the controller's step is computed; the first is the default: ``embedded`` (the whole step in
#: the generated library), ``daqp`` and ``clarabel`` (the core in the library, the QP in Python on
#: that solver, :data:`hierbal_cli.qp.QP_SOLVERS`).
CONTROLLER_BACKENDS: tuple[str, ...] = ("embedded", "daqp", "clarabel")


_SATURATED_MSG = (
    "CoM wrench kept by releasing the torque limits of the joints F_bal cannot reach "
    "(arms, torso); the actuators saturate"
)


def _relaxed_message(s) -> str:
    return ", ".join(f"{t} scaled by {sk:.3f}" for t, sk in zip(TASKS, s) if sk < 1.0 - RELAXED_TOL)


def _cartesian_gains(g, what: str) -> tuple:
    """``(K, D, L, B, e_max)`` of a gains object (each 3 numbers or one; ``e_max`` 0 if absent)."""
    try:
        parts = [np.broadcast_to(np.asarray(getattr(g, k), dtype=float), (3,)) for k in "KDLB"]
        e_max = float(getattr(g, "e_max", 0.0))
    except AttributeError as exc:
        raise ControllerError(
            f"{what} must have K, D, L and B (like the TOML's gains), "
            f"{type(g).__name__} has no {exc.name}"
        ) from None
    except (TypeError, ValueError, OverflowError):
        raise ControllerError(
            f"{what}: K, D, L and B must be 3 numbers each (or one), e_max a number"
        ) from None
    return (*parts, e_max)


def _check_arguments(robot, backend, friction, lib, qp_params, qp_settings) -> None:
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
    hierarchy : ``"int-over-com"``, ``"com-over-int"`` or ``"hro"``
    backend : ``"embedded"`` (default: the whole step in C, DAQP, friction pyramid), ``"daqp"``
        (the Python reference of the same formulation) or ``"clarabel"`` (exact friction cone)
    friction : ``"cone"`` or ``"pyramid"`` (default: the backend's own; the embedded and DAQP
        steps solve the pyramid only)
    lib : a loaded :class:`GeneratedLibrary` (loaded from ``build/<model>`` when omitted)
    hand_gains, com_gains : optional overrides of the TOML's Cartesian gains (objects with K, D, L, B)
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
        hand_gains=None,
        com_gains=None,
        K_pose=None,
        D_pose=None,
        qp_params: QPParams | None = None,
        qp_settings=None,
        cond_min: float | None = None,
    ):
        _check_arguments(robot, backend, friction, lib, qp_params, qp_settings)
        self._lock = threading.Lock()  # the C context, its buffers, the held torque, the QPs
        self.robot = robot
        self.backend = backend
        self.hierarchy = get_hierarchy(hierarchy)
        self.lib = lib if lib is not None else GeneratedLibrary(robot)
        self.n, self.nv = robot.n, robot.nv
        con = self.lib.contract
        self._ref_off = con.offsets["ref"]
        self._ref_size = int(con.layouts["ref"]["size"])
        self._f_bal_d_slice = slice(self._ref_off["F_bal_d"][0], sum(self._ref_off["F_bal_d"]))
        self._param_off = con.offsets["params"]
        self._sl = con.slices("core")
        self._step_sl = con.slices("step")
        self._statuses = con.statuses
        self._qp_statuses = con.qp_statuses
        self._bad_messages = con.bad_input_messages
        cfg = robot.config
        self.qp_params = qp_params or QPParams.from_robot(robot)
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
        self.F_bal_d = default_F_bal_d(robot.mass)
        probe = References(
            np.zeros((2, 3)), np.zeros((2, 4)), np.zeros(3), np.zeros(4), np.zeros(self.n)
        )
        if probe.layout() != self._ref_off:
            raise LibraryError(
                "the library's reference layout differs from this hierbal: run `hierbal codegen`"
            )
        # Joints whose torque F_bal cannot change (arms, torso): when their limits would make the
        # QP give up the CoM wrench (or fail), the step is solved again with those limits released
        # and the torque saturated afterwards.
        self.passive_rows = self.lib.passive_joints
        self._last_tau = np.zeros(self.n)
        self._ctx = None
        self._core_ws: CoreWorkspace | None = None
        if backend == "embedded":
            self.friction = "pyramid"
            self._spec = certificate_spec(self.qp_params, "pyramid")
            self._ctx = self.lib.step_context(self.hierarchy.name)
        else:
            self._setup_python_qp(backend, friction, qp_settings)
        self.set_gains(
            cfg.hand_gains if hand_gains is None else hand_gains,
            cfg.com_gains if com_gains is None else com_gains,
            cfg.K_pose if K_pose is None else K_pose,
            cfg.D_pose if D_pose is None else D_pose,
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
        out, sl, nv = self.ws.out, self._sl, self.nv
        R_ws = (
            out[sl["R_frames"].start : sl["R_frames"].start + 18]
            .reshape(2, 3, 3)
            .transpose(0, 2, 1)
        )
        self._problem = WrenchProblem(
            out[sl["Xi_bal"]].reshape((nv, 12), order="F"),  # (nv, 12) J_bal^T
            out[sl["W"]].reshape((nv, 3), order="F"),  # (nv, 3) projected task columns
            out[sl["g"]],
            R_ws,
            out[sl["F_bal_d"]],
        )

    def _setup_result_fields(self) -> None:
        """StepResult fields: (start, stop, shape) in a snapshot. The Python backends copy the span
        of the core buffer after W/g/Xi; the embedded step copies its whole buffer."""
        kept = (
            "p_frames",
            "R_frames",
            "x_com",
            "F_int",
            "F_c",
            "tau_pose",
            "e_int",
            "e_c",
            "V",
            "cond",
        )
        shapes = {"p_frames": (3, 5), "R_frames": (3, 15)}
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

    # ------------------------------------------------------------------ configuration

    @property
    def params(self) -> np.ndarray:
        """The run-time parameter buffer (read-only view; layout ``params`` of the manifest;
        change it with :meth:`set_gains`)."""
        v = self._params.view()
        v.flags.writeable = False
        return v

    def set_gains(self, hand, com, K_pose, D_pose) -> None:
        """Write the diagonal gains of eq. (7) and the QP parameters into the parameter buffer,
        check it and hand it to the embedded step. ``hand`` and ``com``: objects with ``K``, ``D``,
        ``L``, ``B`` (3 numbers each, or one for all) and optionally ``e_max``; ``K_pose``,
        ``D_pose``: n numbers or one. The buffer is checked as the library checks it
        (:func:`hierbal_cli.runtime.params.params_refusal`: the ranges of the model TOML's schema,
        CoP min < max, f_min at most m g / 2, distinct soft-constraint weights above Q_sole); a
        refused value raises :class:`ControllerError` naming it and its range, and nothing
        changes."""
        params = self._params.copy()

        def put(key, val):
            off, n = self._param_off[key]
            if isinstance(val, (bool, np.bool_)):
                raise ControllerError(
                    f"gain {key} must be {n} numbers (or one for all), got {val!r}"
                )
            try:
                a = np.broadcast_to(float_array(val), (n,))
            except (NotNumbers, ValueError):
                raise ControllerError(
                    f"gain {key} must be {n} numbers (or one for all), got {shown(val)}"
                ) from None
            params[off : off + n] = a

        hK, hD, hL, hB, h_emax = _cartesian_gains(hand, "hand_gains")
        cK, cD, cL, cB, c_emax = _cartesian_gains(com, "com_gains")
        p = self.qp_params
        c = p.contact
        for key, val in (
            ("K_h", np.tile(hK, 2)),
            ("D_h", np.tile(hD, 2)),
            ("L_h", np.tile(hL, 2)),
            ("B_h", np.tile(hB, 2)),
            ("K_c", cK),
            ("D_c", cD),
            ("L_c", cL),
            ("B_c", cB),
            ("K_pose", K_pose),
            ("D_pose", D_pose),
            ("cond_min", self.cond_min),
            ("Q_sole", p.Q_sole),
            ("mu", c.mu),
            ("tau_max", p.tau_max),
            ("relax_w", [p.relax_weights[t] for t in TASKS]),
            ("e_max", [h_emax, c_emax]),
            ("f_min", c.f_min),
            ("relax_linear", p.relax_linear),
            ("px", c.px),
            ("py", c.py),
        ):
            put(key, val)
        why = params_refusal(self.lib.contract, params)
        if why is not None:
            raise ControllerError(why.message)
        with self._lock:
            self._params[:] = params  # in place: the buffer's address is handed to the core
            if self._ctx is not None:
                self._ctx.set_params(self._params)

    def references_at(self, q) -> References:
        """References equal to the pose at ``q`` with zero velocities (theta_d = q's joints)."""
        q = checked(q, (self.robot.nq,), "q")
        if not np.isfinite(q).all():
            raise ControllerError("q must be finite to take references at it (NaN/Inf given)")
        p, R = self.lib.frames(q)
        x, _ = self.lib.com(q)
        return References(
            hand_pos=np.array([p[:, 2], p[:, 3]]),
            hand_quat=np.array([rot_to_quat(R[:, 6:9]), rot_to_quat(R[:, 9:12])]),
            com_pos=np.array(x, dtype=float),
            hip_quat=rot_to_quat(R[:, 12:15]),
            theta_d=np.array(q[7:], dtype=float),
        )

    def pack_references(self, refs: References) -> np.ndarray:
        """The core's reference buffer of ``refs`` (its own buffer; the default F_bal^d filled in)."""
        if not isinstance(refs, References):
            raise ControllerError(
                f"references must be a References object, got {type(refs).__name__}"
            )
        d = refs.__dict__
        buf = d.get("buffer")
        # Everything the library will read through the buffer's address, checked (a References
        # built by hand or altered could point it at too small a buffer).
        n = d.get("n")
        if n != self.n:
            raise ControllerError(
                f"references for {n if isinstance(n, int) else '?'} joints: the model has "
                f"{self.n} joints (build them with references_at or References(...) for it)"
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
            st, out = self._core_ws.controller_core(
                q, v, ref, self._params, self.hierarchy.core_variant
            )
            return st, out.copy()

    def reset(self) -> None:
        """Forget the held torque and the QP's working sets and last answers."""
        with self._lock:
            self._last_tau = np.zeros(self.n)
            if self._ctx is not None:
                self._ctx.reset()
            else:
                for qp in (self.qp, self.qp_released):
                    qp.reset()

    # ------------------------------------------------------------------ the step

    def _state(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        try:
            q, v = float_array(q), float_array(v)
        except NotNumbers as why:
            raise ControllerError(f"the state q, v must be arrays of numbers, got {why}") from None
        if q.shape != (self.robot.nq,) or v.shape != (self.nv,):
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
            return self._refused(str(exc), t0)
        addr = refs._address
        if self._ctx is not None:
            self._ctx.step_raw(q, v, addr)
            return self._embedded_result(self._ctx.out)
        st, bad = self.ws.core_raw(q, v, addr, self._params_addr, self.hierarchy.core_variant)
        t1 = time.perf_counter()
        if bad:
            return self._bad_input_result(bad, t0, t1)
        status, message = "ok", ""
        if st != 0:
            # Singular hierarchy: the core mapped the task wrenches without projection (HRO).
            status, message = (
                "singular",
                self.lib.core_status_message(st) + "; non-projected (HRO) mapping used",
            )
        return self._python_ladder(st, status, message, t0, t1)

    def _python_ladder(
        self, st: int, status: str, message: str, t0: float, t1: float
    ) -> StepResult:
        """The degradation ladder of the Python backends, in the embedded step's order (see the
        module docstring): main QP, released limits, recovery, the held torque; then the HRO
        posture term (eq. 21), actuator saturation and the final status."""
        problem = self._problem  # fixed views into the core's output buffer (no copies)
        res = self.qp.solve(problem)
        released = False
        if (not res.ok or res.s[1] < 1.0 - CONSTANTS["release_s_com"]) and self.passive_rows.size:
            res2 = self.qp_released.solve(problem)
            if res2.ok and (not res.ok or res2.s[1] > res.s[1] + CONSTANTS["release_gain"]):
                res, released = res2, True
        t2 = time.perf_counter()
        F_bal, s_k = res.F_bal, res.s
        if res.ok:
            tau = res.tau.copy()
        else:
            rec = self._recovery.solve(problem)
            if rec.ok:
                status = "recovered"
                message = (
                    f"QP {res.status}; balance recovery: eq. (11) missed by {rec.miss:.3g} N/Nm, "
                    f"task scales {np.round(rec.s, 3).tolist()}"
                )
                F_bal, s_k, tau = rec.F_bal, rec.s, rec.tau
            else:
                status = "qp_fallback"
                message = f"QP {res.status}: {res.message}; {rec.message}; holding the last torque"
                tau = self._last_tau.copy()
        if self.hierarchy.posture_after_qp and st == 0 and status != "qp_fallback":
            tau -= self.ws.out[
                self._sl["u_null"]
            ]  # eq. (21): τ = −Ξ_l F + N_null (−τ_pose), our signs
        # Actuator saturation: the HRO posture term is added after the optimisation (the paper's
        # point against HRO), and a released solve leaves the arm/torso limits to the actuators.
        tmax = self.qp_params.tau_max
        saturated = bool(np.any(np.abs(tau) > tmax))
        if saturated:
            np.clip(tau, -tmax, tmax, out=tau)
        if status == "ok":
            if released:
                status, message = "saturated", _SATURATED_MSG
            elif res.relaxed:
                status = "relaxed"
                message = ", ".join(f"{k} scaled by {1 - d:.3f}" for k, d in res.relaxed.items())
        if not np.isfinite(tau).all():  # pragma: no cover - defensive, certified results are finite
            tau = self._last_tau.copy()
            status, message = "qp_fallback", "non-finite torque replaced by the last valid one"
        self._last_tau = tau
        t3 = time.perf_counter()
        r = self._result(
            self.ws.out,
            tau,
            np.array(F_bal),
            np.array(s_k),
            status,
            message,
            res,
            (t1 - t0) * 1e6,
            (t2 - t1) * 1e6,
            (t3 - t0) * 1e6,
        )
        r.saturated = saturated
        return r

    # ------------------------------------------------------------------ results

    def _result(
        self, out, tau, F_bal, s, status, message, qp, core_us, qp_us, total_us
    ) -> StepResult:
        snap = out[self._snap_slice].copy()  # one copy; the fields are views into it
        return StepResult(
            tau, F_bal, s, status, message, snap, self._snap_fields, qp, core_us, qp_us, total_us
        )

    def _bad_input_result(self, bad: int, t0: float, t1: float) -> StepResult:
        zeros = np.zeros(self.ws.out.size)
        message = f"{self._bad_messages[bad]}: holding the last torque"
        return self._result(
            zeros,
            self._last_tau.copy(),
            np.zeros(12),
            np.zeros(3),
            "bad_input",
            message,
            None,
            (t1 - t0) * 1e6,
            0.0,
            (time.perf_counter() - t0) * 1e6,
        )

    def _refused(self, why: str, t0: float) -> StepResult:
        """``bad_input`` for an input refused before the library is called (wrong type or shape)."""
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
            tau,
            np.zeros(12),
            np.zeros(3),
            "bad_input",
            f"{why}: holding the last torque",
            np.zeros(out.size),
            fields,
            None,
            us,
            0.0,
            us,
        )

    def _embedded_result(self, out: np.ndarray) -> StepResult:
        """A StepResult of the embedded step's output buffer (one copy; fields are views, the QP
        result is built when first read)."""
        o = self._o
        snap = out.copy()
        code = int(snap[o["status"]])
        status = self._statuses[code]
        t_core, t_qp, t_total = snap[o["t_us"] : o["t_us"] + 3].tolist()
        tau, F_bal, s = (
            snap[o["tau"] : o["F_bal"]],
            snap[o["F_bal"] : o["s"]],
            snap[o["s"] : o["s"] + 3],
        )
        message = "" if code == 0 else self._embedded_message(status, snap, s)
        r = StepResult(
            tau,
            F_bal,
            s,
            status,
            message,
            snap,
            self._step_fields,
            None,
            t_core,
            t_qp,
            t_total,
            bool(snap[o["saturated"]]),
            None if status == "bad_input" else (lambda: self._embedded_qp(snap, status)),
        )
        return r

    def _embedded_qp(self, snap: np.ndarray, status: str) -> QPResult:
        o, S = self._o, self._step_sl
        s = snap[S["s"]]
        qst = self._qp_statuses[int(snap[o["qp_status"]])]
        ok = qst == "solved" and status not in ("qp_fallback", "recovered")
        relaxed = {t: 1.0 - sk for t, sk in zip(TASKS, s.tolist()) if sk < 1.0 - RELAXED_TOL}
        t_qp = float(snap[o["t_us"] + 1]) * 1e-6
        u = snap[S["u"]]
        return QPResult(
            snap[S["F_bal"]],
            s,
            u[6:],
            qst,
            ok,
            not ok,
            "embedded",
            "pyramid",
            int(snap[o["qp_iterations"]]),
            0.0,
            0.0,
            t_qp,
            t_qp,
            0.0,
            relaxed,
            0,
            "",
            u,
            snap[S["rc"]].reshape(2, -1),
            self._spec,
        )

    def _embedded_message(self, status: str, snap: np.ndarray, s: np.ndarray) -> str:
        o = self._o
        qst = self._qp_statuses[int(snap[o["qp_status"]])]
        if status == "relaxed":
            return _relaxed_message(s)
        if status == "saturated":
            return _SATURATED_MSG
        if status == "singular":
            return (
                self.lib.core_status_message(int(snap[o["core_status"]]))
                + "; non-projected (HRO) mapping used"
            )
        if status == "recovered":
            return (
                f"QP {qst}; balance recovery: eq. (11) missed by {snap[o['recovery_miss']]:.3g} N/Nm, "
                f"task scales {np.round(s, 3).tolist()}"
            )
        if status == "qp_fallback":
            return f"QP {qst}; balance recovery failed; holding the last torque"
        return f"{self._bad_messages[int(snap[o['bad_input']])]}: holding the last torque"
