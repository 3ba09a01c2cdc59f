"""The model's values that the generated code carries besides its CasADi functions: the
null-space basis partition (pivoted QR with a deterministic tie-break), the joints ``F_bal``
cannot reach, the tree's parent array and the default run-time parameters from the TOML."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hierbal_cli.base import contract

# =========================================================================== model values


def _stance_jacobians(robot):
    m = robot.model
    d = m.createData()
    pin.computeJointJacobians(m, d, robot.q0)
    pin.framesForwardKinematics(m, d, robot.q0)
    J = {
        k: pin.getFrameJacobian(m, d, robot.frame_ids[k], pin.LOCAL_WORLD_ALIGNED)
        for k in contract.FRAME_KEYS
    }
    J["com"] = pin.jacobianCenterOfMass(m, d, robot.q0)
    return J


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


def basis_partition(robot) -> tuple[list[int], list[int], float]:
    """Columns of J_aug kept as pivots (by :func:`pivot_columns` at the nominal stance) and the
    free ones.

    The null-space basis ``Y`` of ``J_aug = [J_bal; J_int; J_c]`` is ``Yᵀ = [−A_P⁻¹ A_F; I]`` for
    this fixed column partition: smooth in q and generatable. Both level orders have the same
    row space, so one partition serves both. Returns (pivots, free, cond(A_P) at the stance).
    """
    J = _stance_jacobians(robot)
    A = np.vstack([J["sole_l"], J["sole_r"], J["hand_l"], J["hand_r"], J["com"], J["hip"][3:6]])
    piv = sorted(pivot_columns(A))
    free = [i for i in range(A.shape[1]) if i not in piv]
    return piv, free, float(np.linalg.cond(A[:, piv]))


def passive_joints(robot) -> list[int]:
    """1 for the actuated joints whose torque ``F_bal`` cannot change (their columns of ``J_bal``
    vanish: arms, torso), 0 otherwise. Their torque limits are the ones the degradation ladder
    releases (status ``saturated``)."""
    J = _stance_jacobians(robot)
    J_bal = np.vstack([J["sole_l"], J["sole_r"]])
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


def params_vector(robot) -> list[float]:
    """The default run-time parameters (:func:`hierbal_cli.base.contract.params_layout`) from the TOML."""
    cfg = robot.config
    n = robot.n
    hands, com, c = cfg.hand_gains, cfg.com_gains, cfg.contact
    weights = dict(zip(cfg.relax_order, cfg.relax_weights))
    values = {
        "K_h": np.tile(hands.K, 2),
        "D_h": np.tile(hands.D, 2),
        "L_h": np.tile(hands.L, 2),
        "B_h": np.tile(hands.B, 2),
        "K_c": com.K,
        "D_c": com.D,
        "L_c": com.L,
        "B_c": com.B,
        "K_pose": np.broadcast_to(cfg.K_pose, (n,)),
        "D_pose": np.broadcast_to(cfg.D_pose, (n,)),
        "e_max": [hands.e_max, com.e_max],
        "cond_min": [contract.CONSTANTS["cond_min"]],
        "Q_sole": c.Q,
        "f_min": [c.f_min],
        "mu": [c.mu],
        "px": list(c.px),
        "py": list(c.py),
        "tau_max": robot.tau_max,
        "relax_w": [weights[t] for t in contract.TASKS],
        "relax_linear": [0.0],
        "watchdog_steps": [0.0],
    }
    out: list[float] = []
    for name, size in contract.params_layout(n).fields:
        vec = [float(x) for x in np.asarray(values[name], dtype=float).reshape(-1)]
        if len(vec) != size:  # pragma: no cover - a contract/mapping mismatch in this file
            raise ValueError(f"params field {name}: {len(vec)} values, layout says {size}")
        out += vec
    return out
