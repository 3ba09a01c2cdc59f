"""Pushes and the model-error options of a run: parsing and validation, the recorded push series,
the combination with an experiment's loads, the CoM offset of both plants, the gain scales, and
``violation_is_fall`` on the rigid plant."""

from __future__ import annotations

import json
import math

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner

from hierbal_cli.errors import HierbalError, PlantError, SimulationError
from hierbal_cli.sim import Push, PushSchedule, SimOptions, parse_push, run_simulation
from hierbal_cli.sim.closed_loop import scaled_gains


def test_parse_push():
    p = parse_push("base_link,150,0,-10,1.0,0.1")
    assert p == Push("base_link", (150.0, 0.0, -10.0), 1.0, 0.1)
    assert p.impulse == pytest.approx(math.hypot(150, 10) * 0.1)
    assert p.active(1.0) and p.active(1.0999) and not p.active(1.1) and not p.active(0.99)


@pytest.mark.parametrize(
    "text, words",
    [
        ("base_link,1,2,3", "FRAME,FX,FY,FZ,T0,DURATION"),
        (",1,2,3,0,1", "FRAME,FX,FY,FZ,T0,DURATION"),
        ("base_link,a,0,0,0,1", "must be numbers"),
        ("base_link,inf,0,0,0,1", "finite"),
        ("base_link,1,0,0,nan,1", "finite"),
        ("base_link,1,0,0,0,0", "0 s < duration"),
        ("base_link,1,0,0,-1,1", "0 s <= t0"),
        ("base_link,1,0,0,0,601", "duration <= 600 s"),
        ("base_link,1e6,0,0,0,1", "above 100000 N"),
        ("base_link,\u0661,0,0,0,1", "ASCII digits"),
        ("base_link, 1,0,0,0,1", "ASCII digits"),
        ("base_link,1_0,0,0,0,1", "ASCII digits"),
    ],
)
def test_parse_push_refuses(text, words):
    with pytest.raises(SimulationError, match=words):
        parse_push(text)


def test_unknown_frame_refused_with_hint(robot):
    with pytest.raises(SimulationError, match="did you mean base_link"):
        PushSchedule(robot, [Push("base_lnk", (1, 0, 0), 0.0, 0.1)])


def test_schedule_adds_pushes_to_the_loads(robot):
    hand = robot.structure.task("interaction").frames[1]
    s = PushSchedule(
        robot, [Push(hand, (0, 0, -5), 0.1, 0.2), Push("base_link", (10, 0, 0), 0.0, 0.05)]
    )
    load = {hand: np.array([0, 0, -14.7, 0, 0, 0.0])}
    out = s.external(0.15, load)
    assert out[hand].tolist() == [0, 0, -19.7, 0, 0, 0] and "base_link" not in out
    assert load[hand][2] == -14.7  # the experiment's own load is not changed
    assert s.external(0.02, None)["base_link"].tolist() == [10, 0, 0, 0, 0, 0]
    assert s.external(0.5, load) is load and s.external(0.5, None) is None


def test_push_series_and_response(robot, lib):
    push = Push("base_link", (80.0, 0.0, 0.0), 0.2, 0.1)
    r = run_simulation(
        robot, "stand", "int-over-com", SimOptions(duration=0.5, pushes=(push,)), lib=lib
    )
    S = r.series
    on = (S["t"] >= 0.2 - 1e-9) & (S["t"] < 0.3 - 1e-9)
    assert np.all(S["push_force"][on] == [80.0, 0.0, 0.0]) and not np.any(S["push_force"][~on])
    assert not np.any(S["push_point"][~on])
    data = robot.model.createData()
    k = int(np.flatnonzero(on)[3])
    pin.framesForwardKinematics(robot.model, data, S["q"][k])
    np.testing.assert_allclose(
        S["push_point"][k], data.oMf[robot.model.getFrameId("base_link")].translation, atol=1e-12
    )
    assert S["com"][-1, 0] - S["com"][0, 0] > 1e-3  # pushed forward
    assert r.summary()["pushes"] == [push.as_dict()]
    json.dumps(r.summary())


def test_no_push_gives_zero_series(robot, lib):
    r = run_simulation(robot, "stand", "hro", SimOptions(duration=0.05), lib=lib)
    assert r.series["push_force"].shape == (50, 3) and not np.any(r.series["push_force"])


@pytest.mark.parametrize("plant", ["rigid", "mujoco"])
def test_com_offset_moves_the_plant_com_exactly(robot, plant):
    from hierbal_cli.sim import make_plant

    delta = np.array([0.012, -0.02, 0.005])
    nominal = pin.centerOfMass(robot.model, robot.model.createData(), robot.q0)
    p = make_plant(robot, SimOptions(plant=plant, com_offset=tuple(delta), mass_scale=1.2))
    moved = pin.centerOfMass(p.model, p.model.createData(), robot.q0)
    np.testing.assert_allclose(moved - nominal, delta, atol=1e-12)
    assert p.mass == pytest.approx(1.2 * robot.mass, rel=1e-12)


