"""The model's values that the generated code carries besides its CasADi functions: the
null-space basis partition (pivoted QR with a deterministic tie-break), the joints ``F_bal``
cannot reach, the tree's parent array and the default run-time parameters from the TOML."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hierbal_cli.base import contract

# =========================================================================== model values


def stacked_jacobians(robot, q) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``J_bal`` (the contacts' rows) and each non-posture task's rows ``J_t`` at ``q``, in the
    structure's order (Pinocchio, LOCAL_WORLD_ALIGNED): a sole 6 rows, a point 3 linear rows;
    frame6d 6 rows per frame, position3d the 3 linear, orientation3d the 3 angular, com_frame
    ``[J_com; J_hip angular]``. The same rows the generated ``model_terms`` computes."""
    m = robot.model
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    pin.framesForwardKinematics(m, d, q)
    st, fid = robot.structure, robot.frame_ids

    def J(key):
        return pin.getFrameJacobian(m, d, fid[key], pin.LOCAL_WORLD_ALIGNED)

    J_bal = np.vstack([J(c.name) if c.dim == 6 else J(c.name)[:3] for c in st.contacts])
    J_t: dict[str, np.ndarray] = {}
    for t in st.tasks:
        if t.type == "frame6d":
            J_t[t.name] = np.vstack([J(k) for k in t.keys])
        elif t.type == "position3d":
            J_t[t.name] = np.vstack([J(k)[:3] for k in t.keys])
        elif t.type == "orientation3d":
            J_t[t.name] = np.vstack([J(k)[3:] for k in t.keys])
        elif t.type == "com_frame":
            J_t[t.name] = np.vstack([pin.jacobianCenterOfMass(m, d, q), J(t.keys[0])[3:]])
    return J_bal, J_t


#: Relative tolerance within which two columns' residual norms tie in :func:`pivot_columns`.
PIVOT_TIE_RTOL = 1e-9


def pivot_columns(A: np.ndarray, rtol: float = PIVOT_TIE_RTOL) -> list[int]:
    """The ``rows(A)`` columns of ``A`` a column-pivoted QR keeps, with a deterministic tie-break.

    Greedy, as Businger-Golub pivoting: each step takes the column of largest norm after the
    chosen ones are projected out (Gram-Schmidt, twice for accuracy). Columns whose norms are
    within ``rtol`` of the largest tie, and the tie goes to the lowest column index. LAPACK's
    ``geqp3`` breaks such ties (mirror-symmetric joints give exactly equal norms) by round-off,
    which differs between BLAS builds and machines; this choice does not, so the generated basis
    (and the formulation hash that identifies it) is reproducible. Returns the indices in the
    order they were chosen."""
    R = np.array(A, dtype=float, copy=True)
    k = R.shape[0]
    chosen: list[int] = []
    for _ in range(k):
        norms = np.linalg.norm(R, axis=0)
        norms[chosen] = -1.0
        top = norms.max()
        j = int(np.flatnonzero(norms >= top * (1.0 - rtol))[0])
        chosen.append(j)
        u = R[:, j] / norms[j]
        for _pass in range(2):
            R -= np.outer(u, u @ R)
    return chosen


def augmented_jacobian(robot, h, q) -> np.ndarray:
    """``J_aug`` of hierarchy ``h`` at ``q``: the contacts' rows, then each level's task rows in
    level order (inside a level, in declaration order)."""
    J_bal, J_t = stacked_jacobians(robot, q)
    rows = [J_bal] + [
        J_t[t] for lvl in h.levels[:-1] for t in sorted(lvl, key=robot.structure.task_index)
    ]
    return np.vstack(rows)


