"""Experiment amplitudes scaled from the robot, for those a model TOML does not give.

The paper's amplitudes are TORO's (76.4 kg, CoM about 0.9 m above the soles at its stance). For
another robot they are scaled (the rule is also in :mod:`.schema`'s docstring):

- ``com_step`` (0.05 m), ``hand_step`` (0.1 m), ``hand_sine`` (0.25 m): times ``h / 0.9 m``, ``h``
  the robot's CoM height above the soles at the stance, to the millimetre;
- ``com_rotation_deg`` (12°): kept (an angle does not scale);
- ``hand_load`` (5 kg per hand): times ``m / 76.4 kg``, capped at 60 % of what the arms hold at
  the stance (the load per hand, both hands loaded, at which the first joint between the base and
  a hand reaches its torque limit, gravity included), to 0.1 kg below. On Talos the cap is
  0.6 × 2.5 kg (the elbows): the 1.5 kg its TOML gives.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np
import pinocchio as pin

from .schema import AMPLITUDES

log = logging.getLogger(__name__)

#: The paper's amplitudes (TORO) and the TORO figures they are scaled against.
PAPER = {
    "com_step": 0.05,
    "com_rotation_deg": 12.0,
    "hand_step": 0.10,
    "hand_sine": 0.25,
    "hand_load": 5.0,
}
TORO_MASS = 76.4  # kg
TORO_COM_HEIGHT = 0.9  # m, above the soles at the stance (approximate)
#: Share of the arms' capacity (:func:`arm_capacity`) the scaled hand load may take.
LOAD_SHARE = 0.6


def hand_keys(structure) -> list[str]:
    """The frame keys of the hands: the frames of the ``frame6d`` tasks (the interaction)."""
    return [k for t in structure.tasks if t.type == "frame6d" for k in t.keys]


def sole_keys(structure) -> list[str]:
    """The frame keys of the soles: the ``surface6d`` contacts."""
    return [c.name for c in structure.contacts if c.type == "surface6d"]


def arm_capacity(
    model, data, q0: np.ndarray, frame_ids: dict[str, int], tau_max: np.ndarray, structure
) -> float:
    """Largest mass [kg] on each hand held at ``q0`` with ``|τ_j| <= τ_max,j`` on every joint
    between the base and the hands: ``τ = g(q0) + m b``, ``b = g0 Σ_hands J_z,handᵀ`` (n,)."""
    g = pin.computeGeneralizedGravity(model, data, q0)[6:]  # (n,) holding torque without load
    pin.computeJointJacobians(model, data, q0)
    pin.updateFramePlacements(model, data)
    g0 = float(np.linalg.norm(model.gravity.linear))
    b = np.zeros(model.nv - 6)
    for key in hand_keys(structure):
        J = pin.getFrameJacobian(model, data, frame_ids[key], pin.LOCAL_WORLD_ALIGNED)  # (6, nv)
        b += g0 * J[2, 6:]
    cap = math.inf
    for gj, bj, tj in zip(g, b, tau_max):
        if abs(bj) > 1e-9:
            cap = min(cap, max(0.0, (tj - math.copysign(1.0, bj) * gj) / abs(bj)))
    return float(cap)


def scaled_amplitudes(
    model, q0: np.ndarray, frame_ids: dict[str, int], tau_max: np.ndarray, structure
) -> dict:
    """Every amplitude scaled from the robot (module docstring), with the figures used:
    ``{"amplitudes": {...}, "com_height": h, "mass": m, "arm_capacity": kg}``."""
    data = model.createData()
    com = pin.centerOfMass(model, data, q0)
    pin.framesForwardKinematics(model, data, q0)
    keys = sole_keys(structure)
    z_soles = sum(data.oMf[frame_ids[k]].translation[2] for k in keys) / len(keys)
    h = float(com[2] - z_soles)
    mass = float(sum(i.mass for i in model.inertias))
    r = max(h, 0.0) / TORO_COM_HEIGHT
    amp = {
        k: min(0.5, max(0.001, round(PAPER[k] * r, 3)))
        for k in ("com_step", "hand_step", "hand_sine")
    }
    amp["com_rotation_deg"] = PAPER["com_rotation_deg"]
    cap = arm_capacity(model, data, q0, frame_ids, tau_max, structure)
    amp["hand_load"] = (
        math.floor(10.0 * min(50.0, PAPER["hand_load"] * mass / TORO_MASS, LOAD_SHARE * cap)) / 10.0
    )
    return {
        "amplitudes": {k: amp[k] for k in AMPLITUDES},
        "com_height": h,
        "mass": mass,
        "arm_capacity": cap,
    }


def with_amplitudes(cfg, model, q0: np.ndarray, frame_ids: dict[str, int], tau_max: np.ndarray):
    """``cfg`` with every amplitude: those of the TOML, the others (``cfg.experiments_scaled``)
    scaled from the robot, with a warning that says so."""
    if not cfg.experiments_scaled:
        return cfg
    s = scaled_amplitudes(model, q0, frame_ids, tau_max, cfg.structure)
    scaled = {k: s["amplitudes"][k] for k in cfg.experiments_scaled}
    log.warning(
        "%s: [experiments] gives no %s: scaled from the robot (CoM height %.2f m against TORO's %.1f m, "
        "mass %.1f kg against %.1f kg, arms hold %.1f kg per hand): %s; give them under [experiments] to choose",
        cfg.toml_path.name,
        ", ".join(scaled),
        s["com_height"],
        TORO_COM_HEIGHT,
        s["mass"],
        TORO_MASS,
        s["arm_capacity"],
        ", ".join(f"{k} = {v:g}" for k, v in scaled.items()),
    )
    experiments = {k: cfg.experiments.get(k, scaled.get(k)) for k in AMPLITUDES}
    return replace(cfg, experiments=experiments)
