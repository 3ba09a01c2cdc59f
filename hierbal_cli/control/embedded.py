"""The result of the embedded step (``<m>_hb_step``) read from its output buffer (layout
``step``): one copy of the buffer, the fields views into it, the QP result built when first
read."""

from __future__ import annotations

import numpy as np

from ..qp import RELAXED_TOL, QPResult
from .ladder import saturated_message
from .result import StepResult


def embedded_result(ctrl, out: np.ndarray) -> StepResult:
    """A StepResult of the embedded step's output buffer ``out`` of controller ``ctrl``."""
    sl_tau, sl_F, sl_s, sl_t, o_status, o_sat, stage_names, (i_qp, i_total) = ctrl._emb
    snap = out.copy()
    code = int(snap[o_status])
    status = ctrl._statuses[code]
    s = snap[sl_s]
    t = snap[sl_t].tolist()  # the contract's timing_stages: terms, tasks, hierarchy, qp, total
    return StepResult(
        tau=snap[sl_tau],
        F_bal=snap[sl_F],
        s=s,
        status=status,
        message="" if code == 0 else embedded_message(ctrl, status, snap, s),
        core=snap,
        fields=ctrl._step_fields,
        core_us=t[0] + t[1] + t[2],  # terms, tasks, hierarchy
        qp_us=t[i_qp],
        total_us=t[i_total],
        saturated=snap[o_sat] != 0.0,
        qp_make=None if status == "bad_input" else (lambda: embedded_qp(ctrl, snap, status)),
        stages=(stage_names, t),
    )


def relaxed_tasks(tasks, s) -> dict[str, float]:
    """``task → 1 − s_k`` of every scale below ``1 − RELAXED_TOL``."""
    return {t: 1.0 - sk for t, sk in zip(tasks, np.asarray(s).tolist()) if sk < 1.0 - RELAXED_TOL}


def embedded_qp(ctrl, snap: np.ndarray, status: str) -> QPResult:
    """The QP result of an embedded step (its certificate vectors from the step's buffer)."""
    o, S = ctrl._o, ctrl._step_sl
    s = snap[S["s"]]
    qst = ctrl._qp_statuses[int(snap[o["qp_status"]])]
    ok = qst == "solved" and status not in ("qp_fallback", "recovered")
    t_qp = float(snap[S["t_us"]][ctrl.lib.contract.timing_stages.index("qp")]) * 1e-6
    u = snap[S["u"]]
    return QPResult(
        F_bal=snap[S["F_bal"]],
        s=s,
        tau=u[6:],
        status=qst,
        ok=ok,
        fallback=not ok,
        backend="embedded",
        friction="pyramid",
        iterations=int(snap[o["qp_iterations"]]),
        setup_time_s=0.0,
        build_time_s=0.0,
        solve_time_s=t_qp,
        total_time_s=t_qp,
        s_violation=0.0,
        relaxed=relaxed_tasks(ctrl.lib.contract.tasks, s),
        consecutive_failures=0,
        message="",
        _u=u,
        _rc=snap[S["rc"]],
        _spec=ctrl._spec,
    )


def embedded_message(ctrl, status: str, snap: np.ndarray, s: np.ndarray) -> str:
    """The message of a step that is not ``ok``, from its codes (as the Python ladder words it)."""
    o = ctrl._o
    qst = ctrl._qp_statuses[int(snap[o["qp_status"]])]
    if status == "relaxed":
        return ", ".join(
            f"{t} scaled by {1 - d:.3f}"
            for t, d in relaxed_tasks(ctrl.lib.contract.tasks, s).items()
        )
    if status == "saturated":
        return saturated_message(ctrl.hierarchy.protect)
    if status == "singular":
        return (
            ctrl.lib.core_status_message(int(snap[o["core_status"]]))
            + "; non-projected (HRO) mapping used"
        )
    if status == "recovered":
        return (
            f"QP {qst}; balance recovery: eq. (11) missed by {snap[o['recovery_miss']]:.3g} N/Nm, "
            f"task scales {np.round(s, 3).tolist()}"
        )
    if status == "qp_fallback":
        return f"QP {qst}; balance recovery failed; holding the last torque"
    return f"{ctrl._bad_messages[int(snap[o['bad_input']])]}: holding the last torque"
