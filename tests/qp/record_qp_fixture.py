"""Record what the two-sole wrench-distribution QP answers, before the structure became data.

Run once, from the pre-redesign checkout (its ``hierbal_cli.qp`` takes ``R_ws`` and a
``ContactModel``), writing into this test folder::

    cd <old checkout> && . .venv/bin/activate && python <this checkout>/tests/qp/record_qp_fixture.py

It builds seeded :class:`WrenchProblem`s of Talos from the reference controller's core
(:meth:`ReferenceController.core`: ``Xi_bal``, ``W``, ``g``, ``R_ws``, ``F_bal^d``) at perturbed
stances, velocities and references of the three hierarchies, some with large task wrenches
(relaxed), some with a heavy load hung off the base (the CoM outside the support polygon:
infeasible, the recovery QP's case) and some with the default ``F_bal^d`` (None), and stores the
problems with the answers of every backend (``F_bal``, ``s``, ``tau``, ``status``, ``ok``) —
each problem solved by a fresh QP (``cold``) and all of them in order by one QP per backend
(``seq``: the hot start, the automatic cost scale and the fallback carried along) — and the
answers of the recovery QP on both backends. ``test_recorded_fixture.py`` checks that the
generic QP reproduces them for Talos's structure.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin

from hierbal_cli.control.reference import ReferenceController
from hierbal_cli.control.references import References
from hierbal_cli.control.rotations import rot_to_quat
from hierbal_cli.model import load_model
from hierbal_cli.qp import QPParams, RecoveryQP, WrenchDistributionQP, WrenchProblem

OUT = Path(__file__).resolve().parent / "fixtures" / "qp_two_soles.npz"
N_PROBLEMS = 300
SEED = 20261224
CONFIGS = (("clarabel", "cone"), ("clarabel", "pyramid"), ("daqp", "pyramid"))
HIERARCHIES = ("int-over-com", "com-over-int", "hro")


def references_at(robot, q) -> References:
    """References equal to the pose at ``q`` (Pinocchio's frame placements), zero velocities."""
    m = robot.model
    d = m.createData()
    pin.framesForwardKinematics(m, d, q)
    fid = robot.frame_ids
    hands = [d.oMf[fid[k]] for k in ("hand_l", "hand_r")]
    return References(
        hand_pos=np.array([h.translation for h in hands]),
        hand_quat=np.array([rot_to_quat(h.rotation) for h in hands]),
        com_pos=pin.centerOfMass(m, d, q).copy(),
        hip_quat=rot_to_quat(d.oMf[fid["hip"]].rotation),
        theta_d=np.array(q[7:], dtype=float),
    )


def heavy_gravity(robot, q, rng) -> np.ndarray:
    """g(q) with 20-60 kg hung 0.3-1 m off the base: the CoM leaves the support polygon."""
    heavy = pin.Model(robot.model)
    lever = rng.uniform(0.3, 1.0) * np.array([rng.choice([-1.0, 1.0]), rng.uniform(-1, 1), 0.0])
    heavy.inertias[1] = heavy.inertias[1] + pin.Inertia(
        rng.uniform(20.0, 60.0), lever, 0.01 * np.eye(3)
    )
    return pin.computeGeneralizedGravity(heavy, heavy.createData(), q).copy()


def make_problems(robot):
    """The seeded problems and their kind (0 nominal, 1 large wrenches, 2 heavy load)."""
    rng = np.random.default_rng(SEED)
    pin.seed(SEED)
    refcs = {h: ReferenceController(robot, h) for h in HIERARCHIES}
    nv = robot.nv
    problems, kinds, hier = [], [], []
    for k in range(N_PROBLEMS):
        h = HIERARCHIES[k % 3]
        kind = int(rng.choice(3, p=(0.7, 0.2, 0.1)))
        q = pin.integrate(robot.model, robot.q0, rng.uniform(0.02, 0.1) * rng.normal(size=nv))
        v = rng.uniform(0.0, 0.4) * rng.normal(size=nv)
        refs = references_at(
            robot, pin.integrate(robot.model, robot.q0, 0.05 * rng.normal(size=nv))
        )
        refs.com_pos = refs.com_pos + rng.uniform(-0.02, 0.02, 3)
        refs.hand_pos = refs.hand_pos + rng.uniform(-0.05, 0.05, (2, 3))
        if kind == 1:  # hand and CoM wrenches beyond what the soles and the arms can take
            refs.ff_int = rng.uniform(-1, 1, 12) * np.tile([300, 300, 300, 30, 30, 30], 2)
            refs.ff_c = rng.uniform(-1, 1, 6) * np.array([800, 800, 800, 150, 150, 150])
        c = refcs[h].core(q, v, refs)
        g = heavy_gravity(robot, q, rng) if kind == 2 else c["g"]
        F_d = None if rng.uniform() < 0.1 else c["F_bal_d"]
        problems.append(WrenchProblem(c["Xi_bal"], c["W"], g, c["R_ws"], F_d))
        kinds.append(kind)
        hier.append(HIERARCHIES.index(h))
    return problems, np.array(kinds), np.array(hier)


def answers(results) -> dict[str, np.ndarray]:
    return {
        "F_bal": np.array([r.F_bal for r in results]),
        "s": np.array([r.s for r in results]),
        "tau": np.array([r.tau for r in results]),
        "status": np.array([r.status for r in results]),
        "ok": np.array([r.ok for r in results]),
    }


def main() -> int:
    robot = load_model("talos")
    params = QPParams.from_robot(robot)
    problems, kinds, hier = make_problems(robot)
    out: dict[str, np.ndarray] = {
        "Xi_bal": np.array([p.Xi_bal for p in problems]),
        "W": np.array([p.W for p in problems]),
        "g": np.array([p.g for p in problems]),
        "R_ws": np.array([p.R_ws for p in problems]),
        "F_bal_d": np.array(
            [np.full(12, np.nan) if p.F_bal_d is None else p.F_bal_d for p in problems]
        ),
        "kind": kinds,
        "hierarchy": hier,
        "tau_max": params.tau_max,
        "mass": np.array(params.mass),
    }
    for backend, friction in CONFIGS:
        tag = f"{backend}_{friction}"
        cold = [WrenchDistributionQP(params, backend, friction).solve(p) for p in problems]
        qp = WrenchDistributionQP(params, backend, friction)
        seq = [qp.solve(p) for p in problems]
        for mode, res in (("cold", cold), ("seq", seq)):
            for key, a in answers(res).items():
                out[f"{tag}_{mode}_{key}"] = a
        print(
            tag,
            {
                s: int(np.sum(out[f"{tag}_cold_status"] == s))
                for s in set(out[f"{tag}_cold_status"])
            },
        )
    for backend in ("clarabel", "daqp"):
        rec = RecoveryQP(params, backend=backend)
        res = [rec.solve(p) for p in problems]
        out[f"recovery_{backend}_F_bal"] = np.array([r.F_bal for r in res])
        out[f"recovery_{backend}_s"] = np.array([r.s for r in res])
        out[f"recovery_{backend}_tau"] = np.array([r.tau for r in res])
        out[f"recovery_{backend}_ok"] = np.array([r.ok for r in res])
        out[f"recovery_{backend}_miss"] = np.array([r.miss for r in res])
        print("recovery", backend, int(sum(r.ok for r in res)), "ok")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(OUT, **out)
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
