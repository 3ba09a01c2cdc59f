"""Fixtures of the C tests (ctest), written by the Python reference controller.

``python tests/c/fixtures.py replay OUT.bin`` records the inputs of the embedded step (variant,
parameters, then per step q, v, ref) and the answers of the Python DAQP path (the same formulation
term by term, :class:`hierbal_cli.control.Controller` with ``backend="daqp"``): tau, F_bal, s
and the status. The C replay (``csrc/examples/hb_replay.c``) runs ``<m>_hb_step`` on the same
sequence, one fresh context per segment, and compares.

Segments, each with two tolerances relative to tau_max and m g (s absolute): one for the steps
whose QP answer has no soft constraint or recovery active (ok, bad_input, singular,
qp_fallback), one for the relaxed, saturated and recovered steps. On those the QP's weights
(1e-3 to 1e8) make its answer sensitive to the last bit of its data, and NumPy and the C step
assemble the same data with different summation orders (BLAS against loops): measured up to
2e-9 in closed loop.

* closed loops of com-step, hand-step, hand-sine and hand-load on the rigid plant for the three
  hierarchies, and hand-load with 5 kg (the arms saturate): 1e-9 / 1e-8;
* refused inputs (NaN/Inf, out of range, zero or non-unit quaternions) between valid steps,
  a forced singular hierarchy (cond_min = 1e-3), an infeasible contact model (the CoP rectangles
  ahead of the CoM: recovered) and torque limits below gravity (qp_fallback): 1e-9 / 1e-8;
* hostile states (random joint configurations and 0.2 m reference offsets, reaching every rung of
  the ladder): 1e-6 / 1e-4 — their QPs are degenerate (many active constraints at once) and
  DAQP 0.5 (C, the casadi wheel) and 0.11 (Python) solve them only to their own accuracy.

``python tests/c/fixtures.py states OUT.bin`` writes 2000 closed-loop states of hand-sine (the
moving state of ``hierbal bench``) for the C timing loop.

``python tests/c/fixtures.py mujoco PREFIX --experiment E`` writes the MuJoCo model and the
scenario of the C closed loop (:func:`hierbal_cli.sim.c_loop.write_scenario`), with the metrics
of the same run in Python.

Binary format (little endian): int64 header fields, then float64 arrays, as written below.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

MAGIC_REPLAY = 0x48425250  # "HBRP"


def _closed_loop(
    robot, lib, hierarchy: str, experiment: str, duration: float, load: float | None = None
):
    """States and Python-DAQP answers of a closed loop on the rigid plant."""
    from hierbal_cli.control import Controller
    from hierbal_cli.sim import Profile, RigidContactPlant, get_experiment

    ctrl = Controller(robot, hierarchy, backend="daqp", lib=lib)
    plant = RigidContactPlant(robot)
    plant.reset(robot.q0)
    refs0 = ctrl.references_at(robot.q0)
    prof = Profile(get_experiment(experiment), robot, refs0, duration=duration)
    if load is not None:
        prof.amp["hand_load"] = load
    refs = refs0.copy()
    rows = []
    for k in range(int(round(duration / 1e-3))):
        t = k * 1e-3
        prof.references(t, refs)
        q, v = plant.q, plant.v
        res = ctrl.step(q, v, refs)
        rows.append((q, v, ctrl.pack_references(refs).copy(), res))
        plant.step(res.tau, prof.external(t))
    return ctrl, rows


def _replay_steps(ctrl, states):
    """Run the Python-DAQP controller on given (q, v, ref buffer) states in order."""
    refs = ctrl.references_at(ctrl.robot.q0)
    refs.F_bal_d_default = False  # the buffers carry their own F_bal^d
    rows = []
    for q, v, ref in states:
        refs.buffer[:] = ref
        rows.append((q, v, ref.copy(), ctrl.step(q, v, refs)))
    return rows


def _bad_inputs(robot, ctrl):
    """Valid steps at the stance interleaved with every class of refused input."""
    q0, v0 = robot.q0.copy(), np.zeros(robot.nv)
    ref0 = ctrl.pack_references(ctrl.references_at(q0)).copy()
    lay = ctrl.lib.contract.offsets["ref"]
    cases = []

    def q_with(i, x, scale_quat=1.0):
        q = q0.copy()
        if i is not None:
            q[i] = x
        q[3:7] *= scale_quat
        return q

    def ref_with(field, i, x, scale=None):
        r = ref0.copy()
        off, size = lay[field]
        if scale is not None:
            r[off : off + size] *= scale
        else:
            r[off + i] = x
        return r

    bad = [
        (q_with(7, np.nan), v0, ref0),
        (q0, np.full(robot.nv, np.inf), ref0),
        (q0, v0, ref_with("com_pos", 2, np.nan)),
        (q_with(0, 1e160), v0, ref0),
        (q_with(3, 1e160), v0, ref0),
        (q0, np.full(robot.nv, 1e308), ref0),
        (q_with(10, 500.0), v0, ref0),
        (q0, v0, ref_with("com_ff", 0, 1e9)),
        (q_with(None, 0, scale_quat=0.0), v0, ref0),  # zero base quaternion
        (q_with(None, 0, scale_quat=1.1), v0, ref0),  # |quat| = 1.1: refused
        (q_with(None, 0, scale_quat=1 + 5e-4), v0, ref0),  # within the tolerance: normalised
        (q0, v0, ref_with("com_quat", 0, 0, scale=0.0)),  # zero reference quaternion
        (q0, v0, ref_with("interaction_quat", 3, 2.0)),  # non-unit reference quaternion
    ]
    for b in bad:
        cases.append((q0, v0, ref0))
        cases.append(b)
    return cases


def _hostile(robot, n: int, seed: int):
    import pinocchio as pin

    pin.seed(seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = pin.integrate(
            robot.model, robot.q0, rng.normal(scale=[0.05] * 3 + [0.3] * 3 + [0.4] * robot.n)
        )
        v = rng.normal(scale=0.5, size=robot.nv)
        out.append((q, v, rng))
    return out


def replay_segments(robot, lib):
    """Yield (name, variant, params, tolerance, rows) for every segment of the replay fixture."""
    from hierbal_cli.control import Controller
    from hierbal_cli.qp import QPParams

    for h in ("int-over-com", "com-over-int", "hro"):
        for exp, dur in (
            ("com-step", 0.6),
            ("hand-step", 1.0),
            ("hand-sine", 1.0),
            ("hand-load", 0.8),
        ):
            ctrl, rows = _closed_loop(robot, lib, h, exp, dur)
            yield f"{exp}/{h}", ctrl.hierarchy.index, ctrl.params.copy(), (1e-9, 1e-8), rows
    ctrl, rows = _closed_loop(robot, lib, "int-over-com", "hand-load", 1.0, load=5.0)
    yield "hand-load 5 kg/int-over-com", 0, ctrl.params.copy(), (1e-9, 1e-8), rows

    ctrl = Controller(robot, "com-over-int", backend="daqp", lib=lib)
    yield (
        "refused inputs/com-over-int",
        1,
        ctrl.params.copy(),
        (1e-9, 1e-8),
        _replay_steps(ctrl, _bad_inputs(robot, ctrl)),
    )
    ctrl = Controller(robot, "int-over-com", backend="daqp", lib=lib, cond_min=1e-3)
    ref0 = ctrl.pack_references(ctrl.references_at(robot.q0)).copy()
    yield (
        "singular (cond_min 1e-3)/int-over-com",
        0,
        ctrl.params.copy(),
        (1e-9, 1e-8),
        _replay_steps(ctrl, [(robot.q0, np.zeros(robot.nv), ref0)] * 20),
    )
    p = QPParams.from_robot(robot)
    # CoP rectangles ahead of the CoM (x 0.018 m at the stance): eq. (15) cannot hold it. (An f_min
    # above m g / 2 would do as well, but the parameter checks refuse it.)
    ctrl = Controller(
        robot,
        "int-over-com",
        backend="daqp",
        lib=lib,
        qp_params=replace(p, contacts=tuple(replace(c, cop_x=(0.06, 0.10)) for c in p.contacts)),
    )
    yield (
        "infeasible contact model (recovered)/int-over-com",
        0,
        ctrl.params.copy(),
        (1e-9, 1e-8),
        _replay_steps(ctrl, [(robot.q0, np.zeros(robot.nv), ref0)] * 20),
    )
    ctrl = Controller(
        robot,
        "int-over-com",
        backend="daqp",
        lib=lib,
        qp_params=replace(p, tau_max=np.ones(robot.n)),
    )
    yield (
        "torque limits below gravity (qp_fallback)/int-over-com",
        0,
        ctrl.params.copy(),
        (1e-9, 1e-8),
        _replay_steps(ctrl, [(robot.q0, np.zeros(robot.nv), ref0)] * 20),
    )

    for h, seed in (("int-over-com", 3), ("com-over-int", 4), ("hro", 5)):
        ctrl = Controller(robot, h, backend="daqp", lib=lib)
        states = []
        for q, v, rng in _hostile(robot, 120, seed):
            refs = ctrl.references_at(robot.q0)
            refs.com_pos += rng.normal(scale=0.1, size=3)
            refs.interaction_pos += rng.normal(scale=0.2, size=(2, 3))
            states.append((q, v, ctrl.pack_references(refs).copy()))
        yield (
            f"hostile/{h}",
            ctrl.hierarchy.index,
            ctrl.params.copy(),
            (1e-6, 1e-4),
            _replay_steps(ctrl, states),
        )


def write_replay(path: Path, robot, lib) -> dict:
    codes = lib.contract.status_codes
    counts: dict[str, int] = {}
    segs = list(replay_segments(robot, lib))
    with open(path, "wb") as fh:
        np.array(
            [
                MAGIC_REPLAY,
                robot.nq,
                robot.nv,
                lib.layouts["ref"]["size"],
                lib.layouts["params"]["size"],
                len(segs),
            ],
            dtype=np.int64,
        ).tofile(fh)
        for name, variant, params, tol, rows in segs:
            label = name.encode()[:63].ljust(64, b"\0")
            fh.write(label)
            np.array([variant, len(rows)], dtype=np.int64).tofile(fh)
            np.array(tol, dtype=float).tofile(fh)
            np.asarray(params, dtype=float).tofile(fh)
            for q, v, ref, res in rows:
                counts[res.status] = counts.get(res.status, 0) + 1
                for a in (q, v, ref, res.tau, res.F_bal, res.s):
                    np.asarray(a, dtype=float).tofile(fh)
                np.array([codes[res.status]], dtype=float).tofile(fh)
    return counts


def write_states(path: Path, robot, lib, n: int = 2000) -> None:
    """The moving state of ``hierbal bench`` for the C timing loop."""
    from hierbal_cli.perf.bench import moving_states, write_states_file

    write_states_file(path, robot, lib, moving_states(robot, lib, n))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("replay", "states", "mujoco"))
    ap.add_argument("out", type=Path)
    ap.add_argument("--model", default="talos")
    ap.add_argument("--experiment", default="com-step")
    ap.add_argument("--hierarchy", default="int-over-com")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from hierbal_cli.model import load_model
    from hierbal_cli.runtime import GeneratedLibrary

    robot = load_model(args.model)
    lib = GeneratedLibrary(robot)
    if args.kind == "replay":
        counts = write_replay(args.out, robot, lib)
        print(f"replay fixture {args.out}: statuses {counts}")
    elif args.kind == "states":
        write_states(args.out, robot, lib)
        print(f"states {args.out}")
    else:
        from hierbal_cli.sim.c_loop import write_scenario

        summary = write_scenario(args.out, robot, lib, args.experiment, args.hierarchy)
        print(
            f"scenario {args.out}: python run {summary['realtime_factor']:.2f}x real time, metrics "
            f"{ {k: v for k, v in summary['metrics'].items() if k.endswith(('_max', '_steady'))} }"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
