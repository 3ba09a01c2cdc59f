"""DAQP backend of the wrench-distribution QP: dual active set, friction pyramid, hot-started
from the previous working set (the Python reference of the embedded step)."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import daqp
import numpy as np

from ...arguments import number, shown
from ...errors import QPError
from ..params import DAQP_SETTINGS
from .base import BackendAnswer

if TYPE_CHECKING:
    from ..distribution import WrenchDistributionQP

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

    def __init__(self, qp: WrenchDistributionQP):
        self.daqp, self.qp = daqp, qp
        self.user = DAQP_SETTINGS | dict(qp._settings)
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
        nv, nc = qp.nv, qp.nc
        m = 3 + nv + nc
        self.bu, self.bl = np.empty(m), np.empty(m)
        self.bl[:3] = 0.0
        self.bl[3 + nv :] = -np.inf
        self.sense0 = np.zeros(m, dtype=np.int32)
        self.sense0[3:9] = SENSE_EQ
        self.f = np.zeros(15)
        # views written every step
        self.bu_E, self.bl_E, self.bu_c = (
            self.bu[3 : 3 + nv],
            self.bl[3 : 3 + nv],
            self.bu[3 + nv :],
        )
        self.cost_dirty = False
        self.cost_changed()
        self.cold = True

    def cost_changed(self):
        # In the scaled variables the Hessian is the identity (P_hat = P S² = 1 up to round-off);
        # the embedded step passes DAQP the exact identity, and so does this backend.
        self.H = np.eye(self.qp._P_hat.size)
        self.f[:3] = self.qp._q_lin_hat
        self.bu[:3] = self.qp._inv_S_d
        self.cost_dirty = self.model is not None

    def reset(self):
        self.cold = True

    def after_failure(self):
        self.cold = True

    def retry(self, status: str) -> bool:  # noqa: ARG002 (the backends' one signature)
        return False

    def solve(self, rE, h_c):
        qp = self.qp
        bu, bl = self.bu, self.bl
        np.add(rE, qp._tmax_ext, out=self.bu_E)
        np.subtract(rE, qp._tmax_ext, out=self.bl_E)
        np.subtract(qp._c_lin2, h_c, out=self.bu_c)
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
            flag, _ = model.setup(self.H, self.f, qp._Dv, bu, bl, self.sense0.copy())
            if (
                flag < 0
            ):  # data-dependent (e.g. dependent equality rows): fail this step, retry next
                return BackendAnswer(
                    None, "failed", message=f"DAQP setup failed ({DAQP_EXIT.get(flag, flag)})"
                )
            self.model = model
            self.cold = self.cost_dirty = False
            t_setup = time.perf_counter() - ts
            qp.n_setups += 1
        elif self.cost_dirty or self.cold:
            kw = {}
            if self.cost_dirty:
                kw["H"], kw["f"] = self.H, self.f
                self.cost_dirty = False
            if self.cold:
                kw["sense"] = self.sense0.copy()  # forget the working set
                self.cold = False
            flag = model.update(A=qp._Dv, bupper=bu, blower=bl, **kw)
            if flag < 0:
                return BackendAnswer(None, "failed", message=f"DAQP update failed ({flag})")
        else:
            flag = model.update(A=qp._Dv, bupper=bu, blower=bl)  # keeps the working set: hot start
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
