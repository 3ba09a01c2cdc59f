"""Numerical checks of the theory of Sec. II on the real model (``hierbal analyze``).

Each check returns a :class:`Check`: its worst value over the samples, the tolerance and whether it
passed. The structural checks (projectors, bases, Λ, force mapping, reduced dynamics, CoM-frame
coordinates) run on the generated library through a *provider* (anything with the
:class:`~hierbal_cli.runtime.GeneratedLibrary` methods ``hierarchy``, ``mass_matrix``, ``gravity``,
``task_jacobians``), so a test double with a wrong projector is caught. The closed-loop checks run
the controller on the rigid-contact plant.

Tolerances, per quantity:

* projector and basis identities, block structure: 1e-9 (relative to the largest entry; the
  idempotence of the O(1) projectors absolute). The
  generated core reproduces them to ~1e-14; 1e-9 leaves room for the conditioning of
  ``J M⁻¹ Jᵀ`` (≤ 1e5 at the samples) without hiding a wrong formula (errors O(1)).
* energy balance: the storage ``S = T + Σ V_i`` must change exactly as the power balance of the
  closed loop predicts (damping and the power the null-space projections move between levels,
  see :func:`passivity`). The residual is first-order integration error (0.2–1.6 % of ``S(0)``
  at 1 kHz, halving with the step), so the check extrapolates it to dt → 0 (Richardson): what is
  left must be below 1e-3 of ``S(0)`` (measured ≤ 1.2e-4); a missing power term would not shrink.
  The largest increase of ``S`` is reported, not judged: it is not monotone here.
* local stability: largest real part of the linearised closed loop < 0.
* decoupling in motion: responses above the diagonal ≤ 2e-2 of the excited level's own response
  (they are not zero in motion: the Coriolis coupling μ of eq. (8)), and HRO must exceed 5e-2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import scipy.linalg as sla

from ..arguments import choice, instance, integer, robot_model
from ..control import HIERARCHIES, Controller
from ..control.reference import hro_null_projector
from ..errors import AnalysisError, LibraryError
from ..runtime import GeneratedLibrary
from ..sim import PLANTS, RigidContactPlant, SimOptions, make_plant

TOL_STRUCT = 1e-9


def _level_names():
    return {name: h.levels for name, h in HIERARCHIES.items()}


LEVEL_NAMES = _level_names()


@dataclass
class Check:
    name: str
    equation: str
    worst: float
    tol: float
    passed: bool
    detail: str = ""
    kind: str = "max"  # "max": worst <= tol; "min": worst >= tol; "info": not judged

    def as_dict(self) -> dict:
        return {
            "check": self.name,
            "equation": self.equation,
            "worst": self.worst,
            "tol": self.tol,
            "passed": self.passed,
            "kind": self.kind,
            "detail": self.detail,
        }


def _chk(name, eq, worst, tol, detail="", kind="max") -> Check:
    worst = float(worst)
    if kind == "max":
        ok = bool(np.isfinite(worst) and worst <= tol)
    elif kind == "min":
        ok = bool(np.isfinite(worst) and worst >= tol)
    else:
        ok = True
    return Check(name, eq, worst, float(tol), ok, detail, kind)


# ---------------------------------------------------------------------------- samples


def samples(robot, n: int, seed: int, spread: float = 0.15) -> list[np.ndarray]:
    """The nominal stance and ``n`` seeded random configurations around it, within joint limits."""
    rng = np.random.default_rng(seed)
    m = robot.model
    out = [robot.q0.copy()]
    lo, hi = m.lowerPositionLimit[7:], m.upperPositionLimit[7:]
    for _ in range(n):
        dv = spread * rng.normal(size=m.nv)
        dv[:6] *= 0.3
        q = pin.integrate(m, robot.q0, dv)
        q[7:] = np.clip(q[7:], lo, hi)
        out.append(q)
    return out


def _levels(provider, q, hierarchy):
    J_bal, J_int, J_c = (np.array(x) for x in provider.task_jacobians(q))
    nv = J_bal.shape[1]
    J_pose = np.hstack([np.zeros((nv - 6, 6)), np.eye(nv - 6)])
    if hierarchy == "com-over-int":
        return [J_bal, J_c, J_int, J_pose]
    return [J_bal, J_int, J_c, J_pose]


def _block_offdiag(A, sizes_r, sizes_c=None, lower_only=False) -> float:
    """Largest off-diagonal (or strictly-lower) block entry relative to the largest entry."""
    sizes_c = sizes_c or sizes_r
    r = np.cumsum([0] + list(sizes_r))
    c = np.cumsum([0] + list(sizes_c))
    worst = 0.0
    for i in range(len(sizes_r)):
        for j in range(len(sizes_c)):
            if i == j or (lower_only and j > i):
                continue
            worst = max(worst, np.abs(A[r[i] : r[i + 1], c[j] : c[j + 1]]).max(initial=0.0))
    return worst / max(np.abs(A).max(), 1e-300)


def block_norms(A, sizes_r, sizes_c) -> np.ndarray:
    r = np.cumsum([0] + list(sizes_r))
    c = np.cumsum([0] + list(sizes_c))
    return np.array(
        [
            [np.linalg.norm(A[r[i] : r[i + 1], c[j] : c[j + 1]], 2) for j in range(len(sizes_c))]
            for i in range(len(sizes_r))
        ]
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
        "lambda": _block_offdiag(Lam, sizes),
        "cond_Jbar": float(np.linalg.cond(Jb)),
        "tri": _block_offdiag(T, sizes, [L.shape[0] for L in Ls], lower_only=True),
        "lambda_star": _block_offdiag(Lstar, sizes[1:]),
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
        Ls = _levels(provider, q, hierarchy)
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
        _chk(
            "samples checked (the stance regular, near-singular ones listed)",
            "-",
            checked,
            1,
            kind="min",
            detail=f"{checked} of {n} samples; the stance is {'regular' if stance_ok else 'SINGULAR'}",
        ),
        _chk("N_i idempotent", "eq. (3)", worst["idem"], TOL_STRUCT),
        _chk(
            "N_i dynamically consistent (J_j M^-1 N_i = 0, j < i)",
            "eq. (3)",
            worst["dc"],
            TOL_STRUCT,
        ),
        _chk(
            "N_1 = I: the core maps F_bal through J_bal^T unprojected",
            "eq. (7)",
            worst["n1"],
            TOL_STRUCT,
        ),
        _chk(
            "control law: the core's columns equal N_i J_i^T F_i",
            "eq. (10)",
            worst["law"],
            TOL_STRUCT,
        ),
        _chk(
            "Z_i = J_i Y^T (Y M Y^T)^-1 Y (SVD basis) = the core's basis-free Z_i, 1 < i < r",
            "eq. (22)",
            worst["z_basis_free"],
            TOL_STRUCT,
        ),
        _chk("Z_r spans null(J_aug): J_aug Z_r^T = 0", "eq. (22)", worst["zr"], TOL_STRUCT),
        _chk(
            "Z_i full row rank (min sigma / max sigma)", "eq. (22)", worst["rank"], 1e-8, kind="min"
        ),
        _chk(
            "Jbar invertible (condition number)",
            "eqs. (23)-(24)",
            worst["cond_Jbar"],
            1e10,
            f"largest cond(Jbar) over the samples {worst['cond_Jbar']:.3g}",
        ),
        _chk("Lambda block diagonal", "eqs. (5), (8)", worst["lambda"], TOL_STRUCT),
        _chk(
            "Lambda block diagonal in CoM-frame coordinates",
            "eq. (9)",
            worst["lambda_c"],
            TOL_STRUCT,
        ),
        _chk(
            "gravity only on the base rows in CoM-frame coordinates (m g0)",
            "eq. (9)",
            worst["gravity_c"],
            TOL_STRUCT,
        ),
        _chk("Jbar^-T (J_r^aug)^T block upper triangular", "eq. (8)", worst["tri"], TOL_STRUCT),
        _chk(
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
    return _block_offdiag(Lam, sizes), g_res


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
        _chk(
            "HRO: N_2 = N_3 = I, N_4 = 0 (unprojected task wrenches, no posture in the QP)",
            "Sec. II-F",
            worst_map,
            TOL_STRUCT,
        ),
        _chk(
            "HRO: the posture term of eq. (21) accelerates neither hands nor soles (rigid contacts)",
            "eq. (21)",
            worst_dc,
            TOL_STRUCT,
        ),
    ]
    return checks, info, None


# ---------------------------------------------------------------------------- closed loop


def _contact_null_basis(lib, q):
    J_bal = np.array(lib.task_jacobians(q)[0])
    return sla.null_space(J_bal)  # (nv, nv − 12)


def passivity(
    robot,
    lib,
    hierarchy: str,
    n_runs: int = 3,
    duration: float = 1.0,
    seed: int = 0,
    dt: float = 1e-3,
):
    """Storage ``S = T + Σ V_i`` from perturbed initial states, no external input.

    With rigid contacts (``J_bal q̇ = 0``) the closed loop's power balance is

        Ṡ = v_θ·τ − v·g + Σ_i vᵀ J_iᵀ F_i^K
          = Σ_i s_i q̇ᵀ (I − N_i) J_iᵀ F_i^K  −  Σ_i s_i q̇ᵀ N_i J_iᵀ F_i^D   (no relaxation, no saturation)

    the first sum of the second line being the power the null-space projections move between the
    levels (zero for a single level; for HRO only its N_null posture term), the second the damping.
    ``S`` is therefore not monotone for a strict hierarchy (cf. energy tanks for passive
    hierarchical impedance). The check is that ``S`` changes exactly as the first line predicts from
    the torques actually applied — no energy from anywhere else, the potentials' gradients are the
    task wrenches — to integration error; the decomposition of the second line is reported.
    Returns ((check, info), figures, curves).

    One function on purpose: one numerical experiment whose integration, storage and power balance
        share the run's state.
    """
    rng = np.random.default_rng(seed)
    ctrl = Controller(robot, hierarchy, backend="daqp", lib=lib)
    variant = "int_over_com" if hierarchy in ("int-over-com", "hro") else "com_over_int"
    cfg = robot.config
    worst_balance, worst_increase, proj_energy, damp_energy = 0.0, 0.0, 0.0, 0.0
    balances = []
    curves = {}
    for run in range(n_runs):
        plant = RigidContactPlant(robot, dt=dt)
        B = _contact_null_basis(lib, robot.q0)
        v0 = B @ rng.normal(size=B.shape[1]) * 0.2
        plant.reset(robot.q0, v0)
        refs = ctrl.references_at(robot.q0)
        refs.com_pos[:] += rng.normal(size=3) * 0.01
        refs.hand_pos[:] += rng.normal(size=(2, 3)) * 0.02
        refs.theta_d[:] += rng.normal(size=robot.n) * 0.03
        S, pred = [], [0.0]
        for k in range(int(duration / dt)):
            q, v = plant.q, plant.v
            res = ctrl.step(q, v, refs)
            T, _ = plant.energy()
            S.append(T + res.V.sum())
            # power balance terms at this state
            J_bal, J_int, J_c = (np.array(x) for x in lib.task_jacobians(q))
            H = lib.hierarchy(q, variant, which=("N2", "N3", "N4"))
            if hierarchy == "int-over-com":
                lv = [
                    (
                        J_int,
                        res.F_int,
                        np.tile(cfg.hand_gains.D, 2),
                        np.tile(cfg.hand_gains.B, 2),
                        H["N2"],
                        0,
                    ),
                    (J_c, res.F_c, cfg.com_gains.D, cfg.com_gains.B, H["N3"], 1),
                ]
            elif hierarchy == "com-over-int":
                lv = [
                    (J_c, res.F_c, cfg.com_gains.D, cfg.com_gains.B, H["N2"], 1),
                    (
                        J_int,
                        res.F_int,
                        np.tile(cfg.hand_gains.D, 2),
                        np.tile(cfg.hand_gains.B, 2),
                        H["N3"],
                        0,
                    ),
                ]
            else:
                lv = [
                    (
                        J_int,
                        res.F_int,
                        np.tile(cfg.hand_gains.D, 2),
                        np.tile(cfg.hand_gains.B, 2),
                        None,
                        0,
                    ),
                    (J_c, res.F_c, cfg.com_gains.D, cfg.com_gains.B, None, 1),
                ]
            P_proj = P_damp = 0.0
            for J, F, D, Bd, N, idx in lv:
                xd = J @ v
                Dfull = (
                    np.concatenate([D[:3], Bd[:3]])
                    if J.shape[0] == 6
                    else np.concatenate([D[:3], Bd[:3], D[3:], Bd[3:]])
                )
                gK = J.T @ (F - Dfull * xd)  # stiffness part, V̇_i = vᵀ gK
                gD = J.T @ (Dfull * xd)
                s = res.s[idx]
                P_proj += v @ gK - s * (v @ (gK if N is None else N @ gK))
                P_damp -= s * (v @ (gD if N is None else N @ gD))
            FDp = np.concatenate([np.zeros(6), cfg.D_pose * v[6:]])
            FKp = np.concatenate([np.zeros(6), res.tau_pose]) - FDp
            if hierarchy == "hro":
                N_null = hro_null_projector(np.array(lib.mass_matrix(q)), J_bal, J_int)  # (n, n)
                P_proj += v @ FKp - v[6:] @ (N_null @ FKp[6:])
                P_damp -= v[6:] @ (N_null @ FDp[6:])
            else:
                s = res.s[2]
                P_proj += v @ FKp - s * (v @ (H["N4"] @ FKp))
                P_damp -= s * (v @ (H["N4"] @ FDp))
            # the rate of S from the torque actually applied (after any relaxation or saturation):
            # Ṫ = v_θ·τ − v·g (rigid contacts do no work), V̇_i = vᵀ J_iᵀ F_i^K
            g = lib.gravity(q)
            V_rate = (
                sum(
                    v
                    @ (
                        J.T
                        @ (
                            F
                            - (
                                np.concatenate([D[:3], Bd[:3]])
                                if J.shape[0] == 6
                                else np.concatenate([D[:3], Bd[:3], D[3:], Bd[3:]])
                            )
                            * (J @ v)
                        )
                    )
                    for J, F, D, Bd, _, _ in lv
                )
                + v @ FKp
            )
            pred.append(pred[-1] + dt * (v[6:] @ res.tau - v @ g + V_rate))
            proj_energy += dt * max(P_proj, 0.0)
            damp_energy += dt * P_damp
            plant.step(res.tau)
        S = np.array(S)
        pred = np.array(pred[:-1])
        balance = np.abs((S - S[0]) - pred).max() / S[0]
        worst_balance = max(worst_balance, balance)
        balances.append(float(balance))
        worst_increase = max(worst_increase, float(np.diff(S).max(initial=0.0)))
        curves[f"run{run}_storage"] = (np.arange(S.size) * dt, S)
        curves[f"run{run}_predicted"] = (np.arange(S.size) * dt, S[0] + pred)
    check = _chk(
        "energy balance: S = T + sum V_i changes as damping + projection power predict",
        "Sec. II-D",
        worst_balance,
        5e-3,
        f"energy injected by the projections {proj_energy:.3g} J, damping {damp_energy:.3g} J over "
        f"{n_runs} runs (residual relative to S(0); first-order integration at 1 kHz)",
    )
    info = _chk(
        "passivity: largest increase of S in one step [J] (not monotone under projections)",
        "Sec. II-D",
        worst_increase,
        0.0,
        kind="info",
        detail="informational: null-space projections move energy between levels (cf. energy tanks)",
    )
    check = (check, info)
    figures = {
        "storage_balance_rel": worst_balance,
        "largest_step_increase_J": worst_increase,
        "projection_energy_J": proj_energy,
        "damping_energy_J": damp_energy,
        "balances": balances,
    }
    return check, figures, curves


def local_stability(robot, lib, hierarchy: str, eps: float = 1e-6):
    """Eigenvalues of the closed loop linearised at the equilibrium by central differences on the
    reduced state (ξ, η): q = q0 ⊕ B ξ, v = B η with B a basis of null(J_bal) (rigid contacts)."""
    ctrl = Controller(robot, hierarchy, backend="clarabel", lib=lib)
    refs = ctrl.references_at(robot.q0)
    B = _contact_null_basis(lib, robot.q0)
    r = B.shape[1]
    Bp = np.linalg.pinv(B)
    plant = RigidContactPlant(robot, dt=1e-3)

    def eta_dot(xi, eta):
        q = pin.integrate(robot.model, robot.q0, B @ xi)
        v = B @ eta
        plant.reset(q, v)
        res = ctrl.step(q, v, refs)
        return Bp @ plant.step(res.tau).ddq

    A = np.zeros((2 * r, 2 * r))
    A[:r, r:] = np.eye(r)
    z = np.zeros(r)
    for i in range(r):
        e = np.zeros(r)
        e[i] = eps
        A[r:, i] = (eta_dot(e, z) - eta_dot(-e, z)) / (2 * eps)
        A[r:, r + i] = (eta_dot(z, e) - eta_dot(z, -e)) / (2 * eps)
    ev = np.linalg.eigvals(A)
    worst = float(np.max(ev.real))
    check = _chk(
        "local stability: max Re(eig) of the linearised closed loop",
        "Sec. II-D",
        worst,
        0.0,
        f"{2 * r} reduced states; slowest mode {worst:.4g} 1/s",
    )
    check.passed = bool(worst < 0.0)
    return check, ev


def decoupling_in_motion(
    robot, lib, hierarchy: str, duration: float = 0.5, pulse: float = 0.01, plant: str = "rigid"
):
    """Response of each level to a short pulse on each other level's reference.

    ``C[i, j]`` = peak deviation of level i (its task coordinates) after a pulse on level j's
    reference, relative to level i's peak after a pulse on its own reference. Levels 2–4 of the hierarchy (balance is held by the contacts).
    Must be (near) zero above the diagonal for the hierarchical variants, and is not for HRO.
    ``plant``: ``"rigid"`` or ``"mujoco"`` (unilateral, frictional contacts).
    """
    levels = LEVEL_NAMES[hierarchy][1:]
    P = np.zeros((3, 3))
    for j, name in enumerate(levels):
        ctrl = Controller(robot, hierarchy, backend="daqp", lib=lib)
        sim = make_plant(robot, SimOptions(plant=plant))
        sim.reset(robot.q0)
        refs0 = ctrl.references_at(robot.q0)
        refs = refs0.copy()
        peaks = np.zeros(3)
        for k in range(int(duration / 1e-3)):
            t = k * 1e-3
            on = t < pulse
            refs.hand_pos[:] = refs0.hand_pos + (
                np.array([0.0, 0.0, 0.05]) if on and name == "interaction" else 0.0
            )
            refs.com_pos[:] = refs0.com_pos + (
                np.array([0.0, 0.0, 0.05]) if on and name == "com" else 0.0
            )
            refs.theta_d[:] = refs0.theta_d + (0.2 if on and name == "posture" else 0.0)
            res = ctrl.step(sim.q, sim.v, refs)
            dev = {
                "interaction": np.linalg.norm(res.p_frames[:, 2:4].T - refs0.hand_pos),
                "com": np.linalg.norm(res.x_com - refs0.com_pos),
                "posture": np.linalg.norm(sim.q[7:] - refs0.theta_d),
            }
            for i, lv in enumerate(levels):
                peaks[i] = max(peaks[i], dev[lv])
            sim.step(res.tau)
        P[:, j] = peaks
    # C[i, j]: level i's response to the pulse on level j relative to its response to its own
    # pulse (unit free: each row in the level's own task coordinates)
    C = P / np.maximum(np.diag(P)[:, None], 1e-300)
    upper = max(C[0, 1], C[0, 2], C[1, 2])
    if hierarchy == "hro":
        check = _chk(
            "HRO couples the levels (response above the diagonal)",
            "Sec. II-F",
            upper,
            5e-2,
            kind="min",
        )
    else:
        check = _chk(
            f"decoupling in motion: responses above the diagonal ({plant} plant)",
            "eq. (8)",
            upper,
            2e-2,
        )
    return check, C, list(levels)


@dataclass
class AnalysisReport:
    model: str
    hierarchy: str
    samples: int
    seed: int
    checks: list[Check]
    sample_info: list[dict]
    nominal: dict | None
    figures: dict = field(default_factory=dict)
    coupling: np.ndarray | None = None
    coupling_levels: list[str] = field(default_factory=list)
    eigenvalues: np.ndarray | None = None
    energy_curves: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def as_dict(self) -> dict:
        sing = [s for s in self.sample_info if s.get("singular")]
        return {
            "model": self.model,
            "hierarchy": self.hierarchy,
            "samples": self.samples,
            "seed": self.seed,
            "passed": self.passed,
            "checks": [c.as_dict() for c in self.checks],
            "singular_samples": sing,
            "sample_info": self.sample_info,
            "nominal": self.nominal,
            "figures": self.figures,
            "coupling_matrix": None if self.coupling is None else self.coupling.tolist(),
            "coupling_levels": self.coupling_levels,
            "eigenvalues_real_max": None
            if self.eigenvalues is None
            else float(np.max(self.eigenvalues.real)),
            "wall_time_s": self.wall_time_s,
        }


#: the most random configurations :func:`analyze` takes (about 0.1 s each)
MAX_SAMPLES = 10_000


def analyze(
    robot,
    lib,
    hierarchy: str,
    n_samples: int = 100,
    seed: int = 0,
    closed_loop: bool = True,
    provider=None,
    plant: str = "rigid",
) -> AnalysisReport:
    """All checks. ``plant`` is used for the decoupling in motion; the energy balance and the
    linearisation assume rigid contacts (``v_1 = 0``, eq. 18) and always use the rigid plant."""
    robot_model(robot, AnalysisError)
    instance(lib, GeneratedLibrary, "lib", AnalysisError, "load it with GeneratedLibrary(robot)")
    hierarchy = choice(hierarchy, tuple(HIERARCHIES), "hierarchy", AnalysisError)
    n_samples = integer(n_samples, "n_samples", AnalysisError, 0, MAX_SAMPLES)
    seed = integer(seed, "seed", AnalysisError, 0, 2**32 - 1)
    choice(plant, PLANTS, "plant", AnalysisError)
    t0 = time.perf_counter()
    qs = samples(robot, n_samples, seed)
    checks, info, nominal = structural_checks(provider or lib, robot, hierarchy, qs)
    rep = AnalysisReport(robot.name, hierarchy, n_samples, seed, checks, info, nominal)
    if closed_loop:
        (c, c_info), figs, curves = passivity(robot, lib, hierarchy, seed=seed)
        # "within integration error": the residual of the balance must shrink with the step (first
        # order), i.e. come from the integration and not from a missing power term
        (c2, _), figs2, _ = passivity(robot, lib, hierarchy, seed=seed, dt=5e-4)
        ratios = [b2 / b1 if b1 > 0 else 0.0 for b1, b2 in zip(figs["balances"], figs2["balances"])]
        c_conv = _chk(
            "energy balance residual halves with the step (integration error only)",
            "Sec. II-D",
            max(ratios),
            0.65,
            f"residual / S(0) at 1 ms: {', '.join(f'{b:.2e}' for b in figs['balances'])}; "
            f"at 0.5 ms: {', '.join(f'{b:.2e}' for b in figs2['balances'])}",
        )
        # The balance itself: extrapolated to dt -> 0 (Richardson, the error being first order) the
        # residual must vanish; a missing power term would leave a residual that does not shrink.
        extrapolated = [abs(2.0 * b2 - b1) for b1, b2 in zip(figs["balances"], figs2["balances"])]
        c = _chk(
            "energy balance: S = T + sum V_i changes as damping + projection power predict (dt -> 0)",
            "Sec. II-D",
            max(extrapolated),
            1e-3,
            f"residual / S(0) extrapolated to dt -> 0 (2 r(dt/2) - r(dt)): "
            f"{', '.join(f'{e:.1e}' for e in extrapolated)}; {c.detail}",
        )
        rep.checks += [c, c_conv, c_info]
        figs["balances_half_step"] = figs2["balances"]
        rep.figures.update(figs)
        rep.energy_curves = curves
        c, ev = local_stability(robot, lib, hierarchy)
        rep.checks.append(c)
        rep.eigenvalues = ev
        c, C, levels = decoupling_in_motion(robot, lib, hierarchy, plant=plant)
        rep.checks.append(c)
        rep.coupling, rep.coupling_levels = C, levels
    rep.wall_time_s = time.perf_counter() - t0
    return rep
