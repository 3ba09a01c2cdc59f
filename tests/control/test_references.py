"""References over the structure: one field per task and kind of the contract's ref layout, and
:meth:`References.problem` agreeing with the library's own checks of the references."""

from __future__ import annotations

import numpy as np
import pytest

from hierbal_cli.base.contract import ref_layout
from hierbal_cli.control import Controller, References
from hierbal_cli.errors import ControllerError

SEED = 20261224


def test_fields_follow_the_contracts_layout(robot):
    refs = References(robot.structure, robot.n)
    assert refs.layout() == ref_layout(robot.structure, robot.n).offsets
    assert refs.interaction_pos.shape == (2, 3) and refs.com_pos.shape == (3,)
    assert refs.frames("com", "quat").shape == (1, 4) and refs.com_quat[3] == 1.0
    assert refs.posture_theta_d.shape == (robot.n,) and refs.F_bal_d is None
    with pytest.raises(ControllerError, match="unknown reference field 'hand_pos'"):
        refs.hand_pos = np.zeros((2, 3))
    with pytest.raises(ControllerError, match="unknown reference field 'hip_quat'"):
        References(robot.structure, robot.n, hip_quat=np.zeros(4))


def test_problem_agrees_with_the_library(robot, lib):
    """Seeded edits of every field (NaN, out of range, zero and non-unit quaternions, harmless
    changes): ``problem()`` is None exactly when the embedded step does not refuse the
    references, and names the field it refuses."""
    rng = np.random.default_rng(SEED)
    ctrl = Controller(robot, "int-over-com", lib=lib)
    q0, v0 = robot.q0, np.zeros(robot.nv)
    base = ctrl.references_at(q0)
    bad_codes = {i for i, n in enumerate(lib.contract.bad_input) if n.startswith("ref_")}
    seen = set()
    for k in range(200):
        refs = base.copy()
        field = str(rng.choice([f for f in refs.fields if f != "F_bal_d"]))
        view = getattr(refs, field).reshape(-1)
        i = int(rng.integers(view.size))
        how = k % 5
        if how == 0:
            view[i] = np.nan
        elif how == 1:
            view[i] = float(rng.choice([1e3, 1e2, 1e6])) * (1 + 1e-6)
        elif how == 2 and field.endswith("_quat"):
            view[:4] = 0.0
        elif how == 3 and field.endswith("_quat"):
            view[:4] *= 1.0 + float(rng.choice([5e-4, 2e-3]))
        else:
            view[i] += 0.01
        why = refs.problem()
        res = ctrl.step(q0, v0, refs)
        refused = res.status == "bad_input" and int(res._core[ctrl._o["bad_input"]]) in bad_codes
        assert (why is not None) == refused, (field, how, why, res.message)
        if why is not None:
            assert field in why
        seen.add(refused)
    assert seen == {True, False}
