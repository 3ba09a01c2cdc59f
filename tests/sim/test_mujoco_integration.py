"""The controller on the MuJoCo plant (unilateral frictional contacts nobody here wrote)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.sim import SimOptions, run_simulation
from hierbal_cli.sim.experiments import EXPERIMENTS

HIERARCHIES = ("int-over-com", "com-over-int", "hro")


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


@pytest.mark.parametrize("hierarchy", HIERARCHIES)
def test_standing_10_s(robot, lib, hierarchy, monkeypatch):
    """References held at the stance for 10 s: no fall, no slip, no lift-off, CoM still."""
    from hierbal_cli.sim import experiments as ex

    monkeypatch.setattr(ex.Profile, "references", lambda self, t, refs: None)  # no command input
    res = run_simulation(
        robot,
        "com-step",
        hierarchy,
        SimOptions(plant="mujoco", backend="daqp", duration=10.0),
        lib=lib,
    )
    assert not res.fell
    assert res.counts["contact_violations"] == 0, "slip, lift-off or CoP outside the sole"
    assert res.metrics["com_pos_err_max"] < 1e-3 and res.metrics["hand_pos_err_max"] < 1e-3


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_experiments_run_on_mujoco(robot, lib, experiment):
    for h in HIERARCHIES:
        res = run_simulation(
            robot, experiment, h, SimOptions(plant="mujoco", backend="daqp", duration=0.5), lib=lib
        )
        assert not res.fell and np.isfinite(res.series["tau"]).all(), f"{experiment}/{h}"


def test_cli_mujoco(lib, tmp_path):
    js = tmp_path / "m.json"
    r = run(
        "-q",
        "simulate",
        "-e",
        "hand-step",
        "--plant",
        "mujoco",
        "--backend",
        "daqp",
        "--duration",
        "0.3",
        "--json",
        str(js),
    )
    assert r.exit_code == 0, r.output
    d = json.loads(js.read_text())
    assert d["fell"] is False and d["time_of_fall"] is None and d["options"]["plant"] == "mujoco"
    r = run(
        "-q",
        "experiments",
        "--out",
        str(tmp_path / "e"),
        "--plant",
        "mujoco",
        "--backend",
        "daqp",
        "--duration-scale",
        "0.05",
        "-e",
        "com-step",
    )
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "e" / "report.json").read_text())
    assert set(rep["findings_by_plant"]) == {"rigid", "mujoco"}
    assert "Findings by plant" in (tmp_path / "e" / "report.md").read_text()
    r = run("analyze", "--samples", "1", "--plant", "mujoco", "-H", "com-over-int")
    assert r.exit_code == 0 and "mujoco plant" in r.output


def test_push_topples_and_is_reported(robot, lib, monkeypatch):
    """A push the robot cannot resist ends the run cleanly with fell/time_of_fall."""
    from hierbal_cli.sim import experiments as ex

    def push(self, t):
        return (
            {robot.structure.task("com").frames[0]: np.array([400.0, 0.0, 0.0, 0.0, 0.0, 0.0])}
            if 0.1 <= t < 0.5
            else None
        )

    monkeypatch.setattr(ex.Profile, "external", push)
    res = run_simulation(
        robot,
        "com-step",
        "int-over-com",
        SimOptions(plant="mujoco", backend="daqp", duration=3.0),
        lib=lib,
    )
    assert res.fell and 0.1 < res.time_of_fall < 3.0
    assert res.sim_time_s < 3.0 and res.summary()["fell"] is True
