"""Structures other than the paper's, with no change of code: Talos with a level per hand (five
levels, and Int-over-CoM under another name) and Talos on four contacts with six levels
(position3d and orientation3d tasks, point contacts). Each is generated and built from its TOML
(``tests/models/``), analysed (every identity of Sec. II to 1e-10) and, the five-level one,
simulated; the core's outputs equal the NumPy reference's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.control import Controller
from hierbal_cli.control.reference import ReferenceController
from hierbal_cli.model import load_model, workspace
from hierbal_cli.runtime import GeneratedLibrary
from hierbal_codegen import run_codegen

pytestmark = pytest.mark.slow

MODELS = Path(__file__).resolve().parents[1] / "models"
SEED = 20261224


def _built(name: str):
    robot = load_model(MODELS / f"{name}.toml")
    ws = workspace(robot)
    run_codegen(robot, ws.generated, ws.build, ws.source_root)
    return robot, GeneratedLibrary(robot, ws=ws)


@pytest.fixture(scope="module")
def five(tmp_path_factory):
    return _built("talos_five")


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    return _built("talos_four")


def _analyze(model: Path, hierarchy: str, tmp_path: Path, *extra: str) -> dict:
    out = tmp_path / f"{hierarchy}.json"
    res = CliRunner().invoke(
        cli, ["-q", "analyze", "--model", str(model), "-H", hierarchy, "--json", str(out), *extra]
    )
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


def _all_pass(report: dict) -> None:
    failed = [c["check"] for c in report["checks"] if not c["passed"]]
    assert report["passed"] and not failed, failed
    assert len(report["checks"]) >= 10


@pytest.mark.parametrize("hierarchy", ["five-levels", "custom"])
def test_five_levels_analyze(five, tmp_path, hierarchy):
    _all_pass(_analyze(MODELS / "talos_five.toml", hierarchy, tmp_path))


def test_six_levels_analyze(four, tmp_path):
    """The identities of Sec. II over six levels and four contacts (the structural checks; the
    closed-loop ones need the hands on a real surface, which this test model does not have)."""
    _all_pass(_analyze(MODELS / "talos_four.toml", "six-levels", tmp_path, "--no-closed-loop"))


def test_five_levels_com_step_simulates(five, tmp_path):
    res = CliRunner().invoke(
        cli,
        [
            "-q",
            "simulate",
            "--model",
            str(MODELS / "talos_five.toml"),
            "-e",
            "com-step",
            "-H",
            "five-levels",
            "--duration",
            "1.5",
            "--json",
            str(tmp_path / "run.json"),
        ],
    )
    assert res.exit_code == 0, res.output
    run = json.loads((tmp_path / "run.json").read_text())
    assert not run["fell"], run


@pytest.mark.parametrize("which", ["five", "four"])
def test_core_equals_the_numpy_reference(request, which):
    """The generated core's task wrenches, projected columns and F_bal^d against Pinocchio +
    NumPy, on seeded states, for every hierarchy of the model (1e-9 of each quantity's scale)."""
    robot, lib = request.getfixturevalue(which)
    rng = np.random.default_rng(SEED)
    pin.seed(SEED)
    for h in robot.structure.hierarchies:
        ctrl = Controller(robot, h.name, backend="daqp", lib=lib)
        ref = ReferenceController(robot, h.name, backend="daqp")
        sl = ctrl._sl
        for _ in range(4):
            q = pin.integrate(robot.model, robot.q0, 0.1 * rng.normal(size=robot.nv))
            v = 0.3 * rng.normal(size=robot.nv)
            refs = ctrl.references_at(
                pin.integrate(robot.model, robot.q0, 0.05 * rng.normal(size=robot.nv))
            )
            st, out = ctrl.core(q, v, refs)
            assert st == 0
            c = ref.core(q, v, refs)
            for key in ("F_t", "tau_pose", "u_null", "F_bal_d"):
                a, b = out[sl[key]], c[key]
                assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(b).max()), (h.name, key)
            W = out[sl["W"]].reshape((robot.nv, robot.structure.n_tasks), order="F")
            assert np.abs(W - c["W"]).max() <= 1e-9 * max(1.0, np.abs(c["W"]).max()), (h.name, "W")
            res = ctrl.step(q, v, refs)
            tau, qp = ref.step(q, v, refs)
            assert np.isfinite(res.tau).all()
            if res.status == "ok" and qp.ok:
                assert np.abs(res.tau - tau).max() <= 1e-8 * robot.tau_max.max(), h.name
