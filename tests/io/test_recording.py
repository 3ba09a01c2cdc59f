"""The Rerun recording, read back with ``rerun.chunk.RrdReader``: what the viewer will show.

A short closed-loop run (0.3 s, two controllers) is recorded once; the tests check the entities,
row counts and values, the kinematics behind the 3D scene against Pinocchio's own geometry
placement, the meshes stored once, the overlays where they must be, the plots in their units,
the blueprint (every view has data, titles, fixed ranges, legends off the curves) and its
application id, and that failures leave nothing behind.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from hierbal_cli.base.contract import STATUSES
from hierbal_cli.errors import OutputError
from hierbal_cli.io import recording, rerun_scene
from hierbal_cli.io.visual import compose, joint_placements, mesh_assets, quat_xyzw_from_rot

DECIMATE = 20
NAMES = ("int-over-com", "hro")


@pytest.fixture(scope="module")
def rrd(tmp_path_factory, robot, short_runs, visual, read_rrd):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    recording.write_rrd(path, robot, short_runs, decimate_3d=DECIMATE, visual=visual)
    return read_rrd(path)


def _frames(res) -> np.ndarray:
    return np.arange(0, len(res.series["t"]), DECIMATE)


# --------------------------------------------------------------------------- visual model


def test_quaternions_match_pinocchio():
    import pinocchio as pin

    rng = np.random.default_rng(7)
    Rs = [pin.exp3(rng.normal(size=3) * s) for s in (0.1, 1.0, 3.0) for _ in range(30)]
    Rs += [
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
        np.eye(3),
        pin.exp3(np.array([0.0, 0.0, np.pi - 1e-9])),
    ]
    q = quat_xyzw_from_rot(np.stack(Rs))
    for R, qk in zip(Rs, q):
        ref = pin.Quaternion(R).normalized().coeffs()  # (x, y, z, w)
        ref = -ref if ref[3] < 0 else ref
        err = min(np.abs(qk - ref).max(), np.abs(qk + ref).max())  # q and -q when w = 0
        assert err < 1e-9, f"quaternion of {R} is {qk}, Pinocchio gives {ref}"


def test_visual_placements_match_pinocchio_geometry(robot, visual):
    """Mesh poses composed from oMi equal pin.updateGeometryPlacements on an independently reduced
    GeometryModel, at seeded random configurations."""
    import pinocchio as pin

    cfg = robot.config
    full = pin.buildModelFromUrdf(str(cfg.urdf_path), pin.JointModelFreeFlyer())
    geom = pin.buildGeomFromUrdf(
        full,
        str(cfg.urdf_path),
        pin.GeometryType.VISUAL,
        package_dirs=[str(p) for p in cfg.package_dirs],
    )
    q_ref = pin.neutral(full)
    for jn, val in cfg.stance.items():
        q_ref[full.joints[full.getJointId(jn)].idx_q] = val
    model, (geom_r,) = pin.buildReducedModel(
        full, [geom], [full.getJointId(j) for j in cfg.locked], q_ref
    )
    assert len(visual.geometries) == geom_r.ngeoms and not visual.skipped
    data, gdata = model.createData(), geom_r.createData()
    pin.seed(3)  # pin.randomConfiguration draws from Pinocchio's own generator
    Q = np.stack(
        [pin.randomConfiguration(model, -np.ones(model.nq), np.ones(model.nq)) for _ in range(4)]
    )
    R_wj, p_wj = joint_placements(robot.model, Q)
    gs = visual.geometries
    R_wg, p_wg = compose(
        R_wj,
        p_wj,
        np.array([g.parent_joint for g in gs]),
        np.stack([g.R_jg for g in gs]),
        np.stack([g.p_jg for g in gs]),
    )
    for k, q in enumerate(Q):
        pin.updateGeometryPlacements(model, data, geom_r, gdata, q)
        for i, oMg in enumerate(gdata.oMg):
            assert np.allclose(R_wg[k, i], oMg.rotation, atol=1e-12), gs[i].name
            assert np.allclose(p_wg[k, i], oMg.translation, atol=1e-12), gs[i].name
    assert any(g.kind == "mesh" and g.scale[1] == -1.0 for g in gs), (
        "Talos's right meshes are mirrored"
    )
    assert {g.kind for g in gs} >= {"mesh", "box", "cylinder"}


def test_mesh_assets_group_each_geometry_once(visual):
    assets = mesh_assets(visual)
    members = sorted(i for a in assets for i in a.members)
    assert members == list(range(len(visual.geometries))), "each geometry in exactly one asset"
    assert len({a.key for a in assets}) == len(assets)
    for a in assets:
        gs = [visual.geometries[i] for i in a.members]
        assert len({(g.kind, str(g.mesh_path), g.color) for g in gs}) == 1, a.key
    assert len(assets) < len(visual.geometries), "a left link and its mirrored twin share one mesh"


# --------------------------------------------------------------------------- names and blueprint


def test_one_recording_keyed_application_id_and_name(rrd):
    (rec,) = rrd.recordings
    (bp,) = rrd.blueprints
    assert rec.application_id == bp.application_id == "hierbal talos com-step - int-over-com hro"
    name = rrd.static_value("/__properties", "RecordingInfo:name")
    assert name == ["talos com-step: Int. over CoM, HRO (rigid plant, daqp QP)"]
    assert not [p for p in os.listdir(rrd.path.parent) if p != rrd.path.name], (
        "temporary file left behind"
    )


def test_every_view_shows_data_of_this_recording(rrd):
    """Each view's origin has entities below it (no empty view), titles name the experiment."""
    entities = rrd.entities
    assert len(rrd.views) >= 12
    for v in rrd.views:
        origin = "/" + v["origin"].strip("/")
        assert any(e == origin or e.startswith(origin + "/") for e in entities), (
            f"view {v['name']!r} is empty"
        )
    titles = {v["name"] for v in rrd.views if v["class"] == "3D"}
    assert "talos: Fig. 3: desired CoM +0.05 m vertical step" in titles
    torques = sorted(v["origin"] for v in rrd.views if v["origin"].startswith("plots/torques"))
    assert torques == [f"plots/torques/{n}" for n in sorted(NAMES)]


