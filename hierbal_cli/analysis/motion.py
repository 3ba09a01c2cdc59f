"""The closed-loop checks: energy balance and passivity of the storage S = T + Σ V_i, local
stability of the linearised closed loop, and decoupling in motion. Tolerances are
:mod:`hierbal_cli.analysis.checks`'s."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import scipy.linalg as sla

from ..control import Controller
from ..control.reference import hro_null_projector
from ..sim import RigidContactPlant, SimOptions, make_plant
from .common import (
    LEVEL_NAMES,
    make_check,
)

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
        for _ in range(int(duration / dt)):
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
        S_k = np.array(S)
        pred_k = np.array(pred[:-1])
        balance = np.abs((S_k - S_k[0]) - pred_k).max() / S_k[0]
        worst_balance = max(worst_balance, balance)
        balances.append(float(balance))
        worst_increase = max(worst_increase, float(np.diff(S_k).max(initial=0.0)))
        curves[f"run{run}_storage"] = (np.arange(S_k.size) * dt, S_k)
        curves[f"run{run}_predicted"] = (np.arange(S_k.size) * dt, S_k[0] + pred_k)
    check = make_check(
        "energy balance: S = T + sum V_i changes as damping + projection power predict",
        "Sec. II-D",
        worst_balance,
        5e-3,
        f"energy injected by the projections {proj_energy:.3g} J, damping {damp_energy:.3g} J over "
        f"{n_runs} runs (residual relative to S(0); first-order integration at 1 kHz)",
    )
    info = make_check(
        "passivity: largest increase of S in one step [J] (not monotone under projections)",
        "Sec. II-D",
        worst_increase,
        0.0,
        kind="info",
        detail="informational: null-space projections move energy between levels (cf. energy tanks)",
    )
    checks = (check, info)
    figures = {
        "storage_balance_rel": worst_balance,
        "largest_step_increase_J": worst_increase,
        "projection_energy_J": proj_energy,
        "damping_energy_J": damp_energy,
        "balances": balances,
    }
    return checks, figures, curves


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
    check = make_check(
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
        check = make_check(
            "HRO couples the levels (response above the diagonal)",
            "Sec. II-F",
            upper,
            5e-2,
            kind="min",
        )
    else:
        check = make_check(
            f"decoupling in motion: responses above the diagonal ({plant} plant)",
            "eq. (8)",
            upper,
            2e-2,
        )
    return check, C, list(levels)
