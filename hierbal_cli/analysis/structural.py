"""The structural checks of Sec. II on sampled configurations: projectors (eqs. 3-4), the
null-space bases Z_i (eq. 22), Λ block-diagonal (eq. 8), the control law's columns, the CoM-frame
coordinates (eq. 9) and the HRO baseline's projector (eq. 21), over the levels of any declared
hierarchy (``J_1 = J_bal``, the declared levels, ``J_r = J_pose``). Tolerances are
:mod:`hierbal_cli.analysis.checks`'s."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from hierbal_cli.base.structure import Hierarchy, Structure

from ..control import Controller
from ..control.reference import hro_null_projector
from ..errors import LibraryError
from .common import (
    TOL_STRUCT,
    block_norms,
    block_offdiag,
    jacobians,
    level_blocks,
    level_sizes,
    level_tasks,
    make_check,
    resolve_hierarchy,
    task_rows,
)

# ---------------------------------------------------------------------------- structural checks


def _projector_errors(Ls, Mi, H) -> dict:
    """Eq. (3): N_i idempotent and dynamically consistent (J_j M⁻¹ N_i = 0 for j < i), i = 2..r."""
    out = {"idem": 0.0, "dc": 0.0}
    for i in range(2, len(Ls) + 1):
        N = H[f"N{i}"]
        out["idem"] = max(out["idem"], np.abs(N @ N - N).max())
        for j in range(i - 1):
            out["dc"] = max(
                out["dc"], np.abs(Ls[j] @ Mi @ N).max() / max(1.0, np.abs(Ls[j] @ Mi).max())
            )
    return out


def _control_law_errors(ctrl, robot, q, J_bal, J_t, H) -> dict:
    """Eqs. (7), (10): the core maps F_bal through J_balᵀ unprojected (N_1 = I) and its column of
    every task of level i is N_i J_tᵀ F_t with the explicit N_i (the posture's N_r (0, τ_pose))."""
    st, h = ctrl.structure, ctrl.hierarchy
    nv, sl = robot.nv, ctrl._sl
    _, out = ctrl.core(q, np.zeros(nv), ctrl.references_at(robot.q0))
    Xi = out[sl["Xi_bal"]].reshape((nv, st.n_force), order="F")
    W = out[sl["W"]].reshape((nv, st.n_tasks), order="F")
    F_t, rows, J = out[sl["F_t"]], st.task_row_slices(), task_rows(st, J_t)
    law = 0.0
    for k, lvl in enumerate(level_tasks(st, h)):
        N = H[f"N{k + 2}"]
        for name in lvl:
            if st.task(name).type == "posture":
                w_ref = N @ np.concatenate([np.zeros(6), out[sl["tau_pose"]]])
            else:
                w_ref = N @ (J[name].T @ F_t[rows[name]])
            col = W[:, st.task_index(name)]
            law = max(law, np.abs(col - w_ref).max() / max(1.0, np.abs(w_ref).max()))
    return {"n1": np.abs(Xi - J_bal.T).max() / max(1.0, np.abs(J_bal).max()), "law": law}


def _basis_errors(Ls, M, H, sizes) -> dict:
    """Eq. (22) against an independent SVD basis Y of null(J_{i-1}^aug):
    Z_i = J_i Yᵀ (Y M Yᵀ)⁻¹ Y for 1 < i < r; Z_r spans null(J_aug); every Z_i has full row rank."""
    r = len(Ls)
    st = np.cumsum([0] + sizes)
    Z, A = H["Z"], np.vstack(Ls[:-1])
    free = 0.0
    for i in range(1, r - 1):
        Y = sla.null_space(np.vstack(Ls[:i])).T
        Zi_ref = Ls[i] @ Y.T @ np.linalg.solve(Y @ M @ Y.T, Y)
        free = max(
            free, np.abs(Z[st[i] : st[i + 1]] - Zi_ref).max() / max(1.0, np.abs(Zi_ref).max())
        )
    rank = min(
        float(np.divide(*np.linalg.svd(Z[st[i] : st[i + 1]], compute_uv=False)[[-1, 0]]))
        for i in range(r)
    )
    return {
        "z_basis_free": free,
        "zr": np.abs(A @ Z[st[r - 1] :].T).max() / max(1.0, np.abs(A).max()),
        "rank": rank,
    }


def _inertia_errors(Ls, M, H, sizes) -> tuple[dict, np.ndarray]:
    """Eqs. (5), (8): Λ block diagonal, the force mapping J̄⁻ᵀ (J_r^aug)ᵀ block upper triangular;
    eqs. (18)-(19), independently of Λ: with rigid contacts q̇ = B ξ (B a basis of null(J_bal)),
    v* = J̄[n_force:] B ξ = T* ξ, so Λ* = T*⁻ᵀ (Bᵀ M B) T*⁻¹ must be block diagonal. Returns the
    errors and the force mapping."""
    Jb, Lam = H["Jbar"], H["Lambda"]
    T = np.linalg.solve(Jb.T, np.vstack(Ls).T)
    B = sla.null_space(Ls[0])
    Tsi = np.linalg.inv(Jb[sizes[0] :] @ B)
    Lstar = Tsi.T @ (B.T @ M @ B) @ Tsi
    return {
        "lambda": block_offdiag(Lam, sizes),
        "cond_Jbar": float(np.linalg.cond(Jb)),
        "tri": block_offdiag(T, sizes, [L.shape[0] for L in Ls], lower_only=True),
        "lambda_star": block_offdiag(Lstar, sizes[1:]),
    }, T


def _com_task(st: Structure, h: Hierarchy) -> str | None:
    """The hierarchy's ``com_frame`` task (the paper's frame C), if it has one."""
    return next((t for t in h.tasks if st.task(t).type == "com_frame"), None)


def structural_checks(provider, robot, hierarchy, qs: list[np.ndarray], cond_warn: float = 1e-8):
    """The structural checks on the samples: projectors (eq. 3), control law (eqs. 7, 10), bases
    (eq. 22), Λ (eq. 8), the force mapping, CoM-frame coordinates (eq. 9, for a hierarchy with a
    ``com_frame`` task), reduced dynamics (eq. 19), over the levels of ``hierarchy`` (any of the
    model's). A near-singular sample (rcond of J_aug M⁻¹ J_augᵀ below ``cond_warn``) is listed,
    not checked. A hierarchy that is not projected (HRO, Sec. II-F) gets the checks of its own
    mapping. Returns (checks, per-sample info, nominal blocks)."""
    h = resolve_hierarchy(robot, hierarchy)
    if not h.projected:
        return _hro_checks(provider, robot, h, qs)
    st = robot.structure
    com = _com_task(st, h)
    ctrl = Controller(robot, h.name, lib=getattr(provider, "lib", provider))
    keys = ("idem", "dc", "n1", "law", "z_basis_free", "zr", "lambda", "tri", "lambda_star") + (
        "lambda_c",
        "gravity_c",
        "cond_Jbar",
    )
    worst = dict.fromkeys(keys, 0.0)
    worst["rank"] = np.inf
    info, nominal, checked = [], None, 0
    for k, q in enumerate(qs):
        J_bal, J_t = jacobians(provider, q)
        Ls = level_blocks(st, h, J_bal, J_t)
        M = np.array(provider.mass_matrix(q))
        Mi = np.linalg.inv(M)
        try:
            H = {key: np.array(val) for key, val in provider.hierarchy(q, h.name).items()}
        except LibraryError as exc:  # a singular sample is reported, not hidden
            info.append({"sample": k, "singular": True, "reason": str(exc)})
            continue
        A = np.vstack(Ls[:-1])  # J_aug: every level above the posture
        rcond = 1.0 / np.linalg.cond(A @ Mi @ A.T)
        info.append({"sample": k, "singular": bool(rcond < cond_warn), "rcond_G": float(rcond)})
        if info[-1]["singular"]:
            continue
        checked += 1
        sizes = level_sizes(Ls)
        inertia, T = _inertia_errors(Ls, M, H, sizes)
        parts = [
            _projector_errors(Ls, Mi, H),
            _control_law_errors(ctrl, robot, q, J_bal, J_t, H),
            _basis_errors(Ls, M, H, sizes),
            inertia,
        ]
        if com is not None:
            J_c = task_rows(st, J_t)[com]
            lc, gc = _com_frame_checks(provider, robot, q, Ls, M, J_c, sizes)
            parts.append({"lambda_c": lc, "gravity_c": gc})
        for part in parts:
            for key, val in part.items():
                worst[key] = min(worst[key], val) if key == "rank" else max(worst[key], val)
        if k == 0:
            col_sizes = [L.shape[0] for L in Ls]
            nominal = {
                "force_mapping_blocks": block_norms(T, sizes, col_sizes).tolist(),
                "level_sizes": sizes,
                "task_sizes": col_sizes,
                "levels": ["contacts", *("+".join(lvl) for lvl in level_tasks(st, h))],
                "cond_Jbar": inertia["cond_Jbar"],
            }
    stance_ok = bool(info) and info[0]["sample"] == 0 and not info[0]["singular"]
    checks = _structural_table(worst, checked, len(qs), stance_ok, com is not None)
    return checks, info, nominal


def _structural_table(worst: dict, checked: int, n: int, stance_ok: bool, com: bool) -> list:
    checks = [
        make_check(
            "samples checked (the stance regular, near-singular ones listed)",
            "-",
            checked,
            1,
            kind="min",
            detail=f"{checked} of {n} samples; the stance is {'regular' if stance_ok else 'SINGULAR'}",
        ),
        make_check("N_i idempotent", "eq. (3)", worst["idem"], TOL_STRUCT),
        make_check(
            "N_i dynamically consistent (J_j M^-1 N_i = 0, j < i)",
            "eq. (3)",
            worst["dc"],
            TOL_STRUCT,
        ),
        make_check(
            "N_1 = I: the core maps F_bal through J_bal^T unprojected",
            "eq. (7)",
            worst["n1"],
            TOL_STRUCT,
        ),
        make_check(
            "control law: the core's columns equal N_i J_i^T F_i",
            "eq. (10)",
            worst["law"],
            TOL_STRUCT,
        ),
        make_check(
            "Z_i = J_i Y^T (Y M Y^T)^-1 Y (SVD basis) = the core's basis-free Z_i, 1 < i < r",
            "eq. (22)",
            worst["z_basis_free"],
            TOL_STRUCT,
        ),
        make_check("Z_r spans null(J_aug): J_aug Z_r^T = 0", "eq. (22)", worst["zr"], TOL_STRUCT),
        make_check(
            "Z_i full row rank (min sigma / max sigma)", "eq. (22)", worst["rank"], 1e-8, kind="min"
        ),
        make_check(
            "Jbar invertible (condition number)",
            "eqs. (23)-(24)",
            worst["cond_Jbar"],
            1e10,
            f"largest cond(Jbar) over the samples {worst['cond_Jbar']:.3g}",
        ),
        make_check("Lambda block diagonal", "eqs. (5), (8)", worst["lambda"], TOL_STRUCT),
    ]
    if com:
        checks += [
            make_check(
                "Lambda block diagonal in CoM-frame coordinates",
                "eq. (9)",
                worst["lambda_c"],
                TOL_STRUCT,
            ),
            make_check(
                "gravity only on the base rows in CoM-frame coordinates (m g0)",
                "eq. (9)",
                worst["gravity_c"],
                TOL_STRUCT,
            ),
        ]
    checks += [
        make_check(
            "Jbar^-T (J_r^aug)^T block upper triangular", "eq. (8)", worst["tri"], TOL_STRUCT
        ),
        make_check(
            "Lambda* = T*^-T (B^T M B) T*^-1 block diagonal (rigid contacts)",
            "eqs. (18)-(19)",
            worst["lambda_star"],
            TOL_STRUCT,
        ),
    ]
    if not stance_ok:
        checks[0].passed = False
    return checks


def _com_frame_checks(provider, robot, q, Ls, M, J_c, sizes):
    """Coordinates of the paper (eq. 9): (ν_c, θ̇) = T_c v with ν_c = J_c v = (ẋ_com, ω_hip), the
    rows of the ``com_frame`` task.

    Returns (Λ off-diagonality in these coordinates, gravity residual: g̃ − (m g0, 0) relative).
    """
    nv, r = robot.nv, len(Ls)
    Tc = np.vstack([J_c, np.hstack([np.zeros((nv - 6, 6)), np.eye(nv - 6)])])
    Tci = np.linalg.inv(Tc)
    Mt = Tci.T @ M @ Tci
    g = np.array(provider.gravity(q))
    gt = Tci.T @ g
    g_expected = np.zeros(nv)
    g_expected[2] = robot.mass * 9.81
    g_res = np.abs(gt - g_expected).max() / (robot.mass * 9.81)
    Lt = [L @ Tci for L in Ls]
    Mti = np.linalg.inv(Mt)
    # Jbar in these coordinates from eqs. (22)-(24) with an SVD null-space basis
    Zs = [np.linalg.solve(Lt[0] @ Mti @ Lt[0].T, Lt[0] @ Mti)]
    for i in range(1, r - 1):
        A = np.vstack(Lt[:i])
        N = np.eye(nv) - A.T @ np.linalg.solve(A @ Mti @ A.T, A @ Mti)
        Zs.append(Lt[i] @ Mti @ N)
    Zs.append(sla.null_space(np.vstack(Lt[:-1])).T)
    Jb = [Lt[0]] + [np.linalg.solve(Z @ Mt @ Z.T, Z @ Mt) for Z in Zs[1:]]
    Jbar = np.vstack(Jb)
    Jinv = np.linalg.inv(Jbar)
    Lam = Jinv.T @ Mt @ Jinv
    return block_offdiag(Lam, sizes), g_res


#: The reference offsets of the HRO checks, per kind of task [m, rad].
_HRO_OFFSETS = {"frame6d": 0.02, "position3d": 0.02, "com_frame": 0.01}


def _hro_checks(provider, robot, h: Hierarchy, qs):
    """Sec. II-F: N_2 = ... = N_{r-1} = I, N_r = 0, the posture through N_null w.r.t. the contacts
    and the first level (eq. 21)."""
    st = robot.structure
    ctrl = provider if isinstance(provider, Controller) else None
    lib = getattr(provider, "lib", provider)
    c = ctrl or Controller(robot, h.name, lib=lib)
    posture = next(t.name for t in st.tasks if t.type == "posture")
    first = [t for t in level_tasks(st, h)[0] if st.task(t).type != "posture"]
    rows = st.task_row_slices()
    worst_map, worst_dc = 0.0, 0.0
    info = []
    rng = np.random.default_rng(5)
    for k, q in enumerate(qs):
        refs = c.references_at(q)
        for t in st.tasks:
            if t.type in _HRO_OFFSETS:
                refs.frames(t.name, "pos")[:] += _HRO_OFFSETS[t.type]
        refs.frames(posture, "theta_d")[:] += 0.05 * rng.normal(size=robot.n)
        v = 0.1 * rng.normal(size=robot.nv)
        code, out = c.core(q, v, refs)
        info.append({"sample": k, "singular": code != 0})
        if code != 0:
            continue
        sl = c._sl
        J_bal, J_t = jacobians(lib, q)
        J = task_rows(st, J_t)
        F_t = out[sl["F_t"]]
        W = out[sl["W"]].reshape((robot.nv, st.n_tasks), order="F")
        ref_cols = np.column_stack(
            [
                np.zeros(robot.nv) if t.type == "posture" else J[t.name].T @ F_t[rows[t.name]]
                for t in st.tasks
            ]
        )
        worst_map = max(worst_map, np.abs(W - ref_cols).max() / max(1.0, np.abs(ref_cols).max()))
        M = np.array(lib.mass_matrix(q))
        J_first = np.vstack([J[t] for t in first]) if first else np.zeros((0, robot.nv))
        N_null = hro_null_projector(M, J_bal, J_first)
        u = out[sl["u_null"]]
        u_ref = N_null @ out[sl["tau_pose"]]
        worst_map = max(worst_map, np.abs(u - u_ref).max() / max(1.0, np.abs(u_ref).max()))
        # the applied posture torque (0; u) accelerates neither the first level nor the contacts
        Mi = np.linalg.inv(M)
        P = Mi - Mi @ J_bal.T @ np.linalg.solve(J_bal @ Mi @ J_bal.T, J_bal @ Mi)
        u_full = np.concatenate([np.zeros(6), u])
        scale = max(1e-12, np.abs(Mi @ u_full).max())
        worst_dc = max(
            worst_dc,
            np.abs(J_first @ P @ u_full).max(initial=0.0) / scale,
            np.abs(J_bal @ P @ u_full).max() / scale,
        )
    r = len(h.levels) + 1
    identity = " = ".join(f"N_{i}" for i in range(2, r))
    checks = [
        make_check(
            f"{h.label or h.name}: {identity + ' = I, ' if identity else ''}N_{r} = 0 (unprojected task "
            "wrenches, no posture in the QP)",
            "Sec. II-F",
            worst_map,
            TOL_STRUCT,
        ),
        make_check(
            f"{h.label or h.name}: the posture term of eq. (21) accelerates neither the first level "
            f"({'+'.join(first) or 'none'}) nor the contacts (rigid contacts)",
            "eq. (21)",
            worst_dc,
            TOL_STRUCT,
        ),
    ]
    return checks, info, None
