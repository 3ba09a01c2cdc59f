"""The closed loop in C: the embedded step on MuJoCo's C API (``csrc/examples/hb_mujoco_loop.c``).

:func:`write_scenario` writes what the C program needs for one run of com-step or hand-load: the
plant's compiled MuJoCo model (MJB, bit for bit), the state mapping between Pinocchio and MuJoCo
(:class:`~hierbal_cli.sim.mujoco_plant.JointMap`), the initial state, the references at the
stance, the controller's parameters and variant (the hierarchy's ``index`` in the model's
structure), the experiment's timing and amplitude, and the bodies where the hand loads act (the
frames of the hand task, the first ``frame6d`` task) — plus the metrics of the same run in Python (the embedded step on
:class:`~hierbal_cli.sim.mujoco_plant.MujocoPlant`) for the C program to compare with.
:func:`run_c_loop` runs the program on such a scenario and returns its JSON.

The C program repeats the Python plant's calls exactly (``mj_step``, or ``mj_step1``, the loads
into ``xfrc_applied``, ``mj_step2``), so both runs give the same trajectory; its errors must agree
with the Python run's to within 1 %.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from ..control import Controller, get_hierarchy
from ..errors import SimulationError
from .closed_loop import SimOptions, run_simulation
from .experiments import experiment_tasks, get_experiment

MAGIC = 0x484D4A53  # "HMJS"
#: experiments the C loop knows (the others change references the C program does not model)
C_EXPERIMENTS = {"com-step": 0, "hand-load": 1}


def write_scenario(
    prefix: Path, robot, lib, experiment: str, hierarchy: str, duration: float | None = None
) -> dict:
    """Write ``<prefix>.mjb`` and ``<prefix>.bin`` for one C run; returns the Python run's summary."""
    from .mujoco_plant import MujocoPlant  # mujoco: only for this

    if experiment not in C_EXPERIMENTS:
        raise SimulationError(f"the C loop runs {', '.join(C_EXPERIMENTS)}, not {experiment!r}")
    exp = get_experiment(experiment)
    hand = experiment_tasks(robot.structure, experiment)[1]
    variant = get_hierarchy(robot.structure, hierarchy).index  # the library's variant
    duration = exp.duration if duration is None else float(duration)
    py = run_simulation(
        robot,
        experiment,
        hierarchy,
        SimOptions(plant="mujoco", backend="embedded", duration=duration),
        lib=lib,
    )
    plant = MujocoPlant(robot)
    plant.save_model(Path(prefix).with_suffix(".mjb"))
    ctrl = Controller(robot, hierarchy, lib=lib)
    refs = ctrl.references_at(robot.q0)
    ref0 = ctrl.pack_references(refs).copy()
    qpos0, qvel0 = plant.map.to_mujoco(robot.q0, np.zeros(robot.nv))
    ext = (  # hand-load: the hand task's frames (the first frame6d task)
        [plant.external_target(f) for f in hand.frames]
        if experiment == "hand-load" and hand is not None
        else []
    )
    amp = robot.config.experiments["com_step" if experiment == "com-step" else "hand_load"]
    scale = duration / exp.duration
    m = py.metrics
    with open(Path(prefix).with_suffix(".bin"), "wb") as fh:
        np.array(
            [
                MAGIC,
                robot.nq,
                robot.nv,
                robot.n,
                ref0.size,
                ctrl.params.size,
                variant,
                C_EXPERIMENTS[experiment],
                int(round(duration / 1e-3)),
                1,
                len(ext),
            ],
            dtype=np.int64,
        ).tofile(fh)
        np.array([1e-3, exp.t_start * scale, amp, 9.81], dtype=float).tofile(fh)
        np.asarray(plant.map.idx_q, dtype=np.int64).tofile(fh)
        np.asarray(plant.map.idx_v, dtype=np.int64).tofile(fh)
        np.array([b for b, _ in ext], dtype=np.int64).tofile(fh)
        np.array([p for _, p in ext], dtype=float).reshape(-1).tofile(fh)
        for a in (qpos0, qvel0, ref0, ctrl.params):
            np.asarray(a, dtype=float).tofile(fh)
        np.array(  # NaN for a metric the model has no task for
            [
                m.get("hand_pos_err_max", np.nan),
                m.get("com_pos_err_max", np.nan),
                m.get("com_pos_err_steady", np.nan),
                py.wall_time_s / py.sim_time_s,
            ],
            dtype=float,
        ).tofile(fh)
    return py.summary()


def run_c_loop(exe: Path, prefix: Path, tol: float = 0.01) -> dict:
    """Run the C closed loop on a scenario; its JSON: metrics, the Python run's, real-time factor."""
    proc = subprocess.run(
        [
            str(exe),
            str(Path(prefix).with_suffix(".mjb")),
            str(Path(prefix).with_suffix(".bin")),
            str(tol),
        ],
        capture_output=True,
        text=True,
        check=False,
        cwd=str(Path(prefix).parent),
    )
    try:
        out = json.loads(proc.stdout)
    except json.JSONDecodeError:
        raise SimulationError(
            f"the C loop {exe} failed: {proc.stderr.strip()[-300:] or proc.stdout[-300:]}"
        ) from None
    out["returncode"] = proc.returncode
    return out
