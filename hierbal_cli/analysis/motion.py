"""The closed-loop checks: energy balance and passivity of the storage S = T + Σ V_i, local
stability of the linearised closed loop, and decoupling in motion, over the tasks and levels of
any declared hierarchy. Tolerances are :mod:`hierbal_cli.analysis.checks`'s."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import scipy.linalg as sla

from hierbal_cli.base.structure import Structure, Task

from ..control import Controller
from ..control.reference import hro_null_projector
from ..control.rotations import axis_angle_to_rot, quat_to_rot, rot_to_quat
from ..sim import RigidContactPlant, SimOptions, make_plant
from .common import jacobians, level_label, level_tasks, make_check, resolve_hierarchy, task_rows

# ---------------------------------------------------------------------------- closed loop


def _contact_null_basis(lib, q):
    J_bal = np.array(lib.task_jacobians(q)[0])
    return sla.null_space(J_bal)  # (nv, nv − n_force)


def _param(ctrl, field: str) -> np.ndarray:
    """The controller's params field ``field`` (what the step uses, overrides included)."""
    off, size = ctrl._param_off[field]
    return np.array(ctrl.params[off : off + size])


def _damping_rows(ctrl, t: Task) -> np.ndarray:
    """The damping of each row of task ``t`` (its rows of ``J_t``, per frame linear then
    angular): ``D`` on the translational rows, ``B`` on the rotational ones (eq. 7)."""
    gains = t.kind.gains
    nf = max(1, t.n_frames)
    D = _param(ctrl, f"{t.name}_D").reshape(nf, 3) if "D" in gains else None
    B = _param(ctrl, f"{t.name}_B").reshape(nf, 3) if "B" in gains else None
    per_frame = [np.concatenate([x[f] for x in (D, B) if x is not None]) for f in range(nf)]
    return np.concatenate(per_frame)


def _perturbed_references(ctrl, st: Structure, rng, n: int):
    """References at the stance with seeded offsets: the positions of the frame tasks (2 cm), the
    CoM (1 cm), the posture (0.03 rad); orientations as they are."""
    refs = ctrl.references_at(ctrl.robot.q0)
    for t in st.tasks:
        if t.type == "posture":
            refs.frames(t.name, "theta_d")[:] += rng.normal(size=n) * 0.03
        elif "pos" in dict(t.kind.refs):
            x = refs.frames(t.name, "pos")
            x[:] += rng.normal(size=x.shape) * (0.01 if t.type == "com_frame" else 0.02)
    return refs


