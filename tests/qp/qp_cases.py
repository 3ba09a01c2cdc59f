"""Structures and problems for the QP tests: Talos's structure as the model TOML declares it, and
a free-floating body whose base rows are exact rigid-body statics (independent of Pinocchio).

The body: contacts at positions ``p_k`` (world), the CoM at ``c``. The base rows of
``Xi_bal = J_balᵀ`` map a contact's force ``f`` (and a sole's moment ``m``) to the base wrench at
the world origin, ``(f, p × f + m)``; ``g[:6] = (m g e_z, c × m g e_z)``. So eq. (11) with
``W = 0`` is exactly the statics ``Σ f = m g e_z``, ``Σ (p × f + m) = c × m g e_z``. The joint rows
are seeded random (the torques), with limits wide enough not to bind unless a test says so.
"""

from __future__ import annotations

import numpy as np

from hierbal_cli.base.structure import Contact, Hierarchy, Structure, Task, surface_frame
from hierbal_cli.qp import QPParams, WrenchProblem

Q6 = (1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0)
RELAX = dict(relax_order=("posture", "interaction", "com"), relax_weights=(1e4, 1e6, 1e8))


def sole(name: str, frame: str, **kw) -> Contact:
    v = dict(mu=0.4, f_min=50.0, f_max=10000.0, Q=Q6, cop_x=(-0.08, 0.10), cop_y=(-0.05, 0.05))
    v.update(kw)
    return Contact(name, frame, "surface6d", **v)


def point(name: str, frame: str, normal=(0.0, 0.0, 1.0), **kw) -> Contact:
    v = dict(mu=0.5, f_min=0.0, f_max=250.0, Q=(1e-3, 1e-3, 1e-3), normal=normal)
    v.update(kw)
    return Contact(name, frame, "point3d", **v)


TASKS = (
    Task(
        "interaction",
        "frame6d",
        ("gripper_left_base_link", "gripper_right_base_link"),
        ("hand_l", "hand_r"),
    ),
    Task("com", "com_frame", ("base_link",), ("hip",)),
    Task("posture", "posture"),
)


def hierarchies(
    levels=(("interaction",), ("com",), ("posture",)), **relax
) -> tuple[Hierarchy, ...]:
    r = RELAX | relax
    lv = tuple(tuple(x) for x in levels)
    return (
        Hierarchy("int-over-com", 0, lv, True, r["relax_order"], r["relax_weights"], "com"),
        Hierarchy(
            "com-over-int",
            1,
            (lv[1], lv[0], *lv[2:]),
            True,
            r["relax_order"],
            r["relax_weights"],
            "com",
        ),
        Hierarchy("hro", 2, lv, False, r["relax_order"], r["relax_weights"], "com"),
    )


def talos_structure() -> Structure:
    """Talos's structure (models/talos.toml in the structure-as-data form)."""
    return Structure(
        (sole("sole_l", "left_sole_link"), sole("sole_r", "right_sole_link")), TASKS, hierarchies()
    )


# --------------------------------------------------------------------------- the floating body


def skew(p) -> np.ndarray:
    return np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])


class Body:
    """A floating body with the contacts of ``structure`` at ``positions`` (world, m) and rotations
    ``R`` (world from contact; a point contact: its surface rotation), ``n`` joints."""

    def __init__(
        self, structure: Structure, positions, R=None, n=12, mass=90.0, seed=0, tau_max=500.0
    ):
        rng = np.random.default_rng(seed)
        self.structure, self.mass, self.n = structure, mass, n
        self.nv = n + 6
        self.p = np.asarray(positions, dtype=float)
        self.R = np.array(
            [
                np.array(surface_frame(c.normal)) if c.type == "point3d" else np.eye(3)
                for c in structure.contacts
            ]
            if R is None
            else R,
            dtype=float,
        )
        self.Xi = np.zeros((self.nv, structure.n_force))
        for k, (c, sl) in enumerate(zip(structure.contacts, structure.force_slices())):
            self.Xi[:3, sl.start : sl.start + 3] = np.eye(3)
            self.Xi[3:6, sl.start : sl.start + 3] = skew(self.p[k])
            if c.dim == 6:
                self.Xi[3:6, sl.start + 3 : sl.start + 6] = np.eye(3)
            self.Xi[6:, sl] = 0.02 * rng.normal(size=(n, c.dim))
        self.tau_max = np.full(n, tau_max)

    def params(self, hierarchy="int-over-com", **overrides) -> QPParams:
        return QPParams.from_structure(
            self.structure, hierarchy, self.tau_max, self.mass, **overrides
        )

    def problem(self, com=(0.0, 0.0, 0.9), W=None, F_bal_d=None) -> WrenchProblem:
        mg = self.mass * 9.81
        g = np.zeros(self.nv)
        g[:3] = (0.0, 0.0, mg)
        g[3:6] = np.cross(com, (0.0, 0.0, mg))
        g[6:] = np.linspace(-5.0, 5.0, self.n)
        if W is None:
            W = np.zeros((self.nv, self.structure.n_tasks))
        return WrenchProblem(self.Xi.copy(), np.asarray(W, dtype=float), g, self.R.copy(), F_bal_d)

    def task_column(self, at, wrench, rng=None, n_joints=0.3):
        """W's column of a wrench ``(f, m)`` applied at ``at`` (world): its base rows and random joint rows."""
        col = np.zeros(self.nv)
        f, m = np.asarray(wrench[:3], float), np.asarray(wrench[3:], float)
        col[:3], col[3:6] = f, np.cross(at, f) + m
        if rng is not None:
            col[6:] = n_joints * rng.normal(size=self.n)
        return col
