"""The outputs follow the model's structure: the task errors shown (by task and frame), the time
series' columns (per contact, task and frame), the controllers' names and colours: for Talos the
names of the paper's configuration, for any other structure its own contacts, tasks and frames."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from hierbal_cli.base.structure import Contact, Hierarchy, Structure, Task
from hierbal_cli.io import plots, quantities, timeseries


def _other_structure() -> Structure:
    """Two soles and a point hand contact; a one-frame hand task, a position task of two
    frames, an orientation task, no com_frame task; two hierarchies."""
    sole = dict(mu=0.4, f_min=10.0, f_max=1e4, Q=(1e-3,) * 3 + (1.0,) * 3)
    contacts = (
        Contact("foot_a", "fa", "surface6d", cop_x=(-0.1, 0.1), cop_y=(-0.05, 0.05), **sole),
        Contact("foot_b", "fb", "surface6d", cop_x=(-0.1, 0.1), cop_y=(-0.05, 0.05), **sole),
        Contact("palm", "fp", "point3d", 0.5, 0.0, 250.0, (1e-3,) * 3),
    )
    tasks = (
        Task("grip", "frame6d", ("g",), ("tool",)),
        Task("knees", "position3d", ("k1", "k2"), ("knee_a", "knee_b")),
        Task("head", "orientation3d", ("h",), ("head",)),
        Task("posture", "posture"),
    )
    order, w = ("posture", "knees", "head", "grip"), (1e4, 1e5, 1e6, 1e8)
    hierarchies = (
        Hierarchy(
            "a", 0, (("grip",), ("knees", "head"), ("posture",)), True, order, w, "grip", "A"
        ),
        Hierarchy("b", 1, (("knees", "head", "grip"), ("posture",)), True, order, w, "grip"),
    )
    return Structure(contacts, tasks, hierarchies)


def _series(st: Structure, N: int = 5) -> dict:
    """Series shaped as the closed loop records them for ``st`` (random values)."""
    rng = np.random.default_rng(0)
    keys = quantities.task_error_keys(st)
    hand = quantities.hand_task(st)
    h = 0 if hand is None else hand.n_frames
    rows = st.task_row_slices()
    shapes = {
        "t": (),
        "q": (7 + 3,),
        "tau": (3,),
        "F_bal": (st.n_force,),
        "F_sole": (st.n_contacts, 6),
        "cop_world": (st.n_contacts, 3),
        "s": (st.n_tasks,),
        "V": (st.n_tasks,),
        "status": (),
        "violated": (),
        "core_us": (),
        "qp_us": (),
        "e_int": (6 * h,),
        "e_c": (0,),
        "hand_pos": (h, 3),
        "hand_pos_d": (h, 3),
        "com": (3,),
        "com_d": (0,),
    }
    for t, key in keys.items():
        if key not in ("e_int", "e_c"):
            shapes[key] = (rows[t].stop - rows[t].start,)
    S = {k: rng.normal(size=(N, *sh)) for k, sh in shapes.items()}
    S["t"] = np.arange(N) * 1e-3
    S["status"] = np.zeros(N, dtype=np.int8)
    S["violated"] = np.zeros(N, dtype=bool)
    return S


def test_talos_shows_the_papers_quantities(robot):
    Q = quantities.quantities(robot.structure)
    assert list(Q) == ["hand_pos_err", "hand_rot_err", "com_pos_err", "com_rot_err"]
    hp, hr = Q["hand_pos_err"], Q["hand_rot_err"]
    assert hp.columns == ("hand_r", "hand_l") and hp.source == "e_int"  # the evaluated hand first
    assert hp.slices == (slice(6, 9), slice(0, 3)) and hr.slices == (slice(9, 12), slice(3, 6))
    assert Q["com_pos_err"].source == "e_c" and Q["com_rot_err"].slices == (slice(3, 6),)
    assert [quantities.label_of(robot, h) for h in robot.structure.hierarchy_names] == [
        "Int. over CoM",
        "CoM over Int.",
        "HRO",
    ]
    assert [plots.color_of(robot, h) for h in robot.structure.hierarchy_names] == [
        "tab:blue",
        "tab:red",
        "tab:green",
    ]


def test_talos_time_series_columns_keep_their_names(robot):
    st = robot.structure
    S = _series(st)
    S["e_c"] = np.zeros((5, 6))
    S["com_d"] = np.zeros((5, 3))
    run = SimpleNamespace(series=S, joint_names=["j0", "j1", "j2"])
    cols = timeseries.timeseries_columns(run, st)
    for name in (
        "hand_l_pos_err_x",
        "hand_r_rot_err_z",
        "hand_r_pos_d_z",
        "com_pos_err_y",
        "com_rot_err_z",
        "com_d_z",
        "s_interaction",
        "s_com",
        "s_posture",
        "F_bal_sole_l_fz",
        "F_sole_sole_r_mx",
        "V_posture",
        "tau_j2",
    ):
        assert name in cols, name
    np.testing.assert_array_equal(cols["hand_r_pos_err_x"], S["e_int"][:, 6])
    np.testing.assert_array_equal(cols["F_bal_sole_r_fz"], S["F_bal"][:, 8])


def test_another_structure_shows_its_own_tasks_and_contacts():
    st = _other_structure()
    Q = quantities.quantities(st)
    assert list(Q) == ["hand_pos_err", "hand_rot_err", "knees_pos_err", "head_rot_err"]
    assert Q["hand_pos_err"].columns == ("tool",)  # one frame: it is the evaluated one
    assert Q["knees_pos_err"].source == "e_knees" and Q["knees_pos_err"].slices == (
        slice(0, 3),
        slice(3, 6),
    )
    S = _series(st)
    vals = Q["knees_pos_err"].values(S)
    np.testing.assert_allclose(vals[:, 1], np.linalg.norm(S["e_knees"][:, 3:6], axis=1) * 1e3)
    run = SimpleNamespace(series=S, joint_names=["j0", "j1", "j2"])
    cols = timeseries.timeseries_columns(run, st)
    assert "knee_b_pos_err_z" in cols and "head_rot_err_x" in cols and "tool_pos_d_x" in cols
    assert "F_bal_palm_fz" in cols and "F_bal_palm_mx" not in cols  # a point: 3 force variables
    np.testing.assert_array_equal(cols["F_bal_palm_fy"], S["F_bal"][:, 13])
    assert [c for c in cols if c.startswith("s_")] == [f"s_{t.name}" for t in st.tasks]
    assert not any(c.startswith("com_d") or c.startswith("com_pos_err") for c in cols)
    robot = SimpleNamespace(structure=st)
    assert quantities.label_of(robot, "a") == "A" and quantities.label_of(robot, "b") == "b"
    assert plots.color_of(robot, "b") == "tab:red"
