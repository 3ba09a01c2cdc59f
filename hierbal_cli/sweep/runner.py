"""One task, run: the closed loop of a :class:`~hierbal_cli.sweep.tasks.Task` and its row of
metrics.

A :class:`TaskRunner` holds what every run of a process shares — the model and its generated
library, loaded once — and turns a task into one row (:meth:`TaskRunner.run`): the task's
parameters, the outcome (fell, time and reason of the fall, an error of the plant), the error
maxima, the step counts per status, the contact margins of the measured sole wrenches, the wall
time, and where it ran. The same runner serves the Dask workers, the in-process benchmark loop and
the re-simulation of the worst case.
"""

from __future__ import annotations

import math
import os
import socket
import time
from typing import Any

import numpy as np
import pinocchio as pin

from hierbal_cli.base.contract import STATUS_CODES

from .. import __version__
from ..control import Controller
from ..errors import HierbalError, SweepError
from ..model import load_model, workspace
from ..runtime import GeneratedLibrary
from ..sim import SimOptions, run_simulation
from ..sim.closed_loop import scaled_gains
from .tasks import BisectState, Chain, Task

#: Error maxima of a run kept in its row (from :func:`hierbal_cli.sim.metrics`).
ERROR_METRICS = (
    "hand_pos_err_max",
    "hand_rot_err_max",
    "com_pos_err_max",
    "com_rot_err_max",
    "com_pos_err_steady",
)
#: N, a sole carrying less has no CoP and friction margin (MuJoCo's lift-off force).
LOADED = 1.0
#: Every n-th step of a run at which the soles' slide is evaluated (10 ms at 1 kHz).
SLIDE_DECIMATION = 10
#: Step counters of a run kept in its row (:class:`~hierbal_cli.sim.SimResult.counts`). The
#: steps per status of the step are the ``steps_<status>`` columns (``steps_relaxed``: the QP
#: scaled a lower task down); the simulation's ``qp_relaxed_steps``, which pools several
#: statuses under a name that reads like ``steps_relaxed``, is not a column of its own.
COUNT_METRICS = (
    "contact_violations",
    "qp_failures",
    "nan_steps",
    "singular_steps",
    "torque_saturated_steps",
    "recovered_steps",
)


