"""The generic QP reproduces, for Talos's structure, what the two-sole QP answered before the
structure became data (``fixtures/qp_two_soles.npz``, recorded by ``record_qp_fixture.py``: 300
seeded problems, each solved by a fresh QP and all in sequence by one, on every backend, and by
the recovery QP).

Tolerance, per quantity relative to its natural scale (``F_bal`` / m g, ``s``, ``τ`` / τ_max,j):
1e-12 for every backend and the recovery QP (:data:`TOL`). Measured: every ``F_bal``, ``s``,
``τ`` and status bitwise equal. The generic rows differ from the two-sole ones only by the f_max
row appended to each contact's linear rows: DAQP never activates it (10 kN) and gives the same
iterates; Clarabel and the Clarabel recovery leave it out until an answer breaks it, so they see
the old problem row for row. ``Xi_bal`` is passed as the recorder's reference controller gave it,
``J_balᵀ`` in Fortran order: from a C-ordered copy, the fallback torque
``g[6:] − Xi_bal[6:] F_bal^d`` of a first infeasible step goes through another BLAS kernel and
differs by an ulp (≤ 1e-13 Nm).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from qp_cases import talos_structure

from hierbal_cli.qp import QPParams, RecoveryQP, WrenchDistributionQP, WrenchProblem

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "qp_two_soles.npz"
HIERARCHIES = ("int-over-com", "com-over-int", "hro")
CONFIGS = (("clarabel", "cone"), ("clarabel", "pyramid"), ("daqp", "pyramid"))
#: (F_bal / m g, s, tau / tau_max) per backend
TOL = {
    ("clarabel", "cone"): (1e-12, 1e-12, 1e-12),
    ("clarabel", "pyramid"): (1e-12, 1e-12, 1e-12),
    ("daqp", "pyramid"): (1e-12, 1e-12, 1e-12),
    "recovery_clarabel": (1e-12, 1e-12, 1e-12),
    "recovery_daqp": (1e-12, 1e-12, 1e-12),
}


@pytest.fixture(scope="module")
def rec():
    return dict(np.load(FIXTURE))


@pytest.fixture(scope="module")
def params(rec):
    return QPParams.from_structure(
        talos_structure(), "int-over-com", rec["tau_max"], float(rec["mass"])
    )


def problems(rec):
    for k in range(rec["Xi_bal"].shape[0]):
        F_d = rec["F_bal_d"][k]
        yield WrenchProblem(
            np.asfortranarray(rec["Xi_bal"][k]),  # J_balᵀ, as recorded (see the module doc)
            rec["W"][k],
            rec["g"][k],
            rec["R_ws"][k],
            None if np.isnan(F_d).any() else F_d,
        )


def worst(a, b, scale) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b)) / scale))


def compare(rec, prefix, F, s, tau, tol, label):
    mg = float(rec["mass"]) * 9.81
    e = (
        worst(F, rec[f"{prefix}_F_bal"], mg),
        worst(s, rec[f"{prefix}_s"], 1.0),
        worst(tau, rec[f"{prefix}_tau"], rec["tau_max"]),
    )
    print(label, "worst F/mg, s, tau/tau_max:", e)
    for name, err, t in zip(("F_bal", "s", "tau"), e, tol):
        assert err <= t, f"{label}: {name} differs by {err:.3g} (tolerance {t:g})"


@pytest.mark.parametrize("mode", ["cold", "seq"])
@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_main_qp_reproduces_the_two_sole_answers(rec, params, backend, friction, mode):
    if mode == "cold":
        res = [WrenchDistributionQP(params, backend, friction).solve(p) for p in problems(rec)]
    else:
        qp = WrenchDistributionQP(params, backend, friction)
        res = [qp.solve(p) for p in problems(rec)]
    prefix = f"{backend}_{friction}_{mode}"
    status = np.array([r.status for r in res])
    bad = np.flatnonzero(status != rec[f"{prefix}_status"])
    assert bad.size == 0, f"{prefix}: statuses differ at problems {bad.tolist()}"
    assert np.array_equal([r.ok for r in res], rec[f"{prefix}_ok"])
    compare(
        rec,
        prefix,
        [r.F_bal for r in res],
        [r.s for r in res],
        [r.tau for r in res],
        TOL[(backend, friction)],
        prefix,
    )


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_recovery_qp_reproduces_the_two_sole_answers(rec, params, backend):
    qp = RecoveryQP(params, backend=backend)
    res = [qp.solve(p) for p in problems(rec)]
    prefix = f"recovery_{backend}"
    assert np.array_equal([r.ok for r in res], rec[f"{prefix}_ok"])
    compare(
        rec,
        prefix,
        [r.F_bal for r in res],
        [r.s for r in res],
        [r.tau for r in res],
        TOL[prefix],
        prefix,
    )
    mg = float(rec["mass"]) * 9.81
    miss = np.array([r.miss for r in res])
    assert np.max(np.abs(miss - rec[f"{prefix}_miss"]) / mg) <= TOL[prefix][0]
