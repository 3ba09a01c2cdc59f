"""The model TOML: the declarative schema and its errors, per-joint values, names, load-time
feasibility, experiment amplitudes scaled from the robot, where user models go."""

from __future__ import annotations

import copy
import json
import logging
import os
from pathlib import Path

import numpy as np
import pytest
import tomllib
from toml_text import emit

from hierbal_cli.base import contract
from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.paths import project_root
from hierbal_cli.errors import ConfigError, ModelError, UnknownFrameError, UnknownModelError
from hierbal_cli.model import SCHEMA, load_model, models_dir, parse_config, resolve_toml, workspace
from hierbal_cli.model.amplitudes import PAPER
from hierbal_cli.model.resources import chosen_folder
from hierbal_codegen.model_values import params_vector

TALOS_TEXT = (models_dir() / "talos.toml").read_text()
TALOS = tomllib.loads(TALOS_TEXT)


def write(tmp_path: Path, doc_or_text, name: str = "robot.toml") -> Path:
    p = tmp_path / name
    if isinstance(doc_or_text, bytes):
        p.write_bytes(doc_or_text)
    else:
        p.write_text(doc_or_text if isinstance(doc_or_text, str) else emit(doc_or_text))
    return p


def talos(**changes) -> dict:
    """A copy of the Talos document with ``section__key=value`` changes (``None`` deletes; a
    number in the path indexes an array of tables, ``tasks__0__K``; a hierarchy's dashes are
    written as ``_``: ``hierarchies__int_over_com__levels``)."""
    doc = copy.deepcopy(TALOS)
    for path, v in changes.items():
        *parents, last = path.split("__")
        d = doc
        for i, p in enumerate(parents):
            if p.isdigit():
                d = d[int(p)]
            else:
                if i > 0 and parents[i - 1] == "hierarchies":
                    p = p.replace("_", "-")
                d = d.setdefault(p, {})
        if v is None:
            if isinstance(d, list):
                d.pop(int(last))
            else:
                d.pop(last, None)
        elif isinstance(d, list):
            d[int(last)] = v
        else:
            d[last] = v
    return doc


