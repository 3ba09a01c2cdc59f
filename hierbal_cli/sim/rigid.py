"""The simulation plant: Pinocchio's constraint dynamics with rigid contacts, one per contact of
the model's structure.

The plant is independent of the generated controller code (Pinocchio's numerical algorithms).
Each contact ``i`` is a rigid constraint between its robot frame ``c_i`` and the placement
``oMc_ref_i`` fixed at :meth:`RigidContactPlant.reset`: a sole (``surface6d``) a 6D constraint
(6 rows, the wrench in the LOCAL sole frame), a point (``point3d``) a 3D one on the frame's origin
(3 rows, the force in world axes, LOCAL_WORLD_ALIGNED; the frame turns freely about it). Every
sub-step solves the KKT system of ``pin.constraintDynamics`` (proximal iterations converged to
round-off)::

    M(q) ddq + h(q, v) = Sᵀ tau + tau_f + J_extᵀ w_ext + J_cᵀ F_c        (M incl. armature)
    J_c ddq + J̇_c v = −Kp e_c − Kd J_c v                                 (Baumgarte)

with ``J_c ∈ R^{m×nv}`` the stacked contact Jacobians (``m`` = Σ 6 per sole, 3 per point),
``F_c ∈ R^m`` what the ground applies (per sole the wrench (force, moment) at the sole origin,
per point the force), and ``e_c`` the contact errors (a sole's ``log6(oMc_ref⁻¹ · oMc)``, a
point's position error). It integrates with semi-implicit
(symplectic) Euler on the configuration manifold: ``v ← v + h ddq``, ``q ← integrate(q, h v)``.

Joint friction ``tau_f(θ̇) = −b θ̇ − c tanh(θ̇ / v_s)`` is integrated linearly implicitly: with
``D = −∂tau_f/∂θ̇ = b + c / v_s · sech²(θ̇ / v_s)`` the sub-step solves
``(M + h D) ddq = … + tau_f(θ̇)``, i.e. ``h D`` is added to the joint armature for that sub-step.
A stiff Coulomb smoothing (``h c / (v_s I) > 2``) then comes to rest instead of chattering.

URDF joint position limits (``joint_limits=True``, the default, as in the MuJoCo plant) are hard
stops: a stiff, damped, unilateral penalty that acts only beyond the limit. With the signed
penetration ``e = θ − θ_max > 0`` (``θ − θ_min < 0`` at the lower stop; zero inside)::

    tau_lim = −k e − d⁺ θ̇⁺,        d⁺ = d while θ̇ e > 0 (moving further in), else 0

The spring is explicit (it only pushes the joint back, never pulls), the damper linearly implicit
like the friction (``h d⁺`` added to the armature, ``θ̇⁺`` the velocity at the end of the
sub-step). See :meth:`RigidContactPlant._limit_gains` for ``k`` and ``d``.

The rigid plant cannot fall or slip, so :meth:`RigidContactPlant.step` checks every sub-step's
contact wrench against each contact's unilateral model of the TOML (lift-off, ``f_z < f_min``,
friction cone ``‖f_t‖ ≤ μ f_z``, CoP in the sole rectangle; for a point contact the normal and
tangential parts in the surface frame of its ``normal``, and no CoP) and reports it.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from hierbal_cli.base.structure import surface_frame

from ..arguments import array, robot_model
from ..errors import PlantError
from .plant_base import (
    PlantBase,
    base_state,
    contact_errors,
    control_period,
    external_wrenches,
    frame_id,
    ground_friction,
    joint_torques,
    joint_vector,
    mass_factors,
    offset_com,
    plant_contacts,
    scale_inertias,
    state_vector,
    substep_count,
)

__all__ = ["PlantStep", "RigidContactPlant", "VIOLATION_KEYS"]

#: Keys of :attr:`PlantStep.violations`; the first three make :attr:`PlantStep.violated`.
VIOLATION_KEYS = ("lift_off", "slip", "cop_outside", "below_f_min")

LOCAL = pin.ReferenceFrame.LOCAL
LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class PlantStep:
    """What one :meth:`RigidContactPlant.step` reports (k contacts, the model's in declaration
    order: on Talos k = 2, the left and the right sole).

    Wrenches, CoPs, ``ddq`` and ``drift`` belong to the last sub-step (the state at its start);
    ``violations`` are OR-ed over all sub-steps of the control period.
    :meth:`RigidContactPlant.drift` gives the drift of the current state.

    Fields (all arrays are this step's own):

    - ``t`` [s] plant time after the step;
    - ``F_sole`` (k, 6) ground-on-sole wrench (f [N], m [Nm]) at the sole origin, sole axes (a
      point contact: its force in the surface frame of its normal, zero moment);
    - ``F_world`` (k, 6) the same wrench at the sole origin in world axes (LWA);
    - ``cop_sole`` (k, 2) [m] CoP (x, y) in the sole frame, NaN where f_z <= 0 (a point: 0);
    - ``cop_world`` (k, 3) [m] CoP in world coordinates, NaN where f_z <= 0 (a point: the
      contact point);
    - ``violations``: :data:`VIOLATION_KEYS` -> (k,) bool per contact;
    - ``violated``: any lift_off, slip or cop_outside (below_f_min is a margin, not a violation);
    - ``ddq`` (nv,) acceleration of the last sub-step (base part: base frame);
    - ``drift`` (k, 6) ``log6(oMc_ref⁻¹ oMc)``: (linear [m], angular [rad]) (a point contact:
      its position error in the reference frame's axes, zero angular part);
    - ``tau_friction`` (n,) [Nm] joint friction ``tau_f(θ̇)`` of the last sub-step;
    - ``at_limit`` (n,) bool: the joint was beyond a position limit (its stop acted) at the start
      of any sub-step of the period;
    - ``tau_limit`` (n,) [Nm] joint-limit torque of the last sub-step (zero inside the limits).

    The rigid plant fills ``t``, ``F_sole``, ``F_world``, ``cop_world``, ``violated`` and ``ddq``
    (what the 1 kHz loop reads) on every step; ``cop_sole``, ``violations``, ``drift`` and
    ``tau_friction``, ``at_limit`` and ``tau_limit`` are derived from the step's stored raw data
    when first read. A plant that passes no ``at_limit`` / ``tau_limit`` reports no joint at a
    limit (all False, zero torque).
    """

    __slots__ = (
        "t",
        "F_sole",
        "F_world",
        "cop_world",
        "violated",
        "ddq",
        "_cop_sole",
        "_violations",
        "_drift",
        "_tau_friction",
        "_at_limit",
        "_tau_limit",
        "_raw",
    )
    # the fields derived on first read (see _deferred), and the raw data they come from
    _cop_sole: np.ndarray | None
    _violations: dict | None
    _drift: np.ndarray | None
    _tau_friction: np.ndarray | None
    _at_limit: np.ndarray | None
    _tau_limit: np.ndarray | None
    _raw: tuple | None

    def __init__(
        self,
        t: float,
        F_sole: np.ndarray,
        F_world: np.ndarray,
        cop_sole: np.ndarray,
        cop_world: np.ndarray,
        violations: dict,
        violated: bool,
        ddq: np.ndarray,
        drift: np.ndarray,
        tau_friction: np.ndarray,
        at_limit=None,
        tau_limit=None,
    ):
        self.t, self.F_sole, self.F_world, self.cop_world = t, F_sole, F_world, cop_world
        self.violated, self.ddq = violated, ddq
        self._cop_sole, self._violations, self._drift = cop_sole, violations, drift
        self._tau_friction = tau_friction
        n = len(tau_friction)
        self._at_limit = np.zeros(n, dtype=bool) if at_limit is None else at_limit
        self._tau_limit = np.zeros(n) if tau_limit is None else tau_limit
        self._raw = None

    @classmethod
    def _deferred(cls, t, F_sole, F_world, cop_world, violated, ddq, raw) -> PlantStep:
        """The rigid plant's constructor: the rarely read fields come from ``raw`` on demand.

        ``raw = (cops, flags, H, oMc_ref, tau_f, n, lim, points)``: per contact ``(p_x, p_y)`` (NaN pair
        where f_z <= 0); the OR-ed flags, ``flags[j k + i]`` = check j of :data:`VIOLATION_KEYS`
        for contact i; ``H`` (k, 4, 4) the contact placements ``oMc`` of the last sub-step;
        the reference placements; the friction torque (None: zero); n; and the joint limits
        (None: no joint beyond one) ``(j, at, tau_l)``: the limited joints' indices in (n,)
        (index array or slice), their OR-ed flags and last limit torque (None: zero); the indices
        of the point contacts.
        """
        self = object.__new__(cls)
        self.t, self.F_sole, self.F_world, self.cop_world = t, F_sole, F_world, cop_world
        self.violated, self.ddq = violated, ddq
        self._cop_sole = self._violations = self._drift = self._tau_friction = None
        self._at_limit = self._tau_limit = None
        self._raw = raw
        return self

    def _raw_data(self) -> tuple:
        """The raw data of :meth:`_deferred` (a step built by ``__init__`` has every field)."""
        if self._raw is None:
            raise PlantError("this PlantStep has no raw data to derive a field from: set the field")
        return self._raw

    @property
    def cop_sole(self) -> np.ndarray:
        """(k, 2) m, CoP (x, y) in the sole frame; NaN where f_z <= 0."""
        if self._cop_sole is None:
            cops = self._raw_data()[0]
            self._cop_sole = np.array(cops, dtype=float).reshape(len(cops), 2)
        return self._cop_sole

    @cop_sole.setter
    def cop_sole(self, value) -> None:
        self._cop_sole = value

    @property
    def violations(self) -> dict:
        """:data:`VIOLATION_KEYS` -> (k,) bool per contact, OR-ed over the sub-steps."""
        if self._violations is None:
            flags = self._raw_data()[1]
            f = np.array(flags, dtype=bool).reshape(len(VIOLATION_KEYS), -1)
            self._violations = {key: f[j] for j, key in enumerate(VIOLATION_KEYS)}
        return self._violations

    @violations.setter
    def violations(self, value) -> None:
        self._violations = value

    @property
    def drift(self) -> np.ndarray:
        """(k, 6) ``log6(oMc_ref⁻¹ oMc)`` of the last sub-step: (linear [m], angular [rad])."""
        if self._drift is None:
            # Pinocchio's own placement error: −log6(oMc⁻¹ oMc_ref), the same floating-point ops.
            raw = self._raw_data()
            H, refs, points = raw[2], raw[3], raw[7]
            drift = np.array(
                [-pin.log6(pin.SE3(Hi).actInv(ref)).vector for Hi, ref in zip(H, refs)]
            ).reshape(len(refs), 6)
            for i in points:  # a point holds its position only
                drift[i, :3] = refs[i].rotation.T @ (H[i][:3, 3] - refs[i].translation)
                drift[i, 3:] = 0.0
            self._drift = drift
        return self._drift

    @drift.setter
    def drift(self, value) -> None:
        self._drift = value

    @property
    def tau_friction(self) -> np.ndarray:
        """(n,) Nm, joint friction tau_f(θ̇) of the last sub-step."""
        if self._tau_friction is None:
            tau_f, n = self._raw_data()[4:6]
            self._tau_friction = np.zeros(n) if tau_f is None else tau_f
        return self._tau_friction

    @tau_friction.setter
    def tau_friction(self, value) -> None:
        self._tau_friction = value

    def _limits(self) -> tuple[np.ndarray, np.ndarray]:
        n, lim = self._raw_data()[5:7]
        at, tau_l = np.zeros(n, dtype=bool), np.zeros(n)
        if lim is not None:
            j, at_j, tau_j = lim
            at[j] = at_j
            if tau_j is not None:
                tau_l[j] = tau_j
        if self._at_limit is None:
            self._at_limit = at
        if self._tau_limit is None:
            self._tau_limit = tau_l
        return self._at_limit, self._tau_limit

    @property
    def at_limit(self) -> np.ndarray:
        """(n,) bool, joint beyond a position limit at the start of any sub-step of the period."""
        return self._limits()[0] if self._at_limit is None else self._at_limit

    @at_limit.setter
    def at_limit(self, value) -> None:
        self._at_limit = value

    @property
    def tau_limit(self) -> np.ndarray:
        """(n,) Nm, joint-limit (hard stop) torque of the last sub-step; zero inside the limits."""
        return self._limits()[1] if self._tau_limit is None else self._tau_limit

    @tau_limit.setter
    def tau_limit(self, value) -> None:
        self._tau_limit = value

    @property
    def a_base(self) -> np.ndarray:
        """(6,) base acceleration (linear, angular), base frame: ``ddq[:6]``."""
        return self.ddq[:6]

    @property
    def drift_pos(self) -> np.ndarray:
        """(k,) m, contact position drift (norm of the linear part of :attr:`drift`)."""
        return np.linalg.norm(self.drift[:, :3], axis=1)

    @property
    def drift_rot(self) -> np.ndarray:
        """(k,) rad, contact orientation drift."""
        return np.linalg.norm(self.drift[:, 3:], axis=1)

    def __repr__(self) -> str:
        return (
            f"PlantStep(t={self.t!r}, F_sole={self.F_sole!r}, F_world={self.F_world!r}, "
            f"cop_sole={self.cop_sole!r}, cop_world={self.cop_world!r}, "
            f"violations={self.violations!r}, violated={self.violated!r}, ddq={self.ddq!r}, "
            f"drift={self.drift!r}, tau_friction={self.tau_friction!r}, "
            f"at_limit={self.at_limit!r}, tau_limit={self.tau_limit!r})"
        )


class RigidContactPlant(PlantBase):
    """A hierbal robot on rigid contacts (its structure's: 6D soles, 3D points), simulated with
    Pinocchio's numerics.

    Parameters
    ----------
    robot : hierbal_cli.model.RobotModel
        The nominal robot; the plant works on its own copy of the Pinocchio model (incl. armature).
    dt : float
        Controller period [s]; one :meth:`step` advances the plant by ``dt``.
    substeps : int
        Sub-steps of ``dt / substeps`` per :meth:`step`, torque held (zero-order hold).
    viscous_friction : float or (n,)
        ``b`` [Nms/rad] on the actuated joints.
    coulomb_friction : float or (n,)
        ``c`` [Nm] on the actuated joints, smoothed as ``c tanh(θ̇ / v_s)`` with ``v_s`` =
        :attr:`coulomb_velocity` [rad/s].
    mass_scale : float or dict
        Model mismatch: body masses and rotational inertias (about the body CoM) multiplied by the
        factor — a scalar for every body, or ``{name: factor}`` with joint or link names. A link
        scales the whole rigid body of its parent joint in the reduced model (links merged by
        fixed or locked joints are one body). The controller keeps the nominal model.
    com_offset : (3,)
        Model mismatch: the whole-body CoM at the stance moved by this [m, world axes], by moving
        the heaviest body rigidly (:func:`~hierbal_cli.sim.plant_base.offset_com`).
    friction : float, optional
        The ground's friction coefficient of the slip check, for every contact (default each
        contact's μ of the TOML).
    baumgarte : (Kp [1/s²], Kd [1/s])
        Drift stabilisation of the contacts. The default (2500, 100) is critically damped at
        50 rad/s: fast against drift, with ``h Kd = 0.1`` at 1 kHz.
    contacts : sequence of contact names, optional
        The contacts held, names of the model's structure; default all, in declaration order (on
        Talos the two soles, left and right).
    joint_limits : bool
        URDF joint position limits of the actuated joints as hard stops (default True, as in the
        MuJoCo plant); False: the joints move freely through them.
    """

    #: Smoothing velocity of the Coulomb friction ``c tanh(θ̇ / v_s)`` [rad/s].
    coulomb_velocity = 1e-2
    #: Tolerance of the contact checks: N for forces, m for the CoP.
    violation_tol = 1e-6
    #: ``ω h`` of the joint-limit stops: natural frequency × sub-step (see :meth:`_limit_gains`).
    limit_omega_h = 0.2

    def __init__(
        self,
        robot,
        dt: float = 1e-3,
        substeps: int = 1,
        viscous_friction=0.0,
        coulomb_friction=0.0,
        mass_scale=1.0,
        com_offset=(0.0, 0.0, 0.0),
        friction=None,
        baumgarte=(2500.0, 100.0),
        contacts=None,
        joint_limits: bool = True,
    ):
        """Validate the options and build the plant's model, contact frames, limits and friction.
        One construction sequence on purpose: each step uses the validated values of the previous."""
        self.robot = robot_model(robot, PlantError)
        self._n = robot.model.nv - 6
        dt = control_period(dt)
        self.substeps = substep_count(substeps)
        self.dt = dt
        self.h = self.dt / self.substeps  # s, sub-step

        self.viscous_friction = joint_vector(viscous_friction, self._n, "viscous_friction")
        self.coulomb_friction = joint_vector(coulomb_friction, self._n, "coulomb_friction")
        self._has_friction = bool(self.viscous_friction.any() or self.coulomb_friction.any())

        # The plant's own model: a copy, so a mass mismatch never reaches the controller's model.
        self.model = pin.Model(robot.model)
        scale_inertias(self.model, mass_factors(self.model, mass_scale))
        offset_com(self.model, com_offset, robot.q0)
        self.mass = float(sum(inertia.mass for inertia in self.model.inertias))  # kg
        self._armature0 = np.array(self.model.armature, dtype=float)  # (nv,)
        self._armature = self._armature0.copy()  # armature + h D while friction is integrated
        self.data = self.model.createData()  # constraintDynamics only
        self._aux = self.model.createData()  # kinematics, Jacobians, energy

        kp, kd = (float(x) for x in array(baumgarte, (2,), "baumgarte (Kp, Kd)", PlantError))
        if kp < 0 or kd < 0:
            raise PlantError(f"baumgarte gains must be >= 0, got {(kp, kd)}")
        # Semi-implicit Euler on ë = −Kp e − Kd ė is stable for h²Kp + 2hKd < 4 (Jury test).
        if self.h**2 * kp + 2 * self.h * kd >= 4.0:
            raise PlantError(
                f"baumgarte {(kp, kd)} is unstable at the sub-step {self.h:g} s: keep "
                f"h²·Kp + 2h·Kd < 4 (lower the gains or raise substeps)"
            )
        self.baumgarte = (kp, kd)

        #: the contacts held (:class:`~hierbal_cli.base.structure.Contact`), their frames
        self.contacts = plant_contacts(robot, contacts)
        self.contact_frames = tuple(c.frame for c in self.contacts)
        self.k = len(self.contacts)
        self._contact_fids = [self._frame_id(f, "contacts") for f in self.contact_frames]
        #: indices of the point contacts (3D constraints) among them
        self.point_contacts = tuple(i for i, c in enumerate(self.contacts) if c.type == "point3d")
        self._cms = pin.StdVec_RigidConstraintModel()
        for c, fid in zip(self.contacts, self._contact_fids):
            frame = self.model.frames[fid]
            # joint 1: the contact frame on its parent joint; joint 2: the universe, at the fixed
            # placement set by reset(). A sole's wrench comes out in the LOCAL sole frame, a
            # point's force in world axes.
            cm = pin.RigidConstraintModel(
                pin.ContactType.CONTACT_6D if c.type == "surface6d" else pin.ContactType.CONTACT_3D,
                self.model,
                frame.parentJoint,
                frame.placement,
                0,
                pin.SE3.Identity(),
                LOCAL if c.type == "surface6d" else LOCAL_WORLD_ALIGNED,
            )
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(kp, kd))
            cm.name = frame.name
            self._cms.append(cm)
        self._cds = pin.StdVec_RigidConstraintData()
        for cm in self._cms:
            self._cds.append(cm.createData())
        self._cd_list = [self._cds[i] for i in range(self.k)]  # references; fast to iterate
        pin.initConstraintDynamics(self.model, self.data, self._cms, self._cds)
        # Proximal KKT solve: mu = 1e-8 is 1e-7 of the Delassus matrix's smallest eigenvalue on
        # Talos at the stance (0.07), so it converges to round-off in 3-5 iterations of one
        # factorisation, and keeps the forces bounded if J_c turns singular (stretched legs).
        self._prox = pin.ProximalSettings(1e-14, 1e-12, 1e-8, 10)

        # Each contact's model: f_min [N], μ (the ground's if given), the sole rectangle [m] in
        # the sole frame, a point's surface frame; ``mu`` the ground's (else the smallest μ).
        mu_ground = None if friction is None else ground_friction(friction)
        self.contact_mu = tuple(c.mu if mu_ground is None else mu_ground for c in self.contacts)
        self.mu = min(self.contact_mu) if mu_ground is None else mu_ground
        self._models = self._contact_checks()

        self._tau_full = np.zeros(self.model.nv)  # generalized force buffer (nv,)
        # (k, 3, 4) staging of _report: rows f̃, m̃ and the CoP (p_x, p_y, 0, 1), homogeneous, so
        # one product with oMc gives the world wrench and CoP of every contact.
        self._Z = np.zeros((self.k, 3, 4))
        self._Z[:, 2, 3] = 1.0
        self._Z_fm = self._Z[:, :2, :3]  # (k, part f|m, 3) view
        self._ext_fids: dict = {}
        self._q = np.empty(self.model.nq)
        self._v = np.empty(self.model.nv)
        self._t = 0.0
        self._oMc_ref: list = []
        self.joint_limits = bool(joint_limits)
        self._limit_gains(robot.q0)
        self.reset(robot.q0)

    # ----------------------------------------------------------------- construction helpers

    def _limit_gains(self, q0) -> None:
        """The limited joints and the stiffness ``k`` and damping ``d`` of their stops.

            Revolute/prismatic joints (nq = nv = 1) with finite limits ``lo < hi`` are limited
            (units below for revolute joints; N/m, N s/m, kg for prismatic ones).
            Public (n,) arrays: :attr:`lower_limit`, :attr:`upper_limit` (±inf where unlimited),
            :attr:`limit_stiffness` [Nm/rad], :attr:`limit_damping` [Nms/rad] (0 where unlimited).

            Gains, per joint j, at the sub-step h (M at q0 incl. armature):

            - ``k = I_min ω²`` with ``ω h = 0.2`` (:attr:`limit_omega_h`) and ``I_min = 1 / (M⁻¹)_jj``
              the smallest inertia the joint can see at q0 (every other joint and the base free;
              contacts only add inertia). The stop is then at most 0.2 / h = 200 rad/s at 1 kHz (a
              period of 31 sub-steps); the explicit spring is stable up to ``ω h ≈ 2``, a factor 100 in
              inertia of margin. Away from q0, ``M ≥ diag(armature)`` bounds the inertia below: on
              Talos (0.1 kg m²) ``ω h ≤ 0.2 √(I_min / 0.1) ≤ 0.64`` at any configuration.
              Talos at 1 kHz: k ≈ 4.2e3 (wrists) … 4.1e4 Nm/rad (hip), 1.1e4 at the elbow, where the
              17.9 Nm effort limit holds the joint 1.6 mrad beyond its limit.
            - ``d = 2 √(k M_jj)``: critically damped at the diagonal inertia ``M_jj`` (the joint alone
              moving), overdamped at any smaller one. Linearly implicit (``h d`` on the armature), so
              any ``d`` is stable. A joint held by its neighbours sees more inertia: on the Talos
              elbow the rebound is 0.3–0.4 of the impact speed (measured).

            Penetration of an impact at θ̇: the entry (``≤ θ̇ h``) plus ``≈ θ̇ / (e ω)``; measured on
            the Talos arms 1.5–2.5 θ̇ h: 5 mrad at 3 rad/s, 21 mrad at 10 rad/s (1 kHz); it scales
            with h (substeps). The entry step adds at most ``½ k (θ̇ h)²`` of stop energy that the
            joint did no work for (≤ 4 % of its kinetic energy at ``I_min``); the damper dissipates
            far more during the same impact. One function on purpose: the gains, the entry-energy bound
        and their clamps are one derivation, read top to bottom.
        """
        m, n = self.model, self._n
        jq: list[int] = []
        jv: list[int] = []
        for jid in range(1, m.njoints):
            jm = m.joints[jid]
            if jm.idx_v < 6 or jm.nq != 1 or jm.nv != 1:
                continue  # the free flyer, and continuous (nq = 2) or multi-dof joints
            lo, hi = float(m.lowerPositionLimit[jm.idx_q]), float(m.upperPositionLimit[jm.idx_q])
            if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
                jq.append(jm.idx_q)
                jv.append(jm.idx_v)
        iq, iv = np.array(jq, dtype=int), np.array(jv, dtype=int)
        ij = iv - 6
        M = pin.crba(m, self._aux, np.asarray(q0, dtype=float))
        M = np.triu(M) + np.triu(M, 1).T  # (nv, nv)
        I_min = 1.0 / np.diag(np.linalg.inv(M))[iv]
        I_diag = np.diag(M)[iv]
        omega = self.limit_omega_h / self.h  # rad/s
        k = I_min * omega**2
        d = 2.0 * np.sqrt(k * I_diag)
        self.lower_limit, self.upper_limit = np.full(n, -np.inf), np.full(n, np.inf)
        self.limit_stiffness, self.limit_damping = np.zeros(n), np.zeros(n)
        self.lower_limit[ij] = m.lowerPositionLimit[iq]
        self.upper_limit[ij] = m.upperPositionLimit[iq]
        self.limit_stiffness[ij], self.limit_damping[ij] = k, d
        self._lim_on = self.joint_limits and len(iq) > 0
        index: tuple[np.ndarray | slice, np.ndarray | slice, np.ndarray | slice] = (iq, iv, ij)
        if len(iq) == n and (iq == np.arange(7, 7 + n)).all():
            index = slice(7, 7 + n), slice(6, 6 + n), slice(0, n)  # views: cheaper
        self._lim_iq, self._lim_iv, self._lim_j = index
        lo_j, hi_j = self.lower_limit[index[2]], self.upper_limit[index[2]]
        self._lim_lo, self._lim_hi = lo_j, hi_j
        self._lim_mid, self._lim_half = (
            0.5 * (lo_j + hi_j),
            0.5 * (hi_j - lo_j),
        )  # |θ − mid| > half: out
        self._lim_k, self._lim_d = k, d

    def _frame_id(self, name, where: str) -> int:
        return frame_id(self.model, name, where, self.robot.name)

    def _contact_checks(self) -> list[tuple]:
        """Per contact what :meth:`_check` needs, tolerances applied: ``(offset in F_c, point,
        f_min − tol, μ, x_min − tol, x_max + tol, y_min − tol, y_max + tol, R_s)`` with ``R_s``
        a point's surface frame (rows: world axes, :func:`surface_frame`), None for a sole."""
        tol, out, off = self.violation_tol, [], 0
        for c, mu in zip(self.contacts, self.contact_mu):
            (x0, x1), (y0, y1) = c.cop_x, c.cop_y
            point = c.type == "point3d"
            R_s = surface_frame(c.normal) if point else None
            out.append((off, point, c.f_min - tol, mu, x0 - tol, x1 + tol, y0 - tol, y1 + tol, R_s))
            off += c.dim
        return out

    # ----------------------------------------------------------------- state

    def reset(self, q, v=None) -> None:
        """Set the state (copied) and t = 0; the contact placements become the current poses.

        ``q ∈ R^nq`` (its quaternion is normalised), ``v ∈ R^nv`` (default zero). A contact
        velocity in ``v`` is not removed: the Baumgarte corrector damps it.
        """
        q, v = base_state(q, v, self.model.nq, self.model.nv)
        self._q[:] = q
        self._v[:] = v
        self._t = 0.0
        self._kinematics(self._q)
        self._oMc_ref = [pin.SE3(self._aux.oMf[fid]) for fid in self._contact_fids]
        for cm, oMc in zip(self._cms, self._oMc_ref):
            cm.joint2_placement = oMc  # joint 2 is the universe: placement = oMc_ref

    @property
    def q(self) -> np.ndarray:
        """(nq,) configuration (a copy)."""
        return self._q.copy()

    @property
    def v(self) -> np.ndarray:
        """(nv,) velocity, base twist in the base frame (a copy)."""
        return self._v.copy()

    # ----------------------------------------------------------------- kinematics and energy

    def _kinematics(self, q) -> None:
        pin.forwardKinematics(self.model, self._aux, q)
        for fid in self._contact_fids:
            pin.updateFramePlacement(self.model, self._aux, fid)

    def contact_jacobian(self, q=None, reference=LOCAL) -> np.ndarray:
        """``J_c ∈ R^{m×nv}`` of the contact frames at ``q`` (default: the plant state), in
        ``reference`` axes: 6 rows per sole, a point contact's 3 linear rows."""
        q = self._q if q is None else state_vector(q, self.model.nq, "q")
        pin.computeJointJacobians(self.model, self._aux, q)
        return np.vstack(
            [
                pin.getFrameJacobian(self.model, self._aux, f, reference)[: c.dim]
                for f, c in zip(self._contact_fids, self.contacts)
            ]
        )

    def drift(self, q=None) -> np.ndarray:
        """(k, 6) contact error ``log6(oMc_ref⁻¹ · oMc)`` (linear [m], angular [rad]) at ``q``.

        Default ``q``: the plant state. The same quantity as :attr:`PlantStep.drift`.
        """
        q = self._q if q is None else state_vector(q, self.model.nq, "q")
        self._kinematics(q)
        return contact_errors(
            self._oMc_ref, [self._aux.oMf[fid] for fid in self._contact_fids], self.point_contacts
        )

    def energy(self) -> tuple[float, float]:
        """``(T, V)`` [J] of the plant: ``T = ½ vᵀ M v`` (M incl. armature), ``V = −m g·c``."""
        M = pin.crba(self.model, self._aux, self._q)  # armature included
        M = np.triu(M) + np.triu(M, 1).T  # (nv, nv), crba fills the upper triangle
        T = 0.5 * float(self._v @ M @ self._v)
        c = pin.centerOfMass(self.model, self._aux, self._q)
        V = -self.mass * float(self.model.gravity.linear @ c)
        return T, V

    # ----------------------------------------------------------------- stepping

    def _external(self, external) -> list:
        """Validate ``{frame: (6,) wrench}`` → list of (frame id, wrench)."""
        return external_wrenches(external, self._ext_fids, self._external_frame)

    def _external_frame(self, name) -> int:
        fid = self._frame_id(name, "external")
        if self.model.frames[fid].parentJoint == 0:
            raise PlantError(f"external: frame {name!r} is fixed to the world: pick a robot frame")
        return fid

    def step(self, tau, external=None) -> PlantStep:
        """Advance the plant by ``dt`` with the joint torques ``tau ∈ R^n`` held constant.

        ``external`` maps frame names to wrenches ``(f [N], m [Nm])`` in world axes at the frame
        origin (LOCAL_WORLD_ALIGNED), applied as ``J_extᵀ w``. Bad input raises
        ``PlantError`` and leaves the state unchanged, as does a step whose result is not
        finite.

        One function on purpose: one semi-implicit Euler step of the constrained dynamics at 1 kHz,
        whose sub-steps share the factorisation and the contact data.
        """
        tau = joint_torques(tau, self._n, self.robot.joint_names)
        ext = self._external(external) if external is not None else None

        model, data, cms, cds, h = self.model, self.data, self._cms, self._cds, self.h
        q, v = self._q, self._v  # replaced, never changed in place: the state commits at the end
        tau_full = self._tau_full
        tau_f = None
        flags = [False] * (4 * self.k)
        friction = self._has_friction
        limits = self._lim_on
        if limits:
            iq, iv, mid, half = self._lim_iq, self._lim_iv, self._lim_mid, self._lim_half
        at_lim = None  # (m,) limited joints beyond a limit, OR-ed over the sub-steps
        stop_armature = False  # model.armature holds a stop's h d⁺ (restore it, or redo friction)
        try:
            for _ in range(self.substeps):
                tau_full[:6] = 0.0
                tau_full[6:] = tau
                if friction:
                    tau_f, D = self._friction(v[6:])
                    tau_full[6:] += tau_f
                    self._armature[6:] = self._armature0[6:] + h * D
                    model.armature = self._armature
                tau_l = None
                # One vectorised test while every joint is inside its limits (≈ 1 µs).
                if limits and np.count_nonzero(np.abs(q[iq] - mid) > half):
                    tau_l, d_l, act = self._limit_torque(q[iq], v[iv])
                    tau_full[iv] += tau_l
                    if not friction:
                        self._armature[:] = self._armature0
                    self._armature[iv] += h * d_l
                    model.armature = self._armature
                    stop_armature = True
                    at_lim = act if at_lim is None else at_lim | act
                elif stop_armature and not friction:  # the stops released in this sub-step
                    model.armature = self._armature0
                    stop_armature = False
                if ext:
                    pin.computeJointJacobians(model, self._aux, q)
                    for fid, w in ext:
                        J = pin.getFrameJacobian(model, self._aux, fid, LOCAL_WORLD_ALIGNED)
                        tau_full += w @ J  # J_extᵀ w; J (6, nv)
                try:
                    ddq = pin.constraintDynamics(model, data, q, v, tau_full, cms, cds, self._prox)
                except (RuntimeError, ValueError) as exc:
                    raise PlantError(
                        f"the contact dynamics failed at t = {self._t:.4f} s ({exc}): the plant "
                        f"state is unchanged"
                    ) from None
                ddq = ddq.copy()
                lam = data.lambda_c.tolist()  # (m,) per sole its wrench (LOCAL), per point f (LWA)
                cops = self._check(lam, flags)
                if tau_l is not None:  # the applied stop torque: −k e − d⁺ θ̇⁺ (implicit damper)
                    tau_l = tau_l - (h * d_l) * ddq[iv]
                v = v + h * ddq
                q = pin.integrate(model, q, h * v)
        finally:
            if friction or stop_armature:
                model.armature = self._armature0
        # A non-finite ddq makes v non-finite; two sums see any NaN/Inf (or an overflow: look closer).
        if not math.isfinite(np.add.reduce(q) + np.add.reduce(v)) and not (
            np.isfinite(q).all() and np.isfinite(v).all() and np.isfinite(ddq).all()
        ):
            raise PlantError(
                f"the plant step at t = {self._t:.4f} s gave NaN/Inf (singular contact Jacobian "
                f"or a diverging state): the plant state is unchanged; check the torques"
            )
        self._q, self._v = q, v  # fresh arrays of integrate and of the update
        self._t += self.dt
        lim = None if at_lim is None else (self._lim_j, at_lim, tau_l)
        return self._report(lam, cops, flags, ddq, tau_f, lim)

    def _limit_torque(self, theta: np.ndarray, dtheta: np.ndarray):
        """The joint stops' explicit torque ``−k e − d⁺ θ̇``, ``d⁺`` and ``e ≠ 0``, each (m,).

        ``e`` is the signed penetration (θ − θ_max > 0, θ − θ_min < 0, else 0) of the m limited
        joints; the damper ``d⁺ = d`` acts while the joint moves further in (θ̇ e > 0). The caller
        adds ``h d⁺`` to the armature, which turns ``−d⁺ θ̇`` into ``−d⁺ θ̇⁺``.
        """
        e = np.maximum(theta - self._lim_hi, 0.0) + np.minimum(theta - self._lim_lo, 0.0)
        d = np.where(e * dtheta > 0.0, self._lim_d, 0.0)
        return -self._lim_k * e - d * dtheta, d, e != 0.0

    def limit_energy(self, q=None) -> float:
        """J, potential energy ``½ Σ k e²`` stored in the joint-limit stops at ``q`` (default: the
        plant state); 0 with ``joint_limits=False``. Add it to :meth:`energy` for a balance."""
        if not self._lim_on:
            return 0.0
        q = self._q if q is None else state_vector(q, self.model.nq, "q")
        theta = q[self._lim_iq]
        e = np.maximum(theta - self._lim_hi, 0.0) + np.minimum(theta - self._lim_lo, 0.0)
        return 0.5 * float(self._lim_k @ (e * e))

    def _friction(self, dtheta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``tau_f = −b θ̇ − c tanh(θ̇/v_s)`` and ``D = −∂tau_f/∂θ̇ ≥ 0``, (n,) each."""
        vs = self.coulomb_velocity
        th = np.tanh(dtheta / vs)
        tau_f = -self.viscous_friction * dtheta - self.coulomb_friction * th
        D = self.viscous_friction + self.coulomb_friction * (1.0 - th * th) / vs
        return tau_f, D

    def _check(self, lam: list, flags: list) -> list:
        """OR the contact-model violations of ``lam`` (the contact forces: a sole's wrench in
        LOCAL, a point's force in world axes) into ``flags``.

        ``flags[j k + i]``: contact i, check j in the order of VIOLATION_KEYS. For a sole an
        undefined CoP (f_z <= 0) counts as outside the sole, and for f_z < 0 the friction cone is
        empty (slip); a point contact has no CoP (never ``cop_outside``) and is checked in the
        surface frame of its normal. Returns the CoPs ``(p_x, p_y)`` in the sole frames (NaN
        where f_z <= 0; a point's ``(0, 0)``, its own origin).
        """
        tol, k = self.violation_tol, self.k
        nan = math.nan
        cops = []
        for i, (off, point, f_lo, mu, x0, x1, y0, y1, R_s) in enumerate(self._models):
            if point:
                wx, wy, wz = lam[off : off + 3]
                fx, fy, fz = (R_s[0][j] * wx + R_s[1][j] * wy + R_s[2][j] * wz for j in range(3))
            else:
                fx, fy, fz, mx, my = lam[off : off + 5]
            if fz < -tol:
                flags[i] = True
            if math.hypot(fx, fy) > mu * fz + tol:
                flags[k + i] = True
            if point:
                px = py = 0.0 if fz > 0.0 else nan
            elif fz > 0.0:  # CoP of a wrench at the sole origin: p = (−m_y, m_x) / f_z
                px, py = -my / fz, mx / fz
                if not (x0 <= px <= x1 and y0 <= py <= y1):
                    flags[2 * k + i] = True
            else:
                px = py = nan
                flags[2 * k + i] = True
            if fz < f_lo:
                flags[3 * k + i] = True
            cops.append((px, py))
        return cops

    def _report(self, lam: list, cops: list, flags: list, ddq: np.ndarray, tau_f, lim) -> PlantStep:
        k, points = self.k, self.point_contacts
        H = np.array([cd.oMc1.homogeneous for cd in self._cd_list])  # (k, 4, 4) oMc, sub-step start
        Z = self._Z  # (k, 3, 4) rows f̃, m̃, (p_x, p_y, 0, 1) in the sole frame, homogeneous
        if points:  # (k, 6): a point's force in its surface frame, zero moment
            F_sole = np.zeros((k, 6))
            for (off, point, *_, R_s), c, F in zip(self._models, self.contacts, F_sole):
                F[: c.dim] = lam[off : off + c.dim]
                if point:
                    F[:3] = np.asarray(R_s).T @ F[:3]
        else:
            F_sole = np.array(lam).reshape(k, 6)
        self._Z_fm[...] = F_sole.reshape(k, 2, 3)
        for i, (px, py) in enumerate(cops):
            Z[i, 2, 0] = px
            Z[i, 2, 1] = py
        Y = np.matmul(Z, H[:, :3].transpose(0, 2, 1))  # (k, 3, 3): f, m in world axes, CoP in world
        for i in points:  # the force in world axes as the constraint gives it, at the point
            off = self._models[i][0]
            Y[i, 0] = lam[off : off + 3]
        return PlantStep._deferred(
            self._t,
            F_sole,
            Y[:, :2].reshape(k, 6),
            Y[:, 2],
            True in flags[: 3 * k],
            ddq,
            (cops, flags, H, self._oMc_ref, tau_f, self._n, lim, points),
        )

    def constraint_residual(self) -> float:
        """∞-norm of ``J_c ddq + J̇_c v + Kp e + Kd J_c v`` at the last sub-step [m/s², rad/s²].

        A certificate of the last KKT solve, from the Jacobians Pinocchio computed for it.
        """
        res = 0.0
        for fid, cd, c in zip(self._contact_fids, self._cd_list, self.contacts):
            ref = LOCAL if c.type == "surface6d" else LOCAL_WORLD_ALIGNED
            J = pin.getFrameJacobian(self.model, self.data, fid, ref)
            a_c = J @ self.data.ddq + cd.contact1_acceleration_drift.vector
            err = a_c - cd.contact_acceleration_error.vector
            res = max(res, float(np.abs(err[: c.dim]).max()))
        return res
