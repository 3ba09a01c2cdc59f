"""The MuJoCo model of a hierbal robot, generated at run time, and the map between MuJoCo's and
Pinocchio's coordinates (:class:`JointMap`); :class:`~hierbal_cli.sim.mujoco_plant.MujocoPlant` runs it.

The MuJoCo model is generated at run time from the model TOML's URDF (:func:`build_spec`):

* URDF → ``MjSpec`` with ``discardvisual``, ``fusestatic = false`` (every URDF link stays a body,
  e.g. the 0.01 kg sole links), ``inertiafromgeom = false`` and ``balanceinertia = false`` (the
  URDF inertias kept exactly); ``package://`` URIs resolved in ``robot.config.package_dirs``.
* A free joint at the URDF root; the TOML's locked joints deleted, i.e. welded at their lock angle
  (the stance angle, zero unless given) exactly as ``pin.buildReducedModel`` does.
* Collision: the URDF's meshes are dropped. Each contact of the model's structure, a sole
  (``surface6d``), gets a box of its rectangle (``cop_x × cop_y``, :data:`SOLE_THICKNESS` thick)
  on its frame whose bottom face lies in the sole plane, i.e. the box is above the sole frame and
  touches the floor at ``z = 0`` at the stance; a floor plane at ``z = 0``. Only sole–floor pairs
  collide (contype/conaffinity). A point contact (``point3d``) declares no geometry to collide
  with: the MuJoCo plant refuses it (:func:`mujoco_contacts`; the rigid plant holds it).
* A ``motor`` per actuated joint (``ctrl = tau``, ``ctrlrange`` = the URDF effort limit, clamped),
  joint ``armature`` = the TOML's (0.1 kg m²), joint ``damping`` = ``viscous_friction`` and
  ``frictionloss`` = ``coulomb_friction`` (see *Friction* below); URDF joint limits kept
  (``joint_limits``), as in the rigid plant (hard stops there, MuJoCo's limit constraints here).

Contact model (the defaults; see :class:`MujocoPlant`): condim 3 (sliding friction; a box on a
plane gets up to 4 corner contacts, so a foot also resists torsion and rolling through them),
elliptic cones (‖f_t‖ ≤ μ f_n exactly, like the TOML's cone), friction μ = each contact's of the
TOML (Talos: 0.4) unless ``friction`` is given (the floor's is the smallest, and MuJoCo takes the
larger of a pair's), ``solref = (max(0.005, 2h), 1)`` (5 ms time constant, critically damped)
and ``solimp = (0.99, 0.999, 0.001)``; ``impratio = 10`` stiffens the friction rows against
slow creep; Newton solver to 1e-10; MuJoCo's ``Euler`` integrator at ``h = dt / substeps``, which
is the rigid plant's scheme (semi-implicit Euler, joint damping linearly implicit); a sole
contact engages within :data:`CONTACT_MARGIN` = 1 µm of the floor. MuJoCo's constraints are
soft: standing, a sole sinks ~4 µm into the floor, a tangential load inside the cone creeps at
~1e-10 m/s, and the instantaneous response of the contact accelerations to a change of torque
is ≈ (1 − d₀) = 1 % of the unconstrained one (the rigid plant's is 0); these are the figures the
tests hold the plant to.

Coordinates (:class:`JointMap`): Pinocchio ``q = (p, quat_xyzw, θ)``, ``v = (v_B, ω_B, θ̇)`` with
the base twist in the base frame B; MuJoCo ``qpos = (p, quat_wxyz, θ_mj)``,
``qvel = (R v_B, ω_B, θ̇_mj)`` — the free joint's linear velocity is the base origin's velocity
in world axes and its angular velocity is in the body frame — with the hinge order of the MJCF
tree (mapped by joint name). Accelerations: ``qacc = (R (a_B + ω_B × v_B), α_B, θ̈_mj)``.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from ..errors import ModelError, PlantError
from .plant_base import plant_contacts

log = logging.getLogger(__name__)


def _mujoco_warning(text: str) -> None:
    """MuJoCo's warnings go to hierbal's log (``-v``), not to ``MUJOCO_LOG.TXT`` in the working
    folder and standard output, which is what MuJoCo does without a handler. The plant counts
    them too (``data.warning``) and reports instability as a fall."""
    log.warning("MuJoCo: %s", text.strip())


mujoco.set_mju_user_warning(_mujoco_warning)


__all__ = [
    "CONTACT_MARGIN",
    "JointMap",
    "SENSOR_DIM",
    "SOLE_THICKNESS",
    "build_spec",
    "mujoco_contacts",
]

#: m, thickness of the sole collision boxes (only their bottom face matters).
SOLE_THICKNESS = 0.01
#: m, contact margin of the soles: contacts engage at touching distance, so a robot reset with
#: its soles exactly on the floor (the stance q0) is carried from the first step instead of
#: dropping into the floor for a step (which slid the feet by 50 µm).
CONTACT_MARGIN = 1e-6

#: Numbers per sole in ``mjData.sensordata``: contact (found, f (3), m (3), pos (3)), v (3), ω (3).
SENSOR_DIM = 16
_REDUCE_NETFORCE = 3  # the contact sensor's reduce="netforce" (MJCF reader's value)


# --------------------------------------------------------------------------- small helpers


def _quat_wxyz(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
    return np.array([w, x, y, z])


def _rot_wxyz(qw: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = np.asarray(qw, dtype=float) / np.linalg.norm(qw)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


# --------------------------------------------------------------------------- model generation


def mujoco_contacts(robot, contacts=None) -> tuple:
    """The contacts of the MuJoCo model: the structure's (``contacts``: names, default all), each a
    sole (``surface6d``) whose rectangle is its collision box. A point contact (``point3d``) has
    no declared geometry to collide with: refused, naming it and the plant that holds it."""
    out = plant_contacts(robot, contacts)
    points = [c.name for c in out if c.type != "surface6d"]
    if points:
        raise PlantError(
            f"the MuJoCo plant collides soles (surface6d contacts) with the floor, and the point "
            f"contact{'s' if len(points) > 1 else ''} {', '.join(points)} of {robot.name!r} "
            f"declare{'' if len(points) > 1 else 's'} no geometry to collide: use --plant rigid "
            f"(its rigid contacts hold a point) or leave it out of the plant's contacts"
        )
    return out


def _urdf_text(robot, keep_meshes: bool) -> str:
    """The URDF with MuJoCo compiler options and absolute mesh paths (``package://`` resolved)."""
    cfg = robot.config
    try:
        root = ET.fromstring(Path(cfg.urdf_path).read_text())
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"URDF {cfg.urdf_path} cannot be read for MuJoCo ({exc})") from None
    for old in root.findall("mujoco"):  # our compiler options replace any MuJoCo extension
        root.remove(old)
    ET.SubElement(root, "mujoco").append(
        ET.Element(
            "compiler",
            {
                "discardvisual": "true",  # visual meshes are never loaded
                "fusestatic": "false",  # keep every link a body (e.g. the 0.01 kg sole links)
                "inertiafromgeom": "false",  # URDF inertias only
                "balanceinertia": "false",  # ... exactly as given
                "strippath": "false",  # mesh paths are absolute below
                "angle": "radian",
                "autolimits": "true",
            },
        )
    )
    dirs = [Path(p) for p in cfg.package_dirs]
    urdf_dir = Path(cfg.urdf_path).parent
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        rel = uri[len("package://") :] if uri.startswith("package://") else None
        cands = [d / rel for d in dirs] if rel is not None else [urdf_dir / uri]
        path = next((c for c in cands if c.is_file()), None)
        if path is None and keep_meshes:
            raise ModelError(
                f"mesh {uri!r} of {Path(cfg.urdf_path).name} is not in the package dirs "
                f"{[str(d) for d in dirs]}: fix [urdf].package_dirs in {cfg.toml_path.name}"
            )
        mesh.set("filename", str(path if path is not None else cands[0]))
    return ET.tostring(root, encoding="unicode")


