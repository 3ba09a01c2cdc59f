"""The certified result of one QP solve: the answer, the status, and the certificate numbers
derived from the answer's own residuals when read."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import QPError
from .params import ACTIVE_REL_TOL, CERT_REL_TOL, S_CLIP_TOL
from .staging import StagedProblem


@dataclass(frozen=True)
class ContactMargins:
    """Distance of each contact's force to its contact model, contact frame, positive = inside;
    one entry per contact in declaration order.

    ``normal`` ``f̃_z − f_min`` [N]; ``f_max`` ``f_max − f̃_z`` [N]; ``friction`` ``μ f̃_z − ‖f̃_t‖``
    (cone) or ``min(μ f̃_z − |f̃_x|, μ f̃_z − |f̃_y|)`` (pyramid) [N]; ``cop`` (n_contacts, 4) [m]
    ``(p_x − px_min, px_max − p_x, p_y − py_min, py_max − p_y)``, −inf where ``f̃_z ≤ 0``, +inf for
    a point contact (no CoP).
    """

    normal: np.ndarray
    f_max: np.ndarray
    friction: np.ndarray
    cop: np.ndarray


@dataclass(frozen=True)
class _CertSpec:
    """Constants the certificate needs (shared by every result of one QP instance)."""

    tau_max: np.ndarray
    c_rows: np.ndarray  # (nc,) right-hand sides of the contact rows (0 on cone rows)
    lin: np.ndarray  # (nc,) True on the linear contact rows
    cone_rows: np.ndarray  # (cones, 3) rows (μ f̃_z, f̃_x, f̃_y) of each cone
    scale_E: np.ndarray  # (nv,) scales of u: m g on the base rows, τ_max on the joints
    scale_c: np.ndarray  # (nc,) scales of the contact rows (inf on cone rows)
    mg: float
    contacts: tuple[tuple[slice, tuple[str, ...], int, bool], ...]  # rows, names, n_lin, cone


def certificate_spec(staged: StagedProblem) -> _CertSpec:
    """The constants a :class:`QPResult` needs to derive its certificate numbers (margins,
    violations) from its residual vectors."""
    return _CertSpec(
        tau_max=staged.params.tau_max,
        c_rows=staged.c_rows,
        lin=staged.lin,
        cone_rows=staged.cone_rows,
        scale_E=staged.scale_E,
        scale_c=staged.scale_c,
        mg=staged.params.weight,
        contacts=tuple(
            (sl, r.names, r.n_lin, r.cone) for sl, r in zip(staged.row_slices, staged.rows)
        ),
    )


@dataclass(slots=True)
class QPResult:
    """Outcome of one :meth:`WrenchDistributionQP.solve`.

    ``F_bal`` (n_force,), ``s`` (n_tasks,) and ``tau`` (n,) are always finite (and read-only).
    When ``ok`` they are this step's certified solution; otherwise ``fallback`` is True and they
    are the fallback documented in :meth:`WrenchDistributionQP.solve`.

    The certificate describes the solver's answer of *this* step, recomputed by this module from
    the step's data. The pass/fail decision (every residual within :data:`CERT_REL_TOL` of its
    scale) and ``relaxed`` are made on every solve; the numbers ``max_violation``,
    ``eq_residual``, ``contact_violation``, ``torque_violation``, ``margins`` and ``tau_active``
    are derived from the stored residual vectors when read (so the 1 kHz loop does not pay for
    them). They are ``inf``/``None`` where the solver gave no answer.
    """

    F_bal: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    status: str  # solved | almost_solved | inaccurate | infeasible | max_iter | failed
    ok: bool
    fallback: bool
    backend: str
    friction: str
    iterations: int
    setup_time_s: float  # solver workspace (re)creation in this call; 0 on an update step
    build_time_s: float  # input checks, our assembly and the solver's data update
    solve_time_s: float  # the solver's solve call
    total_time_s: float  # the whole call, certification included
    s_violation: float  # how far the solver's s left [0, 1] (clipped when ≤ S_CLIP_TOL); inf without an answer
    relaxed: dict[str, float]  # task → 1 − s_k for every returned s_k < 1 − RELAXED_TOL
    consecutive_failures: int
    message: str = ""
    _u: np.ndarray | None = field(default=None, repr=False)  # (nv,) u = g − Xi F − W s
    _rc: np.ndarray | None = field(default=None, repr=False)  # (nc,) contact rows C̃ w̃
    _spec: _CertSpec | None = field(default=None, repr=False)

    def _cert(self) -> _CertSpec:
        """The certificate's constants (every solve passes them; a hand-built result may not)."""
        if self._spec is None:
            raise QPError(
                "this QPResult has no certificate constants: read the certificate of a result "
                "returned by WrenchDistributionQP.solve or Controller.step"
            )
        return self._spec

    @property
    def max_violation(self) -> float:
        """Worst residual of the answer divided by its scale (passes when ≤ CERT_REL_TOL); inf without one."""
        if self._u is None:
            return math.inf
        sp = self._cert()
        rel = np.abs(self._u) / sp.scale_E
        e = max(float(rel[:6].max()), float(rel[6:].max()) - 1.0)  # eq. (11) | |τ|/τ_max − 1
        return max(e, _contact_scaled(self._rc, sp))

    @property
    def eq_residual(self) -> float:
        """‖g[:6] − Xi_bal[:6] F_bal − W[:6] s‖∞ of the answer, eq. (11) [N, Nm]."""
        return math.inf if self._u is None else float(np.abs(self._u[:6]).max())

    @property
    def torque_violation(self) -> float:
        """max_j (|τ_j| − τ_max,j), at least 0 [Nm], eq. (16)."""
        if self._u is None:
            return math.inf
        return max(0.0, float((np.abs(self._u[6:]) - self._cert().tau_max).max()))

    @property
    def contact_violation(self) -> float:
        """Worst violation of the contact rows (eqs. 13-15, f_max) over every contact, at least 0 [N or Nm]."""
        if self._rc is None:
            return math.inf
        sp, rc = self._cert(), self._rc
        worst = float((rc[sp.lin] - sp.c_rows[sp.lin]).max())
        if sp.cone_rows.size:
            k = sp.cone_rows
            worst = max(worst, float((np.hypot(rc[k[:, 1]], rc[k[:, 2]]) - rc[k[:, 0]]).max()))
        return max(0.0, worst)

    @property
    def margins(self) -> ContactMargins | None:
        if self._rc is None:
            return None
        sp = self._cert()
        normal, f_max, fric, cop = [], [], [], []
        for sl, names, n_lin, cone in sp.contacts:
            rc = self._rc[sl]
            lin = sp.c_rows[sl][:n_lin] - rc[:n_lin]  # ≥ 0 inside
            fz = -rc[0]  # row 0 is −f̃_z
            normal.append(lin[0])
            f_max.append(lin[names.index("f_max")])
            if cone:  # μ f̃_z − ‖f̃_t‖
                fric.append(rc[n_lin] - math.hypot(rc[n_lin + 1], rc[n_lin + 2]))
            else:
                pr = [lin[names.index(f"friction_{d}")] for d in ("px", "mx", "py", "my")]
                fric.append(min(min(pr[:2]), min(pr[2:])))
            if "cop_x_max" in names:
                # rows (x max, x min, y max, y min) → (p_x − px_min, px_max − p_x, p_y − py_min, py_max − p_y)
                rows = [lin[names.index(f"cop_{a}")] for a in ("x_min", "x_max", "y_min", "y_max")]
                cop.append([r / fz if fz > 0 else -math.inf for r in rows])
            else:
                cop.append([math.inf] * 4)
        return ContactMargins(
            normal=np.array(normal),
            f_max=np.array(f_max),
            friction=np.array(fric),
            cop=np.array(cop),
        )

    @property
    def tau_active(self) -> tuple[int, ...]:
        """Joints (0..n−1) at their torque limit in the answer."""
        if self._u is None:
            return ()
        lim = (1.0 - ACTIVE_REL_TOL) * self._cert().tau_max
        return tuple(np.flatnonzero(np.abs(self._u[6:]) >= lim).tolist())

    def check(self) -> QPResult:
        """Return self when ``ok``; otherwise raise :class:`QPError` with the reason."""
        if not self.ok:
            raise QPError(
                f"wrench-distribution QP ({self.backend}/{self.friction}) {self.status}: "
                f"{self.message or 'no detail'}; relax the references, raise the torque limits or "
                f"check the contact parameters"
            )
        return self


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