def passivity(
    robot,
    lib,
    hierarchy,
    n_runs: int = 3,
    duration: float = 1.0,
    seed: int = 0,
    dt: float = 1e-3,
):
    """Storage ``S = T + Σ V_i`` from perturbed initial states, no external input.

    With rigid contacts (``J_bal q̇ = 0``) the closed loop's power balance is

        Ṡ = v_θ·τ − v·g + Σ_i vᵀ J_iᵀ F_i^K
          = Σ_i s_i q̇ᵀ (I − N_i) J_iᵀ F_i^K  −  Σ_i s_i q̇ᵀ N_i J_iᵀ F_i^D   (no relaxation, no saturation)

    over every task ``i`` (``N_i`` its level's projector), the first sum of the second line being
    the power the null-space projections move between the levels (zero for a single level; for
    HRO only its N_null posture term), the second the damping. ``S`` is therefore not monotone
    for a strict hierarchy (cf. energy tanks for passive hierarchical impedance). The check is
    that ``S`` changes exactly as the first line predicts from the torques actually applied — no
    energy from anywhere else, the potentials' gradients are the task wrenches — to integration
    error; the decomposition of the second line is reported. Returns ((check, info), figures,
    curves).

    One function on purpose: one numerical experiment whose integration, storage and power balance
        share the run's state.
    """
    h = resolve_hierarchy(robot, hierarchy)
    st = robot.structure
    rng = np.random.default_rng(seed)
    ctrl = Controller(robot, h.name, backend="daqp", lib=lib)
    levels = level_tasks(st, h)
    posture = next(t for t in st.tasks if t.type == "posture")
    i_pose = st.task_index(posture.name)
    first = [t for t in levels[0] if st.task(t).type != "posture"]
    rows = st.task_row_slices()
    damping = {t.name: _damping_rows(ctrl, t) for t in st.tasks if t.type != "posture"}
    D_pose = _param(ctrl, f"{posture.name}_D")
    which = tuple(f"N{k + 2}" for k in range(len(levels)))
    worst_balance, worst_increase, proj_energy, damp_energy = 0.0, 0.0, 0.0, 0.0
    balances = []
    curves = {}
    for run in range(n_runs):
        plant = RigidContactPlant(robot, dt=dt)
        B = _contact_null_basis(lib, robot.q0)
        v0 = B @ rng.normal(size=B.shape[1]) * 0.2
        plant.reset(robot.q0, v0)
        refs = _perturbed_references(ctrl, st, rng, robot.n)
        S, pred = [], [0.0]
        for _ in range(int(duration / dt)):
            q, v = plant.q, plant.v
            res = ctrl.step(q, v, refs)
            T, _ = plant.energy()
            S.append(T + res.V.sum())
            # power balance terms at this state: (J, F, damping, N, task index) of every task
            J_bal, J_t = jacobians(lib, q)
            J = task_rows(st, J_t)
            H = lib.hierarchy(q, h.name, which=which) if h.projected else None
            lv = [
                (J[t], res.F_t[rows[t]], damping[t], None if H is None else H[f"N{k + 2}"], t)
                for k, lvl in enumerate(levels)
                for t in lvl
                if t != posture.name
            ]
            P_proj = P_damp = V_rate = 0.0
            for Jk, F, Dfull, N, name in lv:
                xd = Jk @ v
                gK = Jk.T @ (F - Dfull * xd)  # stiffness part, V̇_i = vᵀ gK
                gD = Jk.T @ (Dfull * xd)
                s = res.s[st.task_index(name)]
                P_proj += v @ gK - s * (v @ (gK if N is None else N @ gK))
                P_damp -= s * (v @ (gD if N is None else N @ gD))
                V_rate += v @ gK
            FDp = np.concatenate([np.zeros(6), D_pose * v[6:]])
            FKp = np.concatenate([np.zeros(6), res.tau_pose]) - FDp
            if H is None:
                J_first = np.vstack([J[t] for t in first]) if first else np.zeros((0, robot.nv))
                N_null = hro_null_projector(np.array(lib.mass_matrix(q)), J_bal, J_first)  # (n, n)
                P_proj += v @ FKp - v[6:] @ (N_null @ FKp[6:])
                P_damp -= v[6:] @ (N_null @ FDp[6:])
            else:
                s, N_r = res.s[i_pose], H[f"N{len(levels) + 1}"]
                P_proj += v @ FKp - s * (v @ (N_r @ FKp))
                P_damp -= s * (v @ (N_r @ FDp))
            # the rate of S from the torque actually applied (after any relaxation or saturation):
            # Ṫ = v_θ·τ − v·g (rigid contacts do no work), V̇_i = vᵀ J_iᵀ F_i^K
            g = lib.gravity(q)
            V_rate += v @ FKp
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


def local_stability(robot, lib, hierarchy, eps: float = 1e-6):
    """Eigenvalues of the closed loop linearised at the equilibrium by central differences on the
    reduced state (ξ, η): q = q0 ⊕ B ξ, v = B η with B a basis of null(J_bal) (rigid contacts)."""
    h = resolve_hierarchy(robot, hierarchy)
    ctrl = Controller(robot, h.name, backend="clarabel", lib=lib)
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


#: The pulse on a level's references: +5 cm along world z on every position, a 0.1 rad turn
#: about world z on every orientation of an ``orientation3d`` task, +0.2 rad on the posture.
PULSE_POSITION = np.array([0.0, 0.0, 0.05])
PULSE_TURN = 0.1
PULSE_POSTURE = 0.2


