"""One step's data of the wrench-distribution QP and the constant contact rows of a sole."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ContactModel


@dataclass
class WrenchProblem:
    """One step's data (shapes and frames in the module docstring).

    ``F_bal_d`` (12,) defaults to :func:`default_F_bal_d` of the parameters' mass.
    """

    Xi_bal: np.ndarray  # (nv, 12) J_balᵀ, LOCAL_WORLD_ALIGNED at the soles
    W: np.ndarray  # (nv, 3) projected task generalized forces, columns TASKS
    g: np.ndarray  # (nv,) gravity
    R_ws: np.ndarray  # (2, 3, 3) world-from-sole rotations (left, right)
    F_bal_d: np.ndarray | None = None  # (12,)


# =========================================================================== sole-frame rows


def sole_rows(contact: ContactModel, friction: str):
    """Constant contact rows of one sole in its frame: ``C̃ w̃ ≤ c`` and, for the cone, ``K w̃ ∈ SOC``.

    Columns ``w̃ = (f̃_x, f̃_y, f̃_z, m̃_x, m̃_y, m̃_z)``. Returns ``(C (nl, 6), c (nl,), moment_row
    (nl,) bool, K (3, 6) or None)``. Row order: f_min (13); CoP x max, x min, y max, y min (15);
    [torsion ±]; [pyramid +x, −x, +y, −y (14)].
    """
    px_min, px_max = contact.px
    py_min, py_max = contact.py
    mu = contact.mu
    rows = [
        ([0, 0, -1, 0, 0, 0], -contact.f_min, False),  # f̃_z ≥ f_min
        ([0, 0, -px_max, 0, -1, 0], 0.0, True),  # p_x ≤ px_max:  −m̃_y ≤ px_max f̃_z
        ([0, 0, px_min, 0, 1, 0], 0.0, True),  # p_x ≥ px_min:  −m̃_y ≥ px_min f̃_z
        ([0, 0, -py_max, 1, 0, 0], 0.0, True),  # p_y ≤ py_max:   m̃_x ≤ py_max f̃_z
        ([0, 0, py_min, -1, 0, 0], 0.0, True),  # p_y ≥ py_min:   m̃_x ≥ py_min f̃_z
    ]
    if contact.mu_torsion is not None:
        mt = contact.mu_torsion
        rows += [([0, 0, -mt, 0, 0, 1], 0.0, True), ([0, 0, -mt, 0, 0, -1], 0.0, True)]
    K = None
    if friction == "pyramid":
        rows += [
            ([s * (i == 0), s * (i == 1), -mu, 0, 0, 0], 0.0, False)
            for i in (0, 1)
            for s in (1, -1)
        ]
    else:  # (μ f̃_z, f̃_x, f̃_y) ∈ SOC
        K = np.array([[0, 0, mu, 0, 0, 0], [1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0]], dtype=float)
    C = np.array([r[0] for r in rows], dtype=float)
    c = np.array([r[1] for r in rows], dtype=float)
    is_moment = np.array([r[2] for r in rows], dtype=bool)
    return C, c, is_moment, K
