"""One step's data of the wrench-distribution QP and the constant rows of each contact type."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import QPContact


@dataclass
class WrenchProblem:
    """One step's data (shapes and frames in :mod:`hierbal_cli.qp.distribution`).

    ``Xi_bal`` (nv, n_force) ``J_balᵀ``, LOCAL_WORLD_ALIGNED at the contacts; ``W`` (nv, n_tasks)
    the projected task generalized forces, a column per task in declaration order; ``g`` (nv,)
    gravity; ``R_c`` (n_contacts, 3, 3) the world-from-contact rotations (a sole's frame; for a
    point3d contact the constant surface rotation ``QPContact.R_surface``); ``F_bal_d``
    (n_force,) defaults to :func:`~hierbal_cli.qp.params.default_F_bal_d` of the parameters.
    """

    Xi_bal: np.ndarray
    W: np.ndarray
    g: np.ndarray
    R_c: np.ndarray
    F_bal_d: np.ndarray | None = None


# =========================================================================== contact-frame rows


@dataclass(frozen=True)
class ContactRows:
    """The constant rows of one contact in its frame: ``C̃ w̃ ≤ c`` and, for the cone, ``K w̃ ∈ SOC``.

    ``C`` (rows, dim) stacks the linear rows and then, for the cone, the 3 rows of ``K``
    (``(μ f̃_z, f̃_x, f̃_y)``); ``c`` (rows,) their right-hand sides (0 on the cone's rows);
    ``names`` the rows' names; ``moment`` (rows,) True on the rows in units of a moment (CoP,
    torsion); ``n_lin`` the number of linear rows; ``cone`` whether the last 3 rows are a cone.
    """

    names: tuple[str, ...]
    C: np.ndarray
    c: np.ndarray
    moment: np.ndarray
    n_lin: int
    cone: bool

    @property
    def n_rows(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def contact_rows(contact: QPContact, friction: str) -> ContactRows:
    """The rows of ``contact`` in its frame (columns ``w̃ = (f̃, m̃)`` of a sole, ``f̃`` of a point),
    in the order of its type's rows (``SURFACE6D_ROWS`` / ``POINT3D_ROWS``):

    - surface6d: f_min (13); CoP x max, x min, y max, y min (15); the friction pyramid +x, −x, +y,
      −y (14, ``friction="pyramid"``); f_max; the optional torsion rows +, − (``mu_torsion``); then,
      for ``friction="cone"``, the cone ``(μ f̃_z, f̃_x, f̃_y) ∈ SOC`` instead of the pyramid;
    - point3d: f_min; the pyramid +t1, −t1, +t2, −t2 (or the cone); f_max.

    (The CoP ``p_x = −m̃_y/f̃_z``, ``p_y = m̃_x/f̃_z`` in the rectangle, multiplied out by ``f̃_z > 0``.)
    """
    mu = contact.mu
    dim = contact.dim

    def row(*entries):
        r = [0.0] * dim
        for i, v in entries:
            r[i] = v
        return r

    rows = [("f_min", row((2, -1.0)), -contact.f_min, False)]  # f̃_z ≥ f_min
    if contact.type == "surface6d":
        (px_min, px_max), (py_min, py_max) = contact.cop_x, contact.cop_y
        rows += [
            ("cop_x_max", row((2, -px_max), (4, -1.0)), 0.0, True),  # −m̃_y ≤ px_max f̃_z
            ("cop_x_min", row((2, px_min), (4, 1.0)), 0.0, True),  # −m̃_y ≥ px_min f̃_z
            ("cop_y_max", row((2, -py_max), (3, 1.0)), 0.0, True),  # m̃_x ≤ py_max f̃_z
            ("cop_y_min", row((2, py_min), (3, -1.0)), 0.0, True),  # m̃_x ≥ py_min f̃_z
        ]
    if friction == "pyramid":  # |f̃_x|, |f̃_y| ≤ μ f̃_z
        rows += [
            ("friction_px", row((0, 1.0), (2, -mu)), 0.0, False),
            ("friction_mx", row((0, -1.0), (2, -mu)), 0.0, False),
            ("friction_py", row((1, 1.0), (2, -mu)), 0.0, False),
            ("friction_my", row((1, -1.0), (2, -mu)), 0.0, False),
        ]
    rows.append(("f_max", row((2, 1.0)), contact.f_max, False))  # f̃_z ≤ f_max
    if contact.mu_torsion is not None:  # |m̃_z| ≤ mu_torsion f̃_z
        mt = contact.mu_torsion
        rows += [
            ("torsion_p", row((2, -mt), (5, 1.0)), 0.0, True),
            ("torsion_m", row((2, -mt), (5, -1.0)), 0.0, True),
        ]
    n_lin = len(rows)
    cone = friction == "cone"
    if cone:
        rows += [
            ("cone_normal", row((2, mu)), 0.0, False),
            ("cone_x", row((0, 1.0)), 0.0, False),
            ("cone_y", row((1, 1.0)), 0.0, False),
        ]
    return ContactRows(
        names=tuple(r[0] for r in rows),
        C=np.array([r[1] for r in rows], dtype=float),
        c=np.array([r[2] for r in rows], dtype=float),
        moment=np.array([r[3] for r in rows], dtype=bool),
        n_lin=n_lin,
        cone=cone,
    )
