"""Study files: the axes (grids, ranges, seeded samples, bisection), the tasks and their keys,
the bisection bracket, the capture-point bound, and bad study files refused with one line."""

from __future__ import annotations

import copy
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.errors import SweepError
from hierbal_cli.sweep import (
    BisectState,
    TaskRunner,
    build_plan,
    load_study,
    parse_study,
    standing_bound,
)
from hierbal_cli.sweep.runner import contact_margins

STUDIES = Path(__file__).resolve().parents[2] / "studies"


def test_grid_and_range_axes(robot):
    s = parse_study(
        {
            "study": {"duration": 1.0},
            "axes": {
                "hierarchy": ["hro", "int-over-com"],
                "push": {"azimuth": {"start": 0, "stop": 270, "step": 90}, "magnitude": 50},
                "mass_scale": {"start": 0.9, "stop": 1.1, "num": 3},
            },
        }
    )
    assert s.axes["push.azimuth"].values == (0.0, 90.0, 180.0, 270.0)
    assert s.axes["mass_scale"].values == pytest.approx((0.9, 1.0, 1.1))
    assert s.varied == ["hierarchy", "push.azimuth", "mass_scale"]
    plan = build_plan(s, robot)
    assert plan.total == len(plan.tasks) == 24 and not plan.chains
    assert len({t.key for t in plan.tasks}) == 24
    t = plan.tasks[0]
    assert t["push.frame"] == "base_link" and t["contact_mu"] == robot.structure.contacts[0].mu
    push = next(t for t in plan.tasks if t["push.azimuth"] == 90.0).sim_options().pushes[0]  # +y
    np.testing.assert_allclose(push.force, [0.0, 50.0, 0.0], atol=1e-12)
    assert t.sim_options().violation_is_fall


def test_random_axes_are_seeded_and_joint(robot):
    raw = {
        "study": {"seed": 3, "samples": 5, "duration": 1.0},
        "axes": {
            "hierarchy": ["hro", "com-over-int"],
            "mass_scale": {"uniform": [0.8, 1.2]},
            "com_offset": {"x": {"normal": [0.0, 0.01]}},
        },
    }
    a, b = build_plan(parse_study(raw), robot), build_plan(parse_study(raw), robot)
    assert [t.key for t in a.tasks] == [t.key for t in b.tasks] and len(a.tasks) == 10
    ms = [t["mass_scale"] for t in a.tasks[:5]]
    assert all(0.8 <= m <= 1.2 for m in ms) and len(set(ms)) == 5
    assert [t["mass_scale"] for t in a.tasks[5:]] == ms  # the same samples for each grid point
    raw["study"]["seed"] = 4
    assert build_plan(parse_study(raw), robot).tasks[0]["mass_scale"] != ms[0]


def test_bisection_chains(robot):
    s = parse_study(
        {
            "study": {"duration": 1.0},
            "axes": {
                "hierarchy": ["hro", "int-over-com"],
                "push": {"magnitude": {"bisect": [0, 400], "steps": 4}},
            },
        }
    )
    plan = build_plan(s, robot)
    assert len(plan.chains) == 2 and plan.total == 8 and not plan.tasks
    c = plan.chains[0]
    st = c.start()
    assert st.value == 200.0 and c.task(st)["push.magnitude"] == 200.0 and c.task(st).chain == c.id
    st = st.after(fell=True).after(fell=False)  # 200 fell, 100 survived
    assert (st.survives, st.falls, st.step, st.value) == (100.0, 200.0, 2, 150.0)
    assert c.resolution() == 25.0
    assert (
        BisectState(10.0, 0.0).after(False).survives == 5.0
    )  # a falling end below the surviving one


def test_example_studies_parse(robot):
    for name in ("push_recovery.toml", "model_error.toml"):
        plan = build_plan(load_study(STUDIES / name), robot)
        assert plan.total > 50, name


