"""Load-time checks of the contact model against the robot: what makes every step infeasible is
refused before anything runs.

- ``f_min`` (eq. 13) against the weight: standing still, the contacts together carry ``m g``, so
  their ``f_min`` may add up to at most ``m g`` (the contract's ``f_min_weight`` relation, which
  the library and the controller check too);
- at the stance, the CoM's ground projection must lie in the support polygon (the convex hull of
  the soles' CoP rectangles ``cop_x × cop_y``, eq. 15): else no sole wrenches hold the robot
  still.

μ > 0, CoP min < max, positive gains, torque limits and weights are checked by the schema and the
loader.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from hierbal_cli.base.contract import CONSTANTS

from ..errors import ConfigError


def check_feasible(model, q0: np.ndarray, frame_ids: dict[str, int], cfg) -> None:
    """Refuse a contact model no step can meet at the stance ``q0`` (see the module docstring)."""
    toml, st = cfg.toml_path.name, cfg.structure
    data = model.createData()
    mass = float(sum(i.mass for i in model.inertias))
    weight = mass * CONSTANTS["gravity"]
    total = sum(c.f_min for c in st.contacts)
    if not total <= weight:
        raise ConfigError(
            f"{toml}: [[contacts]] f_min adds up to {total:g} N but the contacts together carry the "
            f"weight, {weight:.1f} N ({mass:.2f} kg): lower f_min so that the sum is at most that"
        )
    com = pin.centerOfMass(model, data, q0)
    pin.framesForwardKinematics(model, data, q0)
    corners = []
    for c in st.contacts:
        if c.type != "surface6d":
            continue
        oMs = data.oMf[frame_ids[c.name]]  # sole frame in world
        for x in c.cop_x:
            for y in c.cop_y:
                corners.append((oMs.translation + oMs.rotation @ np.array([x, y, 0.0]))[:2])
    hull = ConvexHull(np.array(corners))  # (4 per sole, 2) world x, y
    margin = hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]  # <= 0 inside
    if np.any(margin > 1e-9):
        raise ConfigError(
            f"{toml}: at the stance the CoM (x, y) = ({com[0]:.3f}, {com[1]:.3f}) m is {1e3 * margin.max():.1f} mm "
            f"outside the support polygon of the soles ([[contacts]] cop_x, cop_y): change the stance, the sole "
            f"frames or the sole rectangles"
        )
