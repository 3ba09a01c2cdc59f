"""Pushes: constant external forces on a frame of the robot over a time interval.

A :class:`Push` is a force ``f ∈ R^3`` [N] in world axes, applied at the origin of a frame of the
model from ``t0`` for ``duration`` seconds (world axes at the frame origin, LOCAL_WORLD_ALIGNED,
as the plants' ``external`` wrenches). :class:`PushSchedule` turns a set of pushes into the
plants' external wrenches at time ``t``, added to the experiment's own loads, and gives the
world point of application of the pushes for the recorded series.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..arguments import number_text
from ..errors import SimulationError

__all__ = ["Push", "PushSchedule", "TIME_TOL", "check_pushes", "parse_push"]

#: N, the largest push force (|f|) taken: a hundred times a humanoid's weight.
MAX_PUSH_FORCE = 1e5
#: s, the latest onset and the longest duration of a push (the longest run of ``hierbal simulate``).
MAX_PUSH_TIME = 600.0
#: s, two times closer than this are the same instant (1 ns, far below any control period).
TIME_TOL = 1e-9


@dataclass(frozen=True)
class Push:
    """``force`` (3,) [N, world axes] at the origin of ``frame`` over ``[t0, t0 + duration)`` [s]."""

    frame: str
    force: tuple[float, float, float]
    t0: float
    duration: float

    def __post_init__(self):
        try:
            force = tuple(float(x) for x in self.force)
            t0, duration = float(self.t0), float(self.duration)
        except (TypeError, ValueError):
            raise SimulationError(
                f"push on {self.frame!r}: force, t0 and duration must be numbers, got "
                f"{self.force!r}, {self.t0!r}, {self.duration!r}"
            ) from None
        if len(force) != 3 or not all(math.isfinite(x) for x in (*force, t0, duration)):
            raise SimulationError(
                f"push on {self.frame!r}: force (3 values), t0 and duration must be finite, got "
                f"{force}, {t0}, {duration}"
            )
        if not (0 < duration <= MAX_PUSH_TIME and 0 <= t0 <= MAX_PUSH_TIME):
            raise SimulationError(
                f"push on {self.frame!r}: needs 0 s < duration <= {MAX_PUSH_TIME:g} s and 0 s <= t0 <= "
                f"{MAX_PUSH_TIME:g} s, got t0 = {t0}, duration = {duration}"
            )
        if math.hypot(*force) > MAX_PUSH_FORCE:
            raise SimulationError(
                f"push on {self.frame!r}: |force| = {math.hypot(*force):.3g} N is above {MAX_PUSH_FORCE:g} N: "
                "give a force a robot could meet"
            )
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "t0", t0)
        object.__setattr__(self, "duration", duration)

    @property
    def impulse(self) -> float:
        """Ns, ``‖f‖ · duration``."""
        return float(np.linalg.norm(self.force)) * self.duration

    def active(self, t: float) -> bool:
        """``t0 <= t < t0 + duration``, times within :data:`TIME_TOL` taken as equal (a 0.1 s push
        acts on exactly 100 steps of 1 ms, whatever the rounding of ``k dt``)."""
        return self.t0 - TIME_TOL <= t < self.t0 + self.duration - TIME_TOL

    def as_dict(self) -> dict:
        return {
            "frame": self.frame,
            "force": list(self.force),
            "t0": self.t0,
            "duration": self.duration,
            "impulse": self.impulse,
        }


def parse_push(text: str) -> Push:
    """``"FRAME,FX,FY,FZ,T0,DURATION"`` (N, N, N, s, s) → :class:`Push`."""
    parts = str(text).split(",")
    if len(parts) != 6 or not parts[0]:
        raise SimulationError(
            f"push {text!r} must be FRAME,FX,FY,FZ,T0,DURATION (e.g. base_link,150,0,0,1.0,0.1)"
        )
    try:
        fx, fy, fz, t0, duration = (number_text(p) for p in parts[1:])
    except ValueError:
        raise SimulationError(
            f"push {text!r}: FX,FY,FZ [N], T0 and DURATION [s] must be numbers in ASCII digits, "
            f"with no spaces (e.g. base_link,150,0,0,1.0,0.1)"
        ) from None
    return Push(parts[0], (fx, fy, fz), t0, duration)


def check_pushes(model, pushes, robot_name: str) -> None:
    """Refuse a push on a frame that the Pinocchio ``model`` does not have (close names hinted)."""
    for p in pushes:
        if not isinstance(p, Push):
            raise SimulationError(f"pushes must be Push objects, got {type(p).__name__}")
        if p.frame == "universe":
            raise SimulationError(
                f"push frame 'universe' is the world, which a push cannot move: push a frame of "
                f"the robot, e.g. {model.frames[min(2, len(model.frames) - 1)].name}"
            )
        if not model.existFrame(p.frame):
            close = difflib.get_close_matches(p.frame, [f.name for f in model.frames], n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise SimulationError(
                f"push frame {p.frame!r} is not a frame of the model {robot_name!r}{hint}: use a "
                f"frame name of the URDF"
            )


class PushSchedule:
    """The pushes of one run on one robot: wrenches at ``t`` and their point of application."""

    def __init__(self, robot, pushes):
        self.pushes = tuple(pushes)
        check_pushes(robot.model, self.pushes, robot.name)
        self._model = robot.model
        self._data = robot.model.createData() if self.pushes else None
        self._fids = [robot.model.getFrameId(p.frame) for p in self.pushes]

    def external(self, t: float, loads: dict | None) -> dict | None:
        """The experiment's ``loads`` ``{frame: (6,) wrench}`` (or None) plus the pushes active at
        ``t`` (force in world axes, zero moment), added per frame."""
        active = [p for p in self.pushes if p.active(t)]
        if not active:
            return loads
        out = {k: np.array(w, dtype=float) for k, w in (loads or {}).items()}
        for p in active:
            w = out.setdefault(p.frame, np.zeros(6))
            w[:3] += p.force
        return out

    def force_and_point(self, t: float, q) -> tuple[np.ndarray, np.ndarray]:
        """(3,) N the sum of the pushes active at ``t`` and (3,) m the world origin of the frame of
        the largest one at the configuration ``q``; zeros when none is active."""
        f, point = np.zeros(3), np.zeros(3)
        active = [(p, fid) for p, fid in zip(self.pushes, self._fids) if p.active(t)]
        if not active:
            return f, point
        for p, _ in active:
            f += p.force
        _, fid = max(active, key=lambda a: float(np.linalg.norm(a[0].force)))
        pin.framesForwardKinematics(self._model, self._data, q)
        point[:] = self._data.oMf[fid].translation
        return f, point
