"""The physical bound of standing push recovery without a step: the capture point of the linear
inverted pendulum (LIP).

The LIP keeps the CoM at the height ``z`` above the ground; horizontally (along the push
direction ``u``, with the CoP ``p`` and a push force ``F``)::

    ẍ = ω² (x − p) + F / m,        ω = √(g / z)

The capture point ``ξ = x + ẋ / ω`` obeys ``ξ̇ = ω (ξ − p) + F / (m ω)``. The robot can stop
without a step as long as ``ξ`` stays inside the support polygon. The best a flat-footed robot
can do is to put its CoP on the polygon's edge along ``u`` at the instant of the push,
``p = x₀ + d u``, ``d`` the distance from the CoM's ground projection to that edge. For a constant
``F`` over ``[0, T]`` from rest::

    ξ(T) − p = e^{ωT} (F (1 − e^{−ωT}) / (m ω²) − d)       (the largest value over [0, T])

so the largest force survived is ``F_max = m g d / (z (1 − e^{−ωT}))`` and, for a short push,
the impulse ``F T → m ω d``. Only the horizontal part of a push counts: a push at elevation
``φ`` is bounded by ``F_max / cos φ``. The bound ignores angular momentum (the hip strategy, a
flywheel, may do a little better), the time the CoP needs to get to the edge and the torque
limits (real controllers do worse); it is the reference the measured limits are compared with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

#: m/s², gravity of the bound (the plants' is Pinocchio's 9.81).
GRAVITY = 9.81


@dataclass(frozen=True)
class StandingBound:
    """The LIP of a robot at its stance: ``mass`` [kg], ``com`` (3,) [m] world CoM, ``height`` [m]
    above the soles, ``polygon`` (P, 2) [m] the support polygon (convex hull of the sole
    rectangles, counter-clockwise), ``omega`` [1/s] = √(g / height)."""

    mass: float
    com: np.ndarray
    height: float
    polygon: np.ndarray

    @property
    def omega(self) -> float:
        return math.sqrt(GRAVITY / self.height)

    def distance(self, azimuth_deg: float) -> float:
        """m, from the CoM's ground projection to the polygon's edge along the azimuth (from +x
        towards +y)."""
        a = math.radians(azimuth_deg)
        u = np.array([math.cos(a), math.sin(a)])
        c = self.com[:2]
        best = math.inf
        P = self.polygon
        for i in range(len(P)):
            e0, e1 = P[i], P[(i + 1) % len(P)]
            M = np.column_stack([u, e0 - e1])  # c + t u = e0 + s (e1 - e0)
            if abs(np.linalg.det(M)) < 1e-15:
                continue
            t, s = np.linalg.solve(M, e0 - c)
            if t > 0 and -1e-12 <= s <= 1 + 1e-12:
                best = min(best, t)
        return best

    def force(self, azimuth_deg: float, duration: float, elevation_deg: float = 0.0) -> float:
        """N, the largest push of ``duration`` [s] survived without a step:
        ``m g d / (z (1 − e^{−ωT}) cos φ)``."""
        d = self.distance(azimuth_deg)
        horizontal = (
            self.mass * GRAVITY * d / (self.height * (1.0 - math.exp(-self.omega * duration)))
        )
        return horizontal / max(math.cos(math.radians(elevation_deg)), 1e-12)

    def impulse(self, azimuth_deg: float, duration: float, elevation_deg: float = 0.0) -> float:
        """Ns, :meth:`force` × duration (→ ``m ω d / cos φ`` for a short push)."""
        return self.force(azimuth_deg, duration, elevation_deg) * duration

    def short_impulse(self, azimuth_deg: float, elevation_deg: float = 0.0) -> float:
        """Ns, the bound of an instantaneous push, ``m ω d / cos φ`` (what one computes by
        hand); :meth:`impulse` exceeds it by the factor ``ωT / (1 − e^{−ωT})``."""
        d = self.distance(azimuth_deg)
        return self.mass * self.omega * d / max(math.cos(math.radians(elevation_deg)), 1e-12)


def standing_bound(robot) -> StandingBound:
    """The LIP bound of ``robot`` (nominal model) at its stance ``q0``."""
    model = robot.model
    data = model.createData()
    com = np.array(pin.centerOfMass(model, data, robot.q0))
    pin.framesForwardKinematics(model, data, robot.q0)
    corners = []
    ground = []
    for c in robot.structure.contacts:
        if c.type != "surface6d":
            continue  # the soles make the support polygon
        oMs = data.oMf[robot.frame_ids[c.name]]
        for x in c.cop_x:
            for y in c.cop_y:
                corners.append((oMs.rotation @ np.array([x, y, 0.0]) + oMs.translation)[:2])
        ground.append(oMs.translation[2])
    pts = np.array(corners)
    hull = ConvexHull(pts)
    return StandingBound(
        mass=robot.mass, com=com, height=float(com[2] - np.mean(ground)), polygon=pts[hull.vertices]
    )
