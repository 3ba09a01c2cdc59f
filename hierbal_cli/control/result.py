"""What one controller step returns."""

from __future__ import annotations

from ..qp import QPResult


class StepResult:
    """What one controller step returns.

    ``tau`` (n,) joint torques [Nm], always finite; ``F_bal`` the contact forces (world axes, at
    the contacts, per contact in declaration order); ``s`` the task-wrench scale factors, one per
    task in declaration order; ``status`` one of ``ok``, ``relaxed``, ``saturated``,
    ``recovered``, ``qp_fallback``, ``watchdog``, ``singular``, ``bad_input``; ``qp`` the
    certified QP result (None when no QP was solved). The core's outputs: the stacked task
    wrenches ``F_t``, twists ``xdot_t`` and errors ``e_t`` of the non-posture tasks (eq. 7; per
    frame (pos, rot)), ``tau_pose`` (n,), the potentials ``V`` and the spring saturation flags
    ``sat`` per task, ``x_com`` (3,), ``p_frames`` (3, frames) and ``R_frames`` (3, 3 frames) of
    the operational frames, ``cond_G`` the conditioning of the hierarchy; timings in µs (the
    embedded step's own clock for ``embedded``; ``stage_us`` its stages); ``saturated``: the
    final torque was clipped to the limits (HRO posture term, released solve).

    The core outputs are views into one snapshot of the step's buffer, read when accessed.
    """

    __slots__ = (
        "tau",
        "F_bal",
        "s",
        "status",
        "message",
        "saturated",
        "core_us",
        "qp_us",
        "total_us",
        "_stages",
        "_core",
        "_fields",
        "_qp",
        "_qp_make",
    )

    def __init__(
        self,
        *,
        tau,
        F_bal,
        s,
        status,
        message,
        core,
        fields,
        qp=None,
        core_us=0.0,
        qp_us=0.0,
        total_us=0.0,
        saturated=False,
        qp_make=None,
        stages=None,
    ):
        self.tau, self.F_bal, self.s, self.status, self.message = tau, F_bal, s, status, message
        self.saturated, self.core_us, self.qp_us, self.total_us = (
            saturated,
            core_us,
            qp_us,
            total_us,
        )
        self._stages = stages  # (stage names, their times) of the embedded step's clock
        self._core, self._fields, self._qp, self._qp_make = core, fields, qp, qp_make

    @property
    def stage_us(self) -> dict[str, float] | None:
        """The embedded step's own timing of its stages [µs] (the contract's ``timing_stages``:
        terms, tasks, hierarchy, qp, total); None for the Python backends."""
        return None if self._stages is None else dict(zip(*self._stages))

    def _get(self, key):
        a, b, shape = self._fields[key]
        v = self._core[a:b]
        return v if shape is None else v.reshape(shape, order="F")

    F_t = property(lambda self: self._get("F_t"))
    xdot_t = property(lambda self: self._get("xdot_t"))
    e_t = property(lambda self: self._get("e_t"))
    tau_pose = property(lambda self: self._get("tau_pose"))
    V = property(lambda self: self._get("V"))
    sat = property(lambda self: self._get("sat"))
    x_com = property(lambda self: self._get("x_com"))
    p_frames = property(lambda self: self._get("p_frames"))
    R_frames = property(lambda self: self._get("R_frames"))

    @property
    def cond_G(self) -> float:
        return float(self._core[self._fields["cond"][0]])

    @property
    def qp(self) -> QPResult | None:
        if self._qp is None and self._qp_make is not None:
            self._qp = self._qp_make()
            self._qp_make = None
        return self._qp

    @property
    def relaxed(self) -> dict[str, float]:
        qp = self.qp
        return {} if qp is None else dict(qp.relaxed)

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "relaxed", "recovered", "saturated")

    def __repr__(self) -> str:
        return (
            f"StepResult(status={self.status!r}, tau=[{self.tau.size}], message={self.message!r})"
        )