def test_blueprint_ranges_and_legends(rrd):
    by_origin = {v["origin"]: v for v in rrd.views}
    relax = by_origin["plots/relaxation"]["props"]
    assert relax["ScalarAxis"]["ScalarAxis:range"] == [[0.0, 1.05]], (
        "QP scale factors on a fixed axis"
    )
    for key in ("hand_pos_err", "hand_rot_err", "com_pos_err", "com_rot_err", "command"):
        legend = by_origin[f"plots/{key}"]["props"]["PlotLegend"]
        assert legend["PlotLegend:visible"] == [False], f"{key}: no legend over the step responses"
    assert by_origin["plots/qp_status"]["class"] == "StateTimeline"
    panels = {e: c for e, c in rrd.blueprint.items() if e.endswith("_panel")}
    assert {e for e in panels} >= {"/blueprint_panel", "/selection_panel", "/time_panel"}


def test_application_ids_differ_when_blueprints_do(tmp_path, robot, short_runs, visual, read_rrd):
    """A recording of other runs gets another application id, so its blueprint never replaces
    this one's in the viewer; the same runs give the same id and the same views."""
    a, b, c = (tmp_path / n for n in ("a.rrd", "b.rrd", "c.rrd"))
    recording.write_rrd(a, robot, short_runs[:1], visual=visual)
    recording.write_rrd(b, robot, short_runs[1:], visual=visual)
    recording.write_rrd(c, robot, short_runs[:1], visual=visual)
    ra, rb, rc = read_rrd(a), read_rrd(b), read_rrd(c)
    assert ra.recordings[0].application_id != rb.recordings[0].application_id
    assert ra.recordings[0].application_id == rc.recordings[0].application_id
    assert ra.recordings[0].recording_id != rc.recordings[0].recording_id
    key = lambda r: sorted((v["class"], v["name"], v["origin"]) for v in r.views)  # noqa: E731
    assert key(ra) == key(rc) != key(rb)


