"""Seeded fuzzing of the Python API: hostile values (wrong types, wrong shapes, NaN, infinities,
huge numbers, booleans, bytes, objects) for every argument of the public entry points. Each call
either works or raises a :class:`HierbalError` subclass, never a bare ``TypeError``,
``ValueError``, ``AttributeError`` or a crash; a controller step never raises and never returns a
NaN torque; a refused value leaves the object as it was."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hierbal_cli import (
    Controller,
    GeneratedLibrary,
    HierbalError,
    MujocoPlant,
    References,
    RigidContactPlant,
    SimOptions,
    analyze,
    load_model,
    run_simulation,
)
from hierbal_cli.qp import QPParams

#: examples per entry point (each call is refused before any work: ~1 ms)
EXAMPLES = 100

HOSTILE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.complex_numbers(),
    st.text(max_size=6),
    st.binary(max_size=6),
    st.lists(st.floats(allow_nan=True), max_size=5),
    st.lists(st.lists(st.integers(), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
    st.just(object()),
    st.builds(np.zeros, st.integers(0, 40)),
    st.builds(lambda n: np.full(n, np.nan), st.integers(1, 40)),
    st.just(np.array(["x", "y"])),
    st.just(np.zeros((2, 3, 4))),
)


def _settings():
    return settings(
        max_examples=EXAMPLES,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


def _typed_or_fine(call, value):
    try:
        call(value)
    except HierbalError as exc:
        assert str(exc) and "\n" not in str(exc), repr(exc)


@pytest.fixture(scope="module")
def ctrl(robot, lib):
    return Controller(robot, "int-over-com", lib=lib)


def _entry_points(robot, lib, ctrl):
    q0, v0 = robot.q0, np.zeros(robot.nv)
    short = SimOptions(duration=0.002)
    points = {
        "load_model": lambda v: load_model(v),
        "Controller(robot)": lambda v: Controller(v, lib=lib),
        "Controller(hierarchy)": lambda v: Controller(robot, v, lib=lib),
        "Controller(backend)": lambda v: Controller(robot, backend=v, lib=lib),
        "Controller(friction)": lambda v: Controller(
            robot, backend="clarabel", friction=v, lib=lib
        ),
        "Controller(lib)": lambda v: Controller(robot, lib=v),
        "Controller(gains)": lambda v: Controller(robot, gains=v, lib=lib),
        "Controller(gains.interaction)": lambda v: Controller(
            robot, gains={"interaction": v}, lib=lib
        ),
        "Controller(gains.posture.K)": lambda v: Controller(
            robot, gains={"posture": {"K": v}}, lib=lib
        ),
        "Controller(cond_min)": lambda v: Controller(robot, cond_min=v, lib=lib),
        "Controller(qp_params)": lambda v: Controller(robot, qp_params=v, lib=lib),
        "Controller(qp_settings)": lambda v: Controller(
            robot, backend="daqp", qp_settings=v, lib=lib
        ),
        "set_gains": lambda v: ctrl.set_gains(v),
        "references_at": lambda v: ctrl.references_at(v),
        "References(structure)": lambda v: References(v, robot.n),
        "References(posture_theta_d)": lambda v: References(
            robot.structure, robot.n, posture_theta_d=v
        ),
        "run_simulation(experiment)": lambda v: run_simulation(robot, v, "hro", short, lib=lib),
        "run_simulation(hierarchy)": lambda v: run_simulation(robot, "com-step", v, short, lib=lib),
        "run_simulation(opts)": lambda v: run_simulation(robot, "com-step", "hro", v, lib=lib),
        "RigidContactPlant(robot)": lambda v: RigidContactPlant(v),
        "RigidContactPlant(dt)": lambda v: RigidContactPlant(robot, dt=v),
        "RigidContactPlant(mass_scale)": lambda v: RigidContactPlant(robot, mass_scale=v),
        "RigidContactPlant(viscous_friction)": lambda v: RigidContactPlant(
            robot, viscous_friction=v
        ),
        "MujocoPlant(robot)": lambda v: MujocoPlant(v),
        "GeneratedLibrary(robot)": lambda v: GeneratedLibrary(v),
        "GeneratedLibrary(ws)": lambda v: GeneratedLibrary(robot, ws=v),
        "analyze(n_samples)": lambda v: analyze(robot, lib, "hro", n_samples=v, closed_loop=False),
        "analyze(seed)": lambda v: analyze(
            robot, lib, "hro", n_samples=0, seed=v, closed_loop=False
        ),
        "analyze(hierarchy)": lambda v: analyze(robot, lib, v, n_samples=0, closed_loop=False),
        "QPParams.from_robot": lambda v: QPParams.from_robot(v),
    }
    for field in (
        "plant",
        "backend",
        "duration",
        "dt",
        "substeps",
        "viscous_friction",
        "coulomb_friction",
        "mass_scale",
        "inject_nan_at",
    ):
        points[f"SimOptions({field})"] = lambda v, f=field: run_simulation(
            robot, "com-step", "hro", SimOptions(**{"duration": 0.002, f: v}), lib=lib
        )
    return points, q0, v0


def test_every_entry_point_raises_only_typed_errors(robot, lib, ctrl):
    points, _, _ = _entry_points(robot, lib, ctrl)
    params0 = ctrl.params.copy()
    counted = {}

    def fuzzer(name, call):
        @_settings()
        @given(HOSTILE)
        def run(value):
            counted[name] = counted.get(name, 0) + 1
            _typed_or_fine(call, value)

        return run

    for name, call in points.items():
        try:
            fuzzer(name, call)()
        except Exception as exc:
            raise AssertionError(f"{name}: {type(exc).__name__}: {exc}") from exc
    assert ctrl.params.tolist() == params0.tolist()  # refused gains left the controller as it was
    assert sum(counted.values()) >= EXAMPLES * len(points) * 0.8


@pytest.mark.parametrize("backend", ["embedded", "daqp"])
def test_step_never_raises_and_never_returns_nan(robot, lib, backend):
    ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
    q0, v0 = robot.q0, np.zeros(robot.nv)
    refs = ctrl.references_at(q0)
    good = ctrl.step(q0, v0, refs)
    assert good.status == "ok"

    @_settings()
    @given(
        st.sampled_from(["q", "v", "refs", "field"]),
        HOSTILE,
        st.sampled_from(list(refs.fields)),
    )
    def run(which, value, field):
        q, v, r = q0, v0, refs
        if which == "q":
            q = value
        elif which == "v":
            v = value
        elif which == "refs":
            r = value
        else:
            r = refs.copy()
            try:
                setattr(r, field, value)
            except HierbalError:
                return
        res = ctrl.step(q, v, r)
        assert np.all(np.isfinite(res.tau)) and res.tau.shape == (robot.n,), res
        if res.status == "bad_input":
            assert "holding the last torque" in res.message

    run()
