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

from hierbal_cli.base.errors import BuildError
from hierbal_cli.base.paths import project_root
from hierbal_cli.errors import ConfigError, ModelError, UnknownModelError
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
    """A copy of the Talos document with ``section__key=value`` changes (``None`` deletes)."""
    doc = copy.deepcopy(TALOS)
    for path, v in changes.items():
        *parents, last = path.split("__")
        d = doc
        for p in parents:
            d = d.setdefault(p, {})
        if v is None:
            d.pop(last, None)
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
            {"gains__hands__D": "x"},
            ["[gains.hands] D must be 3 positive numbers", "[Ns/m]", 'got "x"', "fix the value"],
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
        ({"contact__mu": True}, ["[contact] mu must be a positive number", "got true"]),
        ({"contact__mu": 0.0}, ["[contact] mu must be a positive number", "got 0.0"]),
        ({"contact__px": [0.1, -0.08]}, ["[contact] px must be [min, max] with min < max"]),
        ({"contact__Q": {"f": 1}}, ["[contact] Q must be 6 numbers in [1e-6, 1e6]", "got a table"]),
        ({"contact__f_min": 500.0}, ["f_min = 500 N per sole cannot be met", "at most 442"]),
        ({"contact__px": [0.3, 0.4]}, ["outside the support polygon"]),
        ({"gains__com__K": [1000.0, 0.0, 1000.0]}, ["[gains.com] K must be 3 positive numbers"]),
        ({"gains__posture__K": -1.0}, ["[gains.posture] K must be a positive number"]),
        (
            {"qp__relax_weights": [1e8, 1e6, 1e4]},
            ["[qp] relax_weights must be increasing along relax_order"],
        ),
        ({"qp__relax_weights": [0.5, 1e6, 1e8]}, ["above every [contact] Q entry"]),
        (
            {"qp__relax_order": ["posture", "com"]},
            ["[qp] relax_order must be a list ordering exactly"],
        ),
        (
            {"gains__hands__Kp": 1.0},
            ["unknown key [gains.hands] Kp", "valid keys of [gains.hands] are K, L, D, B, e_max"],
        ),
        ({"gain": {"x": 1}}, ["unknown section [gain]", "[gains]"]),
        ({"gains__hands__K\nx": 1.0}, ['unknown key [gains.hands] "K\\nx"']),
        ({"stance__joints__a\nb": 0.1}, ["[stance] joints names 'a\\nb'"]),
        ({"stance__joints__a\nb": "x"}, ['[stance] joints."a\\nb" must be a number']),
        ({"joints__armature": {"*": 0.1, "é\n": 0.2}}, ['[joints] armature names "\\u00e9\\n"']),
        ({"contact__mu": None}, ["[contact] mu is missing: add it"]),
        ({"contact": None}, ["section [contact] is missing"]),
        (
            {"frames__soles": ["left_sole_link"]},
            ["[frames] soles must be a list of 2 distinct frame names"],
        ),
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
                gains__posture__K=listed,
                gains__posture__D={"*": 1.0, "arm_left_7_joint": 0.5},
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
        write(tmp_path, talos(joints__armature={"*": 0.1}, gains__posture__K=[10.0] * robot.n))
    )
    assert r.content_hash() == robot.content_hash()


def test_table_without_star_must_name_every_joint(tmp_path):
    refused(
        tmp_path,
        talos(gains__posture__K={"leg_left_4_joint": 5.0}),
        "[gains.posture] K gives no value for",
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
    other = load_model(write(tmp_path, talos(gains__posture__K=11.0), "talos2.toml"))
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
        ({"*": 10.0, "leg_left_1_joint": [5.0]}, "[gains.posture] K.leg_left_1_joint must be"),
        ([10.0, "x"], "[gains.posture] K[1] must be"),
    ],
)
def test_a_bad_entry_of_a_per_joint_value_is_named(tmp_path, value, words):
    doc = talos()
    doc["gains"]["posture"]["K"] = value
    refused(tmp_path, doc, words)