# --------------------------------------------------------------------------- 3D scene


def test_meshes_stored_once_and_instanced_per_run(robot, short_runs, visual, rrd):
    assets = mesh_assets(visual)
    n_frames = len(_frames(short_runs[0]))
    blobs = [e for e, comps in rrd.static.items() if "Asset3D:blob" in comps]
    assert sorted(blobs) == sorted(f"/world/robots/{a.key}" for a in assets if a.kind == "mesh")
    for a in assets:
        ent = f"/world/robots/{a.key}"
        assert rrd.rows[ent] == n_frames, f"{ent}: {rrd.rows[ent]} frames, expected {n_frames}"
        comp = "InstancePoses3D:translations" if a.kind == "mesh" else None
        if comp:
            _, rows = rrd.column(ent, comp)
            assert {len(r) for r in rows} == {len(a.members) * len(short_runs)}, ent
    # one geometry's instance of the second run at its last frame = its placement + the run's offset
    a = next(x for x in assets if x.kind == "mesh" and len(x.members) == 2)
    gi = a.members[1]
    res = short_runs[1]
    k = _frames(res)[-1]
    R_wj, p_wj = joint_placements(robot.model, res.series["q"][k : k + 1])
    g = visual.geometries[gi]
    _, p = compose(R_wj, p_wj, np.array([g.parent_joint]), g.R_jg[None], g.p_jg[None])
    _, rows = rrd.column(f"/world/robots/{a.key}", "InstancePoses3D:translations")
    offset = 0.5 * rerun_scene.ROBOT_SPACING
    np.testing.assert_allclose(
        rows[-1][1 * len(a.members) + 1], p[0, 0] + [0.0, offset, 0.0], atol=1e-5
    )
    # a mirrored right link keeps its mirror as its instance's scale
    m = next(x for x in assets if any(visual.geometries[i].scale[1] < 0 for i in x.members))
    _, scales = rrd.column(f"/world/robots/{m.key}", "InstancePoses3D:scales")
    expected = [list(visual.geometries[i].scale) for i in m.members] * len(short_runs)
    np.testing.assert_allclose(scales[-1], expected)


def test_mesh_bytes_do_not_grow_with_the_runs(tmp_path, robot, short_runs, visual, read_rrd):
    sizes = []
    for n in (1, 2):
        path = tmp_path / f"{n}.rrd"
        recording.write_rrd(path, robot, short_runs[:n], visual=visual)
        r = read_rrd(path)
        sizes.append(
            sum(
                c.to_record_batch().column("Asset3D:blob").nbytes
                for c in r.chunks
                if c.is_static and "Asset3D:blob" in c.to_record_batch().schema.names
            )
        )
    assert sizes[0] == sizes[1] > 1e6, "the meshes are stored once, whatever the number of runs"


