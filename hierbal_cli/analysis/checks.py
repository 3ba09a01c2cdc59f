"""Numerical checks of the theory of Sec. II on the real model (``hierbal analyze``).

Each check returns a :class:`Check`: its worst value over the samples, the tolerance and whether it
passed. The structural checks (projectors, bases, Λ, force mapping, reduced dynamics, CoM-frame
coordinates) run on the generated library through a *provider* (anything with the
:class:`~hierbal_cli.runtime.GeneratedLibrary` methods ``hierarchy``, ``mass_matrix``, ``gravity``,
``task_jacobians``), so a test double with a wrong projector is caught. The closed-loop checks run
the controller on the rigid-contact plant.

Tolerances, per quantity:

* projector and basis identities, block structure: 1e-9 (relative to the largest entry; the
  idempotence of the O(1) projectors absolute). The
  generated core reproduces them to ~1e-14; 1e-9 leaves room for the conditioning of
  ``J M⁻¹ Jᵀ`` (≤ 1e5 at the samples) without hiding a wrong formula (errors O(1)).
* energy balance: the storage ``S = T + Σ V_i`` must change exactly as the power balance of the
  closed loop predicts (damping and the power the null-space projections move between levels,
  see :func:`passivity`). The residual is first-order integration error (0.2–1.6 % of ``S(0)``
  at 1 kHz, halving with the step), so the check extrapolates it to dt → 0 (Richardson): what is
  left must be below 1e-3 of ``S(0)`` (measured ≤ 1.2e-4); a missing power term would not shrink.
  The largest increase of ``S`` is reported, not judged: it is not monotone here.
* local stability: largest real part of the linearised closed loop < 0.
* decoupling in motion: responses above the diagonal ≤ 2e-2 of the excited level's own response
  (they are not zero in motion: the Coriolis coupling μ of eq. (8)), and HRO must exceed 5e-2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..arguments import choice, instance, integer, robot_model
from ..errors import AnalysisError
from ..runtime import GeneratedLibrary
from ..sim import PLANTS
from .common import Check, make_check, resolve_hierarchy, samples
from .motion import decoupling_in_motion, local_stability, passivity
from .structural import structural_checks


@dataclass
class AnalysisReport:
    """The checks of one ``hierbal analyze`` run, with the model, hierarchy and settings."""

    model: str
    hierarchy: str
    samples: int
    seed: int
    checks: list[Check]
    sample_info: list[dict]
    nominal: dict | None
    figures: dict = field(default_factory=dict)
    coupling: np.ndarray | None = None
    coupling_levels: list[str] = field(default_factory=list)
    eigenvalues: np.ndarray | None = None
    energy_curves: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def as_dict(self) -> dict:
        sing = [s for s in self.sample_info if s.get("singular")]
        return {
            "model": self.model,
            "hierarchy": self.hierarchy,
            "samples": self.samples,
            "seed": self.seed,
            "passed": self.passed,
            "checks": [c.as_dict() for c in self.checks],
            "singular_samples": sing,
            "sample_info": self.sample_info,
            "nominal": self.nominal,
            "figures": self.figures,
            "coupling_matrix": None if self.coupling is None else self.coupling.tolist(),
            "coupling_levels": self.coupling_levels,
            "eigenvalues_real_max": None
            if self.eigenvalues is None
            else float(np.max(self.eigenvalues.real)),
            "wall_time_s": self.wall_time_s,
        }


#: the most random configurations :func:`analyze` takes (about 0.1 s each)
MAX_SAMPLES = 10_000


def analyze(
    robot,
    lib,
    hierarchy: str,
    n_samples: int = 100,
    seed: int = 0,
    closed_loop: bool = True,
    provider=None,
    plant: str = "rigid",
) -> AnalysisReport:
    """All checks of ``hierarchy`` (the name of any of the model's hierarchies,
    ``robot.structure.hierarchy_names``; refused with :class:`AnalysisError` naming them). ``plant`` is used for the decoupling in motion; the energy balance and the
    linearisation assume rigid contacts (``v_1 = 0``, eq. 18) and always use the rigid plant."""
    robot_model(robot, AnalysisError)
    instance(lib, GeneratedLibrary, "lib", AnalysisError, "load it with GeneratedLibrary(robot)")
    hierarchy = resolve_hierarchy(robot, hierarchy).name
    n_samples = integer(n_samples, "n_samples", AnalysisError, 0, MAX_SAMPLES)
    seed = integer(seed, "seed", AnalysisError, 0, 2**32 - 1)
    choice(plant, PLANTS, "plant", AnalysisError)
    t0 = time.perf_counter()
    qs = samples(robot, n_samples, seed)
    checks, info, nominal = structural_checks(provider or lib, robot, hierarchy, qs)
    rep = AnalysisReport(robot.name, hierarchy, n_samples, seed, checks, info, nominal)
    if closed_loop:
        (c, c_info), figs, curves = passivity(robot, lib, hierarchy, seed=seed)
        # "within integration error": the residual of the balance must shrink with the step (first
        # order), i.e. come from the integration and not from a missing power term
        _, figs2, _ = passivity(robot, lib, hierarchy, seed=seed, dt=5e-4)
        ratios = [b2 / b1 if b1 > 0 else 0.0 for b1, b2 in zip(figs["balances"], figs2["balances"])]
        c_conv = make_check(
            "energy balance residual halves with the step (integration error only)",
            "Sec. II-D",
            max(ratios),
            0.65,
            f"residual / S(0) at 1 ms: {', '.join(f'{b:.2e}' for b in figs['balances'])}; "
            f"at 0.5 ms: {', '.join(f'{b:.2e}' for b in figs2['balances'])}",
        )
        # The balance itself: extrapolated to dt -> 0 (Richardson, the error being first order) the
        # residual must vanish; a missing power term would leave a residual that does not shrink.
        extrapolated = [abs(2.0 * b2 - b1) for b1, b2 in zip(figs["balances"], figs2["balances"])]
        c = make_check(
            "energy balance: S = T + sum V_i changes as damping + projection power predict (dt -> 0)",
            "Sec. II-D",
            max(extrapolated),
            1e-3,
            f"residual / S(0) extrapolated to dt -> 0 (2 r(dt/2) - r(dt)): "
            f"{', '.join(f'{e:.1e}' for e in extrapolated)}; {c.detail}",
        )
        rep.checks += [c, c_conv, c_info]
        figs["balances_half_step"] = figs2["balances"]
        rep.figures.update(figs)
        rep.energy_curves = curves
        c, ev = local_stability(robot, lib, hierarchy)
        rep.checks.append(c)
        rep.eigenvalues = ev
        c, C, levels = decoupling_in_motion(robot, lib, hierarchy, plant=plant)
        rep.checks.append(c)
        rep.coupling, rep.coupling_levels = C, levels
    rep.wall_time_s = time.perf_counter() - t0
    return rep
