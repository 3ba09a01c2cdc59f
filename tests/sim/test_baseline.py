"""The paper's 15 experiment runs against the recorded baseline (``tools/record_baseline.py``):
a change of the code's structure must not change what the controller answers.

Tolerances, per quantity, on every stored step: ``tau`` 1e-12 of the largest torque limit,
``F_bal`` 1e-12 of ``m g``, ``s`` 1e-12; the status codes exactly; the counts exactly but for
``torque_saturated_steps``, which may differ by one step: the step's ``saturated`` flag compares
``|τ_j| > τ_max,j`` exactly, and a QP answer on an active torque limit sits there to round-off, so
one ulp decides it (measured after the structure became data: 1 step in hand-step under
Int-over-CoM and under HRO, τ equal to 1e-14 of τ_max); the metrics 1e-9 relative (they decide
the experiments' verdicts). The closed loop feeds round-off back into the state; measured
differences are ≤ 6e-14 (τ, F_bal) and ≤ 6e-15 (s).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

BASELINE = Path(__file__).resolve().parents[1] / "baseline" / "talos_experiments.npz"
EXPERIMENTS = ("com-step", "com-rotation", "hand-step", "hand-sine", "hand-load")
HIERARCHIES = ("int-over-com", "com-over-int", "hro")

pytestmark = [pytest.mark.slow, pytest.mark.closed_loop]


@pytest.fixture(scope="module")
def baseline():
    if not BASELINE.is_file():
        pytest.fail(f"{BASELINE} is missing: python tools/record_baseline.py")
    with np.load(BASELINE) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("hierarchy", HIERARCHIES)
@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_matches_baseline(robot, lib, baseline, experiment, hierarchy):
    from hierbal_cli.sim import SimOptions, run_simulation

    every = int(baseline["every"])
    res = run_simulation(robot, experiment, hierarchy, SimOptions(), lib=lib)
    key = f"{experiment}/{hierarchy}"
    S = {name: np.asarray(res.series[name])[::every] for name in ("tau", "F_bal", "s", "status")}
    assert S["tau"].shape == baseline[f"{key}/tau"].shape, "another number of steps"
    np.testing.assert_array_equal(S["status"], baseline[f"{key}/status"])
    counts = json.loads(str(baseline[f"{key}/counts"]))
    flag = "torque_saturated_steps"
    assert {k: v for k, v in res.counts.items() if k != flag} == {
        k: v for k, v in counts.items() if k != flag
    }
    assert abs(res.counts[flag] - counts[flag]) <= 1, (res.counts[flag], counts[flag])
    tau_max = float(np.max(robot.tau_max))
    mg = robot.mass * 9.81
    for name, scale in (("tau", tau_max), ("F_bal", mg), ("s", 1.0)):
        err = np.max(np.abs(S[name] - baseline[f"{key}/{name}"])) / scale
        assert err <= 1e-12, f"{key} {name}: {err:.3g} of its scale"
    metrics = json.loads(str(baseline[f"{key}/metrics"]))
    assert set(res.metrics) == set(metrics)
    for k, v in metrics.items():
        assert res.metrics[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