def _describe(u, rc, s_viol, spec: _CertSpec) -> str:
    """Which certificate rows failed, in their units (slow path)."""
    parts = []
    eq = float(np.abs(u[:6]).max())
    if eq > CERT_REL_TOL * spec.mg:
        parts.append(f"eq. (11) residual {eq:.3g} (tolerance {CERT_REL_TOL * spec.mg:.3g}) N/Nm")
    t_rel = float((np.abs(u[6:]) / spec.tau_max).max()) - 1.0
    if t_rel > CERT_REL_TOL:
        parts.append(f"torque limit exceeded by {t_rel:.3g} of tau_max")
    c_rel = _contact_scaled(rc, spec)
    if c_rel > CERT_REL_TOL:
        parts.append(f"contact rows violated by {c_rel:.3g} of their scale")
    if s_viol > S_CLIP_TOL:
        parts.append(f"s outside [0, 1] by {s_viol:.3g}")
    return ", ".join(parts) or "no row over tolerance (inconsistent check)"


def _contact_scaled(rc, spec: _CertSpec) -> float:
    """Worst contact-row residual divided by its scale (≤ CERT_REL_TOL passes)."""
    lin = spec.lin
    worst = float(((rc[lin] - spec.c_rows[lin]) / spec.scale_c[lin]).max())
    if spec.cone_rows.size:
        k = spec.cone_rows
        worst = max(
            worst, float(((np.hypot(rc[k[:, 1]], rc[k[:, 2]]) - rc[k[:, 0]]) / spec.mg).max())
        )
    return worst