def test_overlays_are_where_they_are_visible(robot, short_runs, rrd):
    res, name = short_runs[0], NAMES[0]
    n_frames = len(_frames(res))
    for ent in (
        "com/actual",
        "com/desired",
        "com/ground",
        "com/ground_desired",
        "com/plumb",
        "support/soles",
        "support/polygon",
        "support/cop",
        "contacts/sole_l/force",
        "contacts/sole_r/force_cmd",
        "contacts/sole_l/cop",
        "frames/hand_r_d",
        "frames/com",
    ):
        assert rrd.rows[f"/world/{name}/{ent}"] == n_frames, ent
    S, k = res.series, _frames(res)
    # the measured force rises from below the floor and ends at the measured CoP
    _, origins = rrd.column(f"/world/{name}/contacts/sole_l/force", "Arrows3D:origins")
    _, vectors = rrd.column(f"/world/{name}/contacts/sole_l/force", "Arrows3D:vectors")
    tip = np.array([o[0] for o in origins]) + np.array([v[0] for v in vectors])
    np.testing.assert_allclose(tip, S["cop_world"][k, 0], atol=1e-5)
    assert np.all(np.array([o[0] for o in origins])[:, 2] < -0.2), "arrow tail below the floor"
    # the commanded force is drawn beside the measured one, not under it
    _, cmd_o = rrd.column(f"/world/{name}/contacts/sole_l/force_cmd", "Arrows3D:origins")
    _, cmd_v = rrd.column(f"/world/{name}/contacts/sole_l/force_cmd", "Arrows3D:vectors")
    cmd_tip = np.array([o[0] for o in cmd_o]) + np.array([v[0] for v in cmd_v])
    gap = np.linalg.norm((cmd_tip - tip)[:, :2], axis=1)
    assert np.all(gap > 0.5 * rerun_scene.CMD_OFFSET), gap
    # the CoM's floor projection lies in the support polygon
    _, poly = rrd.column(f"/world/{name}/support/polygon", "LineStrips3D:strips")
    _, ground = rrd.column(f"/world/{name}/com/ground", "Points3D:positions")
    for strips, pts in zip(poly, ground):
        assert _inside(np.array(strips[0])[:, :2], np.array(pts[0])[:2]), (
            "CoM projection outside support"
        )


def _inside(loop: np.ndarray, p: np.ndarray) -> bool:
    """Point in a closed convex counter-clockwise loop."""
    d = np.diff(loop, axis=0)
    cross = d[:, 0] * (p[1] - loop[:-1, 1]) - d[:, 1] * (p[0] - loop[:-1, 0])
    return bool(np.all(cross >= -1e-9))


def test_no_loads_drawn_when_there_are_none(rrd):
    assert not [e for e in rrd.entities if "/loads/" in e]


def test_hand_loads_and_pushes_are_drawn(tmp_path, robot, lib, visual, read_rrd):
    """The hand loads of Fig. 7 hang from the hands (labelled in N); a push recorded in
    ``push_force``/``push_point`` ends at its point."""
    from hierbal_cli.sim import SimOptions, run_simulation

    res = run_simulation(
        robot, "hand-load", "hro", SimOptions(duration=0.3, backend="daqp"), lib=lib
    )
    N = len(res.series["t"])
    push_f, push_p = np.zeros((N, 3)), np.zeros((N, 3))
    push_f[100:200] = [150.0, 0.0, 0.0]
    push_p[100:200] = res.series["com"][100:200]
    pushed = dataclasses.replace(
        res, series={**res.series, "push_force": push_f, "push_point": push_p}
    )
    path = tmp_path / "loads.rrd"
    recording.write_rrd(path, robot, [pushed], decimate_3d=DECIMATE, visual=visual)
    r = read_rrd(path)
    t, vec = r.column("/world/hro/loads/load_hand_r", "Arrows3D:vectors")
    _, labels = r.column("/world/hro/loads/load_hand_r", "Arrows3D:labels")
    t_start = 0.5 * 0.3 / 5.0
    on = [v for tt, v in zip(t, vec) if tt >= t_start]
    assert on and all(len(v) == 1 and v[0][2] < 0 for v in on), "the load hangs down from the hand"
    assert labels[-1] == [f"{1.5 * 9.81:.0f} N"]
    assert all(len(v) == 0 for tt, v in zip(t, vec) if tt < t_start - 1e-9)
    t, o = r.column("/world/hro/loads/push", "Arrows3D:origins")
    _, v = r.column("/world/hro/loads/push", "Arrows3D:vectors")
    k = np.arange(0, N, DECIMATE)
    for tt, oo, vv, kk in zip(t, o, v, k):
        assert tt == pytest.approx(kk * 1e-3)
        if 100 <= kk < 200:
            np.testing.assert_allclose(np.add(oo[0], vv[0]), push_p[kk], atol=1e-5)
        else:
            assert len(oo) == 0


