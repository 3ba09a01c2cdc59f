"""The degradation ladder of the Python backends, in the embedded step's order.

The ladder itself is the library's (``csrc/hb_step.cpp``); this is the one Python function every
Python backend shares, step for step the same: the main QP; when it fails or gives up the
protected task's wrench (its scale below ``1 − release_s_com``) and some joints cannot be reached
by the contact forces, the QP again with those joints' limits released, kept if it raises the
protected scale by more than ``release_gain``; the recovery QP; the held torque. Then the HRO
posture term (eq. 21), the actuators' saturation and the final status.
"""

from __future__ import annotations

import time

import numpy as np

from hierbal_cli.base.contract import CONSTANTS

from .result import StepResult

_SATURATED_MSG = (
    "{task} wrench kept by releasing the torque limits of the joints F_bal cannot reach "
    "(arms, torso); the actuators saturate"
)


def saturated_message(task: str) -> str:
    """The message of a ``saturated`` step that kept ``task``'s wrench."""
    return _SATURATED_MSG.format(task=task)


def python_ladder(ctrl, st: int, status: str, message: str, t0: float, t1: float) -> StepResult:
    """One step's QP part for a Python backend of :class:`~hierbal_cli.control.Controller`
    ``ctrl``, after its core ran (core code ``st``, the status and message so far)."""
    problem = ctrl._problem  # fixed views into the core's output buffer (no copies)
    k = ctrl._protect
    res = ctrl.qp.solve(problem)
    released = False
    if (not res.ok or res.s[k] < 1.0 - CONSTANTS["release_s_com"]) and ctrl.passive_rows.size:
        res2 = ctrl.qp_released.solve(problem)
        if res2.ok and (not res.ok or res2.s[k] > res.s[k] + CONSTANTS["release_gain"]):
            res, released = res2, True
    t2 = time.perf_counter()
    F_bal, s_k = res.F_bal, res.s
    if res.ok:
        tau = res.tau.copy()
    else:
        rec = ctrl._recovery.solve(problem)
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
            tau = ctrl._last_tau.copy()
    if not ctrl.hierarchy.projected and st == 0 and status != "qp_fallback":
        tau -= ctrl.ws.out[ctrl._sl["u_null"]]  # eq. (21): τ = −Ξ_l F + N_null (−τ_pose), our signs
    # Actuator saturation: the HRO posture term is added after the optimisation (the paper's
    # point against HRO), and a released solve leaves the arm/torso limits to the actuators.
    tmax = ctrl.qp_params.tau_max
    saturated = bool(np.any(np.abs(tau) > tmax))
    if saturated:
        np.clip(tau, -tmax, tmax, out=tau)
    if status == "ok":
        if released:
            status, message = "saturated", saturated_message(ctrl.hierarchy.protect)
        elif res.relaxed:
            status = "relaxed"
            message = ", ".join(f"{t} scaled by {1 - d:.3f}" for t, d in res.relaxed.items())
    if not np.isfinite(tau).all():  # pragma: no cover - defensive, certified results are finite
        tau = ctrl._last_tau.copy()
        status, message = "qp_fallback", "non-finite torque replaced by the last valid one"
    ctrl._last_tau = tau
    t3 = time.perf_counter()
    return ctrl.result(
        ctrl.ws.out,
        tau=tau,
        F_bal=np.array(F_bal),
        s=np.array(s_k),
        status=status,
        message=message,
        qp=res,
        core_us=(t1 - t0) * 1e6,
        qp_us=(t2 - t1) * 1e6,
        total_us=(t3 - t0) * 1e6,
        saturated=saturated,
    )
