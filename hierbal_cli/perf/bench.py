"""Benchmarks: generated C (through ctypes) beside Pinocchio + NumPy, in the same run.

Each row times one quantity over many calls on a moving state (a smooth trajectory through
configurations around the stance), reporting the median and the 95th percentile in µs.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy.linalg as sla

from hierbal_cli.base.paths import project_root
from hierbal_cli.base.structure import surface_frame
from hierbal_codegen import run_codegen

from ..control import Controller
from ..control.reference import ReferenceController
from ..io.recording import load_visual, write_rrd
from ..qp import WrenchDistributionQP, WrenchProblem
from ..sim import Profile, RigidContactPlant, SimOptions, get_experiment, run_simulation
from ..sim.c_loop import run_c_loop, write_scenario


@dataclass
class Row:
    """One benchmark row: timings in µs (median, p95, p99, max) beside an optional reference."""

    name: str
    median_us: float
    p95_us: float
    reference_median_us: float | None = None
    reference_p95_us: float | None = None
    note: str = ""
    p99_us: float | None = None
    max_us: float | None = None
    extra: dict | None = None

    def as_dict(self) -> dict:
        d = {"name": self.name, "median_us": self.median_us, "p95_us": self.p95_us}
        if self.p99_us is not None:
            d["p99_us"], d["max_us"] = self.p99_us, self.max_us
        if self.reference_median_us is not None:
            d["reference_median_us"] = self.reference_median_us
            d["reference_p95_us"] = self.reference_p95_us
            d["speedup"] = self.reference_median_us / self.median_us
        if self.note:
            d["note"] = self.note
        if self.extra:
            d.update(self.extra)
        return d


@dataclass(frozen=True)
class Timing:
    """Statistics of a timed call, µs."""

    median: float
    p95: float
    p99: float
    max: float


def time_calls(fn, args_seq: list[tuple], n_calls: int, warmup: int = 50) -> Timing:
    """Median, p95, p99 and max wall time [µs] of ``fn(*args)`` cycling through ``args_seq``."""
    k = len(args_seq)
    for i in range(warmup):
        fn(*args_seq[i % k])
    ts = np.empty(n_calls)
    clock = time.perf_counter_ns
    for i in range(n_calls):
        a = args_seq[i % k]
        t0 = clock()
        fn(*a)
        ts[i] = clock() - t0
    ts *= 1e-3
    return Timing(
        float(np.median(ts)),
        float(np.percentile(ts, 95)),
        float(np.percentile(ts, 99)),
        float(ts.max()),
    )


def row(name: str, t: Timing, ref: Timing | None = None, note: str = "") -> Row:
    """A bench row of ``t``, with the reference and the speed-up when ``ref`` is given."""
    return Row(
        name,
        t.median,
        t.p95,
        None if ref is None else ref.median,
        None if ref is None else ref.p95,
        note,
        t.p99,
        t.max,
    )


def trajectory(
    robot, n: int = 200, amplitude: float = 0.2, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """A smooth periodic trajectory (q_k, v_k) around the stance: each joint a sine of its own
    frequency and phase (seeded)."""
    rng = np.random.default_rng(seed)
    nv = robot.nv
    freq = rng.uniform(0.5, 2.0, nv)
    phase = rng.uniform(0, 2 * np.pi, nv)
    amp = amplitude * rng.uniform(0.3, 1.0, nv)
    amp[:6] *= 0.2
    qs, vs = [], []
    for k in range(n):
        t = k / n
        dq = amp * np.sin(2 * np.pi * freq * t + phase)
        qs.append(pin.integrate(robot.model, robot.q0, dq))
        vs.append(amp * 2 * np.pi * freq * np.cos(2 * np.pi * freq * t + phase))
    return np.array(qs), np.array(vs)


class PinocchioReference:
    """The same quantities computed with Pinocchio + NumPy (the reference implementation), over
    the model's structure: its contacts' and tasks' frames, its hierarchies' levels."""

    def __init__(self, robot):
        self.pin = pin
        self.robot = robot
        self.st = robot.structure
        self.model = robot.model
        self.data = robot.model.createData()
        self.fids = {k: robot.frame_ids[k] for k in self.st.frame_keys}

    def mass_matrix(self, q):
        M = self.pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    def gravity(self, q):
        return self.pin.computeGeneralizedGravity(self.model, self.data, q)

    def com(self, q):
        c = self.pin.centerOfMass(self.model, self.data, q)
        return c, self.pin.jacobianCenterOfMass(self.model, self.data, q)

    def task_jacobians(self, q):
        """(J_bal, J_t) as the generated ``task_jacobians``: the contacts' rows (a sole 6, a point
        the 3 linear), then each non-posture task's rows in declaration order."""
        pin, m, d = self.pin, self.model, self.data
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)

        def J(key):
            return pin.getFrameJacobian(m, d, self.fids[key], pin.LOCAL_WORLD_ALIGNED)

        J_bal = np.vstack([J(c.name) if c.dim == 6 else J(c.name)[:3] for c in self.st.contacts])
        rows = []
        for t in self.st.tasks:
            if t.type == "frame6d":
                rows += [J(k) for k in t.keys]
            elif t.type == "position3d":
                rows += [J(k)[:3] for k in t.keys]
            elif t.type == "orientation3d":
                rows += [J(k)[3:] for k in t.keys]
            elif t.type == "com_frame":
                rows += [pin.jacobianCenterOfMass(m, d, q, False), J(t.keys[0])[3:]]
        return J_bal, np.vstack(rows) if rows else np.zeros((0, m.nv))

    def projectors(self, q, hierarchy: str | None = None):
        """M, Jacobians, CoM and N_2..N_r (eq. 3, one per level of ``hierarchy``, default the
        model's first projected one) with NumPy linear algebra."""
        h = (
            self.st.hierarchy(hierarchy)
            if hierarchy
            else next(x for x in self.st.hierarchies if x.projected)
        )
        M = self.mass_matrix(q)
        J_bal, J_t = self.task_jacobians(q)
        sl = self.st.task_row_slices()
        levels = [J_bal] + [
            np.vstack([J_t[sl[t]] for t in sorted(lvl, key=self.st.task_index)])
            for lvl in h.levels[:-1]
        ]
        A = np.vstack(levels)
        cf = sla.cho_factor(M)
        AMi = sla.cho_solve(cf, A.T).T  # A M^-1
        G = AMi @ A.T
        out = []
        k = 0
        I = np.eye(M.shape[0])
        for Jl in levels:
            k += Jl.shape[0]
            X = np.linalg.solve(G[:k, :k], AMi[:k])
            out.append(I - A[:k].T @ X)
        return out