def basis_partition(robot, h) -> tuple[list[int], list[int], float]:
    """Columns of ``J_aug`` of hierarchy ``h`` kept as pivots (by :func:`pivot_columns` at the
    nominal stance) and the free ones.

    The null-space basis ``Y`` of ``J_aug`` is ``Yᵀ = [−A_P⁻¹ A_F; I]`` for this fixed column
    partition: smooth in q and generatable. The choice depends only on the row space (the column
    norms and projections do not change when rows are reordered), so hierarchies with the same
    tasks in other level orders get the same partition. Returns (pivots, free, cond(A_P) at the
    stance).
    """
    A = augmented_jacobian(robot, h, robot.q0)
    piv = sorted(pivot_columns(A))
    free = [i for i in range(A.shape[1]) if i not in piv]
    return piv, free, float(np.linalg.cond(A[:, piv]))


def passive_joints(robot) -> list[int]:
    """1 for the actuated joints whose torque ``F_bal`` cannot change (their columns of ``J_bal``
    vanish: arms, torso), 0 otherwise. Their torque limits are the ones the degradation ladder
    releases (status ``saturated``)."""
    J_bal, _ = stacked_jacobians(robot, robot.q0)
    return [int(x) for x in (np.abs(J_bal[:, 6:]).max(axis=0) == 0.0)]


def parents(robot) -> list[int]:
    """λ(i): the parent degree of freedom of each velocity coordinate in the kinematic tree (-1 at
    the root; the free flyer's six as a chain). Pinocchio orders the tree depth first, so
    λ(i) < i, which the core's LᵀL factorisation of M relies on."""
    m = robot.model
    lam: list[int] = []
    for j in range(1, m.njoints):
        jm, p = m.joints[j], m.parents[j]
        for k in range(jm.nv):
            i = jm.idx_v + k
            if k > 0:
                lam.append(i - 1)
            elif p == 0:
                lam.append(-1)
            else:
                pj = m.joints[p]
                lam.append(pj.idx_v + pj.nv - 1)
    if any(
        not (-1 <= lam[i] < i) for i in range(len(lam))
    ):  # pragma: no cover - Pinocchio guarantees it
        raise ValueError("the model's velocity coordinates are not ordered parents first")
    return lam


def params_values(robot) -> dict[str, list[float]]:
    """The default run-time parameters by params field (:func:`hierbal_cli.base.contract.params_fields`),
    from the TOML: task gains (3 per axis repeated per frame; the posture's per joint), contact
    models, the soft-constraint weights of every hierarchy by task (a task not in a hierarchy
    gets the largest weight of it, unused)."""
    st = robot.structure
    values: dict[str, list[float]] = {}
    for t in st.tasks:
        for g in t.kind.gains:
            v = list(t.gains[g])
            values[f"{t.name}_{g}"] = v if t.type == "posture" else v * max(1, t.n_frames)
        if t.kind.saturates:
            values[f"{t.name}_e_max"] = [t.e_max]
    values["cond_min"] = [contract.CONSTANTS["cond_min"]]
    for c in st.contacts:
        values[f"{c.name}_Q"] = list(c.Q)
        values[f"{c.name}_f_min"] = [c.f_min]
        values[f"{c.name}_f_max"] = [c.f_max]
        values[f"{c.name}_mu"] = [c.mu]
        if c.type == "surface6d":
            values[f"{c.name}_cop_x"] = list(c.cop_x)
            values[f"{c.name}_cop_y"] = list(c.cop_y)
    values["tau_max"] = [float(x) for x in robot.tau_max]
    w: list[float] = []
    for h in st.hierarchies:
        by_task = dict(zip(h.relax_order, h.relax_weights))
        w += [by_task.get(t.name, max(h.relax_weights)) for t in st.tasks]
    values["relax_w"] = w
    values["relax_linear"] = [0.0]
    values["watchdog_steps"] = [0.0]
    return values


def params_vector(robot) -> list[float]:
    """The default params buffer (:func:`hierbal_cli.base.contract.params_layout`) from the TOML."""
    values = params_values(robot)
    out: list[float] = []
    for f in contract.params_fields(robot.structure, robot.n):
        vec = [float(x) for x in values[f.name]]
        if len(vec) != f.size:  # pragma: no cover - a contract/mapping mismatch in this file
            raise ValueError(f"params field {f.name}: {len(vec)} values, layout says {f.size}")
        out += vec
    return out
