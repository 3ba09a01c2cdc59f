"""The hierarchy's conditioning is a real estimate: the core's ``cond`` is the reciprocal condition
number of G = J_aug M⁻¹ J_augᵀ in the 1-norm, compared here with the exact one computed in NumPy
from the model terms (Hager–Higham's estimate of ‖G⁻¹‖₁ is a lower bound, so the estimate is at
least the exact value, and within a small factor of it); the squared pivot ratio used before was
larger than both. HRO's ``J_h J_hᵀ`` of eq. (21) is checked the same way: below ``cond_min`` the
step is ``singular`` with no posture term, where the projected variants (same G) stay ``ok``."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest


def _exact(lib, robot, q):
    """(rcond₁ of G, squared pivot ratio of its Cholesky factor, rcond₁ of J_h J_hᵀ) at q."""
    M = lib.mass_matrix(q)
    J_bal, J_t = lib.task_jacobians(q)
    J_int = J_t[robot.structure.task_row_slices()["interaction"]]  # HRO's first level
    Minv = np.linalg.inv(M)
    A = np.vstack([J_bal, J_t])
    G = A @ Minv @ A.T

    def rcond(X):
        return 1.0 / (np.linalg.norm(X, 1) * np.linalg.norm(np.linalg.inv(X), 1))

    d = np.diag(np.linalg.cholesky(G))
    S = np.zeros((robot.nv, robot.n))
    S[6:] = np.eye(robot.n)
    G11 = J_bal @ Minv @ J_bal.T
    J_h = J_int @ Minv @ S - J_int @ Minv @ J_bal.T @ np.linalg.solve(G11, J_bal @ Minv @ S)
    return rcond(G), (d.min() / d.max()) ** 2, rcond(J_h @ J_h.T)


def _core(robot, lib, hierarchy, q, cond_min=None):
    from hierbal_cli.control import Controller

    ctrl = Controller(robot, hierarchy=hierarchy, backend="daqp", lib=lib, cond_min=cond_min)
    refs = ctrl.references_at(q)
    refs.posture_theta_d[:] += 0.1  # a posture error: a posture torque to project
    st, out = ctrl.core(q, np.zeros(robot.nv), refs)
    sl = lib.contract.slices("core")
    return st, out[sl["cond"]], out[sl["u_null"]]


def test_cond_is_the_reciprocal_condition_number_of_the_hierarchy(robot, lib, random_states):
    for q in [robot.q0, *random_states[0][:20]]:
        exact, pivots, _ = _exact(lib, robot, q)
        for h in ("int-over-com", "com-over-int"):  # G permuted: the same 1-norm condition
            st, cond, _ = _core(robot, lib, h, q)
            assert st == 0
            assert exact * (1 - 1e-9) <= cond[0] <= 3.0 * exact, (h, cond[0], exact)
            assert cond[1] == 1.0
        if q is robot.q0:
            assert pivots > 2.0 * exact  # the old measure, optimistic at the stance (2.4x)


@pytest.fixture(scope="module")
def hro_worse_than_g(robot, lib):
    """A seeded random state where J_h J_hᵀ is conditioned at most 0.6 times as well as G, with both
    values (exact)."""
    pin.seed(20261224)
    m = robot.model
    lo, hi = m.lowerPositionLimit.copy(), m.upperPositionLimit.copy()
    lo[:3], hi[:3] = -1.0, 1.0
    for _ in range(400):
        q = pin.randomConfiguration(m, lo, hi)
        rc_g, _, rc_h = _exact(lib, robot, q)
        if rc_h < 0.6 * rc_g:
            return q, rc_g, rc_h
    pytest.fail("no state with J_h J_hᵀ conditioned below 0.6 of G among 400")


def test_hro_refuses_an_ill_conditioned_j_h(robot, lib, hro_worse_than_g):
    q, rc_g, rc_h = hro_worse_than_g
    between = float(np.sqrt(rc_g * rc_h))
    st, cond, u_null = _core(robot, lib, "hro", q, cond_min=between)
    codes = [c["name"] for c in lib.manifest["contract"]["core_codes"]]
    assert st == codes.index("singular")
    assert cond[1] == 0.0 and not u_null.any()  # no posture term that step
    for h in ("int-over-com", "com-over-int"):
        assert _core(robot, lib, h, q, cond_min=between)[0] == 0
    st, cond, u_null = _core(robot, lib, "hro", q, cond_min=0.1 * rc_h)
    assert st == 0 and cond[1] == 1.0 and np.abs(u_null).max() > 0.0