def _weld(spec, name: str, angle: float) -> None:
    """Delete joint ``name``, welding its body at ``angle`` (rad for hinges, m for slides)."""
    joint = spec.joint(name)
    body = joint.parent
    if angle != 0.0:
        kind = joint.type
        axis = np.asarray(joint.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        if kind == mujoco.mjtJoint.mjJNT_HINGE:
            R_j = pin.AngleAxis(angle, axis).toRotationMatrix()
            p = np.asarray(joint.pos, dtype=float)
            t_j = p - R_j @ p  # rotation about the joint anchor p (body frame)
        elif kind == mujoco.mjtJoint.mjJNT_SLIDE:
            R_j, t_j = np.eye(3), angle * axis
        else:
            raise ModelError(f"locked joint {name!r} is neither a hinge nor a slide: lock it at 0")
        R_pb = _rot_wxyz(body.quat)  # body in parent
        body.pos = np.asarray(body.pos, dtype=float) + R_pb @ t_j
        body.quat = _quat_wxyz(R_pb @ R_j)
    spec.delete(joint)


def build_spec(
    robot,
    *,
    timestep: float,
    friction: float | Sequence[float],
    solref: tuple[float, float],
    solimp: tuple[float, ...],
    viscous_friction: np.ndarray,
    coulomb_friction: np.ndarray,
    joint_limits: bool = True,
    keep_meshes: bool = False,
    contacts=None,
):
    """The ``MjSpec`` of ``robot`` standing on a floor (see the module docstring).

    Returns ``(spec, root_name, sole_geoms, sole_sites)`` — the name of the body carrying the free
    joint and the names of the added sole boxes and sole sites (in the order of ``contacts``, the
    soles of :func:`mujoco_contacts`, default all the structure's). ``friction``: one μ for every
    contact, or one per contact. ``viscous_friction``/``coulomb_friction`` are (n,) in
    Pinocchio's joint order.

    One function on purpose: one construction sequence of the MJCF (joints, bodies, geoms, sites,
        actuators, options), each part referring to the parts built before it.
    """
    cfg, model = robot.config, robot.model
    spec = mujoco.MjSpec.from_string(_urdf_text(robot, keep_meshes))
    spec.modelname = f"hierbal_{robot.name}"
    if keep_meshes:  # collision meshes as visual-only geoms (no mass: inertiafromgeom false)
        spec.compiler.discardvisual = False  # the URDF visuals are gone already (parse time)
        for g in spec.geoms:
            g.contype, g.conaffinity, g.group = 0, 0, 1
    else:
        for g in list(spec.geoms):
            spec.delete(g)
        for mesh in list(spec.meshes):
            spec.delete(mesh)

    roots = spec.worldbody.bodies  # direct children of the world
    root = roots[0] if len(roots) == 1 else None
    if root is None:
        raise ModelError(f"URDF {cfg.urdf_path.name} does not have exactly one root link")
    root.add_freejoint(name="root_joint")

    # Locked joints at the angles of pin.buildReducedModel (stance value, else 0).
    for name in cfg.locked:
        _weld(spec, name, float(cfg.stance.get(name, 0.0)))

    names = [model.names[j] for j in range(2, model.njoints)]
    mj_names = {j.name for j in spec.joints} - {"root_joint"}
    if mj_names != set(names):
        raise ModelError(
            f"the MuJoCo model's joints differ from the reduced Pinocchio model's: "
            f"extra {sorted(mj_names - set(names))}, missing {sorted(set(names) - mj_names)}"
        )
    arm = np.asarray(model.armature, dtype=float)
    tau_max = np.asarray(robot.tau_max, dtype=float)
    for k, name in enumerate(names):
        jnt = spec.joint(name)
        jnt.armature = float(arm[6 + k])
        jnt.damping = [float(viscous_friction[k]), 0.0, 0.0]  # linear coefficient only
        jnt.frictionloss = float(coulomb_friction[k])
        jnt.stiffness = [0.0, 0.0, 0.0]
        if not joint_limits:
            jnt.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        act = spec.add_actuator(name=name, target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
        act.gear = [1.0, 0, 0, 0, 0, 0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-float(tau_max[k]), float(tau_max[k])]

    # Sole boxes and sites, placed with Pinocchio's frame placement in the parent joint's body.
    soles = mujoco_contacts(robot, contacts)
    mus = (
        [float(friction)] * len(soles)
        if isinstance(friction, (int, float))
        else [float(x) for x in friction]
    )
    if len(mus) != len(soles):
        raise PlantError(f"friction: give one μ or {len(soles)} (one per contact), got {len(mus)}")
    imp5 = (list(solimp) + [0.95, 0.001, 0.5, 2.0][len(solimp) - 1 :])[:5]  # MuJoCo's defaults
    geoms, sites = [], []
    for c, mu in zip(soles, mus):
        (x0, x1), (y0, y1) = c.cop_x, c.cop_y
        half = np.array([(x1 - x0) / 2, (y1 - y0) / 2, SOLE_THICKNESS / 2])
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, SOLE_THICKNESS / 2])  # bottom at z = 0
        fname = c.frame
        frame = model.frames[model.getFrameId(fname)]
        body = root if frame.parentJoint == 1 else spec.joint(model.names[frame.parentJoint]).parent
        jMf = frame.placement
        q_f = _quat_wxyz(jMf.rotation)
        site = body.add_site(name=f"{fname}_site", pos=jMf.translation.copy(), quat=q_f)
        geom = body.add_geom(
            name=f"{fname}_box",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=half,
            pos=jMf.translation + jMf.rotation @ centre,
            quat=q_f,
        )
        geom.contype, geom.conaffinity, geom.condim = 2, 1, 3
        geom.margin = CONTACT_MARGIN
        geom.friction = [mu, 0.005, 0.0001]
        geom.solref, geom.solimp = list(solref), imp5
        geom.mass, geom.density = 0.0, 0.0
        geom.rgba = [0.8, 0.3, 0.2, 1.0]
        geoms.append(geom.name)
        sites.append(site.name)
    floor = spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05]
    )
    floor.contype, floor.conaffinity, floor.condim = 1, 2, 3
    floor.friction = [min(mus), 0.005, 0.0001]  # a pair takes the larger: each sole's own
    floor.solref, floor.solimp = list(solref), imp5

    # Sensors, SENSOR_DIM numbers per sole (evaluated by MuJoCo at each step's start state):
    # net floor-on-sole contact (found, force, torque about pos, pos; world axes), and the sole
    # site's linear and angular velocity (world axes).
    for gname, sname in zip(geoms, sites):
        sen = spec.add_sensor(name=f"{gname}_contact", type=mujoco.mjtSensor.mjSENS_CONTACT)
        sen.objtype, sen.objname = mujoco.mjtObj.mjOBJ_GEOM, "floor"
        sen.reftype, sen.refname = mujoco.mjtObj.mjOBJ_GEOM, gname
        bits = sum(
            1 << int(f)
            for f in (
                mujoco.mjtConDataField.mjCONDATA_FOUND,
                mujoco.mjtConDataField.mjCONDATA_FORCE,
                mujoco.mjtConDataField.mjCONDATA_TORQUE,
                mujoco.mjtConDataField.mjCONDATA_POS,
            )
        )
        sen.intprm = [bits, _REDUCE_NETFORCE, 1]  # data fields, reduce = netforce, num = 1
        for kind in (mujoco.mjtSensor.mjSENS_FRAMELINVEL, mujoco.mjtSensor.mjSENS_FRAMEANGVEL):
            sen = spec.add_sensor(type=kind)
            sen.objtype, sen.objname = mujoco.mjtObj.mjOBJ_SITE, sname

    opt = spec.option
    opt.timestep = timestep
    opt.gravity = np.asarray(model.gravity.linear, dtype=float)
    return spec, root.name, geoms, sites


