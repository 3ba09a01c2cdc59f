"""DAQP backend of the wrench-distribution QP: dual active set, friction pyramid, hot-started
from the previous working set (the Python reference of the embedded step)."""

from __future__ import annotations

import time
from collections.abc import Mapping

import daqp
import numpy as np

from ...arguments import number, shown
from ...errors import QPError
from ..params import DAQP_SETTINGS
from ..staging import StagedProblem
from .base import BackendAnswer

# =========================================================================== backend: DAQP


DAQP_STATUS = {1: "solved", 2: "solved", -1: "infeasible", -4: "max_iter"}
DAQP_EXIT = {
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial working set",
}


#: DAQP's constraint sense of an equality row.
SENSE_EQ = 5


class DaqpBackend:
    """Dual active set: ``min ½ x̂ᵀx̂ + fᵀx̂  s.t.  0 ≤ δ̂ ≤ 1/S_δ,  bl ≤ A x̂ ≤ bu`` (dense).

    ``A`` is the staging matrix itself: eq. (11) as equalities (sense 5), the torque rows
    two-sided, the sole rows one-sided. ``daqp.Model.update`` without ``sense`` keeps the working
    set of the previous solve, so each step is hot-started (typically 1 iteration); after a failed
    solve the working set is reset (cold start). In the scaled variables the Hessian is ``I``,
    which DAQP exploits (no ``R⁻¹`` products).
    """

    # An all-zero column of W gives δ_k = 0 exactly here (zero gradient, active set): nothing to fix.
    unused_columns: list[bool] | None = None

    def __init__(self, staged: StagedProblem, settings: Mapping[str, object]):
        self.daqp, self.st = daqp, staged
        self.n_setups = 0
        self.user = DAQP_SETTINGS | dict(settings)
        known = daqp.Model().settings
        unknown = sorted(map(str, set(self.user) - set(known)))
        if unknown:
            raise QPError(
                f"unknown DAQP setting(s) {shown(unknown)}: use {', '.join(sorted(known))}"
            )
        for k, v in self.user.items():
            number(
                v,
                f"DAQP setting {k}",
                QPError,
                0.0,
                1e12,
                open_lo=k.endswith("tol") or k == "iter_limit",
            )
        self.model = None
        nv, nc, nt = staged.nv, staged.nc, staged.n_tasks
        m = nt + nv + nc
        self.bu, self.bl = np.empty(m), np.empty(m)
        self.bl[:nt] = 0.0
        self.bl[nt + nv :] = -np.inf
        self.sense0 = np.zeros(m, dtype=np.int32)
        self.sense0[nt : nt + 6] = SENSE_EQ
        self.f = np.zeros(staged.nx)
        # views written every step
        self.bu_E, self.bl_E, self.bu_c = (
            self.bu[nt : nt + nv],
            self.bl[nt : nt + nv],
            self.bu[nt + nv :],
        )
        self.cost_dirty = False
        self.cost_changed()
        self.cold = True

    def cost_changed(self):
        # In the scaled variables the Hessian is the identity (P_hat = P S² = 1 up to round-off);
        # the embedded step passes DAQP the exact identity, and so does this backend.
        st, nt = self.st, self.st.n_tasks
        self.H = np.eye(st.nx)
        self.f[:nt] = st.q_lin_hat
        self.bu[:nt] = st.inv_S_d
        self.cost_dirty = self.model is not None

    def reset(self):
        self.cold = True

    def after_failure(self):
        self.cold = True

    def retry(self, status: str) -> bool:  # noqa: ARG002 (the backends' one signature)
        return False

    def solve(self):
        st = self.st
        bu, bl = self.bu, self.bl
        np.add(st.h_E, st.tmax_ext, out=self.bu_E)
        np.subtract(st.h_E, st.tmax_ext, out=self.bl_E)
        np.subtract(st.c_rows, st.h_c, out=self.bu_c)
        t_setup = 0.0
        model = self.model
        if model is None:
            ts = time.perf_counter()
            model = self.daqp.Model()
            if self.user:
                unknown = sorted(set(self.user) - set(model.settings))
                if unknown:
                    raise QPError(
                        f"unknown DAQP setting(s) {unknown}: use {', '.join(sorted(model.settings))}"
                    )
                model.settings = self.user
            flag, _ = model.setup(self.H, self.f, st.Dv, bu, bl, self.sense0.copy())
            if (
                flag < 0
            ):  # data-dependent (e.g. dependent equality rows): fail this step, retry next
                return BackendAnswer(
                    None, "failed", message=f"DAQP setup failed ({DAQP_EXIT.get(flag, flag)})"
                )
            self.model = model
            self.cold = self.cost_dirty = False
            t_setup = time.perf_counter() - ts
            self.n_setups += 1
        elif self.cost_dirty or self.cold:
            kw = {}
            if self.cost_dirty:
                kw["H"], kw["f"] = self.H, self.f
                self.cost_dirty = False
            if self.cold:
                kw["sense"] = self.sense0.copy()  # forget the working set
                self.cold = False
            flag = model.update(A=st.Dv, bupper=bu, blower=bl, **kw)
            if flag < 0:
                return BackendAnswer(None, "failed", message=f"DAQP update failed ({flag})")
        else:
            flag = model.update(A=st.Dv, bupper=bu, blower=bl)  # keeps the working set: hot start
            if flag < 0:
                return BackendAnswer(None, "failed", message=f"DAQP update failed ({flag})")
        t1 = time.perf_counter()
        x, _fval, exitflag, info = model.solve()
        t_solve = time.perf_counter() - t1
        status = DAQP_STATUS.get(exitflag, "failed")
        if status == "solved":
            return BackendAnswer(x, status, info["iterations"], t_setup, t_solve)
        return BackendAnswer(
            None,
            status,
            info["iterations"],
            t_setup,
            t_solve,
            f"DAQP: {DAQP_EXIT.get(exitflag, exitflag)}",
        )
