"""Shared fixtures: the Talos model and its generated library (built once if missing or stale).

The tests are grouped by pipeline stage (model, codegen, runtime, control, qp, sim, analysis, io,
cli); ``c/`` holds the fixtures of the C tests (ctest). Randomness is seeded everywhere, Pinocchio's
own generator (``pin.seed``) as well as NumPy's.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest


@pytest.fixture(scope="session")
def robot():
    from hierbal_cli.model import load_model

    return load_model("talos")


@pytest.fixture(scope="session")
def workspace(robot):
    from hierbal_cli.model import workspace

    return workspace(robot)


@pytest.fixture(scope="session")
def lib(robot, workspace):
    from hierbal_cli.runtime import GeneratedLibrary
    from hierbal_codegen import run_codegen

    run_codegen(robot, workspace.generated, workspace.build, workspace.source_root)
    return GeneratedLibrary(robot, ws=workspace)


@pytest.fixture(scope="session")
def random_states(robot):
    """50 seeded configurations within the joint limits (base anywhere nearby) and velocities.
    ``pin.randomConfiguration`` draws from Pinocchio's generator, hence ``pin.seed``."""
    pin.seed(20260101)
    rng = np.random.default_rng(20260101)
    m = robot.model
    lo, hi = m.lowerPositionLimit.copy(), m.upperPositionLimit.copy()
    lo[:3], hi[:3] = -1.0, 1.0
    qs, vs = [], []
    for _ in range(50):
        qs.append(pin.randomConfiguration(m, lo, hi))
        vs.append(rng.normal(size=m.nv))
    return qs, vs
