"""Closed-loop simulation: every experiment × hierarchy runs; outputs; bad input; the findings."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.base.paths import project_root
from hierbal_cli.cli.main import cli
from hierbal_cli.errors import ModelError, SimulationError
from hierbal_cli.sim import SimOptions, run_simulation
from hierbal_cli.sim.experiments import EXPERIMENTS

HIERARCHIES = ("int-over-com", "com-over-int", "hro")
METRIC_KEYS = {
    "hand_pos_err_max",
    "hand_rot_err_max",
    "com_pos_err_max",
    "com_rot_err_max",
    "com_pos_err_steady",
    "com_rot_err_steady",
    "hand_pos_err_rms",
    "hand_rot_err_rms",
    "com_pos_err_rms",
    "com_rot_err_rms",
}


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


@pytest.mark.parametrize("experiment", list(EXPERIMENTS))
def test_every_experiment_runs_shortened(robot, lib, experiment):
    for h in HIERARCHIES:
        res = run_simulation(
            robot, experiment, h, SimOptions(duration=0.3, backend="daqp"), lib=lib
        )
        S = res.series
        assert len(S["t"]) == 300 and np.isfinite(S["tau"]).all()
        assert res.counts["qp_failures"] == 0 and res.counts["nan_steps"] == 0
        assert METRIC_KEYS <= set(res.metrics)
        over = np.abs(S["tau"]) - robot.tau_max
        assert over.max() <= 1e-6 * robot.tau_max.max(), (
            f"{h}: torque limit exceeded by {over.max():.3g} Nm"
        )


def test_simulate_json_and_timeseries(lib, tmp_path):
    js, csv, pq, png = (tmp_path / n for n in ("s.json", "s.csv", "s.parquet", "s.png"))
    res = run(
        "-q",
        "simulate",
        "-e",
        "hand-step",
        "-H",
        "com-over-int",
        "--duration",
        "0.2",
        "--backend",
        "daqp",
        "--json",
        str(js),
        "--timeseries",
        str(csv),
        "--plot",
        str(png),
    )
    assert res.exit_code == 0, res.output
    d = json.loads(js.read_text())
    assert {
        "experiment",
        "hierarchy",
        "model",
        "metrics",
        "contact_violations",
        "qp_relaxed_steps",
        "qp_failures",
        "nan_steps",
        "sim_time_s",
        "wall_time_s",
    } <= set(d)
    assert METRIC_KEYS <= set(d["metrics"])
    assert (
        d["experiment"] == "hand-step"
        and d["hierarchy"] == "com-over-int"
        and d["model"] == "talos"
    )
    assert d["sim_time_s"] == pytest.approx(0.2)
    header = csv.read_text().splitlines()[0].split(",")
    assert {
        "t",
        "com_pos_err_x",
        "hand_r_pos_err_z",
        "tau_arm_left_4_joint",
        "s_interaction",
    } <= set(header)
    assert len(csv.read_text().splitlines()) == 201
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = run(
        "-q",
        "simulate",
        "-e",
        "com-step",
        "--duration",
        "0.1",
        "--backend",
        "daqp",
        "--timeseries",
        str(pq),
    )
    assert res.exit_code == 0
    import pyarrow.parquet as pqm

    assert pqm.read_table(pq).num_rows == 100


def test_summary_is_printed(lib):
    res = run("simulate", "-e", "com-step", "--duration", "0.1", "--backend", "daqp")
    assert res.exit_code == 0
    assert "hand position error [mm] (hand_r)" in res.output and "real time" in res.output


def test_injected_nan_is_survived(lib, tmp_path):
    js = tmp_path / "nan.json"
    res = run(
        "-q",
        "simulate",
        "-e",
        "com-step",
        "--duration",
        "0.3",
        "--backend",
        "daqp",
        "--inject-nan",
        "0.1",
        "--json",
        str(js),
    )
    assert res.exit_code == 0
    d = json.loads(js.read_text())
    assert d["nan_steps"] == 1 and d["metrics"]["com_pos_err_max"] < 0.1


def test_bad_inputs(lib, tmp_path):
    r = run("simulate", "-e", "moonwalk")
    assert r.exit_code == 2 and "moonwalk" in r.output
    r = run("simulate", "-e", "com-step", "-H", "bottom-up")
    assert r.exit_code == 2 and "bottom-up" in r.output
    r = run("simulate", "-e", "com-step", "--json", str(tmp_path / "missing" / "x.json"))
    assert r.exit_code == 2 and "does not exist" in r.output
    r = run("simulate", "-e", "com-step", "--timeseries", str(tmp_path / "x.xlsx"))
    assert r.exit_code == 2 and ".csv or .parquet" in r.output
    r = run("simulate", "-e", "com-step", "--plot", str(project_root() / "models" / "x.png"))
    assert r.exit_code == 2 and "inside hierbal's sources or a model's generated files" in r.output
    assert not (project_root() / "models" / "x.png").exists()
    assert list(tmp_path.iterdir()) == []


def test_meshes_that_do_not_load_are_refused_before_the_run(lib, tmp_path, monkeypatch):
    import hierbal_cli.cli.simulate as simulate_cmd

    def no_meshes(robot):
        raise ModelError(
            "the visual meshes of talos.urdf do not load (Mesh NOPE.STL could not be found.)"
        )

    def no_run(*a, **k):
        raise AssertionError("the run started")

    monkeypatch.setattr(simulate_cmd, "load_visual", no_meshes)
    monkeypatch.setattr(simulate_cmd, "run_simulation", no_run)
    r = run(
        "simulate",
        "-e",
        "stand",
        "--rrd",
        str(tmp_path / "a.rrd"),
        "--json",
        str(tmp_path / "a.json"),
    )
    assert (
        r.exit_code == 2 and r.stdout == "" and r.stderr.startswith("Error: the visual meshes")
    ), r.output
    assert list(tmp_path.iterdir()) == []


def test_diverging_plant_writes_nothing(robot, lib, tmp_path, monkeypatch):
    from hierbal_cli.errors import ControllerError
    from hierbal_cli.sim import rigid as plant_mod

    real_step = plant_mod.RigidContactPlant.step
    calls = {"n": 0}

    def failing(self, tau, external=None):
        calls["n"] += 1
        if calls["n"] > 50:
            raise ControllerError("the plant state became NaN")
        return real_step(self, tau, external)

    monkeypatch.setattr(plant_mod.RigidContactPlant, "step", failing)
    with pytest.raises(SimulationError, match="t = 0.050"):
        run_simulation(robot, "com-step", "hro", SimOptions(duration=0.2, backend="daqp"), lib=lib)
    calls["n"] = 0
    js = tmp_path / "x.json"
    r = run(
        "-q",
        "simulate",
        "-e",
        "com-step",
        "--duration",
        "0.2",
        "--backend",
        "daqp",
        "--json",
        str(js),
        "--timeseries",
        str(tmp_path / "x.csv"),
    )
    assert r.exit_code == 2 and "could not be stepped" in r.output
    assert list(tmp_path.iterdir()) == [], "nothing may be half-written"


def test_experiments_command_short(lib, tmp_path):
    r = run(
        "-q",
        "experiments",
        "--out",
        str(tmp_path),
        "--backend",
        "daqp",
        "--duration-scale",
        "0.05",
        "-e",
        "com-step",
        "-e",
        "hand-load",
    )
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "report.json").read_text())
    assert [f["experiment"] for f in rep["findings"]] == ["com-step", "hand-load"]
    assert (tmp_path / "com-step.png").is_file() and "| com-step" in (
        tmp_path / "report.md"
    ).read_text()


@pytest.mark.slow
def test_paper_findings_full_length(robot, lib):
    """The paper's findings on the full-length runs (default backend, rigid plant).

    What does not carry over to the frictionless ideal simulation, and is recorded as such in the
    report: in com-rotation (Fig. 4, hardware) HRO's hand error is the largest, not
    smaller than CoM-over-Int's; in com-step CoM-over-Int's hand error is below HRO's; in hand-sine
    the CoM-frame orientation errors are not about equal (on TORO joint friction evened them out).
    """
    from hierbal_cli.io.report import findings

    results = {}
    for name in EXPERIMENTS:
        for h in HIERARCHIES:
            res = run_simulation(robot, name, h, SimOptions(), lib=lib)
            assert not res.fell and res.counts["qp_failures"] == 0, f"{name}/{h}"
            results[(name, h)] = res
    rows = {r["experiment"]: r for r in findings(results)}
    holds = {(name, c["claim"]): c["holds"] for name, r in rows.items() for c in r["claims"]}
    # the simulation findings of the paper (Figs. 3, 5) and the static one (Fig. 7)
    assert holds[("com-step", "Int-over-CoM clearly smallest right-hand error")]
    assert holds[("hand-step", "CoM-over-Int clearly smallest CoM position error")]
    assert holds[
        (
            "hand-load",
            "HRO and Int-over-CoM negligible steady-state CoM-frame deviation, CoM-over-Int large",
        )
    ]
    # the hardware experiments (Figs. 4, 6): the parts that carry over to the ideal simulation
    assert holds[("com-rotation", "Int-over-CoM better than CoM-over-Int")]
    assert holds[("hand-sine", "CoM-over-Int best in CoM-frame position")]


def test_outputs_all_or_nothing(lib, tmp_path, monkeypatch):
    """A failure in the last writer leaves none of the earlier outputs behind."""
    import hierbal_cli.cli.simulate as simulate_cmd

    def broken_plot(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(simulate_cmd, "plot_results", broken_plot)
    res = run(
        "-q",
        "simulate",
        "-e",
        "com-step",
        "--duration",
        "0.05",
        "--backend",
        "daqp",
        "--json",
        str(tmp_path / "a.json"),
        "--timeseries",
        str(tmp_path / "a.csv"),
        "--plot",
        str(tmp_path / "a.png"),
    )
    assert res.exit_code == 2
    assert res.stderr.strip().startswith(  # the output being written, named
        f"Error: cannot write {tmp_path / 'a.png'}: disk full: no output was written ("
    )
    assert list(tmp_path.iterdir()) == []
