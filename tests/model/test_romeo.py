"""The second shipped humanoid, Romeo, end to end: codegen (the build, ~40 s, once), the analysis
checks, and a short com-step per hierarchy that neither falls nor fails."""

from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.model import load_model, workspace
from hierbal_cli.runtime import GeneratedLibrary
from hierbal_cli.sim import SimOptions, run_simulation
from hierbal_codegen import run_codegen

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def romeo():
    robot = load_model("romeo")
    ws = workspace(robot)
    run_codegen(robot, ws.generated, ws.build, ws.source_root)
    return robot, GeneratedLibrary(robot, ws=ws)


def test_romeo_is_a_larger_humanoid(romeo):
    robot, lib = romeo
    assert robot.n == 27 > 24 and robot.nv == 33 and robot.nq == 34
    assert [c.frame for c in robot.structure.contacts] == ["l_sole_centre", "r_sole_centre"]
    assert robot.config.experiments_scaled == ()
    k = robot.joint_names.index("LWristPitch")
    assert robot.config.K_pose[k] == 2.0 and robot.config.K_pose[0] == 10.0  # per-joint gains
    assert robot.armature[k] == 0.01 and robot.armature[0] == 0.08
    np.testing.assert_allclose(
        np.diag(lib.mass_matrix(robot.q0))[6:] - np.diag(_crba_without_armature(robot))[6:],
        robot.armature,
        atol=1e-12,
    )


def _crba_without_armature(robot):
    import pinocchio as pin

    m = robot.model
    arm = m.armature.copy()
    m.armature[:] = 0.0
    try:
        return pin.crba(m, m.createData(), robot.q0)
    finally:
        m.armature[:] = arm


def test_romeo_codegen_is_up_to_date(romeo):
    res = CliRunner().invoke(cli, ["-q", "codegen", "--model", "romeo"], catch_exceptions=False)
    assert res.exit_code == 0, res.output


def test_romeo_analysis_passes(romeo):
    res = CliRunner().invoke(
        cli,
        ["-q", "analyze", "--model", "romeo", "-H", "int-over-com", "--samples", "10"],
        catch_exceptions=False,
    )
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize("hierarchy", ["int-over-com", "com-over-int", "hro"])
def test_romeo_stands_a_com_step(romeo, hierarchy):
    robot, lib = romeo
    res = run_simulation(robot, "com-step", hierarchy, SimOptions(duration=0.5), lib=lib)
    S, c = res.series, res.counts
    assert not res.fell and np.isfinite(S["tau"]).all()
    assert c["qp_failures"] == 0 and c["nan_steps"] == 0 and c["contact_violations"] == 0, c
    assert np.all(np.abs(S["tau"]) <= robot.tau_max * (1 + 1e-9))
    # the CoM follows the step (3 cm): the error shrinks after the command
    step = robot.config.experiments["com_step"]
    assert res.metrics["com_pos_err_max"] <= step * 1.05
    assert res.metrics["com_pos_err_steady"] < 0.9 * step
    assert res.metrics["hand_pos_err_max"] < 0.01  # m
