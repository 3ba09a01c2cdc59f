"""Shared fixtures: the Talos model and its generated library (built once if missing or stale).

The tests are grouped by pipeline stage (model, codegen, runtime, control, qp, sim, analysis, io,
cli); ``c/`` holds the fixtures of the C tests (ctest). Randomness is seeded everywhere, Pinocchio's
own generator (``pin.seed``) as well as NumPy's.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

#: Markers of whole test modules (pyproject.toml declares them; CONTRIBUTING.md has the inner loop
#: that leaves the slow classes out). Single tests carry their own ``@pytest.mark.<name>``.
MODULE_MARKS: dict[str, tuple[str, ...]] = {
    "test_fuzz_api.py": ("fuzz",),
    "test_fuzz_cli.py": ("fuzz",),
    "test_fuzz_toml.py": ("fuzz",),
    "test_fuzz_library.py": ("fuzz", "subprocess"),
    "test_mujoco_plant.py": ("mujoco", "closed_loop"),
    "test_mujoco_integration.py": ("mujoco", "closed_loop"),
    "test_interrupts.py": ("subprocess",),
    "test_streaming.py": ("subprocess", "closed_loop"),
    "test_viewer.py": ("subprocess", "closed_loop"),
    "test_build.py": ("subprocess",),
    "test_execute.py": ("subprocess", "closed_loop"),
    "test_simulation.py": ("closed_loop",),
    "test_pushes.py": ("closed_loop",),
    "test_recording.py": ("closed_loop",),
    "test_romeo.py": ("slow", "closed_loop"),
    "test_bench.py": ("slow", "subprocess"),
    "test_figures.py": ("slow", "closed_loop"),
    "test_full_disk.py": ("subprocess", "closed_loop"),
    "test_timeseries.py": ("closed_loop",),
}


def pytest_collection_modifyitems(config, items):
    """Apply :data:`MODULE_MARKS`."""
    for item in items:
        for name in MODULE_MARKS.get(item.path.name, ()):
            item.add_marker(getattr(pytest.mark, name))


@pytest.fixture(scope="session")
def robot():
    from hierbal_cli.model import load_model

    return load_model("talos")


def robot_fingerprint(robot) -> str:
    """What a test could change of the shared robot: its parsed values (formulation, parameters,
    experiment amplitudes), the stance and the Pinocchio model's inertias, limits and armature."""
    import hashlib
    import json

    m = robot.model
    h = hashlib.sha256()
    doc = {
        "formulation": robot.formulation_values(),
        "params": robot.params_values(),
        "experiments": dict(robot.config.experiments),
    }
    h.update(json.dumps(doc, sort_keys=True, default=str).encode())
    for a in (robot.q0, m.lowerPositionLimit, m.upperPositionLimit, m.effortLimit, m.armature):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    for inertia in m.inertias:
        h.update(np.ascontiguousarray(inertia.toDynamicParameters()).tobytes())
    return h.hexdigest()


@pytest.fixture(autouse=True)
def _shared_robot_unchanged(request):
    """Every test that takes the session's ``robot`` leaves it as it found it (a test that needs
    another robot loads or copies its own)."""
    if "robot" not in request.fixturenames:
        yield
        return
    robot = request.getfixturevalue("robot")
    before = robot_fingerprint(robot)
    yield
    assert robot_fingerprint(robot) == before, "the test changed the session-scoped robot"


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
