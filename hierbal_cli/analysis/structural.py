"""The structural checks of Sec. II on sampled configurations: projectors (eqs. 3-4), the
null-space bases Z_i (eq. 22), Λ block-diagonal (eq. 8), the control law's columns, the CoM-frame
coordinates (eq. 9) and the HRO baseline's projector (eq. 21). Tolerances are
:mod:`hierbal_cli.analysis.checks`'s."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..control import Controller
from ..control.reference import hro_null_projector
from ..errors import LibraryError
from .common import (
    LEVEL_NAMES,
    TOL_STRUCT,
    block_norms,
    block_offdiag,
    level_blocks,
    make_check,
)

# ---------------------------------------------------------------------------- structural checks


def _projector_errors(Ls, Mi, H) -> dict:
    """Eq. (3): N_i idempotent and dynamically consistent (J_j M⁻¹ N_i = 0 for j < i)."""
    out = {"idem": 0.0, "dc": 0.0}
    for i, key in ((2, "N2"), (3, "N3"), (4, "N4")):
        N = H[key]
        out["idem"] = max(out["idem"], np.abs(N @ N - N).max())
        for j in range(i - 1):
            out["dc"] = max(
                out["dc"], np.abs(Ls[j] @ Mi @ N).max() / max(1.0, np.abs(Ls[j] @ Mi).max())
            )
    return out


def _control_law_errors(ctrl, robot, q, Ls, H, hierarchy) -> dict:
    """Eqs. (7), (10): the core maps F_bal through J_balᵀ unprojected (N_1 = I) and its columns are
    N_i J_iᵀ F_i with the explicit N_i."""
    nv, sl = robot.nv, ctrl._sl
    _, out = ctrl.core(q, np.zeros(nv), ctrl.references_at(robot.q0))
    Xi = out[sl["Xi_bal"]].reshape((nv, 12), order="F")
    W = out[sl["W"]].reshape((nv, 3), order="F")
    F = {"interaction": out[sl["F_int"]], "com": out[sl["F_c"]]}
    lvl, cols = LEVEL_NAMES[hierarchy], {"interaction": 0, "com": 1}
    law = 0.0
    for i, key in ((1, "N2"), (2, "N3")):
        w_ref = H[key] @ (Ls[i].T @ F[lvl[i]])
        law = max(law, np.abs(W[:, cols[lvl[i]]] - w_ref).max() / max(1.0, np.abs(w_ref).max()))
    w_ref = H["N4"] @ np.concatenate([np.zeros(6), out[sl["tau_pose"]]])
    law = max(law, np.abs(W[:, 2] - w_ref).max() / max(1.0, np.abs(w_ref).max()))
    return {"n1": np.abs(Xi - Ls[0].T).max() / max(1.0, np.abs(Ls[0]).max()), "law": law}


def _basis_errors(Ls, M, H, sizes) -> dict:
    """Eq. (22) against an independent SVD basis Y of null(J_{i-1}^aug):
    Z_i = J_i Yᵀ (Y M Yᵀ)⁻¹ Y; Z_r spans null(J_aug); every Z_i has full row rank."""
    st = np.cumsum([0] + sizes)
    Z, A = H["Z"], np.vstack(Ls[:3])
    free = 0.0
    for i in (1, 2):
        Y = sla.null_space(np.vstack(Ls[:i])).T
        Zi_ref = Ls[i] @ Y.T @ np.linalg.solve(Y @ M @ Y.T, Y)
        free = max(
            free, np.abs(Z[st[i] : st[i + 1]] - Zi_ref).max() / max(1.0, np.abs(Zi_ref).max())
        )
    rank = min(
        float(np.divide(*np.linalg.svd(Z[st[i] : st[i + 1]], compute_uv=False)[[-1, 0]]))
        for i in range(4)
    )
    return {
        "z_basis_free": free,
        "zr": np.abs(A @ Z[30:].T).max() / max(1.0, np.abs(A).max()),
        "rank": rank,
    }


def _inertia_errors(Ls, M, H, sizes) -> tuple[dict, np.ndarray]:
    """Eqs. (5), (8): Λ block diagonal, the force mapping J̄⁻ᵀ (J_r^aug)ᵀ block upper triangular;
    eqs. (18)-(19), independently of Λ: with rigid contacts q̇ = B ξ (B a basis of null(J_bal)),
    v* = J̄[12:] B ξ = T* ξ, so Λ* = T*⁻ᵀ (Bᵀ M B) T*⁻¹ must be block diagonal. Returns the errors
    and the force mapping."""
    Jb, Lam = H["Jbar"], H["Lambda"]
    T = np.linalg.solve(Jb.T, np.vstack(Ls).T)
    B = sla.null_space(Ls[0])
    Tsi = np.linalg.inv(Jb[12:] @ B)
    Lstar = Tsi.T @ (B.T @ M @ B) @ Tsi
    return {
        "lambda": block_offdiag(Lam, sizes),
        "cond_Jbar": float(np.linalg.cond(Jb)),
        "tri": block_offdiag(T, sizes, [L.shape[0] for L in Ls], lower_only=True),
        "lambda_star": block_offdiag(Lstar, sizes[1:]),
    }, T


def structural_checks(
    provider, robot, hierarchy: str, qs: list[np.ndarray], cond_warn: float = 1e-8
):
    """The structural checks on the samples: projectors (eq. 3), control law (eqs. 7, 10), bases
    (eq. 22), Λ (eq. 8), the force mapping, CoM-frame coordinates (eq. 9), reduced dynamics (eq. 19).
    A near-singular sample (rcond of J_aug M⁻¹ J_augᵀ below ``cond_warn``) is listed, not checked.
    Returns (checks, per-sample info, nominal blocks)."""
    if hierarchy == "hro":
        return _hro_checks(provider, robot, qs)
    variant = hierarchy.replace("-", "_")
    ctrl = Controller(robot, hierarchy, lib=getattr(provider, "lib", provider))
    worst = {
        k: 0.0
        for k in (
            "idem",
            "dc",
            "n1",
            "law",
            "z_basis_free",
            "zr",
            "lambda",
            "tri",
            "lambda_star",
            "lambda_c",
            "gravity_c",
            "cond_Jbar",
        )
    }
    worst["rank"] = np.inf
    info, nominal, checked = [], None, 0
    for k, q in enumerate(qs):
        Ls = level_blocks(provider, q, hierarchy)
        M = np.array(provider.mass_matrix(q))
        Mi = np.linalg.inv(M)
        try:
            H = {key: np.array(val) for key, val in provider.hierarchy(q, variant).items()}
        except LibraryError as exc:  # a singular sample is reported, not hidden
            info.append({"sample": k, "singular": True, "reason": str(exc)})
            continue
        A = np.vstack(Ls[:3])
        rcond = 1.0 / np.linalg.cond(A @ Mi @ A.T)
        info.append({"sample": k, "singular": bool(rcond < cond_warn), "rcond_G": float(rcond)})
        if info[-1]["singular"]:
            continue
        checked += 1
        sizes = [L.shape[0] for L in Ls[:3]] + [robot.nv - 30]
        inertia, T = _inertia_errors(Ls, M, H, sizes)
        lc, gc = _com_frame_checks(provider, robot, q, Ls, M, hierarchy)
        for part in (
            _projector_errors(Ls, Mi, H),
            _control_law_errors(ctrl, robot, q, Ls, H, hierarchy),
            _basis_errors(Ls, M, H, sizes),
            inertia,
            {"lambda_c": lc, "gravity_c": gc},
        ):
            for key, val in part.items():
                worst[key] = min(worst[key], val) if key == "rank" else max(worst[key], val)
        if k == 0:
            col_sizes = [L.shape[0] for L in Ls]
            nominal = {
                "force_mapping_blocks": block_norms(T, sizes, col_sizes).tolist(),
                "level_sizes": sizes,
                "task_sizes": col_sizes,
                "cond_Jbar": inertia["cond_Jbar"],
            }
    stance_ok = bool(info) and info[0]["sample"] == 0 and not info[0]["singular"]
    checks = _structural_table(worst, checked, len(qs), stance_ok)
    return checks, info, nominal


def _structural_table(worst: dict, checked: int, n: int, stance_ok: bool) -> list:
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


def _com_frame_checks(provider, robot, q, Ls, M, hierarchy):
    """Coordinates of the paper (eq. 9): (ν_c, θ̇) = T_c v with ν_c = (ẋ_com, ω_hip).

    Returns (Λ off-diagonality in these coordinates, gravity residual: g̃ − (m g0, 0) relative).
    """
    nv = robot.nv
    J_c = Ls[1] if hierarchy == "com-over-int" else Ls[2]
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
    for i in (1, 2):
        A = np.vstack(Lt[:i])
        N = np.eye(nv) - A.T @ np.linalg.solve(A @ Mti @ A.T, A @ Mti)
        Zs.append(Lt[i] @ Mti @ N)
    Zs.append(sla.null_space(np.vstack(Lt[:3])).T)
    Jb = [Lt[0]] + [np.linalg.solve(Z @ Mt @ Z.T, Z @ Mt) for Z in Zs[1:]]
    Jbar = np.vstack(Jb)
    Jinv = np.linalg.inv(Jbar)
    Lam = Jinv.T @ Mt @ Jinv
    sizes = [L.shape[0] for L in Ls[:3]] + [nv - 30]
    return block_offdiag(Lam, sizes), g_res


def _hro_checks(provider, robot, qs):
    """Sec. II-F: N_2 = N_3 = I, N_4 = 0, posture through N_null w.r.t. [J_bal; J_int] (eq. 21)."""
    ctrl = provider if isinstance(provider, Controller) else None
    lib = getattr(provider, "lib", provider)
    c = ctrl or Controller(robot, "hro", lib=lib)
    worst_map, worst_dc = 0.0, 0.0
    info = []
    rng = np.random.default_rng(5)
    for k, q in enumerate(qs):
        refs = c.references_at(q)
        refs.com_pos[:] += 0.01
        refs.hand_pos[:] += 0.02
        refs.theta_d[:] += 0.05 * rng.normal(size=robot.n)
        v = 0.1 * rng.normal(size=robot.nv)
        st, out = c.core(q, v, refs)
        info.append({"sample": k, "singular": st != 0})
        if st != 0:
            continue
        sl = c._sl
        J_bal, J_int, J_c = (np.array(x) for x in lib.task_jacobians(q))
        W = out[sl["W"]].reshape((robot.nv, 3), order="F")
        ref_cols = np.column_stack(
            [J_int.T @ out[sl["F_int"]], J_c.T @ out[sl["F_c"]], np.zeros(robot.nv)]
        )
        worst_map = max(worst_map, np.abs(W - ref_cols).max() / max(1.0, np.abs(ref_cols).max()))
        M = np.array(lib.mass_matrix(q))
        N_null = hro_null_projector(M, J_bal, J_int)
        u = out[sl["u_null"]]
        u_ref = N_null @ out[sl["tau_pose"]]
        worst_map = max(worst_map, np.abs(u - u_ref).max() / max(1.0, np.abs(u_ref).max()))
        # the applied posture torque (0; u) accelerates neither the hands nor the soles (rigid contacts)
        Mi = np.linalg.inv(M)
        P = Mi - Mi @ J_bal.T @ np.linalg.solve(J_bal @ Mi @ J_bal.T, J_bal @ Mi)
        u_full = np.concatenate([np.zeros(6), u])
        worst_dc = max(
            worst_dc,
            np.abs(J_int @ P @ u_full).max() / max(1e-12, np.abs(Mi @ u_full).max()),
            np.abs(J_bal @ P @ u_full).max() / max(1e-12, np.abs(Mi @ u_full).max()),
        )
    checks = [
        make_check(
            "HRO: N_2 = N_3 = I, N_4 = 0 (unprojected task wrenches, no posture in the QP)",
            "Sec. II-F",
            worst_map,
            TOL_STRUCT,
        ),
        make_check(
            "HRO: the posture term of eq. (21) accelerates neither hands nor soles (rigid contacts)",
            "eq. (21)",
            worst_dc,
            TOL_STRUCT,
        ),
    ]
    return checks, info, None