class JointMap:
    """Pinocchio ↔ MuJoCo state conversion for one pair of models (joints matched by name).

    ``to_mujoco``/``from_mujoco`` map ``(q, v) ↔ (qpos, qvel)``: quaternion xyzw ↔ wxyz, base
    linear velocity base frame ↔ world (``v_mj = R v_B``), angular velocity in the base frame in
    both, hinges permuted by name.
    """

    def __init__(self, pin_model, mj_model, root_joint: str = "root_joint"):
        self.nq, self.nv = pin_model.nq, pin_model.nv
        if (mj_model.nq, mj_model.nv) != (self.nq, self.nv):
            raise ModelError(
                f"MuJoCo model (nq, nv) = {(mj_model.nq, mj_model.nv)} differs from Pinocchio's "
                f"{(self.nq, self.nv)}"
            )
        jr = mj_model.joint(root_joint)
        if int(jr.type[0]) != mujoco.mjtJoint.mjJNT_FREE or int(jr.qposadr[0]) != 0:
            raise ModelError(f"{root_joint!r} must be MuJoCo's first joint and a free joint")
        iq, iv = [], []
        for j in range(2, pin_model.njoints):
            jm = mj_model.joint(pin_model.names[j])
            iq.append(int(jm.qposadr[0]))
            iv.append(int(jm.dofadr[0]))
        self.idx_q = np.array(iq)  # (n,) qpos index of Pinocchio's q[7 + k]
        self.idx_v = np.array(iv)  # (n,) qvel index of Pinocchio's v[6 + k]
        self._R = np.empty(9)  # scratch rotation (row-major)

    def to_mujoco(self, q, v=None) -> tuple[np.ndarray, np.ndarray]:
        """``(qpos (nq,), qvel (nv,))`` of the Pinocchio state ``(q, v)`` (v default zero)."""
        q = np.asarray(q, dtype=float)
        qpos = np.empty(self.nq)
        qpos[:3] = q[:3]
        qpos[3] = q[6]
        qpos[4:7] = q[3:6]
        qpos[self.idx_q] = q[7:]
        qvel = np.zeros(self.nv)
        if v is not None:
            v = np.asarray(v, dtype=float)
            R = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
            qvel[:3] = R @ v[:3]
            qvel[3:6] = v[3:6]
            qvel[self.idx_v] = v[6:]
        return qpos, qvel

    def from_mujoco(self, qpos, qvel=None) -> tuple[np.ndarray, np.ndarray]:
        """``(q (nq,), v (nv,))`` of the MuJoCo state (qvel default zero)."""
        qpos = np.asarray(qpos, dtype=float)
        q = np.empty(self.nq)
        q[:3] = qpos[:3]
        q[3:6] = qpos[4:7]
        q[6] = qpos[3]
        q[7:] = qpos[self.idx_q]
        v = np.zeros(self.nv)
        if qvel is not None:
            qvel = np.asarray(qvel, dtype=float)
            R = _rot_wxyz(qpos[3:7])
            v[:3] = R.T @ qvel[:3]
            v[3:6] = qvel[3:6]
            v[6:] = qvel[self.idx_v]
        return q, v

    def acc_from_mujoco(self, qacc, qpos, qvel) -> np.ndarray:
        """Pinocchio ``ddq (nv,)`` of MuJoCo's ``qacc`` at the state ``(qpos, qvel)``.

        ``d/dt (R v_B) = R (a_B + ω_B × v_B)``, so ``a_B = Rᵀ qacc_lin − ω_B × v_B``.
        """
        R = self._R
        mujoco.mju_quat2Mat(R, np.asarray(qpos[3:7], dtype=float))  # normalises
        Rm = R.reshape(3, 3)
        vx, vy, vz = (Rm.T @ qvel[:3]).tolist()  # v_B
        wx, wy, wz = qvel[3:6].tolist()
        ddq = np.empty(self.nv)
        ddq[:3] = Rm.T @ qacc[:3]
        ddq[0] -= wy * vz - wz * vy
        ddq[1] -= wz * vx - wx * vz
        ddq[2] -= wx * vy - wy * vx
        ddq[3:6] = qacc[3:6]
        ddq[6:] = qacc[self.idx_v]
        return ddq

    def velocity_map(self, q) -> np.ndarray:
        """``T (nv, nv)`` with ``qvel = T v`` at ``q``: ``M_pin = Tᵀ M_mj T``."""
        q = np.asarray(q, dtype=float)
        T = np.zeros((self.nv, self.nv))
        T[:3, :3] = pin.Quaternion(q[6], q[3], q[4], q[5]).normalized().toRotationMatrix()
        T[3:6, 3:6] = np.eye(3)
        T[self.idx_v, 6 + np.arange(self.nv - 6)] = 1.0
        return T


# --------------------------------------------------------------------------- the plant