def test_capture_point_bound(robot):
    b = standing_bound(robot)
    assert b.height == pytest.approx(b.com[2])  # the soles at z = 0
    d0 = b.polygon[:, 0].max() - b.com[0]
    assert b.distance(0.0) == pytest.approx(d0)
    assert b.distance(90.0) == pytest.approx(b.polygon[:, 1].max() - b.com[1])
    # the short-push limit is the impulse m ω d; a long push tends to the static m g d / z
    assert b.impulse(0.0, 1e-6) == pytest.approx(b.mass * b.omega * d0, rel=1e-5)
    assert b.force(0.0, 100.0) == pytest.approx(b.mass * 9.81 * d0 / b.height, rel=1e-9)
    assert b.force(0.0, 0.1, 60.0) == pytest.approx(2 * b.force(0.0, 0.1))
    # the closed form against the capture-point ODE, integrated at the limit and 1 % beyond it
    T = 0.1
    for scale, ends_inside in ((1.0, True), (1.01, False)):
        F, xi, dt = scale * b.force(0.0, T), 0.0, 1e-6
        for _ in range(int(T / dt)):
            xi += dt * (b.omega * (xi - d0) + F / (b.mass * b.omega))
        assert (xi <= d0 + 1e-6) == ends_inside


def test_contact_margins():
    F = np.zeros((2, 2, 6))
    F[..., 2] = 400.0
    F[0, 0, 4] = -400.0 * 0.09  # CoP x = 0.09: 1 cm inside px = (-0.08, 0.10)
    F[1, 1, 0] = 100.0  # |f_t| / f_z = 0.25
    m = contact_margins(F, (-0.08, 0.10), (-0.05, 0.05), 0.4)
    assert m["cop_margin_min"] == pytest.approx(0.01) and m["friction_margin_min"] == pytest.approx(
        0.15
    )
    assert m["normal_force_min"] == 400.0
    assert math.isnan(contact_margins(np.zeros((0, 2, 6)), (0, 1), (0, 1), 1.0)["cop_margin_min"])


BAD = [
    (
        {"axes": {"push": {"magnitud": 10}}},
        "unknown axis 'push.magnitud' (did you mean push.magnitude?)",
    ),
    ({"axes": {"mass": [1.0]}}, "unknown axis 'mass'"),
    ({"axes": {"hierarchy": []}}, "is empty"),
    ({"axes": {"push": {"azimuth": {"start": 90, "stop": 0, "step": 30}}}}, "empty range"),
    ({"axes": {"mass_scale": {"start": 1, "stop": 2, "num": 0}}}, "empty range"),
    ({"axes": {"mass_scale": {"uniform": [1.2, 1.2]}}, "study": {"samples": 3}}, "empty range"),
    ({"axes": {"push": {"magnitude": {"bisect": [100, 100]}}}}, "empty range"),
    ({"axes": {"mass_scale": math.nan}}, "not finite"),
    ({"axes": {"push": {"azimuth": [0.0, math.inf]}}}, "not finite"),
    ({"axes": {"mass_scale": {"uniform": [0.9, math.inf]}}, "study": {"samples": 3}}, "not finite"),
    ({"study": {"duration": math.inf}}, "not finite"),
    ({"axes": {"mass_scale": 0.0}}, "out of range"),
    ({"axes": {"hierarchy": 3}}, "takes names"),
    ({"axes": {"mass_scale": "big"}}, "takes numbers"),
    ({"axes": {"mass_scale": {"uniform": [0.8, 1.2]}}}, "samples = N"),
    ({"axes": {"mass_scale": {"normal": [0.1, 0.2]}}, "study": {"samples": 50}}, "out of range"),
    (
        {"axes": {"mass_scale": {"bisect": [1, 2]}, "push": {"magnitude": {"bisect": [0, 1]}}}},
        "at most one",
    ),
    ({"axis": {}}, "unknown table 'axis' (did you mean axes?)"),
    ({"study": {"duraton": 1.0}}, "unknown key 'duraton'"),
    ({"report": {"heatmap": ["mass_scale", "push.azimuth"]}}, "not varied"),
    (
        {"axes": {"push": {"azimuth": {"start": 0, "stop": 330, "step": 1e-300}}}},
        "more than 10000 values",
    ),
    (
        {"axes": {"push": {"azimuth": {"start": 0, "stop": 330, "num": 10**9}}}},
        "more than 10000 values",
    ),
    (
        {"axes": {"mass_scale": {"uniform": [0.8, 1.2]}}, "study": {"samples": 10**10}},
        "samples = 10000000000 must be",
    ),
    (
        {
            "axes": {
                "mass_scale": {"start": 0.5, "stop": 1.5, "num": 1000},
                "contact_mu": {"start": 0.3, "stop": 1.0, "num": 1001},
            }
        },
        "1,001,000 runs, more than 1,000,000",
    ),
    ({"study": {"seed": 2**64}}, "seed = 18446744073709551616 must be in [0, 2^32 - 1]"),
    ({"study": {"name": "a\n../b"}}, "must be one line of printable text"),
]


