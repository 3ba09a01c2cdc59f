"""The simulation over the model's structure: a model's contacts in the plants (6D soles, 3D
points), the experiments by task type, the series per contact and task, the metrics of every task.

The test models: ``talos_four`` (both soles and both hands as point contacts; a com_frame, an
orientation3d task per wrist and a position3d shoulder; no frame6d task) and ``talos_five`` (each hand its own
one-frame frame6d task and level; hierarchies with names of their own).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.control import References
from hierbal_cli.errors import ExperimentError, PlantError
from hierbal_cli.model import load_model
from hierbal_cli.sim import Profile, RigidContactPlant, get_experiment
from hierbal_cli.sim.closed_loop import _Recorder, metrics, scaled_gains, task_error_keys
from hierbal_cli.sim.experiments import EXPERIMENTS, PAPER_HIERARCHIES, experiment_tasks

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def four():
    return load_model(MODELS / "talos_four.toml")


@pytest.fixture(scope="module")
def five():
    return load_model(MODELS / "talos_five.toml")


# --------------------------------------------------------------------------- the rigid plant


def test_rigid_plant_holds_soles_in_6d_and_points_in_3d(four):
    plant = RigidContactPlant(four)
    st = four.structure
    assert plant.k == 4 and plant.point_contacts == (2, 3)
    assert plant.contact_frames == tuple(c.frame for c in st.contacts)
    assert plant.contact_jacobian().shape == (st.n_force, four.nv)  # 6 + 6 + 3 + 3 rows
    # Newton's law of the whole body: the contact forces (a wrench at each sole origin, a pure
    # force at each hand) and gravity give the CoM its acceleration, m c̈ = Σ f_i + m g.
    tau_g = pin.computeGeneralizedGravity(plant.model, plant.model.createData(), four.q0)[6:]
    s = plant.step(tau_g)
    assert plant.constraint_residual() < 1e-9
    assert np.all(s.F_sole[2:, 3:] == 0.0) and np.all(s.F_world[2:, 3:] == 0.0)
    data = plant.model.createData()
    pin.centerOfMass(plant.model, data, four.q0, np.zeros(four.nv), s.ddq)
    m, g = four.mass, plant.model.gravity.linear
    np.testing.assert_allclose(s.F_world[:, :3].sum(0), m * (data.acom[0] - g), atol=1e-6 * m)
    assert (s.F_world[2:, 2] != 0).all()  # the hands carry load
    data = plant.model.createData()
    pin.framesForwardKinematics(plant.model, data, four.q0)
    for i in (2, 3):  # a loaded point's CoP is the point itself, its surface frame the world's
        fid = plant.model.getFrameId(st.contacts[i].frame)
        if s.F_world[i, 2] > 0:
            np.testing.assert_allclose(s.cop_world[i], data.oMf[fid].translation, atol=1e-6)
            assert s.cop_sole[i].tolist() == [0.0, 0.0]
        np.testing.assert_allclose(s.F_sole[i, :3], s.F_world[i, :3])  # normal (0, 0, 1)
    assert np.abs(s.drift[2:, 3:]).max() == 0.0  # a point holds no orientation
    assert np.abs(plant.drift()).max() < 1e-6


def test_point_contact_flags_its_own_model(four):
    """A hand pulled up leaves its unilateral model (lift-off) and is never outside a CoP."""
    plant = RigidContactPlant(four)
    hand = four.structure.contacts[3]
    up = {hand.frame: np.array([0.0, 0.0, 300.0, 0.0, 0.0, 0.0])}
    s = plant.step(np.zeros(four.n), external=up)
    assert s.F_world[3, 2] < 0 and s.violations["lift_off"][3] and s.violated
    assert not s.violations["cop_outside"][3] and np.isnan(s.cop_world[3]).all()
    side = {hand.frame: np.array([400.0, 0.0, -10.0, 0.0, 0.0, 0.0])}
    plant.reset(four.q0)
    s = plant.step(np.zeros(four.n), external=side)
    f = s.F_world[3]
    assert (np.hypot(f[0], f[1]) > hand.mu * f[2]) == bool(s.violations["slip"][3])


def test_plant_contacts_are_a_selection_of_the_structure(four):
    plant = RigidContactPlant(four, contacts=["sole_l", "sole_r"])
    assert plant.k == 2 and plant.point_contacts == ()
    with pytest.raises(PlantError, match="'table' is not a contact of the model 'talos_four'"):
        RigidContactPlant(four, contacts=["sole_l", "table"])


def test_mujoco_refuses_a_point_contact_by_name(four):
    pytest.importorskip("mujoco")
    from hierbal_cli.sim.mujoco_plant import MujocoPlant

    with pytest.raises(PlantError, match="hand_l, hand_r of 'talos_four' declare no geometry"):
        MujocoPlant(four)
    plant = MujocoPlant(four, contacts=["sole_l", "sole_r"])  # the soles alone are fine
    assert plant.contact_frames == ("left_sole_link", "right_sole_link")


# --------------------------------------------------------------------------- experiments


def test_experiments_need_their_task_type(four, five):
    for name in ("com-step", "com-rotation", "stand"):
        experiment_tasks(four.structure, name)
    for name in ("hand-step", "hand-sine", "hand-load"):
        with pytest.raises(
            ExperimentError, match="declares none .* wrist_left \\(orientation3d\\)"
        ):
            experiment_tasks(four.structure, name)
    com, hand = experiment_tasks(five.structure, "hand-step")
    assert (com.name, hand.name) == ("com", "hand_left")  # the first frame6d task
    with pytest.raises(ExperimentError, match="'hand_left' has one frame"):
        experiment_tasks(five.structure, "hand-sine")


def test_profiles_write_the_new_reference_fields(five):
    st = five.structure
    refs0 = References(st, five.n, com_pos=[0.0, 0.0, 0.9], hand_left_pos=[0.3, 0.2, 1.0])
    step = Profile(get_experiment("com-step"), five, refs0)
    refs = refs0.copy()
    step.references(1.0, refs)
    assert refs.com_pos.tolist() == pytest.approx(
        [0.0, 0.0, 0.9 + five.config.experiments["com_step"]]
    )
    hand = Profile(get_experiment("hand-step"), five, refs0)
    refs = refs0.copy()
    hand.references(1.0, refs)
    assert refs.hand_left_pos[2] == pytest.approx(1.0 + five.config.experiments["hand_step"])
    assert refs.hand_right_pos.tolist() == [0.0, 0.0, 0.0]  # not the hand task: untouched
    rot = Profile(get_experiment("com-rotation"), five, refs0)
    refs = refs0.copy()
    rot.references(3.0, refs)
    assert refs.com_twist[:3].tolist() == [0.0, 0.0, 0.0] and refs.com_twist[5] != 0.0
    load = Profile(get_experiment("hand-load"), five, refs0)
    assert list(load.external(1.0)) == ["gripper_left_base_link"]


def test_claims_compare_the_papers_three_controllers():
    exp = EXPERIMENTS["com-step"]
    m = {"hand_pos_err_max": 1.0}
    assert exp.check({"five-levels": m, "custom": m}) == []  # not the paper's controllers
    vals = dict(zip(PAPER_HIERARCHIES, (0.1, 1.5, 1.0)))
    checked = exp.check({h: {"hand_pos_err_max": v} for h, v in vals.items()})
    assert [ok for _, ok in checked] == [True, True]


# --------------------------------------------------------------------------- series and metrics


def test_series_follow_the_structure(robot, four, five):
    assert _Recorder(robot, 3).bytes_per_step() == 1250  # the paper's series, unchanged
    talos = _Recorder(robot, 3).S
    assert talos["F_bal"].shape == (3, 12) and talos["e_int"].shape == (3, 12)
    assert talos["hand_pos"].shape == (3, 2, 3) and talos["e_c"].shape == (3, 6)
    S = _Recorder(four, 3).S
    assert S["F_bal"].shape == (3, 18) and S["F_sole"].shape == (3, 4, 6)
    assert S["s"].shape == (3, 5) and S["V"].shape == (3, 5)
    assert S["e_int"].shape == (3, 0) and S["hand_pos"].shape == (3, 0, 3)  # no frame6d task
    assert S["e_c"].shape == (3, 6) and S["com_d"].shape == (3, 3)
    assert S["e_wrist_left"].shape == (3, 3) and S["e_shoulder_left"].shape == (3, 3)
    assert task_error_keys(five.structure) == {
        "hand_left": "e_int",
        "hand_right": "e_hand_right",
        "com": "e_c",
    }


def test_metrics_of_every_task(four):
    N = 2001
    S = {k: np.zeros((N, *v.shape[1:])) for k, v in _Recorder(four, 1).S.items()}
    S["t"] = np.arange(N) * 1e-3
    S["e_c"][:, 2] = 0.01
    S["e_wrist_left"][:, 0] = 0.02
    S["e_shoulder_left"][:, 1] = 0.03
    m = metrics(S, 0.5, four.structure)
    assert not any(k.startswith("hand_") for k in m)  # no hand task
    assert m["com_pos_err_max"] == pytest.approx(0.01)
    assert m["wrist_left_rot_err_max"] == pytest.approx(0.02) and "wrist_left_pos_err_max" not in m
    assert m["shoulder_left_pos_err_max"] == pytest.approx(0.03)
    assert m["wrist_right_rot_err_steady"] == 0.0


def test_gain_scales_by_task_type(four):
    g = scaled_gains(four, _options(gain_scale_hands=4.0))["gains"]
    assert set(g) == {"wrist_left", "wrist_right", "shoulder_left"}  # the frame tasks
    wrist = four.structure.task("wrist_left").gains
    assert g["wrist_left"]["L"] == pytest.approx(4 * np.array(wrist["L"]))
    assert g["wrist_left"]["B"] == pytest.approx(2 * np.array(wrist["B"]))


def _options(**kw):
    from hierbal_cli.sim import SimOptions

    return SimOptions(**kw)


# --------------------------------------------------------------------------- closed loops


def _library(model):
    from hierbal_cli.model import workspace
    from hierbal_cli.runtime import GeneratedLibrary
    from hierbal_codegen import run_codegen

    ws = workspace(model)
    run_codegen(model, ws.generated, ws.build, ws.source_root)
    return GeneratedLibrary(model, ws=ws)


@pytest.mark.slow
@pytest.mark.closed_loop
def test_any_declared_hierarchy_runs_com_step(five, four, tmp_path):
    """``com-step`` with hierarchies of the test models' own names (five levels; four contacts, two
    of them points), on the rigid plant; and ``hierbal simulate -H NAME`` with such a name."""
    import json

    from click.testing import CliRunner

    from hierbal_cli.cli.main import cli
    from hierbal_cli.sim import SimOptions, run_simulation

    for model in (five, four):
        lib = _library(model)
        for h in model.structure.hierarchy_names:
            res = run_simulation(model, "com-step", h, SimOptions(duration=0.3), lib=lib)
            S = res.series
            assert res.hierarchy == h and len(S["t"]) == 300 and not res.fell
            assert np.isfinite(S["tau"]).all() and res.counts["qp_failures"] == 0, h
            assert S["F_bal"].shape[1] == model.structure.n_force
            assert S["com_d"][-1, 2] - S["com_d"][0, 2] == pytest.approx(0.05)
            assert res.metrics["com_pos_err_max"] > 0.0
    out = tmp_path / "five.json"
    r = CliRunner().invoke(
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
            "0.05",
            "--json",
            str(out),
        ],
        catch_exceptions=False,
    )
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["hierarchy"] == "five-levels"