def bench_model(robot, lib, n_calls: int = 2000, seed: int = 0) -> list[Row]:
    """Rows for the generated model terms and the projectors of each projected hierarchy of the
    model (``model_and_projectors_<hierarchy>``), and the analysis' whole hierarchy of the first
    (``hierarchy_<hierarchy>``)."""
    qs, vs = trajectory(robot, seed=seed)
    ref = PinocchioReference(robot)
    args = [(q,) for q in qs]
    rows = []
    pairs = [
        ("mass_matrix", lib.mass_matrix, ref.mass_matrix),
        ("gravity", lib.gravity, ref.gravity),
        ("com", lib.com, ref.com),
        ("task_jacobians", lib.task_jacobians, ref.task_jacobians),
    ]
    for name, f_gen, f_ref in pairs:
        rows.append(row(name, time_calls(f_gen, args, n_calls), time_calls(f_ref, args, n_calls)))
    qv = [(q, v) for q, v in zip(qs, vs)]
    rows.append(
        row(
            "nonlinear_effects",
            time_calls(lib.nonlinear_effects, qv, n_calls),
            time_calls(
                lambda q, v: ref.pin.nonLinearEffects(ref.model, ref.data, q, v), qv, n_calls
            ),
        )
    )
    projected = [h for h in robot.structure.hierarchies if h.projected]
    for h in projected:
        which = tuple(f"N{k + 2}" for k in range(len(h.levels)))

        def f(q, name=h.name, which=which):
            return lib.hierarchy(q, name, which=which)

        rows.append(
            row(
                f"model_and_projectors_{h.c_name}",
                time_calls(f, args, n_calls),
                time_calls(lambda q, name=h.name: ref.projectors(q, name), args, n_calls),
                f"M + Jacobians + CoM + N_2..N_{len(h.levels) + 1} in one call",
            )
        )
    if projected:
        h = projected[0]
        rows.append(
            row(
                f"hierarchy_{h.c_name}",
                time_calls(lambda q: lib.hierarchy(q, h.name), args, max(200, n_calls // 4)),
                note="N_i, Z, Jbar, Lambda (analysis only)",
            )
        )
    return rows


# --------------------------------------------------------------------------- the controller step


def bench_experiment(robot) -> str:
    """The experiment the bench moves the robot with: ``hand-sine`` (the hands move all the time)
    for a model with a ``frame6d`` task, else ``com-rotation``."""
    return (
        "hand-sine" if any(t.type == "frame6d" for t in robot.structure.tasks) else "com-rotation"
    )


def moving_states(robot, lib, n: int = 2000, hierarchy: str | None = None) -> list[tuple]:
    """A closed-loop moving state: ``n`` steps of :func:`bench_experiment` compressed to ``n`` ms
    (``hierarchy``, default the model's first; the Python DAQP path, rigid plant), as
    ``(q, v, References)``."""
    ctrl = Controller(
        robot, hierarchy or robot.structure.hierarchy_names[0], backend="daqp", lib=lib
    )
    plant = RigidContactPlant(robot)
    plant.reset(robot.q0)
    refs0 = ctrl.references_at(robot.q0)
    profile = Profile(get_experiment(bench_experiment(robot)), robot, refs0, duration=n * 1e-3)
    refs = refs0.copy()
    states = []
    for k in range(n):
        profile.references(k * 1e-3, refs)
        q, v = plant.q, plant.v
        res = ctrl.step(q, v, refs)
        ctrl.pack_references(refs)  # fills the default F_bal^d into the buffer
        states.append((q, v, refs.copy()))
        plant.step(res.tau)
    return states


#: Header tag of a states file for the C timing loop (``csrc/examples/hb_bench.c``).
STATES_MAGIC = 0x48425354


def write_states_file(path, robot, lib, states) -> None:
    """The states as the C timing loop reads them: an int64 header, then (q, v, ref) rows."""
    with open(path, "wb") as fh:
        np.array(
            [STATES_MAGIC, robot.nq, robot.nv, lib.layouts["ref"]["size"], len(states), 0],
            dtype=np.int64,
        ).tofile(fh)
        for q, v, refs in states:
            for a in (q, v, refs.buffer):
                np.asarray(a, dtype=float).tofile(fh)


def bench_embedded_c(robot, lib, ws, states, n_calls: int = 20000) -> list[Row]:
    """Rows ``embedded_step_c[_<hierarchy>]``: the C timing loop (``hb_bench``, built with the
    library) over the moving state — no Python in the loop — with its heap-allocation count, for
    each of the model's hierarchies (the library's variant index; no suffix for the first)."""
    exe = ws.build / "csrc" / "examples" / "hb_bench"
    if not exe.is_file():
        return [
            Row(
                "embedded_step_c",
                float("nan"),
                float("nan"),
                note=f"{exe} not built: run `hierbal codegen --model {robot.config.rebuild_arg}`",
            )
        ]
    rows = []
    with tempfile.TemporaryDirectory(prefix="hierbal-bench-") as tmp:
        path = Path(tmp) / "states.bin"
        write_states_file(path, robot, lib, states)
        for h in robot.structure.hierarchies:
            suffix = "" if h.index == 0 else f"_{h.c_name}"
            proc = subprocess.run(
                [str(exe), str(path), str(max(10000, n_calls)), str(h.index)],
                capture_output=True,
                text=True,
                check=False,
                cwd=tmp,
            )
            try:
                r = json.loads(proc.stdout)
            except json.JSONDecodeError:
                rows.append(
                    Row(
                        f"embedded_step_c{suffix}",
                        float("nan"),
                        float("nan"),
                        note=f"hb_bench failed: {proc.stderr.strip()[-200:]}",
                    )
                )
                continue
            t = Timing(r["median_us"], r["p95_us"], r["p99_us"], r["max_us"])
            rows.append(
                Row(
                    f"embedded_step_c{suffix}",
                    t.median,
                    t.p95,
                    note=(f"C loop, {r['calls']} calls, heap allocations {r['heap_allocations']}"),
                    p99_us=t.p99,
                    max_us=t.max,
                    extra={
                        "heap_allocations": r["heap_allocations"],
                        "heap_allocations_per_step": r["heap_allocations"] / r["calls"],
                        "statuses": r["statuses"],
                    },
                )
            )
    return rows


def timing_of(ts) -> Timing:
    """Median, p95, p99 and max of samples ``ts`` [µs]."""
    ts = np.asarray(ts, dtype=float)
    return Timing(
        float(np.median(ts)),
        float(np.percentile(ts, 95)),
        float(np.percentile(ts, 99)),
        float(ts.max()),
    )


#: What each stage row of the embedded step times (the step's own clock, ``t_us``).
STAGE_NOTES = {
    "terms": "model terms: M, g, frames, Jacobians, CoM",
    "tasks": "task wrenches of eq. (7)",
    "hierarchy": "factorisation and projections of eq. (10)",
    "qp": "every QP solve of the ladder (eqs. 11-16)",
    "ladder": "the rest of the step: certificate, ladder, torques (total - the stages)",
    "total": "the whole step inside the library",
}


def bench_stages(ctrl, states, n_calls: int = 2000, warmup: int = 50) -> list[Row]:
    """Rows ``embedded_stage_<stage>``: the embedded step's own timing of its stages
    (:attr:`StepResult.stage_us`, the contract's ``timing_stages``) over ``n_calls`` steps on the
    moving state, and ``embedded_stage_ladder`` = total − the other stages (the certificate and
    the degradation ladder around the QP)."""
    k = len(states)
    for i in range(warmup):
        ctrl.step(*states[i % k])
    samples: dict[str, list[float]] = {}
    for i in range(n_calls):
        stage_us = ctrl.step(*states[i % k]).stage_us or {}
        for name, us in stage_us.items():
            samples.setdefault(name, []).append(float(us))
    if "total" not in samples:
        return []
    total = np.asarray(samples["total"])
    parts = [name for name in samples if name != "total"]
    ladder = total - sum((np.asarray(samples[name]) for name in parts), np.zeros_like(total))
    stages = {**{name: samples[name] for name in parts}, "ladder": ladder, "total": total}
    return [
        row(
            f"embedded_stage_{name}",
            timing_of(ts),
            note=f"{STAGE_NOTES.get(name, name)} ({ctrl.hierarchy.name}, the step's own clock)",
        )
        for name, ts in stages.items()
    ]


def _problems(ctrl, robot, states) -> list[tuple]:
    """The wrench-distribution problems of the states, as the controller's core poses them: the
    contacts' rotations from the core's frames (a sole's own frame, a point's fixed surface
    frame of its normal)."""
    st, sl, nv = ctrl.structure, ctrl._sl, robot.nv
    nfr = len(st.frames)
    fixed = {i: np.array(surface_frame(c.normal)) for i, c in enumerate(st.contacts) if c.dim == 3}
    problems = []
    for q, v, r in states:
        _, out = ctrl.core(q, v, r)
        Rf = out[sl["R_frames"]].reshape((3, 3 * nfr), order="F")
        R_c = np.array([fixed.get(i, Rf[:, 3 * i : 3 * i + 3]) for i in range(st.n_contacts)])
        problems.append(
            (
                WrenchProblem(
                    out[sl["Xi_bal"]].reshape((nv, st.n_force), order="F").copy(),
                    out[sl["W"]].reshape((nv, st.n_tasks), order="F").copy(),
                    out[sl["g"]].copy(),
                    R_c,
                    out[sl["F_bal_d"]].copy(),
                ),
            )
        )
    return problems


def bench_controller(
    robot, lib, ws, n_calls: int = 2000, hierarchy: str | None = None
) -> list[Row]:
    """Rows ``controller_core``, ``qp_clarabel``, ``qp_daqp``, ``controller_step_clarabel``,
    ``controller_step_daqp``, ``controller_step_embedded`` (one ctypes call), the embedded step's
    stages (``embedded_stage_*``) and the C loop, on a closed-loop moving state with
    ``hierarchy`` (default the model's first), beside the Pinocchio + NumPy reference where there
    is one."""
    hierarchy = hierarchy or robot.structure.hierarchy_names[0]
    states = moving_states(robot, lib, hierarchy=hierarchy)
    c_cl = Controller(robot, hierarchy, backend="clarabel", lib=lib)
    ref_impl = ReferenceController(robot, hierarchy)
    n_ref = max(500, n_calls // 4)
    rows = [
        row(
            "controller_core",
            time_calls(c_cl.core, states, n_calls),
            time_calls(ref_impl.core, states, n_ref),
            "task wrenches + projected columns, no QP",
        )
    ]
    problems = _problems(c_cl, robot, states)
    for backend, note in (("clarabel", "exact friction cone"), ("daqp", "pyramid, hot-started")):
        qp = WrenchDistributionQP(c_cl.qp_params, backend=backend)
        rows.append(row(f"qp_{backend}", time_calls(qp.solve, problems, n_calls), note=note))
    qp_dq = WrenchDistributionQP(c_cl.qp_params, backend="daqp")
    rows.append(
        row(
            "controller_step_clarabel",
            time_calls(c_cl.step, states, n_calls),
            time_calls(ref_impl.step, states, n_ref),
            "whole step, clarabel (reference: Pinocchio+NumPy+clarabel)",
        )
    )
    c_dq = Controller(robot, hierarchy, backend="daqp", lib=lib)
    rows.append(
        row(
            "controller_step_daqp",
            time_calls(c_dq.step, states, n_calls),
            time_calls(lambda q, v, r: ref_impl.step(q, v, r, qp=qp_dq), states, n_ref),
            "whole step, daqp in Python",
        )
    )
    c_em = Controller(robot, hierarchy, backend="embedded", lib=lib)
    rows.append(
        row(
            "controller_step_embedded",
            time_calls(c_em.step, states, n_calls),
            time_calls(c_dq.step, states, n_ref),
            "whole step in C through one ctypes call (reference: controller_step_daqp)",
        )
    )
    c_em.reset()
    rows += bench_stages(c_em, states, n_calls)
    rows += bench_embedded_c(robot, lib, ws, states, max(10000, 5 * n_calls))
    return rows


def bench_build(robot) -> list[Row]:
    """Cold codegen + build in a scratch copy of the project, then a warm (no-change) run."""
    with tempfile.TemporaryDirectory(prefix="hierbal-bench-") as tmp:
        root = Path(tmp)
        src = project_root()
        shutil.copytree(src / "csrc", root / "csrc")
        shutil.copy2(src / "CMakeLists.txt", root / "CMakeLists.txt")
        gen, bld = root / "generated" / robot.name, root / "build" / robot.name
        t0 = time.perf_counter()
        cold = run_codegen(robot, gen, bld, root, force=True)
        t_cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        warm = run_codegen(robot, gen, bld, root)
        t_warm = time.perf_counter() - t0
    note_cold = f"codegen {cold['codegen_s']:.1f} s + build {cold['build']['total_s']:.1f} s"
    note_warm = f"regenerated={warm['generated']}, rebuilt={warm['built']}"
    return [
        Row("codegen_build_cold", t_cold * 1e6, t_cold * 1e6, note=note_cold),
        Row("codegen_build_warm", t_warm * 1e6, t_warm * 1e6, note=note_warm),
    ]


def bench_simulation(
    robot,
    lib,
    runs: int = 5,
    duration: float = 4.0,
    record: bool = True,
    hierarchy: str | None = None,
) -> list[Row]:
    """Wall time per simulated second of the closed loop (controller + plant + recording), median
    and max of ``runs`` runs of :func:`bench_experiment` (``hierarchy``, default the model's
    first), for every backend and both plants. The MuJoCo rows carry the rigid plant's figure as
    their reference."""
    hierarchy = hierarchy or robot.structure.hierarchy_names[0]
    experiment = bench_experiment(robot)
    visual = None
    if record:
        visual = load_visual(robot)
    rows: list[Row] = []
    rigid: dict[str, tuple[float, float]] = {}  # backend -> the rigid plant's (median, max)
    with tempfile.TemporaryDirectory(prefix="hierbal-bench-") as tmp:
        if record:  # the first recording of a process pays Rerun's start-up (~0.4 s): not timed
            warm = run_simulation(
                robot,
                experiment,
                hierarchy,
                SimOptions(backend="daqp", duration=0.1),
                lib=lib,
            )
            write_rrd(os.path.join(tmp, "warm.rrd"), robot, [warm], visual=visual)
        for plant in ("rigid", "mujoco"):
            for backend in ("clarabel", "daqp", "embedded"):
                walls = []
                for _ in range(runs):
                    t0 = time.perf_counter()
                    res = run_simulation(
                        robot,
                        experiment,
                        hierarchy,
                        SimOptions(plant=plant, backend=backend, duration=duration),
                        lib=lib,
                    )
                    if record:
                        write_rrd(os.path.join(tmp, "bench.rrd"), robot, [res], visual=visual)
                    walls.append((time.perf_counter() - t0) / res.sim_time_s)
                med, worst = float(np.median(walls)), float(np.max(walls))
                ref = rigid.get(backend) if plant == "mujoco" else None
                if plant == "rigid":
                    rigid[backend] = (med, worst)
                rows.append(
                    Row(
                        f"sim_{plant}_{backend}_wall_per_sim_s",
                        med * 1e6,
                        worst * 1e6,
                        None if ref is None else ref[0] * 1e6,
                        None if ref is None else ref[1] * 1e6,
                        f"{1.0 / med:.2f}x real time (median of {runs}; p95 column = slowest run)"
                        + (", recording on" if record else ""),
                    )
                )
    return rows


def bench_c_loop(robot, lib, ws, runs: int = 3, hierarchy: str | None = None) -> list[Row]:
    """Row ``sim_c_mujoco_realtime_factor``: the closed loop in C (``hb_mujoco_loop``: the embedded
    step on MuJoCo's C API) on com-step and (for a model with a ``frame6d`` task) hand-load with
    ``hierarchy`` (default the model's first), wall time per simulated second over ``runs`` runs
    each; the Python closed loop on the same plant is the reference."""
    hierarchy = hierarchy or robot.structure.hierarchy_names[0]
    hands = any(t.type == "frame6d" for t in robot.structure.tasks)
    experiments = ("com-step", "hand-load") if hands else ("com-step",)
    exe = ws.build / "csrc" / "examples" / "hb_mujoco_loop"
    if not exe.is_file():
        return [
            Row(
                "sim_c_mujoco_realtime_factor",
                float("nan"),
                float("nan"),
                note=f"{exe} not built (MuJoCo's C library not found at configure time)",
            )
        ]
    walls, py_walls, rts = [], [], []
    with tempfile.TemporaryDirectory(prefix="hierbal-bench-") as tmp:
        for exp in experiments:
            prefix = Path(tmp) / exp
            write_scenario(prefix, robot, lib, exp, hierarchy)
            for _ in range(runs):
                r = run_c_loop(exe, prefix)
                rts.append(r["realtime_factor"])
                walls.append(1.0 / r["realtime_factor"])
                py_walls.append(1.0 / r["python_realtime_factor"])
    med, worst = float(np.median(walls)), float(np.max(walls))
    return [
        Row(
            "sim_c_mujoco_realtime_factor",
            med * 1e6,
            worst * 1e6,
            float(np.median(py_walls)) * 1e6,
            float(np.max(py_walls)) * 1e6,
            f"{1.0 / med:.1f}x real time in C (median of {len(walls)} runs, {' and '.join(experiments)}; reference: "
            f"the Python closed loop with the embedded step, {1.0 / np.median(py_walls):.1f}x)",
            extra={"realtime_factor": 1.0 / med, "realtime_factors": rts},
        )
    ]
