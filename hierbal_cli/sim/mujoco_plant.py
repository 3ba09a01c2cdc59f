"""A second plant on MuJoCo: the same robot on unilateral, frictional (soft) sole contacts (the
soles of the model's structure; a point contact is refused, see
:func:`~hierbal_cli.sim.mujoco_model.mujoco_contacts`).

Where :class:`~hierbal_cli.sim.RigidContactPlant` welds the contacts to the ground and only
*reports* when the contact wrench leaves the contact model, :class:`MujocoPlant` lets the feet
lift, tilt about an edge and slide, and the robot fall. Same interface: ``reset``,
``q``/``v``/``t`` in Pinocchio's coordinates, ``step(tau, external) -> PlantStep``, ``energy``;
plus :attr:`MujocoPlant.fell` and :attr:`MujocoPlant.time_of_fall`.

The MuJoCo model and the coordinate map are :mod:`hierbal_cli.sim.mujoco_model`'s.

Friction: MuJoCo's ``frictionloss`` is a (soft) *set-valued* Coulomb constraint, |τ_f| ≤ c with
stiction at θ̇ = 0, solved by the constraint solver; the rigid plant uses the smooth
``c tanh(θ̇ / v_s)`` with v_s = 0.01 rad/s, which has no stiction (a joint under a load below c
creeps at a speed ≈ v_s · atanh(load / c) there, and only by the constraint softness here).
For |θ̇| ≫ v_s both give ``−c sign(θ̇)``. Viscous ``damping`` is the same ``−b θ̇`` in both,
integrated implicitly in both. :attr:`PlantStep.tau_friction` is MuJoCo's damper force plus the
frictionloss constraint forces.

Contact reports (:class:`PlantStep`, as the rigid plant's): per sole the net floor-on-sole wrench
of its contacts (a MuJoCo ``contact`` sensor with ``reduce="netforce"``, moved to the sole origin),
in sole axes and in world axes (LOCAL_WORLD_ALIGNED), the CoP, and the flags OR-ed over the
sub-steps: ``lift_off`` (normal force ≤ :attr:`MujocoPlant.lift_force`), ``slip`` (a loaded sole
sliding faster than :attr:`MujocoPlant.slip_velocity` — the physical counterpart of the rigid
plant's cone check; MuJoCo's forces never leave the cone), ``cop_outside`` (only at zero force:
the contact points are the rectangle's), ``below_f_min``. ``drift`` is the sole pose error
against the pose at :meth:`MujocoPlant.reset`.

Falls: :attr:`MujocoPlant.fell` is set (with :attr:`~MujocoPlant.time_of_fall` and
:attr:`~MujocoPlant.fall_reason`) when the base drops below 70 % of its height at reset, its z axis
tilts beyond 45°, or a sole has had no contact for 0.5 s (the controller has no stepping). The
simulation goes on after a fall — but only the soles collide, so the body then passes through the
floor: the numbers after ``time_of_fall`` are not physical, and the caller is expected to stop.
A state that diverges after a fall is frozen (no exception); before a fall it raises.
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np
import pinocchio as pin

from ..arguments import NotNumbers, array, float_array, integer, number, robot_model, shown
from ..errors import ModelError, PlantError
from .mujoco_model import (
    CONTACT_MARGIN,
    SENSOR_DIM,
    SOLE_THICKNESS,
    JointMap,
    build_spec,
    mujoco_contacts,
)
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
    scale_inertias,
    state_vector,
    substep_count,
)
from .rigid import VIOLATION_KEYS, PlantStep

log = logging.getLogger(__name__)

__all__ = [
    "CONTACT_MARGIN",
    "FALL_REASONS",
    "JointMap",
    "MujocoPlant",
    "SOLE_THICKNESS",
    "build_spec",
]

#: Values of :attr:`MujocoPlant.fall_reason`.
FALL_REASONS = ("height", "tilt", "foot_airborne")


class MujocoPlant(PlantBase):
    """A hierbal robot on MuJoCo's soft, unilateral, frictional contacts at its soles (the
    ``surface6d`` contacts of its structure, in declaration order).

    Parameters
    ----------
    robot : hierbal_cli.model.RobotModel
    dt : float
        Controller period [s]; one :meth:`step` advances by ``dt``, torque held.
    substeps : int
        MuJoCo steps of ``h = dt / substeps`` per :meth:`step` (default 1: ``h`` = 1 ms at 1 kHz,
        the contact time constant 5 ms is 5 h; 2 halves the rest penetration and the settling
        transients at twice the cost).
    viscous_friction, coulomb_friction : float or (n,)
        Joint ``damping`` b [Nms/rad] and ``frictionloss`` c [Nm] (set-valued Coulomb friction,
        compared with the rigid plant's ``c tanh(θ̇/v_s)`` in the module docstring).
    mass_scale : float or dict
        As for :class:`RigidContactPlant`: body masses and rotational inertias about the body CoM
        scaled per rigid body of the reduced model (``{link or joint name: factor}``).
    com_offset : (3,)
        As for :class:`RigidContactPlant`: the whole-body CoM at the stance moved by this [m, world
        axes]; every MuJoCo body of the moved rigid body gets the same world shift.
    friction : float, optional
        Floor/sole friction coefficient for every sole; default each contact's μ of the TOML, so
        that the plant slips exactly when the controller's friction cone is violated (pass e.g.
        0.8 for a realistic floor on which μ = 0.4 is a safety margin).
    solref, solimp : contact softness (MuJoCo's); default ``(max(0.005, 2h), 1)`` and
        ``(0.99, 0.999, 0.001)``.
    impratio : float
        Friction-to-normal impedance ratio of the elliptic cones (default 10).
    noslip_iterations : int
        MuJoCo's post-solver that removes friction creep (default 0: standing creep ~1e-10 m/s).
    joint_limits : bool
        Keep the URDF joint limits (default True, as the rigid plant's stops).
    keep_meshes : bool
        Keep the collision meshes as visual-only geoms (for rendering; slower to load).
    contacts : sequence of contact names, optional
        The soles of the model's structure that collide (default all its contacts; a point
        contact is refused).

    Attributes
    ----------
    fell : bool
        A fall was detected since the last :meth:`reset` (criteria in the module docstring).
    time_of_fall : float or None
        Plant time [s] of the step that detected it; ``fall_reason`` one of :data:`FALL_REASONS`.
    mj_model, mj_data : the MuJoCo model and data (read them; :meth:`reset` and :meth:`step` own
        the state). ``map`` is the :class:`JointMap`; ``model`` the Pinocchio model with the
        same mass mismatch.
    """

    #: N, a sole with a normal force at or below this has lifted off (``lift_off``).
    lift_force = 1.0
    #: m/s, a loaded sole whose sliding speed ``‖v_xy‖ + |ω_z| r`` (``r``: farthest corner of
    #: the rectangle) exceeds this slips (``slip``). Soft-contact creep standing: ~1e-10 m/s.
    slip_velocity = 5e-3
    #: Tolerance of the CoP/f_min checks: N for forces, m for the CoP.
    violation_tol = 1e-6
    #: A fall: base height below this fraction of its height at reset ...
    fall_height_ratio = 0.7
    #: ... or the base z axis tilted more than this from the vertical [rad] ...
    fall_tilt = math.radians(45.0)
    #: ... or a sole without any contact for longer than this [s].
    fall_airborne_time = 0.5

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
        solref=None,
        solimp=(0.99, 0.999, 0.001),
        impratio: float = 10.0,
        noslip_iterations: int = 0,
        joint_limits: bool = True,
        keep_meshes: bool = False,
        contacts=None,
    ):
        """Validate the options, build and compile the MuJoCo model, set its solver options and the mass
        mismatch, and map it to Pinocchio's. One construction sequence on purpose: each step uses the
        compiled model of the previous one."""
        self.robot = robot_model(robot, PlantError)
        self._n = robot.model.nv - 6
        self.dt = control_period(dt)
        self.substeps = substep_count(substeps)
        self.h = self.dt / self.substeps
        self.viscous_friction = joint_vector(viscous_friction, self._n, "viscous_friction")
        self.coulomb_friction = joint_vector(coulomb_friction, self._n, "coulomb_friction")

        #: the contacts (soles) of the plant, and each one's friction coefficient
        self.contacts = mujoco_contacts(robot, contacts)
        mu_ground = None if friction is None else ground_friction(friction)
        self.contact_mu = tuple(c.mu if mu_ground is None else mu_ground for c in self.contacts)
        self.mu = min(self.contact_mu)
        self.friction = self.mu if mu_ground is None else mu_ground
        if solref is None:
            solref = (max(0.005, 2.0 * self.h), 1.0)
        ref = array(solref, (2,), "solref (timeconst, dampratio)", PlantError)
        self.solref: tuple[float, float] = (float(ref[0]), float(ref[1]))
        if not (self.solref[0] > 0 and self.solref[1] > 0):
            raise PlantError(f"solref must be (timeconst > 0 s, dampratio > 0), got {self.solref}")
        try:
            imp = float_array(solimp).reshape(-1)
        except NotNumbers as why:
            raise PlantError(
                f"solimp must be (d0, dwidth, width[, mid, power]), got {why}"
            ) from None
        if (
            not 3 <= imp.size <= 5
            or not np.isfinite(imp).all()
            or not (0 < imp[0] < 1 and 0 < imp[1] < 1 and imp[2] > 0)
        ):
            raise PlantError(
                f"solimp must be (d0, dwidth, width[, mid, power]) with d0, dwidth in (0, 1) and "
                f"width > 0 m, got {shown(solimp)}"
            )
        self.solimp = tuple(float(x) for x in imp)

        # Pinocchio's reduced model with the same mass mismatch: the reference for the checks.
        self.model = pin.Model(robot.model)
        factors = mass_factors(self.model, mass_scale)
        scale_inertias(self.model, factors)
        j_moved, d_moved = offset_com(self.model, com_offset, robot.q0)
        self.mass = float(sum(Y.mass for Y in self.model.inertias))  # kg

        spec, root, geoms, sites = build_spec(
            robot,
            timestep=self.h,
            friction=self.contact_mu,
            solref=self.solref,
            solimp=self.solimp,
            viscous_friction=self.viscous_friction,
            coulomb_friction=self.coulomb_friction,
            joint_limits=joint_limits,
            keep_meshes=keep_meshes,
            contacts=[c.name for c in self.contacts],
        )
        try:
            self.mj_model = spec.compile()
        except ValueError as exc:
            detail = "; ".join(ln.strip() for ln in str(exc).splitlines() if ln.strip())  # one line
            raise ModelError(
                f"MuJoCo cannot compile the model of {robot.name!r} ({detail}): fix the URDF (e.g. a "
                f"link's <inertia> that no body can have) or use --plant rigid"
            ) from None
        m = self.mj_model
        opt = m.opt
        opt.integrator = mujoco.mjtIntegrator.mjINT_EULER  # the rigid plant's scheme
        opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC  # ‖f_t‖ ≤ μ f_n, the TOML's cone
        opt.impratio = number(impratio, "impratio", PlantError, 0.0, 1e6, open_lo=True)
        opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
        opt.iterations, opt.ls_iterations, opt.tolerance = 50, 50, 1e-10
        opt.noslip_iterations = integer(noslip_iterations, "noslip_iterations", PlantError, 0, 1000)
        opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET  # a bad step is ours to handle
        # No island discovery: the same answers bit for bit, ~3 µs less per step (one island here).
        opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
        self.mj_data = mujoco.MjData(m)
        self._scratch = mujoco.MjData(m)  # energy, drift(q)

        self.map = JointMap(self.model, m)
        self.root_body = m.body(root).id  # MuJoCo body of the free joint
        self.sole_geom_ids = [m.geom(g).id for g in geoms]  # the sole boxes, contact_frames order
        self._sole_sites = [m.site(s).id for s in sites]
        self.sole_site_ids = list(self._sole_sites)  # the sole frames as MuJoCo sites
        self.k = len(self._sole_sites)
        self.contact_frames = tuple(c.frame for c in self.contacts)
        # per sole: f_min − tol [N], the rectangle widened by tol [m], the farthest corner [m]
        tol = self.violation_tol
        self._sole_models = [
            (
                c.f_min - tol,
                c.cop_x[0] - tol,
                c.cop_x[1] + tol,
                c.cop_y[0] - tol,
                c.cop_y[1] + tol,
                float(np.linalg.norm([[x, y] for x in c.cop_x for y in c.cop_y], axis=1).max()),
            )
            for c in self.contacts
        ]

        # The bodies of each Pinocchio joint: mass scaling and external wrenches.
        self._body_joint = self._pin_joint_of_bodies()
        for b in range(1, m.nbody):
            s = factors.get(self._body_joint[b], 1.0)
            if s != 1.0:
                m.body_mass[b] *= s
                m.body_inertia[b] *= s
        if j_moved:
            self._move_body(j_moved, d_moved)
        if factors or j_moved:
            mujoco.mj_setConst(m, self.mj_data)
        self._joint_body = {j: b for b, j in reversed(list(enumerate(self._body_joint))) if j > 0}
        self._check_inertia()

        self._ext_cache: dict = {}
        self._oMc_ref: list = []
        self._t = 0.0
        self.reset(robot.q0)

    # ----------------------------------------------------------------- construction helpers

    def _pin_joint_of_bodies(self) -> list:
        """Pinocchio joint id of each MuJoCo body (0 for the world): the first joint up the tree."""
        m, model = self.mj_model, self.model
        out = [0] * m.nbody
        for b in range(1, m.nbody):
            a = b
            while a != 0 and m.body_jntnum[a] == 0:
                a = int(m.body_parentid[a])
            if a == 0:
                continue  # welded to the world: not part of the robot
            jname = m.joint(int(m.body_jntadr[a])).name
            out[b] = 1 if jname == "root_joint" else model.getJointId(jname)
        return out

    def _move_body(self, j: int, d: np.ndarray) -> None:
        """Shift the CoM of every MuJoCo body of Pinocchio joint ``j`` by ``d`` (3,) [m, world
        axes at q0]: the rigid move of :func:`~hierbal_cli.sim.plant_base.offset_com`."""
        m, data = self.mj_model, self._scratch
        data.qpos[:], _ = self.map.to_mujoco(self.robot.q0)
        mujoco.mj_kinematics(m, data)
        for b in range(1, m.nbody):
            if self._body_joint[b] == j:
                m.body_ipos[b] += data.xmat[b].reshape(3, 3).T @ d

    def _check_inertia(self) -> None:
        """Total mass and CoM at q0 of MuJoCo's model against Pinocchio's (to 1e-9)."""
        m, d = self.mj_model, self._scratch
        mass_mj = float(m.body_mass[1:].sum())
        if abs(mass_mj - self.mass) > 1e-9 * self.mass:
            raise ModelError(
                f"MuJoCo's model of {self.robot.name!r} weighs {mass_mj:.12g} kg, Pinocchio's "
                f"{self.mass:.12g} kg: the URDF import lost or added bodies"
            )
        q0 = self.robot.q0
        d.qpos[:], _ = self.map.to_mujoco(q0)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        c_pin = pin.centerOfMass(self.model, self.model.createData(), q0)
        err = float(np.abs(d.subtree_com[0] - c_pin).max())
        if err > 1e-9:
            raise ModelError(
                f"MuJoCo's CoM of {self.robot.name!r} at q0 is {err:.3g} m off Pinocchio's: the "
                f"URDF import changed the inertias"
            )

    # ----------------------------------------------------------------- state

    def reset(self, q, v=None) -> None:
        """Set the state (copied), t = 0, no fall; the sole poses become the drift references.

        ``q ∈ R^nq`` (quaternion xyzw, normalised), ``v ∈ R^nv`` (default zero; base twist in
        the base frame). Contact forces are a function of the state in MuJoCo (no memory): they
        build up within the first steps as the soles sink by the rest penetration (a few µm)
        and take the load.
        """
        q, v = base_state(q, v, self.model.nq, self.model.nv)
        m, d = self.mj_model, self.mj_data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = self.map.to_mujoco(q, v)
        mujoco.mj_forward(m, d)
        self._t = 0.0
        self._oMc_ref = [self._site_pose(d, s) for s in self._sole_sites]
        self._z0 = float(d.qpos[2])
        self._airborne = np.zeros(self.k)  # s without any contact, per sole
        self._last = self._contacts([False] * (4 * self.k))  # at the reset state
        self._airborne[:] = 0.0
        self.fell = False
        self.time_of_fall: float | None = None
        self.fall_reason: str | None = None
        self._frozen = False

    @property
    def q(self) -> np.ndarray:
        """(nq,) configuration, Pinocchio's convention (a copy)."""
        return self.map.from_mujoco(self.mj_data.qpos)[0]

    @property
    def v(self) -> np.ndarray:
        """(nv,) velocity, base twist in the base frame (a copy)."""
        return self.map.from_mujoco(self.mj_data.qpos, self.mj_data.qvel)[1]

    def to_mujoco(self, q, v=None) -> tuple[np.ndarray, np.ndarray]:
        """``(qpos, qvel)`` of a Pinocchio state (see :class:`JointMap`)."""
        return self.map.to_mujoco(q, v)

    def from_mujoco(self, qpos, qvel=None) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` of a MuJoCo state (see :class:`JointMap`)."""
        return self.map.from_mujoco(qpos, qvel)

    @staticmethod
    def _site_pose(d, sid: int) -> pin.SE3:
        return pin.SE3(d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy())

    # ----------------------------------------------------------------- kinematics and energy

    def drift(self, q=None) -> np.ndarray:
        """(k, 6) sole error ``log6(oMc_ref⁻¹ · oMc)`` (linear [m], angular [rad]) at ``q``."""
        d = self._scratch
        if q is None:
            d.qpos[:] = self.mj_data.qpos
        else:
            d.qpos[:], _ = self.map.to_mujoco(state_vector(q, self.model.nq, "q"))
        mujoco.mj_kinematics(self.mj_model, d)
        return contact_errors(self._oMc_ref, [self._site_pose(d, s) for s in self._sole_sites])

    def energy(self) -> tuple[float, float]:
        """``(T, V)`` [J]: ``T = ½ vᵀ M v`` (M incl. armature), ``V = −m g·c``; MuJoCo's values."""
        m, d = self.mj_model, self._scratch
        d.qpos[:] = self.mj_data.qpos
        d.qvel[:] = self.mj_data.qvel
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_energyPos(m, d)
        mujoco.mj_energyVel(m, d)
        return float(d.energy[1]), float(d.energy[0])

    def mass_matrix(self, q=None) -> np.ndarray:
        """MuJoCo's ``M (nv, nv)`` incl. armature, in Pinocchio's coordinates (``Tᵀ M_mj T``)."""
        m, d = self.mj_model, self._scratch
        q = self.q if q is None else state_vector(q, self.model.nq, "q")
        d.qpos[:], _ = self.map.to_mujoco(q)
        mujoco.mj_fwdPosition(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        T = self.map.velocity_map(q)
        return T.T @ M @ T

    # ----------------------------------------------------------------- stepping

    def _external(self, external) -> list:
        """``{frame: (6,) wrench}`` → list of (MuJoCo body, frame origin in the body, f, m)."""
        return [
            (b, p, w[:3], w[3:])
            for (b, p), w in external_wrenches(external, self._ext_cache, self._frame_target)
        ]

    def save_model(self, path) -> None:
        """Save the compiled MuJoCo model (options, contacts, actuators and any mass mismatch
        included) as MJB, bit for bit: the model of the C closed loop. Readable by the same MuJoCo
        version only (the XML writer keeps 6 digits and loses the options set after compiling)."""
        mujoco.mj_saveModel(self.mj_model, str(path), None)

    def external_target(self, name) -> tuple[int, np.ndarray]:
        """(MuJoCo body, point in that body's frame) where an external wrench at frame ``name``
        acts (see :meth:`_apply_external`)."""
        return self._frame_target(name)

    def _frame_target(self, name) -> tuple[int, np.ndarray]:
        """(MuJoCo body of the frame's parent joint, frame origin in that body's frame)."""
        frame = self.model.frames[frame_id(self.model, name, "external", self.robot.name)]
        if frame.parentJoint == 0:
            raise PlantError(f"external: frame {name!r} is fixed to the world: pick a robot frame")
        return self._joint_body[frame.parentJoint], frame.placement.translation.copy()

    def _apply_external(self, ext: list) -> None:
        """Set ``xfrc_applied`` (force, torque about the body CoM, world axes) at the current
        kinematics: a wrench (f, m) at the frame origin p is (f, m + (p − c) × f) at the CoM c."""
        d = self.mj_data
        d.xfrc_applied[:] = 0.0
        for b, p_local, f, mo in ext:
            rx, ry, rz = (d.xpos[b] + d.xmat[b].reshape(3, 3) @ p_local - d.xipos[b]).tolist()
            fx, fy, fz = f.tolist()
            d.xfrc_applied[b, :3] += f
            d.xfrc_applied[b, 3:] += mo
            d.xfrc_applied[b, 3:] += (ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx)

    def step(self, tau, external=None) -> PlantStep:
        """Advance by ``dt`` with the joint torques ``tau ∈ R^n`` (Pinocchio's joint order) held.

        Torques beyond the URDF effort limits are clamped (``ctrlrange``). ``external`` maps
        frame names to wrenches ``(f [N], m [Nm])`` in world axes at the frame origin. Bad input
        raises ``PlantError`` and leaves the state unchanged, as does a non-finite result
        before a fall; after a fall (:attr:`fell`) a diverging state is frozen instead and the
        step reports it without raising.
        """
        tau = joint_torques(tau, self._n, self.robot.joint_names)
        ext = self._external(external)

        m, d = self.mj_model, self.mj_data
        flags = [False] * (4 * self.k)
        if self._frozen:  # a fallen robot that diverged: time runs, the state stays
            self._t += self.dt
            return self._report(self._last, np.zeros(self.model.nv), flags)
        saved = (
            d.qpos.copy(),
            d.qvel.copy(),
            d.qacc_warmstart.copy(),
            d.time,
            self._airborne.copy(),
        )
        d.ctrl[:] = tau
        last = self.substeps - 1
        for s in range(self.substeps):
            if s == last:
                qpos0, qvel0 = d.qpos.copy(), d.qvel.copy()
            if ext:
                mujoco.mj_step1(m, d)
                self._apply_external(ext)
                mujoco.mj_step2(m, d)
            else:
                mujoco.mj_step(m, d)
            contacts = self._contacts(flags)
        if ext:
            d.xfrc_applied[:] = 0.0
        if not (np.isfinite(d.qvel).all() and np.isfinite(d.qacc).all()):
            d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.time, self._airborne[:] = saved
            mujoco.mj_forward(m, d)
            if not self.fell:
                raise PlantError(
                    f"the MuJoCo step at t = {self._t:.4f} s gave NaN/Inf (a diverging state): "
                    f"the plant state is unchanged; check the torques"
                )
            self._frozen = True
            self._t += self.dt
            return self._report(self._last, np.zeros(self.model.nv), [False] * (4 * self.k))
        self._t += self.dt
        self._last = contacts
        self._detect_fall()
        return self._report(contacts, self.map.acc_from_mujoco(d.qacc, qpos0, qvel0), flags)

    def _contacts(self, flags: list) -> list:
        """Per sole ``(o, R, F_w, F_s, cop)`` of the sub-step just taken (its start state): sole
        origin and rotation (row-major), the floor-on-sole wrench (f, m) at the sole origin in
        world and in sole axes (6 floats each), the CoP (x, y) in the sole frame or None.

        ORs the contact checks into ``flags`` (``flags[4 i + j]``: sole i, VIOLATION_KEYS[j]) and
        counts each sole's time without contact. Plain floats: this runs every sub-step.
        """
        d = self.mj_data
        sd = d.sensordata.tolist()
        xp, xm = d.site_xpos.tolist(), d.site_xmat.tolist()
        f_lift, v_slip = self.lift_force, self.slip_velocity
        out = []
        for i, (sid, model) in enumerate(zip(self._sole_sites, self._sole_models)):
            f_lo, x0, x1, y0, y1, r_sole = model
            b = SENSOR_DIM * i
            o, R = xp[sid], xm[sid]
            k = 4 * i
            if sd[b] > 0:  # contacts found: the net wrench (f, m about pos) moved to o
                fx, fy, fz, tx, ty, tz, px, py, pz = sd[b + 1 : b + 10]
                rx, ry, rz = px - o[0], py - o[1], pz - o[2]
                mx, my, mz = tx + ry * fz - rz * fy, ty + rz * fx - rx * fz, tz + rx * fy - ry * fx
                F_w = [fx, fy, fz, mx, my, mz]
                F_s = [  # Rᵀ f, Rᵀ m with R row-major
                    R[0] * fx + R[3] * fy + R[6] * fz,
                    R[1] * fx + R[4] * fy + R[7] * fz,
                    R[2] * fx + R[5] * fy + R[8] * fz,
                    R[0] * mx + R[3] * my + R[6] * mz,
                    R[1] * mx + R[4] * my + R[7] * mz,
                    R[2] * mx + R[5] * my + R[8] * mz,
                ]
                self._airborne[i] = 0.0
            else:
                F_w, F_s = [0.0] * 6, [0.0] * 6
                self._airborne[i] += self.h
            fn = F_s[2]
            if fn <= f_lift:
                flags[k] = True
            elif math.hypot(sd[b + 10], sd[b + 11]) + abs(sd[b + 15]) * r_sole > v_slip:
                flags[k + 1] = True  # a loaded sole sliding: ‖v_xy‖ + |ω_z| r
            if fn > 0.0:  # CoP of a wrench at the sole origin: p = (−m_y, m_x) / f_z
                cop = (-F_s[4] / fn, F_s[3] / fn)
                if not (x0 <= cop[0] <= x1 and y0 <= cop[1] <= y1):
                    flags[k + 2] = True
            else:
                cop = None
                flags[k + 2] = True
            if fn < f_lo:
                flags[k + 3] = True
            out.append((o, R, F_w, F_s, cop))
        return out

    def _detect_fall(self) -> None:
        """Set :attr:`fell` (once): base below ``fall_height_ratio`` of its height at reset, the
        base z axis tilted beyond ``fall_tilt``, or a sole without contact for longer than
        ``fall_airborne_time``."""
        if self.fell:
            return
        qpos = self.mj_data.qpos
        w, x, y, z = qpos[3:7].tolist()
        cos_tilt = 1.0 - 2.0 * (x * x + y * y) / (w * w + x * x + y * y + z * z)  # R_zz
        reason = None
        if qpos[2] < self.fall_height_ratio * self._z0:
            reason = "height"
        elif cos_tilt < math.cos(self.fall_tilt):
            reason = "tilt"
        elif max(self._airborne) > self.fall_airborne_time:
            reason = "foot_airborne"
        if reason is not None:
            self.fell, self.time_of_fall, self.fall_reason = True, self._t, reason

    def _report(self, contacts: list, ddq: np.ndarray, flags: list) -> PlantStep:
        d, k, nan = self.mj_data, self.k, math.nan
        cop_s, drift = [], []
        cop_w: list[tuple[float, float, float] | list[float]] = []
        for ref, (o, R, _, _, cop) in zip(self._oMc_ref, contacts):
            if cop is None:
                cop_s.append((nan, nan))
                cop_w.append((nan, nan, nan))
            else:
                cx, cy = cop
                cop_s.append(cop)
                cop_w.append([o[r] + R[3 * r] * cx + R[3 * r + 1] * cy for r in range(3)])
            oMc = pin.SE3(np.array(R).reshape(3, 3), np.array(o))
            drift.append(pin.log6(ref.actInv(oMc)).vector)
        # Joint friction of the sub-step: damping (qfrc_damper) + frictionloss rows of the solver.
        tau_f = d.qfrc_damper[self.map.idx_v]
        nf = d.nf
        if nf:
            ne = d.ne
            tau_mj = np.zeros(self.model.nv)
            np.add.at(tau_mj, d.efc_id[ne : ne + nf], d.efc_force[ne : ne + nf])
            tau_f += tau_mj[self.map.idx_v]
        f = np.array(flags, dtype=bool).reshape(k, 4)
        return PlantStep(
            t=self._t,
            F_sole=np.array([c[3] for c in contacts]),
            F_world=np.array([c[2] for c in contacts]),
            cop_sole=np.array(cop_s),
            cop_world=np.array(cop_w),
            violations={key: f[:, j].copy() for j, key in enumerate(VIOLATION_KEYS)},
            violated=bool(f[:, :3].any()),
            ddq=ddq,
            drift=np.array(drift),
            tau_friction=tau_f,
        )