def _pulse(refs, refs0, st: Structure, lvl: list[str]) -> None:
    """``refs`` = ``refs0`` with the pulse on the tasks of ``lvl``."""
    refs.buffer[:] = refs0.buffer
    turn = axis_angle_to_rot(np.array([0.0, 0.0, 1.0]), PULSE_TURN)
    for name in lvl:
        t = st.task(name)
        if t.type == "posture":
            refs.frames(name, "theta_d")[:] += PULSE_POSTURE
        elif t.type == "orientation3d":
            quats = refs.frames(name, "quat")
            for k in range(quats.shape[0]):
                quats[k] = rot_to_quat(turn @ quat_to_rot(quats[k]))
        else:
            refs.frames(name, "pos")[:] += PULSE_POSITION


def _deviation(res, q, refs0, st: Structure, lvl: list[str]) -> float:
    """How far the tasks of a level are from their references at the stance, in their own
    coordinates: positions [m] (the CoM for ``com_frame``), orientation angles [rad] of the
    ``orientation3d`` frames, joint angles [rad] of the posture; the norm of them all."""
    parts = []
    for name in lvl:
        t = st.task(name)
        if t.type == "posture":
            parts.append(q[7:] - refs0.frames(name, "theta_d")[0])
        elif t.type == "com_frame":
            parts.append(res.x_com - refs0.frames(name, "pos")[0])
        elif t.type == "orientation3d":
            for k, key in enumerate(t.keys):
                i = st.frame_index(key)
                R_d = quat_to_rot(refs0.frames(name, "quat")[k])
                R = res.R_frames[:, 3 * i : 3 * i + 3]
                c = np.clip((np.trace(R_d.T @ R) - 1.0) / 2.0, -1.0, 1.0)
                parts.append(np.array([np.arccos(c)]))
        else:
            cols = [st.frame_index(key) for key in t.keys]
            parts.append((res.p_frames[:, cols].T - refs0.frames(name, "pos")).ravel())
    return float(np.linalg.norm(np.concatenate(parts)))


def decoupling_in_motion(
    robot, lib, hierarchy, duration: float = 0.5, pulse: float = 0.01, plant: str = "rigid"
):
    """Response of each level to a short pulse on each other level's references.

    ``C[i, j]`` = peak deviation of level i (its task coordinates) after a pulse on level j's
    references, relative to level i's peak after a pulse on its own references; the levels are
    those declared below the contacts (balance is held by the contacts), posture last. Must be
    (near) zero above the diagonal for a projected hierarchy, and is not for HRO.
    ``plant``: ``"rigid"`` or ``"mujoco"`` (unilateral, frictional contacts). Returns (check,
    C, the levels' names).
    """
    h = resolve_hierarchy(robot, hierarchy)
    st = robot.structure
    levels = level_tasks(st, h)
    L = len(levels)
    P = np.zeros((L, L))
    for j, pulsed in enumerate(levels):
        ctrl = Controller(robot, h.name, backend="daqp", lib=lib)
        sim = make_plant(robot, SimOptions(plant=plant))
        sim.reset(robot.q0)
        refs0 = ctrl.references_at(robot.q0)
        refs = refs0.copy()
        peaks = np.zeros(L)
        for k in range(int(duration / 1e-3)):
            on = k * 1e-3 < pulse
            _pulse(refs, refs0, st, pulsed if on else [])
            res = ctrl.step(sim.q, sim.v, refs)
            for i, lvl in enumerate(levels):
                peaks[i] = max(peaks[i], _deviation(res, sim.q, refs0, st, lvl))
            sim.step(res.tau)
        P[:, j] = peaks
    # C[i, j]: level i's response to the pulse on level j relative to its response to its own
    # pulse (unit free: each row in the level's own task coordinates)
    C = P / np.maximum(np.diag(P)[:, None], 1e-300)
    upper = max((C[i, j] for i in range(L) for j in range(i + 1, L)), default=0.0)
    if not h.projected:
        check = make_check(
            f"{h.label or h.name} couples the levels (response above the diagonal)",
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
    return check, C, [level_label(lvl) for lvl in levels]