# --------------------------------------------------------------------------- plots


def test_plots_in_their_units_with_the_status_by_name(robot, short_runs, rrd):
    for res, name in zip(short_runs, NAMES):
        S, N = res.series, len(res.series["t"])
        for key in (
            "hand_pos_err",
            "hand_rot_err",
            "com_pos_err",
            "com_rot_err",
            "command",
            "relaxation",
            "normal_force",
        ):
            ent = f"/plots/{key}/{name}"
            assert rrd.rows[ent] == N, f"{ent}: {rrd.rows[ent]} rows, expected {N}"
            assert "SeriesLines:names" in rrd.static[ent], ent
        t, vals = rrd.column(f"/plots/hand_pos_err/{name}", "Scalars:scalars")
        np.testing.assert_allclose(t, S["t"], atol=1e-9)
        np.testing.assert_allclose(
            [v[0] for v in vals], np.linalg.norm(S["e_int"][:, 6:9], axis=1) * 1e3, rtol=1e-12
        )
        _, cmd = rrd.column(f"/plots/command/{name}", "Scalars:scalars")
        assert max(v[0] for v in cmd) == pytest.approx(50.0), "the CoM step in mm"
        # torques: one entity per run, one series per joint, at 250 Hz
        t, tau = rrd.column(f"/plots/torques/{name}", "Scalars:scalars")
        assert len(tau[0]) == robot.n and len(t) == len(range(0, N, 4))
        np.testing.assert_allclose([v[3] for v in tau], S["tau"][::4, 3], rtol=1e-12)
        # status lanes: names from the contract, one state change per change
        _, states = rrd.column(f"/plots/qp_status/{name}/controller", "StateChange:state")
        names = {n for n, _ in STATUSES}
        assert states and all(s[0] in names for s in states)
        cfg = rrd.static_value(f"/plots/qp_status/{name}/controller", "StateConfiguration:values")
        assert cfg == [n for n, _ in STATUSES]
    assert not [e for e in rrd.entities if e.startswith("/plots/torques/") and e.count("/") > 3]


def test_summary_in_mm_and_deg_with_every_counter(rrd, short_runs):
    (text,) = rrd.static_value("/info/summary", "TextDocument:text")
    m = short_runs[0].metrics
    assert f"| hand_pos_err_max | {m['hand_pos_err_max'] * 1e3:.3f} mm |" in text
    assert f"{np.rad2deg(m['com_rot_err_max']):.3f} deg" in text
    for counter in (
        "torque-saturated steps",
        "recovered steps",
        "contact violations",
        "QP relaxed steps",
    ):
        assert f"| {counter} |" in text
    assert "Int. over CoM" in text and "HRO" in text


# --------------------------------------------------------------------------- failures


def test_failure_midway_leaves_no_file(tmp_path, robot, short_runs, visual, monkeypatch):
    path = tmp_path / "out.rrd"
    path.write_bytes(b"previous recording")

    def boom(*args, **kwargs):
        raise RuntimeError("disk gone")

    monkeypatch.setattr(recording, "log_plots_block", boom)
    with pytest.raises(RuntimeError, match="disk gone"):
        recording.write_rrd(path, robot, short_runs, visual=visual)
    assert path.read_bytes() == b"previous recording", "the old file was touched"
    assert sorted(os.listdir(tmp_path)) == ["out.rrd"], "a temporary file was left behind"
    path.unlink()
    with pytest.raises(RuntimeError):
        recording.write_rrd(path, robot, short_runs, visual=visual)
    assert os.listdir(tmp_path) == []


