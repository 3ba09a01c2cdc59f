"""The embedded step (``<m>_hb_step``, one ctypes call) against the Python DAQP path of the same
formulation, its input checks, and its contexts.

The C replay of ``ctest`` checks the same answers from a C program; here they go through
``Controller(backend="embedded")``.
"""

from __future__ import annotations

import importlib.util
import threading
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.control import Controller
from hierbal_cli.errors import ControllerError


def _fixtures():
    path = Path(__file__).parents[1] / "c" / "fixtures.py"
    spec = importlib.util.spec_from_file_location("hb_c_fixtures", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def segments(robot, lib):
    return list(_fixtures().replay_segments(robot, lib))


@pytest.mark.slow
@pytest.mark.closed_loop
def test_embedded_step_equals_the_python_daqp_path(robot, lib, segments):
    """Every segment of the replay fixture (closed loops, refused inputs, a singular hierarchy, an
    infeasible contact model, torque limits below gravity, hostile states): the same status, tau
    to tau_max, F_bal to m g and s, within the segment's tolerances (see tests/c/fixtures.py)."""
    mg = robot.mass * 9.81
    seen = set()
    for name, variant, params, (tol, tol_active), rows in segments:
        h = robot.structure.hierarchies[variant].name
        emb = Controller(robot, h, backend="embedded", lib=lib)
        emb._ctx.set_params(params)
        tau_max = params[emb._param_off["tau_max"][0] :][: robot.n]
        refs = emb.references_at(robot.q0)
        refs.F_bal_d_default = False
        for k, (q, v, ref, py) in enumerate(rows):
            refs.buffer[:] = ref
            r = emb.step(q, v, refs)
            seen.add(r.status)
            t = tol_active if py.status in ("relaxed", "saturated", "recovered") else tol
            assert r.status == py.status, (
                f"{name} step {k}: {r.status} vs {py.status} ({py.message})"
            )
            assert (np.abs(r.tau - py.tau) / tau_max).max() <= t, f"{name} step {k}: tau"
            assert np.abs(r.F_bal - py.F_bal).max() / mg <= t, f"{name} step {k}: F_bal"
            assert np.abs(r.s - py.s).max() <= t, f"{name} step {k}: s"
    assert seen == {
        "ok",
        "relaxed",
        "saturated",
        "recovered",
        "qp_fallback",
        "bad_input",
        "singular",
    }, seen


@pytest.mark.parametrize("backend", ("embedded", "daqp", "clarabel"))
def test_refused_inputs(robot, lib, backend):
    """Each class of bad input gives bad_input with its own message and holds the last torque;
    step never raises and never returns a non-finite torque (C and Python alike)."""
    ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
    q0, v0 = robot.q0, np.zeros(robot.nv)
    refs = ctrl.references_at(q0)
    good = ctrl.step(q0, v0, refs)
    assert good.status == "ok"

    def q_with(i=None, x=0.0, quat=1.0):
        q = q0.copy()
        if i is not None:
            q[i] = x
        q[3:7] *= quat
        return q

    cases = {
        "NaN/Inf in the configuration": (q_with(7, np.nan), v0, None),
        "NaN/Inf in the velocity": (q0, np.full(robot.nv, np.inf), None),
        "configuration q is out of range": (q_with(0, 1e160), v0, None),
        "base quaternion q[3:7] is not unit": (q_with(3, 1e160), v0, None),
        "velocity v is out of range": (q0, np.full(robot.nv, 1e308), None),
        "base quaternion q[3:7] is zero": (q_with(quat=0.0), v0, None),
        "reference quaternion (a task's _quat field) is zero": (q0, v0, ("com_quat", np.zeros(4))),
        "reference quaternion (a task's _quat field) is not unit": (
            q0,
            v0,
            ("com_quat", 1.1 * refs.com_quat),
        ),
        "NaN/Inf in the references": (q0, v0, ("com_pos", np.array([0.0, np.nan, 0.0]))),
        "a reference is out of range": (q0, v0, ("com_ff", np.full(6, 1e9))),
    }
    for words, (q, v, edit) in cases.items():
        r_refs = refs.copy()
        if edit is not None:
            setattr(r_refs, edit[0], edit[1])
        res = ctrl.step(q, v, r_refs)
        assert res.status == "bad_input" and words in res.message, (words, res.status, res.message)
        assert np.array_equal(res.tau, good.tau) and np.isfinite(res.tau).all()
        assert res.qp is None
    for words, (q, v, r) in {
        "shape": (q0[:-1], v0, refs),
        "numbers": (["a"] * robot.nq, v0, refs),
        "References": (q0, v0, refs.buffer),
    }.items():
        res = ctrl.step(q, v, r)  # wrong types and shapes too: refused, never raised
        assert res.status == "bad_input" and words in res.message, (words, res.message)
        assert np.array_equal(res.tau, good.tau) and res.qp is None


@pytest.mark.parametrize("backend", ("embedded", "daqp"))
def test_non_unit_base_quaternion_is_normalised_within_the_tolerance(robot, lib, backend):
    ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
    rng = np.random.default_rng(2)
    q = pin.integrate(robot.model, robot.q0, 0.05 * rng.normal(size=robot.nv))
    v = 0.1 * rng.normal(size=robot.nv)
    refs = ctrl.references_at(robot.q0)
    a = ctrl.step(q, v, refs).tau.copy()
    ctrl.reset()
    q2 = q.copy()
    q2[3:7] *= 1 + 5e-4
    b = ctrl.step(q2, v, refs)
    assert b.status in ("ok", "relaxed") and np.abs(a - b.tau).max() < 1e-9


def test_contexts_are_independent_across_threads(robot, lib):
    """Two embedded controllers stepped concurrently from two threads give the answers each gives
    alone: no state is shared between contexts (the ctypes call releases the GIL)."""
    pin.seed(7)
    rng = np.random.default_rng(7)
    states = [
        (
            pin.integrate(robot.model, robot.q0, 0.05 * rng.normal(size=robot.nv)),
            0.2 * rng.normal(size=robot.nv),
        )
        for _ in range(300)
    ]

    def run(h):
        c = Controller(robot, h, lib=lib)
        refs = c.references_at(robot.q0)
        return np.array([c.step(q, v, refs).tau for q, v in states])

    alone = {h: run(h) for h in ("int-over-com", "hro")}
    got = {}
    threads = [threading.Thread(target=lambda h=h: got.__setitem__(h, run(h))) for h in alone]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for h in alone:
        assert np.array_equal(got[h], alone[h]), h


def test_library_refuses_invalid_parameters(robot, lib):
    ctrl = Controller(robot, "int-over-com", lib=lib)
    p = ctrl.params.copy()
    p[ctrl._param_off["sole_l_cop_x"][0]] = 1.0  # cop_x min > max
    with pytest.raises(
        ControllerError,
        match=r"parameter sole_l_cop_x refused \(sole_l's cop_x = \[1, 0.1\]\): .* is not \(min, max\) with min < max",
    ):
        ctrl._ctx.set_params(p)
    p = ctrl.params.copy()
    p[ctrl._param_off["sole_r_mu"][0]] = np.nan
    with pytest.raises(
        ControllerError,
        match=r"parameter sole_r_mu\[0\] .* is nan: give a finite value in \(0, 10\]",
    ):
        ctrl._ctx.set_params(p)


def test_embedded_result_carries_the_certificate(robot, lib):
    """The QP result of an embedded step derives its certificate numbers from the step's own
    residuals: eq. (11) met to the certificate tolerance, contact margins inside the model."""
    ctrl = Controller(robot, "com-over-int", lib=lib)
    refs = ctrl.references_at(robot.q0)
    refs.com_pos[2] += 0.03
    r = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert r.status == "ok" and r.qp.ok and r.qp.backend == "embedded"
    assert r.qp.eq_residual < 1e-6 * robot.mass * 9.81
    assert r.qp.max_violation <= 1e-6
    m = r.qp.margins
    assert (m.normal >= -1e-6).all() and (m.friction >= -1e-6).all() and (m.cop >= -1e-9).all()
    assert r.core_us > 0 and r.qp_us > 0 and r.total_us >= r.core_us