@pytest.mark.parametrize("raw, words", BAD, ids=[w for _, w in BAD])
def test_bad_study_refused(raw, words):
    with pytest.raises(SweepError, match=re.escape(words)):
        parse_study(raw)


def test_a_hierarchy_the_model_does_not_declare_is_refused(robot):
    with pytest.raises(
        SweepError,
        match=re.escape(
            "'hr0' is not a hierarchy of talos: use one of int-over-com, com-over-int, hro"
        ),
    ):
        build_plan(parse_study({"axes": {"hierarchy": ["hro", "hr0"]}}), robot)


def test_push_after_the_run_and_unknown_frame_refused(robot):
    with pytest.raises(SweepError, match="ends after the run"):
        build_plan(
            parse_study(
                {"study": {"duration": 0.5}, "axes": {"push": {"onset": 0.45, "magnitude": 10}}}
            ),
            robot,
        )
    with pytest.raises(SweepError, match="not a frame of the model"):
        build_plan(parse_study({"axes": {"push": {"frame": "nowhere"}}}), robot)


@pytest.mark.parametrize(
    "text, words",
    [
        ("[axes]\nmass_scale = nan\n", "not finite"),
        ("[axes]\npush.azimut = [0, 90]\n", "unknown axis 'push.azimut'"),
        ("[axes]\nhierarchy = []\n", "is empty"),
        ("[axes\n", "not valid TOML"),
    ],
)
def test_cli_refuses_bad_study_before_anything_starts(tmp_path, text, words):
    from hierbal_cli.cli.main import cli

    study = tmp_path / "bad.toml"
    study.write_text(text)
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["sweep", str(study), "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and words in lines[0], res.output
    assert not out.exists()


def test_foot_slide(robot):
    from hierbal_cli.sweep.runner import foot_slide

    t = np.arange(100) * 1e-3
    q = np.tile(robot.q0, (100, 1))
    q[60:, 0] += 0.03  # the whole robot, soles included, 3 cm along x from step 60 on
    t_k, slide = foot_slide(robot, t, q)
    assert t_k[0] == 0.0 and t_k[-1] == t[-1]
    assert slide.max() == pytest.approx(0.03) and slide[t_k < 0.06].max() == 0.0
    assert t_k[np.argmax(slide > 0.02)] == pytest.approx(0.06)


def test_gain_scales_outside_the_schemas_ranges_refused_before_any_run(robot):
    """A model whose hand stiffness is near the top of its range: scaling it up is refused with the
    study, not run as falls. The unscaled robot's gains pass at both ends of the axis."""
    runner = TaskRunner("talos")
    study = parse_study({"axes": {"gain_scale": {"hands": [0.5, 2.0]}}})
    runner.check_gains(build_plan(study, runner.robot))  # the shipped gains scale fine
    stiff = copy.copy(runner.robot)
    cfg = stiff.config
    st = cfg.structure
    tasks = tuple(
        replace(t, gains={**t.gains, "K": (6e5,) * 3}) if t.name == "interaction" else t
        for t in st.tasks
    )
    stiff.config = replace(cfg, structure=replace(st, tasks=tasks))
    runner.robot = stiff
    with pytest.raises(
        SweepError, match=r"at gain_scale.hands = 2.*interaction_K.*narrow the gain_scale axes"
    ):
        runner.check_gains(build_plan(study, stiff))


#: (axis, values around its ends): each must be refused by the study exactly when the run's own
#: checks (SimOptions, Push, the plants' ground friction and joint friction) refuse it.
HOSTILE = [
    ("push.magnitude", [0.0, 1e5, 1.0000001e5, 1e6, 1e308]),
    ("push.duration", [1e-9, 600.0, 600.1, 1e300]),
    ("push.onset", [0.0, 600.0, 600.1]),
    ("contact_mu", [1e-9, 10.0, 10.000001, 1e300]),
    ("viscous_friction", [0.0, 1e3, 1000.001, 1e300]),
    ("coulomb_friction", [0.0, 1e3, 1000.001, 1e300]),
    ("mass_scale", [1e-3, 9e-4, 1e3, 1001.0]),
    ("com_offset.y", [-0.5, 0.5, 0.5000001]),
    ("gain_scale.com", [1e-9, 100.0, 100.001, 1e300]),
]


def _run_refuses(robot, axis: str, value: float) -> bool:
    """Whether the run's own checks refuse ``axis = value`` (a push of 10 N when the axis is
    one of the push's, so that the push exists)."""
    from hierbal_cli.errors import HierbalError
    from hierbal_cli.sim.plant_base import ground_friction, joint_vector

    base = build_plan(parse_study({"axes": {"push": {"magnitude": 10.0, "onset": 0.0}}}), robot)
    task = base.tasks[0].with_value(axis, value)
    try:
        opts = task.sim_options()
        opts.check()
        if axis == "contact_mu":
            ground_friction(value)
        if axis.endswith("_friction"):
            joint_vector(value, 3, axis)
    except HierbalError:
        return True
    return False


@pytest.mark.parametrize("axis, values", HOSTILE, ids=[a for a, _ in HOSTILE])
def test_study_axes_refuse_what_the_runs_refuse(robot, axis, values):
    refused_somewhere = False
    for value in values:
        try:
            parse_study({"axes": {axis: value}})
            study_refuses = False
        except SweepError as exc:
            study_refuses = True
            assert axis in str(exc) and "out of range" in str(exc)
        assert study_refuses == _run_refuses(robot, axis, value), (axis, value)
        refused_somewhere |= study_refuses
    assert refused_somewhere  # every axis has an upper or lower end that is refused


@pytest.mark.parametrize(
    "text, words",
    [
        ("[axes]\ncontact_mu = 1e300\n", "contact_mu = 1e+300 is out of range"),
        ("[axes]\npush.magnitude = 1e6\n", "push.magnitude = 1e+06 is out of range"),
        ("[axes]\npush.magnitude = { bisect = [0, 1e308], steps = 7 }\n", "out of range"),
        ('[axes]\npush.frame = "universe"\npush.magnitude = 10\n', "'universe' is the world"),
        ("[axes]\ncoulomb_friction = [0, 1e9]\n", "coulomb_friction = 1e+09 is out of range"),
    ],
)
def test_hostile_study_refused_before_any_run(tmp_path, text, words):
    from hierbal_cli.cli.main import cli

    study = tmp_path / "hostile.toml"
    study.write_text("[study]\nduration = 0.6\n" + text)
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["sweep", str(study), "--out", str(out)])
    assert res.exit_code == 2, res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and words in lines[0], res.output
    assert not out.exists()  # no cluster, no folder: nothing ran
