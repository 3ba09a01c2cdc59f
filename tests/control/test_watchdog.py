"""The watchdog: after more than ``watchdog_steps`` held steps in a row, pure joint damping.

References: the torque ``-D_pose θ̇`` clipped to ``tau_max`` computed here from the parameters;
the embedded step (the library's watchdog) and the Python DAQP backend (its mirror) against each
other and against that."""

from __future__ import annotations

import numpy as np
import pytest

from hierbal_cli.control import Controller
from hierbal_cli.errors import ControllerError


def _damping(ctrl, v):
    off = ctrl._param_off
    d = ctrl._params[off["posture_D"][0] : off["posture_D"][0] + ctrl.n]
    tmax = ctrl._params[off["tau_max"][0] : off["tau_max"][0] + ctrl.n]
    return np.clip(-d * v[6:], -tmax, tmax)


def _run(robot, lib, backend, steps):
    ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
    refs = ctrl.references_at(robot.q0)
    rng = np.random.default_rng(3)
    v = 0.02 * rng.standard_normal(robot.nv)
    q_nan = robot.q0.copy()
    q_nan[7] = np.nan
    v_nan = v.copy()
    v_nan[-1] = np.nan
    ctrl.set_watchdog(steps)
    out = []
    for q_k, v_k in [(robot.q0, v)] + [(q_nan, v)] * (steps + 4) + [(robot.q0, v_nan)]:
        out.append(ctrl.step(q_k, v_k, refs))
    out.append(ctrl.step(robot.q0, v, refs))  # a step that is not held ends it
    out.append(ctrl.step(q_nan, v, refs))
    return ctrl, v, out


@pytest.mark.parametrize("backend", ["embedded", "daqp"])
def test_held_then_damping_then_over(robot, lib, backend):
    ctrl, v, res = _run(robot, lib, backend, 3)
    good = res[0]
    assert good.status not in ("bad_input", "qp_fallback", "watchdog")
    for r in res[1:4]:  # held steps 1..N hold the last torque
        assert r.status == "bad_input"
        np.testing.assert_array_equal(r.tau, good.tau)
    for r in res[4:8]:  # from step N + 1: joint damping within tau_max
        assert r.status == "watchdog"
        np.testing.assert_array_equal(r.tau, _damping(ctrl, v))
    assert res[8].status == "watchdog"  # v refused: zero torque
    np.testing.assert_array_equal(res[8].tau, np.zeros(ctrl.n))
    assert res[9].status not in ("bad_input", "watchdog")
    assert res[10].status == "bad_input"  # the count starts again
    np.testing.assert_array_equal(res[10].tau, res[9].tau)


def test_embedded_and_python_watchdogs_agree(robot, lib):
    _, _, emb = _run(robot, lib, "embedded", 2)
    _, _, py = _run(robot, lib, "daqp", 2)
    assert [r.status for r in emb] == [r.status for r in py]
    for a, b in zip(emb, py):
        np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=1e-9)  # round-off of the QP paths
        if a.status == "watchdog":
            np.testing.assert_array_equal(a.tau, b.tau)  # the same products and clips


@pytest.mark.parametrize("backend", ["embedded", "daqp"])
def test_off_by_default_holds_for_ever(robot, lib, backend):
    ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
    refs = ctrl.references_at(robot.q0)
    q_nan = robot.q0.copy()
    q_nan[0] = np.nan
    for _ in range(300):
        r = ctrl.step(q_nan, np.zeros(robot.nv), refs)
        assert r.status == "bad_input"
        np.testing.assert_array_equal(r.tau, np.zeros(ctrl.n))  # a fresh context holds zero


@pytest.mark.parametrize("bad", [-1, 1e10, np.nan, True, "3"])
def test_a_bad_watchdog_is_refused_and_changes_nothing(robot, lib, bad):
    ctrl = Controller(robot, "int-over-com", lib=lib)
    before = ctrl._params.copy()
    with pytest.raises(ControllerError, match="watchdog_steps"):
        ctrl.set_watchdog(bad)
    np.testing.assert_array_equal(ctrl._params, before)