def test_rerun_usage_error_inside_is_raised_not_warned(
    tmp_path, robot, short_runs, visual, monkeypatch
):
    """Rerun logs bad input as a warning by default; here it must fail the write."""
    real = recording.log_plots_block

    def bad_series(rec, *args, **kwargs):
        import rerun as rr

        rec.send_columns(
            "plots/bad",
            indexes=[rr.TimeColumn("sim_time", duration=[0.0, 1.0])],
            columns=rr.Scalars.columns(scalars=[1.0, 2.0, 3.0]),
        )
        real(rec, *args, **kwargs)

    monkeypatch.setattr(recording, "log_plots_block", bad_series)
    with pytest.raises(ValueError, match="same length"):
        recording.write_rrd(tmp_path / "bad.rrd", robot, short_runs[:1], visual=visual)
    assert os.listdir(tmp_path) == []


def test_unwritable_paths_raise_output_error(tmp_path, robot, short_runs, visual):
    with pytest.raises(OutputError, match="does not exist"):
        recording.write_rrd(tmp_path / "missing" / "out.rrd", robot, short_runs, visual=visual)
    with pytest.raises(OutputError, match="is a folder"):
        recording.write_rrd(tmp_path, robot, short_runs, visual=visual)
    with pytest.raises(OutputError, match="does not exist"):
        recording.write_analysis_rrd(tmp_path / "missing" / "a.rrd", np.eye(2), ["a", "b"], {})
    assert os.listdir(tmp_path) == []


def test_bad_arguments_raise_output_error(tmp_path, robot, short_runs, visual):
    with pytest.raises(OutputError, match="no simulation results"):
        recording.write_rrd(tmp_path / "a.rrd", robot, [], visual=visual)
    with pytest.raises(OutputError, match="decimate_3d"):
        recording.write_rrd(tmp_path / "a.rrd", robot, short_runs, decimate_3d=0, visual=visual)
    with pytest.raises(OutputError, match="opacity"):
        recording.write_rrd(tmp_path / "a.rrd", robot, short_runs, opacity=0.0, visual=visual)
    other = dataclasses.replace(short_runs[0], model="other")
    with pytest.raises(OutputError, match="model 'other'"):
        recording.write_rrd(tmp_path / "a.rrd", robot, [other], visual=visual)
    with pytest.raises(OutputError, match="square"):
        recording.write_analysis_rrd(tmp_path / "a.rrd", np.ones((2, 3)), ["a", "b"], {})
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- analysis


def test_analysis_recording(tmp_path, read_rrd):
    path = tmp_path / "analysis.rrd"
    levels = ["int", "com", "pose"]
    C = np.abs(np.random.default_rng(0).normal(size=(3, 3))) * 1e-9 + np.eye(3)
    t = np.linspace(0.0, 1.0, 101)
    recording.write_analysis_rrd(
        path,
        C,
        levels,
        {"T + sum V": (t, 10.0 - t), "V_int": (t, t**2)},
        robot_name="talos",
        hierarchy="hro",
    )
    r = read_rrd(path)
    assert (
        r.recordings[0].application_id
        == r.blueprints[0].application_id
        == "hierbal talos analyze hro"
    )
    assert {
        "/analysis/coupling",
        "/analysis/coupling_log10",
        "/analysis/coupling_table",
    } <= r.entities
    assert r.static_value("/analysis/coupling", "Tensor:value_range") == [[0.0, 1.0]]
    assert r.static_value("/analysis/coupling_log10", "Tensor:value_range") == [[-8.0, 0.0]]
    assert r.rows["/energy/T___sum_V"] == 101 and r.rows["/energy/V_int"] == 101
    for v in r.views:
        origin = "/" + v["origin"].strip("/")
        assert any(e.startswith(origin) for e in r.entities), v["name"]
    assert os.listdir(tmp_path) == ["analysis.rrd"]