def contact_margins(F_sole: np.ndarray, px, py, mu: float) -> dict[str, float]:
    """The smallest margins of the measured sole wrenches ``F_sole`` (N, k, 6) (sole frames),
    ``px``, ``py`` the soles' CoP limits (per sole: (k, 2) each, or one pair for all):

    - ``cop_margin_min`` [m]: distance of the CoP inside its sole rectangle ``px × py``
      (negative outside), over the steps and soles that carry ``f_z >`` :data:`LOADED` (the CoP
      of a nearly unloaded sole is not defined);
    - ``friction_margin_min``: ``μ − ‖f_t‖ / f_z`` (negative: outside the friction cone);
    - ``normal_force_min`` [N]: the smallest ``f_z`` (negative: the rigid contact pulls).

    NaN for an empty run.
    """
    if F_sole.size == 0:
        return {
            "cop_margin_min": math.nan,
            "friction_margin_min": math.nan,
            "normal_force_min": math.nan,
        }
    fz = F_sole[..., 2]
    loaded = fz > LOADED
    px, py = (
        np.broadcast_to(np.asarray(px, float), (F_sole.shape[1], 2)),
        np.broadcast_to(np.asarray(py, float), (F_sole.shape[1], 2)),
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        cx, cy = -F_sole[..., 4] / fz, F_sole[..., 3] / fz  # CoP p = (−m_y, m_x) / f_z
        cop = np.minimum.reduce([cx - px[:, 0], px[:, 1] - cx, cy - py[:, 0], py[:, 1] - cy])
        fric = mu - np.hypot(F_sole[..., 0], F_sole[..., 1]) / fz
    return {
        "cop_margin_min": float(cop[loaded].min()) if loaded.any() else math.nan,
        "friction_margin_min": float(fric[loaded].min()) if loaded.any() else math.nan,
        "normal_force_min": float(fz.min()),
    }


def foot_slide(robot, t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t_k, slide_k)``: the largest horizontal distance [m] of a sole from where it stood at
    ``q[0]``, every :data:`SLIDE_DECIMATION`-th step of the series ``t`` (N,), ``q`` (N, nq)."""
    model, data = robot.model, robot.model.createData()
    fids = [robot.frame_ids[c.name] for c in robot.structure.contacts if c.type == "surface6d"]
    idx = (
        np.unique(np.append(np.arange(0, len(t), SLIDE_DECIMATION), len(t) - 1))
        if len(t)
        else np.arange(0)
    )
    p = np.empty((len(idx), len(fids), 2))
    for j, k in enumerate(idx):
        pin.framesForwardKinematics(model, data, q[k])
        p[j] = [data.oMf[f].translation[:2] for f in fids]
    slide = np.linalg.norm(p - p[:1], axis=2).max(axis=1) if len(idx) else np.zeros(0)
    return t[idx], slide


class TaskRunner:
    """The model and library of one process, and the runs of tasks on them.

    ``model``: a shipped model's name or the path of a model TOML; ``build_dir`` as for
    ``--build-dir``; ``model_hash``: if given, the loaded model's content hash must equal it (a
    worker whose model differs from the client's is refused).
    """

    def __init__(self, model: str, build_dir=None, model_hash: str | None = None):
        self.robot = load_model(model)
        self.model_hash = self.robot.content_hash()
        if model_hash is not None and model_hash != self.model_hash:
            raise SweepError(
                f"this worker's model {model!r} has hash {self.model_hash[:12]}, the study's "
                f"{model_hash[:12]}: install the same hierbal and model files on every worker"
            )
        self.lib = GeneratedLibrary(self.robot, ws=workspace(self.robot, build_dir))
        self.where = f"{socket.gethostname()}:{os.getpid()}"

    def check_gains(self, plan) -> None:
        """Refuse, before any run starts, gain scales that put a gain outside the model schema's
        ranges (a run would fail on them, not fall). Stiffness grows with its scale and damping
        with its root, so the smallest and the largest scale of each axis are the ones to check."""
        names = {
            "gain_scale.hands": "gain_scale_hands",
            "gain_scale.com": "gain_scale_com",
            "gain_scale.posture": "gain_scale_posture",
        }
        values = {n: [float(v) for v in plan.axis_values(n)] for n in names}
        for pick in (min, max):
            scales = {n: pick(v) for n, v in values.items() if v}
            kw: dict[str, Any] = {names[n]: s for n, s in scales.items()}
            opts = SimOptions(**kw)
            try:
                opts.check()
                Controller(self.robot, lib=self.lib, **scaled_gains(self.robot, opts))
            except HierbalError as exc:
                shown_scales = ", ".join(f"{n} = {s:g}" for n, s in scales.items())
                raise SweepError(
                    f"study: at {shown_scales}: {exc}; narrow the gain_scale axes"
                ) from None

    def simulate(self, task: Task):
        """The :class:`~hierbal_cli.sim.SimResult` of ``task`` (raises the run's HierbalError)."""
        return run_simulation(
            self.robot, task["experiment"], task["hierarchy"], task.sim_options(), lib=self.lib
        )

    def run(self, task: Task) -> dict:
        """The row of ``task``: parameters, metrics and provenance. A run that the plant cannot
        go on with (it diverged) counts as a fall, its message in ``error``."""
        t0 = time.perf_counter()
        try:
            res = self.simulate(task)
        except HierbalError as exc:
            res, error = None, str(exc)
        else:
            error = ""
        row = self.row(task, res, error)
        row["wall_time_s"] = time.perf_counter() - t0
        return row

    def row(self, task: Task, res, error: str = "") -> dict:
        row = {
            "key": task.key,
            "chain": task.chain,
            "step": task.step,
            "bisect_axis": "",
            "bisect_survives": math.nan,
            "bisect_falls": math.nan,
            "model": task.model,
            "model_hash": self.model_hash,
            "hierbal_version": __version__,
            "duration": task.duration,
            "max_foot_slide": task.max_foot_slide,
        }
        row.update(dict(task.params))
        row.update(self._outcome(task, res, error))
        row["worker"] = self.where
        row["finished_at"] = time.time()
        return row

    def _outcome(self, task: Task, res, error: str) -> dict:
        nan = math.nan
        if res is None:
            return {
                "fell": True,
                "time_of_fall": nan,
                "fall_reason": "error",
                "error": error,
                "sim_time_s": nan,
                "run_wall_time_s": nan,
                **{k: nan for k in ERROR_METRICS},
                **{k: -1 for k in COUNT_METRICS},
                **{f"steps_{s}": -1 for s in STATUS_CODES},
                **{
                    "cop_margin_min": nan,
                    "friction_margin_min": nan,
                    "normal_force_min": nan,
                    "foot_slide_max": nan,
                },
            }
        soles = [c for c in self.robot.structure.contacts if c.type == "surface6d"]
        status = np.bincount(res.series["status"].astype(np.int64), minlength=len(STATUS_CODES))
        out = {
            "fell": bool(res.fell),
            "time_of_fall": nan if res.time_of_fall is None else float(res.time_of_fall),
            "fall_reason": res.fall_reason,
            "error": error,
            "sim_time_s": res.sim_time_s,
            "run_wall_time_s": res.wall_time_s,
        }
        out.update({k: float(res.metrics[k]) for k in ERROR_METRICS})
        out.update({k: int(res.counts[k]) for k in COUNT_METRICS})
        out.update({f"steps_{s}": int(status[i]) for s, i in STATUS_CODES.items()})
        k = [i for i, c in enumerate(self.robot.structure.contacts) if c.type == "surface6d"]
        out.update(
            contact_margins(
                res.series["F_sole"][:, k],
                [c.cop_x for c in soles],
                [c.cop_y for c in soles],
                float(task["contact_mu"]),
            )
        )
        t_k, slide = foot_slide(self.robot, res.series["t"], res.series["q"])
        out["foot_slide_max"] = float(slide.max()) if slide.size else 0.0
        limit = task.max_foot_slide
        if limit > 0 and out["foot_slide_max"] > limit:
            t_slide = float(t_k[np.argmax(slide > limit)])
            if not out["fell"] or t_slide < out["time_of_fall"]:
                out.update(
                    fell=True,
                    time_of_fall=t_slide,
                    fall_reason=f"a sole slid more than {1e3 * limit:g} mm",
                )
        return out

    def bisect_step(self, chain: Chain, state: BisectState) -> tuple[dict, BisectState]:
        """Run step ``state.step`` of ``chain``: its row (with the bracket it tried) and the
        bracket after it."""
        row = self.run(chain.task(state))
        row.update(
            {
                "bisect_axis": chain.axis,
                "bisect_survives": state.survives,
                "bisect_falls": state.falls,
            }
        )
        return row, state.after(bool(row["fell"]))
