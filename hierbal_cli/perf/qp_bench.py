"""Benchmark of the wrench-distribution QP alone on a smooth trajectory of realistic problems."""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from ..model import load_model
from ..qp import QPParams, WrenchDistributionQP, WrenchProblem

# =========================================================================== benchmark


def moving_problems(robot, n_steps: int, seed: int = 0, dt: float = 1e-3) -> list[WrenchProblem]:
    """A smooth trajectory of realistic problems on ``robot`` (benchmarks; needs Pinocchio).

    Joints and base follow small sines around ``q0``; the task wrenches are slow sines of the size
    the Table II gains give for centimetre errors (hands ±15 N / ±0.5 Nm, CoM ±20 N / ±5 Nm,
    posture ±0.5 Nm), projected as in "Int. over CoM" (eq. 10):
    ``W = [N_2 J_intᵀ F_int, N_3 J_cᵀ F_c, N_4 (0, τ_pose)]`` with the projectors of eq. (3).
    """
    rng = np.random.default_rng(seed)
    model, data = robot.model, robot.model.createData()
    nv = model.nv
    fid = robot.frame_ids
    amp = rng.uniform(0.0, 0.04, nv)
    freq = rng.uniform(0.2, 1.5, nv)
    phase = rng.uniform(0, 2 * np.pi, nv)
    hand_amp = np.hstack([rng.uniform(-15, 15, (2, 3)), rng.uniform(-0.5, 0.5, (2, 3))]).reshape(12)
    com_amp = np.concatenate([rng.uniform(-20, 20, 3), rng.uniform(-5, 5, 3)])
    pose_amp = rng.uniform(-0.5, 0.5, nv - 6)
    eye = np.eye(nv)

    def projector(J, Minv):  # N = I − Jᵀ (J M⁻¹ Jᵀ)⁻¹ J M⁻¹, eq. (3)
        JMi = J @ Minv
        return eye - J.T @ np.linalg.solve(JMi @ J.T, JMi)

    out = []
    for k in range(n_steps):
        t = k * dt
        q = pin.integrate(model, robot.q0, amp * np.sin(2 * np.pi * freq * t + phase))
        M = pin.crba(model, data, q)
        Minv = np.linalg.inv(np.triu(M) + np.triu(M, 1).T)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = {
            key: pin.getFrameJacobian(model, data, fid[key], pin.LOCAL_WORLD_ALIGNED) for key in fid
        }
        J_bal = np.vstack([J["sole_l"], J["sole_r"]])  # (12, nv)
        J_int = np.vstack([J["hand_l"], J["hand_r"]])  # (12, nv)
        J_c = np.vstack([pin.jacobianCenterOfMass(model, data, q), J["hip"][3:]])  # (6, nv)
        g = pin.computeGeneralizedGravity(model, data, q)
        s_t = np.sin(2 * np.pi * 0.5 * t)
        W = np.empty((nv, 3))
        W[:, 0] = projector(J_bal, Minv) @ (J_int.T @ (hand_amp * s_t))
        W[:, 1] = projector(np.vstack([J_bal, J_int]), Minv) @ (J_c.T @ (com_amp * s_t))
        W[:, 2] = projector(np.vstack([J_bal, J_int, J_c]), Minv) @ np.concatenate(
            [np.zeros(6), pose_amp * np.cos(2 * np.pi * 0.7 * t)]
        )
        R_ws = np.stack([data.oMf[fid["sole_l"]].rotation, data.oMf[fid["sole_r"]].rotation])
        out.append(WrenchProblem(J_bal.T.copy(), W, g.copy(), R_ws))
    return out


def benchmark_qp(
    n_calls: int = 2000,
    seed: int = 0,
    model: str = "talos",
    configs: tuple[tuple[str, str], ...] = (
        ("clarabel", "cone"),
        ("clarabel", "pyramid"),
        ("daqp", "pyramid"),
    ),
) -> dict[str, dict[str, float]]:
    """Time :meth:`WrenchDistributionQP.solve` over ``n_calls`` steps of :func:`moving_problems`.

    Generating the problems is not timed; the first call (workspace setup) is excluded. Returns
    ``{"backend/friction": {"median_us", "p95_us", "max_us", "solve_median_us",
    "build_median_us", "iterations_median", "ok_fraction"}}``; total times are the whole
    ``solve()`` call (input checks, assembly, solver, certification).
    """
    robot = load_model(model)
    params = QPParams.from_robot(robot)
    problems = moving_problems(robot, n_calls + 1, seed)
    stats = {}
    for backend, friction in configs:
        qp = WrenchDistributionQP(params, backend=backend, friction=friction)
        qp.solve(problems[0])
        total, solve, build, iters, oks = [], [], [], [], 0
        for p in problems[1:]:
            t0 = time.perf_counter()
            r = qp.solve(p)
            total.append(time.perf_counter() - t0)
            solve.append(r.solve_time_s)
            build.append(r.build_time_s)
            iters.append(r.iterations)
            oks += r.ok
        total_us = np.array(total) * 1e6
        stats[f"{backend}/{friction}"] = {
            "median_us": float(np.median(total_us)),
            "p95_us": float(np.percentile(total_us, 95)),
            "max_us": float(total_us.max()),
            "solve_median_us": float(np.median(solve) * 1e6),
            "build_median_us": float(np.median(build) * 1e6),
            "iterations_median": float(np.median(iters)),
            "ok_fraction": oks / n_calls,
        }
    return stats
