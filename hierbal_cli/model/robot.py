"""Model TOML → validated configuration → reduced Pinocchio model.

:func:`load_model` validates a model TOML (:mod:`.schema`) and builds the reduced Pinocchio model
(free-flyer root, locked joints removed, armature set) with the nominal configuration ``q0``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import sys
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import pinocchio as pin

from hierbal_cli.base.contract import PARAM_RANGES
from hierbal_cli.base.structure import Structure

from ..errors import ConfigError, ModelError, UnknownFrameError
from .amplitudes import with_amplitudes
from .feasibility import check_feasible
from .resources import resolve_toml
from .schema import UNIVERSE, ModelConfig, parse_config
from .spec import JointValues

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- the robot model


@dataclass
class RobotModel:
    """A reduced Pinocchio model plus the operational frames of the hierarchy.

    Coordinates are Pinocchio's: ``q = (p_base, quat_xyzw, θ) ∈ R^nq``,
    ``v = (v_base, ω_base, θ̇) ∈ R^nv`` with the base twist in the base frame.
    """

    config: ModelConfig
    model: Any  # pinocchio.Model (Pinocchio has no type information)
    q0: np.ndarray  # (nq,) nominal stance, soles flat at z = 0
    frame_ids: dict[str, int]  # the structure's frame keys (contacts', then tasks') -> frame id
    tau_max: np.ndarray  # (n,) URDF effort limits of the actuated joints [Nm]
    joint_names: list[str]  # actuated joints, in v order

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        return self.model.nv

    @property
    def n(self) -> int:
        """Number of actuated joints (nv − 6)."""
        return self.model.nv - 6

    @property
    def mass(self) -> float:
        return float(sum(i.mass for i in self.model.inertias))

    def data(self):
        return self.model.createData()

    def formulation_values(self) -> dict:
        """The parsed values that define the generated model terms (JSON-able, deterministic):
        the name (the symbol prefix), the reduced model's joints and armature, the operational
        frames, the nominal stance ``q0``, mass and torque limits. With the URDF's bytes they fix
        the generated CasADi functions."""
        cfg = self.config
        return {
            "name": self.name,
            "locked": list(cfg.locked),
            "joint_names": list(self.joint_names),
            "armature": [float(a) for a in self.model.armature[6:]],
            "frames": [list(f) for f in cfg.structure.frames],
            "structure": {
                "contacts": [[c.name, c.type] for c in cfg.structure.contacts],
                "tasks": [[t.name, t.type, list(t.frames)] for t in cfg.structure.tasks],
            },
            "custom_frames": [
                [f.name, f.parent, list(f.xyz), list(f.rpy)] for f in cfg.custom_frames
            ],
            "q0": [float(x) for x in self.q0],
            "mass": self.mass,
            "tau_max": [float(x) for x in self.tau_max],
        }

    def params_values(self) -> dict:
        """The parsed structure with its values (contacts, task gains, hierarchies: the defaults
        of the run-time parameters the generated library carries)."""
        return self.config.structure.as_dict()

    @property
    def structure(self) -> Structure:
        """The contacts, tasks and hierarchies (the posture's gains resolved per joint)."""
        return self.config.structure

    @property
    def armature(self) -> np.ndarray:
        """(n,) reflected rotor inertia of the actuated joints [kg m²], joint order."""
        return np.asarray(self.model.armature[6:], dtype=float)

    def content_hash(self) -> str:
        """SHA-256 of what the generated library of this model depends on, apart from hierbal's own
        sources: the URDF's bytes, :meth:`formulation_values` and :meth:`params_values`. Cheap
        (no CasADi, no sources): the runtime compares it with the manifest at load."""
        h = hashlib.sha256()
        h.update(Path(self.config.urdf_path).read_bytes())
        doc = {"formulation": self.formulation_values(), "params": self.params_values()}
        h.update(json.dumps(doc, sort_keys=True).encode())
        return h.hexdigest()


def load_model(name_or_path: str | Path) -> RobotModel:
    """Load and validate a model TOML and build its reduced Pinocchio model.

    Steps, each validating what the next one uses: the TOML against the schema, the URDF, the
    locked joints and the stance angles (names, limits), the reduced model, the custom and the
    operational frames, the per-joint values against the actuated joints, the torque limits, the
    stance ``q0`` (soles flat at z = 0), the contact model against the robot (:mod:`.feasibility`),
    and last the experiment amplitudes the TOML does not give (:mod:`.amplitudes`).
    """
    cfg = parse_config(resolve_toml(name_or_path))
    model = _reduce(_load_urdf(cfg), cfg)
    _add_custom_frames(model, cfg)
    frame_ids = _frame_ids(model, cfg)
    joint_names = [model.names[j] for j in range(2, model.njoints)]
    armature = _resolved(cfg.armature, joint_names)
    K_pose, D_pose = _resolved(cfg.K_pose, joint_names), _resolved(cfg.D_pose, joint_names)
    st = cfg.structure
    tasks = tuple(
        replace(t, gains={"K": tuple(map(float, K_pose)), "D": tuple(map(float, D_pose))})
        if t.type == "posture"
        else t
        for t in st.tasks
    )
    cfg = replace(
        cfg,
        armature=armature,
        K_pose=K_pose,
        D_pose=D_pose,
        structure=replace(st, tasks=tasks),
    )
    _check_rows(model, cfg)
    model.armature = np.concatenate(
        [np.zeros(6), armature]
    )  # reflected rotor inertia (M and the plant)
    tau_max = _torque_limits(model, joint_names)
    q0 = _stance(model, cfg, frame_ids)
    check_feasible(model, q0, frame_ids, cfg)
    cfg = with_amplitudes(cfg, model, q0, frame_ids, tau_max)
    return RobotModel(cfg, model, q0, frame_ids, tau_max, joint_names)


def _resolved(v: JointValues | np.ndarray, joint_names: list[str]) -> np.ndarray:
    """Per-joint values as parsed (:class:`JointValues`) → (n,) in joint order."""
    return v.resolve(joint_names) if isinstance(v, JointValues) else np.asarray(v, dtype=float)


@contextlib.contextmanager
def _captured_stderr():
    """The process's standard error (file descriptor 2) into a list of one string, for the span
    of the block: the URDF parser under Pinocchio prints its errors there itself, which would
    make a second ``Error:`` line beside hierbal's."""
    captured: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no standard error to redirect
        yield captured
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.append(tmp.read().decode("utf-8", errors="replace"))


def _check_inertials(urdf_path) -> None:
    """Every ``<inertial>`` of the URDF physically possible: a finite mass >= 0 and, for a link
    with mass, a finite, positive semi-definite inertia matrix; the robot's mass above 0. (The
    URDF parser reads ``nan`` as a massless link and takes negative values as they are.)"""
    try:
        root = ElementTree.parse(urdf_path).getroot()
    except (ElementTree.ParseError, OSError):
        return  # the parser has accepted it: nothing more to read here
    total = 0.0
    for link in root.iter("link"):
        name = link.get("name", "?")
        inertial = link.find("inertial")
        if inertial is None:
            continue
        where = f"URDF {Path(urdf_path).name}: link {name!r}"
        mass_el = inertial.find("mass")
        mass_text = mass_el.get("value", "0") if mass_el is not None else "0"
        try:
            mass = float(mass_text)
        except ValueError:
            raise ModelError(
                f"{where} has mass {mass_text!r}, not a number: fix the file"
            ) from None
        if not (math.isfinite(mass) and mass >= 0.0):
            raise ModelError(f"{where} has mass {mass:g} kg: give a finite mass >= 0")
        total += mass
        el = inertial.find("inertia")
        if el is None or mass == 0.0:
            continue
        try:
            ixx, ixy, ixz, iyy, iyz, izz = (
                float(el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
            )
        except ValueError:
            raise ModelError(
                f"{where} has an inertia entry that is not a number: fix the file"
            ) from None
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if not np.isfinite(inertia).all():
            raise ModelError(f"{where} has a non-finite inertia: fix the file")
        lowest = float(np.linalg.eigvalsh(inertia)[0])
        if lowest < -1e-9 * max(1.0, float(np.abs(inertia).max())):
            raise ModelError(
                f"{where} has an inertia matrix that is not positive semi-definite (eigenvalue "
                f"{lowest:.3g} kg m²): fix ixx..izz"
            )
    if total <= 0.0:
        raise ModelError(
            f"URDF {Path(urdf_path).name}: the links' masses add up to {total:g} kg: give the links "
            "their masses"
        )


def _load_urdf(cfg: ModelConfig):
    """The URDF's full model on a free-flyer root."""
    with _captured_stderr() as parser_output:
        try:
            full = pin.buildModelFromUrdf(str(cfg.urdf_path), pin.JointModelFreeFlyer())
            exc = None
        except (ValueError, RuntimeError) as e:
            full, exc = None, e
    said = " ".join(" ".join(parser_output).split()).removeprefix("Error: ")
    if exc is not None:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        detail = f"; the parser said: {said[:200]}" if said else ""
        raise ModelError(f"URDF {cfg.urdf_path} does not load ({msg}{detail}): fix the file")
    if said:
        log.info("URDF parser: %s", said)
    _check_inertials(cfg.urdf_path)
    if full.njoints < 2 or full.joints[1].shortname() != "JointModelFreeFlyer":
        raise ModelError("the URDF root could not take a free-flyer joint")
    return full


def _reduce(full, cfg: ModelConfig):
    """Check the locked and stance joints (names, 1 DoF, limits) and lock the locked ones at their
    stance angle; every remaining joint must be a 1-DoF joint."""
    toml = cfg.toml_path.name
    names = [full.names[i] for i in range(2, full.njoints)]
    for key, jn in [("[joints] locked", j) for j in cfg.locked] + [
        ("[stance] joints", j) for j in cfg.stance
    ]:
        if not full.existJointName(jn):
            fixed = any(f.name == jn and f.type == pin.FrameType.FIXED_JOINT for f in full.frames)
            if fixed:
                raise ConfigError(
                    f"{toml}: {key} names {jn!r}, a fixed joint of the URDF (it has no angle): "
                    f"remove it"
                )
            raise ConfigError(
                f"{toml}: {key} names {jn!r}, not a joint of the URDF; valid joints: {', '.join(names)}"
            )
        jid = full.getJointId(jn)
        if jid == 0:
            raise ConfigError(
                f"{toml}: {key} names {jn!r}, Pinocchio's world (not a joint of the robot): remove it"
            )
        if jid == 1:
            raise ConfigError(
                f"{toml}: {key} names {jn!r}, the free-flyer root joint of the floating base "
                f"(the base is never locked, and its pose is solved for at the stance): remove it"
            )
    for jn in cfg.locked:
        j = full.joints[full.getJointId(jn)]
        if j.nv != 1:
            raise ConfigError(
                f"{toml}: [joints] locked names {jn!r} ({j.shortname()}, {j.nv} DoF): only actuated "
                f"1-DoF joints (revolute, continuous, prismatic) can be locked; remove it"
            )
    q_ref = pin.neutral(full)
    for jn, val in cfg.stance.items():
        j = full.joints[full.getJointId(jn)]
        if j.nq != 1:
            raise ConfigError(f"{toml}: [stance] joints.{jn} is not a 1-DoF joint: remove it")
        lo, hi = full.lowerPositionLimit[j.idx_q], full.upperPositionLimit[j.idx_q]
        if np.isfinite(lo) and np.isfinite(hi) and lo < hi and not lo - 1e-9 <= val <= hi + 1e-9:
            raise ConfigError(
                f"{toml}: [stance] joints.{jn} = {val:g} rad is outside the joint's limits "
                f"[{lo:g}, {hi:g}]: fix the angle"
            )
        q_ref[j.idx_q] = val
    lock_ids = [full.getJointId(j) for j in cfg.locked]
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    for j in range(2, model.njoints):
        if model.joints[j].nq != 1 or model.joints[j].nv != 1:
            raise ModelError(
                f"joint {model.names[j]!r} ({model.joints[j].shortname()}) is not a 1-DoF revolute/prismatic "
                f"joint: lock it under [joints] locked in {toml}"
            )
    if model.nv <= 6:
        raise ConfigError(f"{toml}: [joints] locked leaves no actuated joint: lock fewer joints")
    return model


def _add_custom_frames(model, cfg: ModelConfig) -> None:
    """The ``[[frames.custom]]`` frames, at their offsets from existing frames."""
    for cf in cfg.custom_frames:
        if model.existFrame(cf.name):
            raise ConfigError(
                f"{cfg.toml_path.name}: [[frames.custom]] {cf.name!r} is already a frame of the "
                f"URDF: use it as it is or give the new frame another name"
            )
        if not model.existFrame(cf.parent):
            raise UnknownFrameError(
                cf.parent, f"frames.custom {cf.name!r} parent", cfg.toml_path.name
            )
        pf = model.frames[model.getFrameId(cf.parent)]
        placement = pf.placement * pin.SE3(pin.rpy.rpyToMatrix(*cf.rpy), np.asarray(cf.xyz))
        model.addFrame(
            pin.Frame(
                cf.name,
                pf.parentJoint,
                model.getFrameId(cf.parent),
                placement,
                pin.FrameType.OP_FRAME,
            )
        )


def _frame_ids(model, cfg: ModelConfig) -> dict[str, int]:
    """The operational frames of the structure (contacts', then tasks'), by key: frames of the
    model, distinct not only by name but as frames (a custom frame at no offset from another
    operational frame is that frame again: two task spaces on one frame make their stacked
    Jacobian rank deficient)."""
    toml = cfg.toml_path.name
    frame_ids: dict[str, int] = {}
    labels: dict[str, str] = {}
    st = cfg.structure
    owners = [(c.name, f"contacts {c.name!r} frame") for c in st.contacts]
    owners += [(k, f"tasks {t.name!r} frames") for t in st.tasks for k in t.keys]
    for (key, fname), (_, label) in zip(st.frames, owners):
        if fname == UNIVERSE:
            raise ConfigError(
                f"{toml}: [{label}] is {UNIVERSE!r}, the world frame (it does not move with the "
                "robot): name a frame of the robot"
            )
        if not model.existFrame(fname):
            raise UnknownFrameError(fname, label, toml)
        frame_ids[key], labels[key] = model.getFrameId(fname), label
    keys = list(frame_ids)
    for i, a in enumerate(keys):
        fa = model.frames[frame_ids[a]]
        for b in keys[i + 1 :]:
            fb = model.frames[frame_ids[b]]
            if frame_ids[a] == frame_ids[b] or (
                fa.parentJoint == fb.parentJoint and fa.placement.isApprox(fb.placement, 1e-9)
            ):
                raise ConfigError(
                    f"{toml}: [{labels[a]}] ({fa.name!r}) and [{labels[b]}] ({fb.name!r}) are the same "
                    f"frame of the robot: the operational frames must be distinct, give each its own frame"
                )
    return frame_ids


def _check_rows(model, cfg: ModelConfig) -> None:
    """Fewer rows above the posture than the robot has velocities, in every hierarchy: else the
    posture level has no room (and ``J_aug M⁻¹ J_augᵀ`` is singular)."""
    st = cfg.structure
    for h in st.hierarchies:
        rows = st.rows_above_posture(h)
        if rows >= model.nv:
            raise ConfigError(
                f"{cfg.toml_path.name}: [hierarchies.{h.name}] stacks {rows} rows above the posture "
                f"(contacts and tasks) but the robot has nv = {model.nv} velocities: the posture needs "
                f"room, so use fewer or smaller tasks (at most {model.nv - 1} rows)"
            )


def _torque_limits(model, joint_names: list[str]) -> np.ndarray:
    """The URDF's effort limits of the actuated joints (n,) [Nm], all positive and finite."""
    tau_max = np.asarray(model.effortLimit[6:], dtype=float).copy()
    bad = [j for j, t in zip(joint_names, tau_max) if not (np.isfinite(t) and t > 0)]
    if bad or tau_max.shape != (len(joint_names),):
        raise ModelError(
            f"the URDF gives no positive effort limit for {', '.join(bad)}: add "
            f"<limit effort=...> or lock them under [joints] locked"
        )
    r = PARAM_RANGES["tau_max"]  # the range the library checks
    huge = [f"{j} ({t:g} Nm)" for j, t in zip(joint_names, tau_max) if not r.contains(float(t))]
    if huge:
        raise ModelError(
            f"the URDF's effort limit of {', '.join(huge)} is outside {r.text}: give the "
            f"actuator's real limit in <limit effort=...>"
        )
    return tau_max


def soles(cfg: ModelConfig) -> list[str]:
    """The keys of the sole contacts (``surface6d``): the robot stands on them at the stance."""
    return [c.name for c in cfg.structure.contacts if c.type == "surface6d"]


def _stance(model, cfg: ModelConfig, frame_ids: dict[str, int]) -> np.ndarray:
    """Nominal stance: stance joint angles, base placed so the soles (the ``surface6d`` contacts)
    are at z = 0, centred in x/y, each flat, all at one height."""
    keys = soles(cfg)
    toml = cfg.toml_path.name
    if not keys:
        raise ConfigError(
            f"{toml}: [[contacts]] has no surface6d contact (a sole): the robot needs one to stand on"
        )
    q = pin.neutral(model)
    for jn, val in cfg.stance.items():
        if model.existJointName(jn):
            q[model.joints[model.getJointId(jn)].idx_q] = val
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    p = np.mean([data.oMf[frame_ids[k]].translation for k in keys], axis=0)
    q[0:2] -= p[:2]
    q[2] -= p[2]
    pin.framesForwardKinematics(model, data, q)
    for k in keys:
        R = data.oMf[frame_ids[k]].rotation
        if abs(R[2, 2] - 1.0) > 1e-6:
            raise ConfigError(
                f"{toml}: at the stance the sole {model.frames[frame_ids[k]].name!r} is "
                f"not flat (tilt {math.degrees(math.acos(min(1.0, R[2, 2]))):.2f} deg): make hip + knee + "
                f"ankle pitch sum to zero"
            )
    z = [data.oMf[frame_ids[k]].translation[2] for k in keys]
    if max(z) - min(z) > 1e-6:
        raise ConfigError(
            f"{toml}: at the stance the soles are {(max(z) - min(z)) * 1e3:.1f} mm "
            f"apart in height: change the stance so that all are on the floor"
        )
    return q