def refused(tmp_path, doc, *words, exc=ConfigError):
    with pytest.raises(exc) as info:
        load_model(write(tmp_path, doc))
    msg = str(info.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, f"{w!r} not in {msg!r}"
    return msg


# --------------------------------------------------------------------------- Talos unchanged


def test_talos_content_hash_is_the_manifests(robot):
    manifest = json.loads((project_root() / "generated" / "talos" / "manifest.json").read_text())
    assert robot.content_hash() == manifest["model_hash"]


def test_talos_parsed_values(robot):
    cfg = robot.config
    assert cfg.name == "talos" and robot.n == 28 and cfg.experiments_scaled == ()
    np.testing.assert_array_equal(cfg.K_pose, np.full(28, 10.0))
    np.testing.assert_array_equal(cfg.D_pose, np.full(28, 1.0))
    np.testing.assert_array_equal(robot.armature, np.full(28, 0.1))
    assert cfg.experiments == {
        "com_step": 0.05,
        "com_rotation_deg": 12.0,
        "hand_step": 0.10,
        "hand_sine": 0.12,
        "hand_load": 1.5,
    }


# --------------------------------------------------------------------------- one error per class


@pytest.mark.parametrize(
    "changes, words",
    [
        (
            {"tasks__0__D": "x"},
            [
                "[tasks #1] D must be a positive number <= 1e6, or a list of them",
                'got "x"',
                "fix the value",
            ],
        ),
        (
            {"joints__armature": [0.1, 0.1]},
            ["[joints] armature lists 2 values", "28 actuated joints"],
        ),
        ({"joints__armature": {"knee": 1.0}}, ["[joints] armature names knee", "leg_left_4_joint"]),
        ({"joints__armature": "0.1"}, ["[joints] armature must be a non-negative number"]),
        ({"experiments__com_step": float("nan")}, ["[experiments] com_step must be", "got nan"]),
        ({"experiments__hand_load": float("inf")}, ["[experiments] hand_load", "got inf"]),
        ({"experiments__hand_load": 0.0}, ["[experiments] hand_load", "got 0"]),
        (
            {"stance__joints__leg_left_4_joint": float("nan")},
            ["[stance] joints.leg_left_4_joint", "got nan"],
        ),
        (
            {"stance__joints__leg_left_4_joint": 3.0},
            ["leg_left_4_joint = 3 rad is outside the joint's limits"],
        ),
        ({"contacts__0__mu": True}, ["[contacts #1] mu must be a positive number", "got true"]),
        ({"contacts__1__mu": 0.0}, ["[contacts #2] mu must be a positive number", "got 0.0"]),
        (
            {"contacts__0__cop_x": [0.1, -0.08]},
            ["[contacts #1] cop_x must be [min, max] with min < max"],
        ),
        ({"contacts__0__Q": {"f": 1}}, ["[contacts #1] Q must be", "got a table"]),
        ({"contacts__0__Q": [1.0, 1.0]}, ["[contacts #1] Q must be 6 weights"]),
        (
            {"contacts__0__f_min": 500.0, "contacts__1__f_min": 500.0},
            ["f_min adds up to 1000 N", "885.6 N"],
        ),
        ({"contacts__0__f_max": 40.0}, ["[contacts #1] f_max must be above f_min (50 N)"]),
        (
            {"contacts__0__cop_x": [0.3, 0.4], "contacts__1__cop_x": [0.3, 0.4]},
            ["outside the support polygon"],
        ),
        (
            {"contacts__0__type": "surface"},
            ["[contacts #1] type must be one of surface6d, point3d"],
        ),
        (
            {"contacts__0__cop_y": None},
            ["[contacts #1] cop_y is missing: a surface6d contact needs it"],
        ),
        (
            {"contacts__0__normal": [0.0, 0.0, 1.0]},
            ["[contacts #1] normal is not a key of a surface6d contact"],
        ),
        ({"contacts": []}, ["[[contacts]] is empty"]),
        (
            {"tasks__1__K": [1000.0, 0.0, 1000.0]},
            ["[tasks #2] K[1] must be a positive number", "got 0.0"],
        ),
        ({"tasks__2__K": -1.0}, ["[tasks #3] K must be a positive number"]),
        ({"tasks__0__K": [1.0, 2.0]}, ["[tasks #1] K must be 3 numbers (x, y, z) or one for all"]),
        ({"tasks__0__type": "pose"}, ["[tasks #1] type must be one of frame6d, position3d"]),
        ({"tasks__0__frames": []}, ["[tasks #1] frames must be a list of one or more frame names"]),
        (
            {"tasks__1__frames": ["base_link", "torso_2_link"]},
            ["[tasks #2] frames must be one frame, the hip"],
        ),
        ({"tasks__0__L": None}, ["[tasks #1] L is missing: a frame6d task needs K, D, L, B"]),
        ({"tasks__2__L": 1.0}, ["[tasks #3] L is not a gain of a posture task (K, D): remove it"]),
        (
            {"tasks__2__e_max": 0.1},
            ["[tasks #3] e_max: a posture task has no translational spring"],
        ),
        ({"tasks__0__keys": ["hand_l"]}, ["[tasks #1] keys must be 2 keys, one per frame"]),
        (
            {
                "tasks__2__type": "com_frame",
                "tasks__2__frames": ["torso_2_link"],
                "tasks__2__L": 1.0,
                "tasks__2__B": 1.0,
                "tasks__2__K": 1.0,
                "tasks__2__D": 1.0,
            },
            ["declares 0 posture tasks"],
        ),
        ({"tasks__1__name": "sole_l"}, ["[contacts #1] and [tasks #2] are both named 'sole_l'"]),
        (
            {"tasks__1__frames": ["left_sole_link"]},
            ["frame 'left_sole_link' is a contact and a task", "[contacts #1]", "[tasks #2]"],
        ),
        (
            {"tasks__1__frames": ["gripper_left_base_link"]},
            ["frame 'gripper_left_base_link' is twice", "[tasks #1] and [tasks #2]"],
        ),
        ({"tasks__1__keys": ["hand_l"]}, ["both use the frame key 'hand_l'"]),
        (
            {
                "hierarchies__int_over_com__levels": [
                    ["interaction"],
                    ["com"],
                    ["posture"],
                    ["hands"],
                ]
            },
            ["[hierarchies.int-over-com] levels must be levels of declared tasks", 'got "hands"'],
        ),
        (
            {
                "hierarchies__int_over_com__levels": [
                    ["interaction"],
                    ["com", "interaction"],
                    ["posture"],
                ]
            },
            ["[hierarchies.int-over-com] levels must be each task in one level only"],
        ),
        (
            {"hierarchies__int_over_com__levels": [["interaction"], ["posture"], ["com"]]},
            ['levels must be the posture task "posture" alone in the last level'],
        ),
        (
            {"hierarchies__int_over_com__levels": [["interaction"], ["com", "posture"]]},
            ['levels must be the posture task "posture" alone in the last level'],
        ),
        (
            {"hierarchies__int_over_com__levels": [["interaction"], [], ["com"], ["posture"]]},
            ["[hierarchies.int-over-com] levels[1] must be a non-empty list of task names"],
        ),
        (
            {"hierarchies__int_over_com__relax_order": ["posture", "com"]},
            [
                "[hierarchies.int-over-com] relax_order must be an order of exactly this hierarchy's tasks"
            ],
        ),
        (
            {"hierarchies__hro__relax_weights": [1e8, 1e6, 1e4]},
            ["[hierarchies.hro] relax_weights must be increasing along relax_order"],
        ),
        ({"hierarchies__hro__relax_weights": [0.5, 1e6, 1e8]}, ["above every contact's Q entry"]),
        (
            {"hierarchies__hro__relax_weights": [1e6, 1e8]},
            ["must be 3 weights, one per task of relax_order"],
        ),
        (
            {"hierarchies__hro__protect": "hands"},
            ["[hierarchies.hro] protect must be one of this hierarchy's tasks"],
        ),
        (
            {"hierarchies__hro__projected": "no"},
            ["[hierarchies.hro] projected must be true or false"],
        ),
        ({"hierarchies": {}}, ["[hierarchies] is empty"]),
        (
            {"hierarchies__int_over_com__levelz": 1},
            ["unknown key [hierarchies.int-over-com] levelz"],
        ),
        (
            {"tasks__0__Kp": 1.0},
            ["unknown key [tasks #1] Kp", "valid keys of [tasks #1] are name, type"],
        ),
        ({"gain": {"x": 1}}, ["unknown section [gain]", "[tasks]"]),
        ({"tasks__0__K\nx": 1.0}, ['unknown key [tasks #1] "K\\nx"']),
        ({"stance__joints__a\nb": 0.1}, ["[stance] joints names 'a\\nb'"]),
        ({"stance__joints__a\nb": "x"}, ['[stance] joints."a\\nb" must be a number']),
        ({"joints__armature": {"*": 0.1, "é\n": 0.2}}, ['[joints] armature names "\\u00e9\\n"']),
        ({"contacts__0__mu": None}, ["[contacts #1] mu is missing: add it"]),
        ({"tasks": None}, ["[tasks] is missing"]),
        (
            {"frames__custom": [{"name": "x", "parent": "base_link", "xyz": [0, 0]}]},
            ["[frames.custom #1] xyz must be 3 numbers"],
        ),
        ({"urdf__file": "robot.urdf"}, ["[urdf] gives file and package/path"]),
        (
            {"joints__locked": ["gripper_left_joint", "no_such_joint"]},
            ["[joints] locked names 'no_such_joint'"],
        ),
    ],
)
def test_bad_values_name_key_and_file(tmp_path, changes, words):
    msg = refused(tmp_path, talos(**changes), *words)
    assert msg.startswith("robot.toml: "), msg


@pytest.mark.parametrize(
    "name", ["my robot", "röbot", "../evil", "a" * 65, "1talos", "", "tal-os", "a\nb"]
)
def test_model_names_must_be_c_identifiers(tmp_path, name):
    refused(tmp_path, talos(model__name=name), "[model] name must be a C identifier")


def test_identifier_of_64_characters_is_a_name(tmp_path):
    cfg = parse_config(write(tmp_path, talos(model__name="a" * 64)))
    assert cfg.name == "a" * 64


@pytest.mark.parametrize(
    "data, words",
    [
        (
            "name = 'é'".encode("latin-1"),
            ["not UTF-8 text (byte 0xe9 at offset 8)", "save it as UTF-8"],
        ),
        (TALOS_TEXT.encode("utf-16"), ["not UTF-8 text (byte 0xff at offset 0)"]),
        (b"[model\nname = ", ["not valid TOML"]),
        (b"a = " + b"[" * 5000, ["not valid TOML"]),
    ],
)
def test_unreadable_files(tmp_path, data, words):
    refused(tmp_path, data, *words)


def test_directory_named_toml(tmp_path):
    (tmp_path / "d.toml").mkdir()
    with pytest.raises(ConfigError, match="is not a regular file"):
        resolve_toml(tmp_path / "d.toml")


@pytest.mark.parametrize(
    "name", ["../models/talos", "models/talos", "talos\n", "ta los", "/etc/passwd"]
)
def test_names_given_as_models_never_leave_models(name):
    with pytest.raises(UnknownModelError):
        resolve_toml(name)


def test_every_schema_key_is_documented():
    def keys(table, prefix=""):
        for k, key in table.keys.items():
            yield prefix + k, key
            sub = getattr(key.type, "table", key.type)
            if hasattr(sub, "keys") and isinstance(sub.keys, dict):
                yield from keys(sub, prefix + k + ".")

    missing = [k for k, key in keys(SCHEMA) if not key.doc]
    assert not missing, f"keys without a doc line: {missing}"


# --------------------------------------------------------------------------- per-joint values


def test_per_joint_values_in_three_forms(tmp_path, robot):
    names = robot.joint_names
    table = {"*": 0.1, "leg_left_4_joint": 0.3}
    listed = [0.2] * len(names)
    r = load_model(
        write(
            tmp_path,
            talos(
                joints__armature=table,
                tasks__2__K=listed,
                tasks__2__D={"*": 1.0, "arm_left_7_joint": 0.5},
            ),
        )
    )
    k = names.index("leg_left_4_joint")
    np.testing.assert_array_equal(r.armature, np.where(np.arange(len(names)) == k, 0.3, 0.1))
    np.testing.assert_array_equal(r.config.K_pose, np.full(len(names), 0.2))
    assert r.config.D_pose[names.index("arm_left_7_joint")] == 0.5 and r.config.D_pose[0] == 1.0
    M = r.model
    assert M.armature[6 + k] == 0.3 and M.armature[6] == 0.1
    # the per-joint posture gains reach the library's default parameters
    p = np.array(params_vector(r))
    assert np.count_nonzero(p == 0.2) >= len(names) and 0.5 in p


def test_equivalent_forms_keep_the_hash(tmp_path, robot):
    r = load_model(
        write(tmp_path, talos(joints__armature={"*": 0.1}, tasks__2__K=[10.0] * robot.n))
    )
    assert r.content_hash() == robot.content_hash()


def test_table_without_star_must_name_every_joint(tmp_path):
    refused(
        tmp_path,
        talos(tasks__2__K={"leg_left_4_joint": 5.0}),
        "[tasks #3] K gives no value for",
        '"*" = value',
    )


# --------------------------------------------------------------------------- amplitudes


def test_missing_amplitudes_are_scaled_and_said(tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="hierbal_cli.model.amplitudes"):
        r = load_model(write(tmp_path, talos(experiments=None)))
    cfg = r.config
    assert set(cfg.experiments_scaled) == set(PAPER) == set(cfg.experiments)
    assert "scaled from the robot" in caplog.text and "robot.toml" in caplog.text
    # Talos: CoM 0.87 m high (TORO 0.9 m), the elbows hold 2.5 kg: 60 % of it
    assert cfg.experiments["com_step"] == pytest.approx(0.048)
    assert cfg.experiments["hand_sine"] == pytest.approx(0.242)
    assert cfg.experiments["com_rotation_deg"] == 12.0
    assert cfg.experiments["hand_load"] == pytest.approx(1.4)
    assert cfg.experiments["hand_load"] < PAPER["hand_load"]


def test_given_amplitudes_are_kept(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        r = load_model(write(tmp_path, talos(experiments={"hand_load": 2.0})))
    assert r.config.experiments["hand_load"] == 2.0
    assert (
        "hand_load" not in r.config.experiments_scaled and "com_step" in r.config.experiments_scaled
    )
    assert "gives no com_step" in caplog.text


# --------------------------------------------------------------------------- workspaces


def test_user_toml_named_talos_never_touches_the_shipped_sources(tmp_path, monkeypatch, robot):
    monkeypatch.setenv("HIERBAL_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("HIERBAL_BUILD_DIR", raising=False)
    user = load_model(write(tmp_path, TALOS_TEXT, "talos.toml"))
    assert user.name == "talos" and user.config.rebuild_arg == str(tmp_path / "talos.toml")
    ws = workspace(user)
    assert not ws.shipped
    assert ws.generated.is_relative_to(tmp_path / "cache") and ws.build.is_relative_to(
        tmp_path / "cache"
    )
    assert ws.generated.parent.name == f"talos-{user.content_hash()[:12]}"
    shipped = workspace(robot)
    assert shipped.shipped and shipped.generated == project_root() / "generated" / "talos"
    # a different content gets a different folder
    other = load_model(write(tmp_path, talos(tasks__2__K=11.0), "talos2.toml"))
    assert workspace(other).generated != ws.generated


def test_loading_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("HIERBAL_CACHE", str(tmp_path / "cache"))
    before = sorted(tmp_path.rglob("*"))
    workspace(load_model(write(tmp_path, TALOS_TEXT, "mine.toml")))
    after = sorted(tmp_path.rglob("*"))
    assert after == sorted(before + [tmp_path / "mine.toml"])


def test_urdf_file_next_to_the_toml(tmp_path):
    doc = talos(urdf={"file": "no_such_robot.urdf"})
    with pytest.raises(ModelError, match="no_such_robot.urdf"):
        load_model(write(tmp_path, doc))


@pytest.mark.parametrize(
    "value, words",
    [
        ("", "is empty"),
        ("~no-such-user-hierbal/b", "not a known user"),
        ("n" * 300, "longer than 255 bytes"),
        ("{root}/generated/x", "inside hierbal's generated/"),
        ("{root}/models", "inside hierbal's models/"),
        ("{root}/csrc/b", "inside hierbal's csrc/"),
        ("{tmp}/loop/b", "Too many levels of symbolic links"),
    ],
)
def test_build_folders_that_cannot_work_are_refused(tmp_path, value, words):
    os.symlink(tmp_path / "loop2", tmp_path / "loop")
    os.symlink(tmp_path / "loop", tmp_path / "loop2")
    value = value.replace("{root}", str(project_root())).replace("{tmp}", str(tmp_path))
    with pytest.raises(BuildError, match=words):
        chosen_folder(value, "--build-dir")


def test_a_relative_build_folder_is_made_absolute_when_chosen(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert chosen_folder("b/c", "--build-dir") == tmp_path / "b" / "c"
    assert not (tmp_path / "b").exists()


def test_a_byte_order_mark_is_named(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + (project_root() / "models" / "talos.toml").read_bytes())
    with pytest.raises(ConfigError, match="byte-order mark"):
        load_model(path)


@pytest.mark.parametrize(
    "value, words",
    [
        ({"*": 10.0, "leg_left_1_joint": [5.0]}, "[tasks #3] K.leg_left_1_joint must be"),
        ([10.0, "x"], "[tasks #3] K[1] must be"),
    ],
)
def test_a_bad_entry_of_a_per_joint_value_is_named(tmp_path, value, words):
    doc = talos()
    doc["tasks"][2]["K"] = value
    refused(tmp_path, doc, words)


# --------------------------------------------------------------------------- the structure


def test_an_old_form_toml_is_refused_with_the_new_form(tmp_path):
    old = (project_root() / "tests" / "model" / "old_form_talos.toml").read_text()
    msg = refused(
        tmp_path, old, "uses the old form", "[contact]", "[gains]", "[qp]", "[frames] soles"
    )
    assert "[[contacts]]" in msg and "[[tasks]]" in msg and "[hierarchies.int-over-com]" in msg


def test_the_paper_hierarchies_are_three_entries(robot):
    st = robot.structure
    assert st.hierarchy_names == ("int-over-com", "com-over-int", "hro")
    h = {x.name: x for x in st.hierarchies}
    assert h["int-over-com"].levels == (("interaction",), ("com",), ("posture",))
    assert h["com-over-int"].levels == (("com",), ("interaction",), ("posture",))
    assert not h["hro"].projected and h["int-over-com"].projected
    assert {x.protect for x in st.hierarchies} == {"com"}
    assert [c.name for c in st.contacts] == ["sole_l", "sole_r"]
    assert st.frame_keys == ("sole_l", "sole_r", "hand_l", "hand_r", "hip")
    assert st.rows_above_posture(h["hro"]) == 30 and st.n_force == 12 and st.n_contact_rows == 20


def test_rows_above_the_posture_must_leave_it_room(tmp_path):
    doc = talos()
    doc["tasks"].insert(
        2,
        {
            "name": "arms",
            "type": "frame6d",
            "frames": ["arm_left_5_link", "arm_right_5_link"],
            "K": 100.0,
            "D": 10.0,
            "L": 1.0,
            "B": 0.1,
        },
    )
    for h in doc["hierarchies"].values():
        h["levels"] = [["interaction"], ["com"], ["arms"], ["posture"]]
        h["relax_order"] = ["posture", "arms", "interaction", "com"]
        h["relax_weights"] = [1e3, 1e4, 1e6, 1e8]
    refused(tmp_path, doc, "[hierarchies.int-over-com] stacks 42 rows above the posture", "nv = 34")


def test_an_unknown_frame_is_named_with_its_key(tmp_path):
    with pytest.raises(
        UnknownFrameError, match=r"frame 'no_such_frame' \(tasks 'com' frames in robot.toml\)"
    ):
        load_model(write(tmp_path, talos(tasks__1__frames=["no_such_frame"])))


def test_hierarchy_names_that_spell_one_c_name_are_refused(tmp_path):
    doc = talos()
    doc["hierarchies"]["int_over_com"] = copy.deepcopy(doc["hierarchies"]["int-over-com"])
    refused(tmp_path, doc, "names int_over_com twice")


def test_a_hierarchy_under_any_name_and_a_subset_of_tasks(tmp_path):
    doc = talos()
    doc["hierarchies"]["custom"] = {
        "levels": [["com"], ["posture"]],
        "relax_order": ["posture", "com"],
        "relax_weights": [1e4, 1e8],
    }
    r = load_model(write(tmp_path, doc))
    h = r.structure.hierarchy("custom")
    assert h.index == 3 and h.protect == "com" and h.label == "custom"
    assert r.structure.rows_above_posture(h) == 18
    w = dict(zip([f.name for f in contract.params_fields(r.structure, r.n)], range(1000)))
    assert "relax_w" in w  # one row of weights per hierarchy: 4 x 3 here
    assert (
        next(f.size for f in contract.params_fields(r.structure, r.n) if f.name == "relax_w") == 12
    )