def test_com_offset_refused(robot):
    from hierbal_cli.sim import RigidContactPlant

    with pytest.raises(PlantError, match="com_offset"):
        RigidContactPlant(robot, com_offset=(0.0, math.nan, 0.0))


def test_contact_mu_is_the_plants(robot):
    from hierbal_cli.sim import make_plant

    assert make_plant(robot, SimOptions(contact_mu=0.9)).mu == 0.9
    assert make_plant(robot, SimOptions(plant="mujoco", contact_mu=0.9)).friction == 0.9
    with pytest.raises(SimulationError, match="contact_mu"):
        SimOptions(contact_mu=-1.0).check()


def test_gain_scale_keeps_the_damping_ratio(robot):
    g = scaled_gains(robot, SimOptions(gain_scale_com=4.0, gain_scale_posture=0.25))["gains"]
    c, pose = robot.structure.task("com").gains, robot.structure.task("posture").gains
    np.testing.assert_allclose(g["com"]["K"], 4 * np.array(c["K"]))
    np.testing.assert_allclose(g["com"]["L"], 4 * np.array(c["L"]))
    np.testing.assert_allclose(g["com"]["D"], 2 * np.array(c["D"]))
    np.testing.assert_allclose(g["com"]["B"], 2 * np.array(c["B"]))
    assert "interaction" not in g  # a factor of 1: the TOML's gains, no override
    assert g["posture"]["K"] == pytest.approx(0.25 * np.array(pose["K"]))
    assert g["posture"]["D"] == pytest.approx(0.5 * np.array(pose["D"]))
    assert scaled_gains(robot, SimOptions()) == {"gains": {}}
    h = scaled_gains(robot, SimOptions(gain_scale_hands=9.0))["gains"]
    assert set(h) == {"interaction"}
    np.testing.assert_allclose(
        h["interaction"]["B"], 3 * np.array(robot.structure.task("interaction").gains["B"])
    )
    with pytest.raises(SimulationError, match="gain_scale_hands"):
        SimOptions(gain_scale_hands=0.0).check()


def test_violation_is_fall_ends_a_rigid_run(robot, lib):
    push = Push("base_link", (400.0, 0.0, 0.0), 0.1, 0.1)
    opts = SimOptions(duration=1.0, pushes=(push,), violation_is_fall=True)
    r = run_simulation(robot, "stand", "int-over-com", opts, lib=lib)
    assert r.fell and r.fall_reason.startswith("contact model left")
    assert 0.1 < r.time_of_fall <= 1.0 and len(r.series["t"]) < 1000
    assert r.series["violated"][-1] and not r.series["violated"][:-1].any()


def test_simulate_cli_push(tmp_path):
    from hierbal_cli.cli.main import cli

    out = tmp_path / "run.json"
    res = CliRunner().invoke(
        cli,
        [
            "-q",
            "simulate",
            "-e",
            "stand",
            "--duration",
            "0.3",
            "--push",
            "base_link,50,0,0,0.1,0.1",
            "--json",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["pushes"][0]["force"] == [50.0, 0.0, 0.0]
    bad = tmp_path / "bad.json"
    res = CliRunner().invoke(
        cli, ["simulate", "-e", "stand", "--push", "nowhere,1,0,0,0,1", "--json", str(bad)]
    )
    assert res.exit_code == 2 and "Error: push frame 'nowhere'" in res.output and not bad.exists()
    assert issubclass(SimulationError, HierbalError)


def test_pushes_drawn_in_the_recording(robot, lib, tmp_path):
    from rerun.chunk import RrdReader

    from hierbal_cli.io.recording import write_rrd

    opts = SimOptions(duration=0.3, pushes=(Push("base_link", (60.0, 0.0, 0.0), 0.1, 0.1),))
    r = run_simulation(robot, "stand", "int-over-com", opts, lib=lib)
    path = tmp_path / "push.rrd"
    write_rrd(path, robot, [r], decimate_3d=10)
    rows = sum(
        c.num_rows
        for c in RrdReader(path).stream().to_chunks()
        if c.entity_path.endswith("/loads/push") and not c.is_static
    )
    assert rows == 30  # one row per 3D frame, an arrow on the 10 frames of the push


def test_a_push_on_the_world_is_refused(robot):
    with pytest.raises(SimulationError, match="'universe' is the world"):
        PushSchedule(robot, [Push("universe", (1, 0, 0), 0.0, 0.1)])
