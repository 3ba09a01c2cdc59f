"""Load-time checks of the contact model against the robot: what makes every step infeasible is
refused before anything runs.

- ``f_min`` (eq. 13) per sole against the weight: standing still, the soles together carry
  ``m g``, so ``2 f_min <= m g`` (:func:`hierbal_cli.base.contract.f_min_max`, which the library and the
  controller check too);
- at the stance, the CoM's ground projection must lie in the support polygon (the convex hull of
  the two sole rectangles ``px × py``, eq. 15): else no sole wrenches hold the robot still.

μ > 0, CoP min < max, positive gains, torque limits and weights are checked by the schema and the
loader.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from hierbal_cli.base.contract import N_SOLES, f_min_max

from ..errors import ConfigError


def check_feasible(model, q0: np.ndarray, frame_ids: dict[str, int], cfg) -> None:
    """Refuse a contact model no step can meet at the stance ``q0`` (see the module docstring)."""
    toml, c = cfg.toml_path.name, cfg.contact
    data = model.createData()
    mass = float(sum(i.mass for i in model.inertias))
    f_max = f_min_max(mass)  # the same bound as the library's check of a params vector
    if not c.f_min <= f_max:
        weight = f_max * N_SOLES
        raise ConfigError(
            f"{toml}: [contact] f_min = {c.f_min:g} N per sole cannot be met: the two soles together carry "
            f"the weight, {weight:.1f} N ({mass:.2f} kg), so f_min must be at most {f_max:.1f} N: lower it"
        )
    com = pin.centerOfMass(model, data, q0)
    pin.framesForwardKinematics(model, data, q0)
    corners = []
    for key in ("sole_l", "sole_r"):
        oMs = data.oMf[frame_ids[key]]  # sole frame in world
        for x in c.px:
            for y in c.py:
                corners.append((oMs.translation + oMs.rotation @ np.array([x, y, 0.0]))[:2])
    hull = ConvexHull(np.array(corners))  # (8, 2) world x, y
    margin = hull.equations[:, :2] @ com[:2] + hull.equations[:, 2]  # <= 0 inside
    if np.any(margin > 1e-9):
        raise ConfigError(
            f"{toml}: at the stance the CoM (x, y) = ({com[0]:.3f}, {com[1]:.3f}) m is {1e3 * margin.max():.1f} mm "
            f"outside the support polygon of the soles ([contact] px, py): change the stance, the sole frames "
            f"or the sole rectangles"
        )
