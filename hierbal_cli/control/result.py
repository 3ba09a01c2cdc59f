"""What one controller step returns."""

from __future__ import annotations

from ..qp import QPResult


class StepResult:
    """What one controller step returns.

    ``tau`` (n,) joint torques [Nm], always finite; ``F_bal`` (12,) sole wrenches (world axes, at
    the soles); ``s`` (3,) task-wrench scale factors (interaction, com, posture); ``status`` one of
    ``ok``, ``relaxed``, ``saturated``, ``recovered``, ``qp_fallback``, ``watchdog``, ``singular``,
    ``bad_input``; ``qp`` the certified QP result (None when no QP was solved); task wrenches
    ``F_int`` (12,), ``F_c`` (6,), ``tau_pose`` (n,); errors ``e_int`` (12: left pos, left rot,
    right pos, right rot), ``e_c`` (6: CoM pos, hip rot); potentials ``V`` (interaction, com,
    posture) [J]; ``x_com`` (3,); ``p_frames`` (3, 5) and ``R_frames`` (3, 15) of sole_l, sole_r,
    hand_l, hand_r, hip; ``cond_G`` the conditioning of the hierarchy; timings in µs (the
    embedded step's own clock for ``embedded``); ``saturated``: the final torque was clipped to
    the limits (HRO posture term, released solve).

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
        "_core",
        "_fields",
        "_qp",
        "_qp_make",
    )

    def __init__(
        self,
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
    ):
        self.tau, self.F_bal, self.s, self.status, self.message = tau, F_bal, s, status, message
        self.saturated, self.core_us, self.qp_us, self.total_us = (
            saturated,
            core_us,
            qp_us,
            total_us,
        )
        self._core, self._fields, self._qp, self._qp_make = core, fields, qp, qp_make

    def _get(self, key):
        a, b, shape = self._fields[key]
        v = self._core[a:b]
        return v if shape is None else v.reshape(shape, order="F")

    F_int = property(lambda self: self._get("F_int"))
    F_c = property(lambda self: self._get("F_c"))
    tau_pose = property(lambda self: self._get("tau_pose"))
    e_int = property(lambda self: self._get("e_int"))
    e_c = property(lambda self: self._get("e_c"))
    V = property(lambda self: self._get("V"))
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
