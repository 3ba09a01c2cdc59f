"""The model stage's checks of what the TOML names in the URDF: five distinct operational frames,
never the world, locked joints that are actuated 1-DoF joints (not the world, not the free-flyer
root, not a fixed joint), the soles in [left, right] order, and a ``[urdf] path`` that names
exactly one file of the wheel. Each is refused by the API with a one-line ConfigError/ModelError
naming the keys, and by the CLI with one ``Error:`` line, exit code 2 and nothing written."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner
from test_schema import TALOS, refused, talos, write

from hierbal_cli.cli.main import cli
from hierbal_cli.errors import ConfigError, ModelError
from hierbal_cli.model import load_model, locate_package_data, parse_config
from hierbal_cli.model.schema import FRAME_KEYS, operational_frames

SEED = 20261215
#: The TOML keys of the five operational frames and how to set each in the Talos document.
KEYS = [label for _, label in FRAME_KEYS]


def with_frame(doc: dict, label: str, name: str) -> dict:
    """``doc`` with the operational frame ``label`` (``soles[0]``, ..., ``hip``) set to ``name``."""
    fr = doc["frames"]
    if label == "hip":
        fr["hip"] = name
    else:
        level, i = label[:-3], int(label[-2])
        names = list(fr[level])
        names[i] = name
        fr[level] = names
    return doc


def urdf_frames(robot) -> list[str]:
    """Names of the URDF's body frames of the reduced Talos (links), the world left out."""
    return sorted(
        {
            f.name
            for f in robot.model.frames
            if f.type == pin.FrameType.BODY and f.name != "universe"
        }
    )


# --------------------------------------------------------------------------- distinct frames


@pytest.mark.parametrize(
    "a, b", [(a, b) for a, b in itertools.combinations(KEYS, 2) if a[:5] != b[:5]]
)
def test_two_levels_on_one_frame_are_refused_naming_both_keys(tmp_path, robot, a, b):
    """Each pair of keys of different levels, on a frame drawn (seeded) from the URDF's links."""
    rng = np.random.default_rng([SEED, KEYS.index(a), KEYS.index(b)])
    name = str(rng.choice(urdf_frames(robot)))
    doc = with_frame(with_frame(talos(), a, name), b, name)
    if (
        len({n for *_, n in operational_frames(doc["frames"])}) < 4
    ):  # the drawn name was a third key's too
        pytest.skip("drawn frame already names another key")
    msg = refused(tmp_path, doc, f"[frames] {a} and {b} both name {name!r}", "must be distinct")
    assert msg.startswith("robot.toml: ")


def test_one_level_twice_is_refused(tmp_path):
    refused(
        tmp_path,
        talos(frames__hands=["left_sole_link", "left_sole_link"]),
        "[frames] hands must be a list of 2 distinct frame names",
    )


def test_a_custom_frame_at_no_offset_is_the_same_frame(tmp_path):
    doc = talos(frames__custom=[{"name": "left_palm", "parent": "left_sole_link"}])
    doc = with_frame(doc, "hands[0]", "left_palm")
    refused(
        tmp_path,
        doc,
        "[frames] soles[0] ('left_sole_link') and hands[0] ('left_palm') are the same frame",
    )


def test_a_custom_frame_at_an_offset_is_another_frame(tmp_path):
    doc = talos(
        frames__custom=[
            {"name": "left_palm", "parent": "gripper_left_base_link", "xyz": [0, 0, -0.05]}
        ]
    )
    robot = load_model(write(tmp_path, with_frame(doc, "hands[0]", "left_palm")))
    assert robot.model.frames[robot.frame_ids["hand_l"]].name == "left_palm"


# --------------------------------------------------------------------------- the world


@pytest.mark.parametrize("label", KEYS)
def test_universe_is_not_an_operational_frame(tmp_path, label):
    refused(
        tmp_path,
        with_frame(talos(), label, "universe"),
        f"[frames] {label} is 'universe', the world frame",
    )


def test_universe_is_not_a_custom_frames_parent(tmp_path):
    refused(
        tmp_path,
        talos(frames__custom=[{"name": "w", "parent": "universe"}]),
        "[frames.custom #1] parent is 'universe'",
    )


@pytest.mark.parametrize(
    "joint, words",
    [
        ("universe", ["[joints] locked names 'universe', Pinocchio's world"]),
        ("root_joint", ["[joints] locked names 'root_joint', the free-flyer root joint"]),
        ("leg_left_sole_fix_joint", ["'leg_left_sole_fix_joint', a fixed joint of the URDF"]),
    ],
)
def test_locked_joints_are_actuated_joints(tmp_path, joint, words):
    refused(tmp_path, talos(joints__locked=["head_1_joint", joint]), *words)


@pytest.mark.parametrize("joint", ["universe", "root_joint"])
def test_stance_of_the_world_or_the_root_is_refused(tmp_path, joint):
    refused(
        tmp_path,
        talos(stance__joints={**TALOS["stance"]["joints"], joint: 0.1}),
        f"[stance] joints names {joint!r}",
    )


def test_locked_multi_dof_joint_is_refused(tmp_path):
    """A spherical joint (3 DoF) in a small URDF next to the TOML cannot be locked."""
    urdf = tmp_path / "ball.urdf"
    urdf.write_text("""<robot name="ball">
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="arm"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="ball_joint" type="floating"><parent link="base"/><child link="arm"/></joint>
</robot>""")
    doc = talos(urdf={"file": "ball.urdf"}, joints__locked=["ball_joint"], stance={})
    refused(
        tmp_path, doc, "[joints] locked names 'ball_joint'", "6 DoF", "only actuated 1-DoF joints"
    )


# --------------------------------------------------------------------------- left and right


def test_swapped_soles_are_refused(tmp_path):
    msg = refused(
        tmp_path,
        talos(frames__soles=["right_sole_link", "left_sole_link"]),
        "the left sole 'right_sole_link' is not to the left of the right sole 'left_sole_link'",
        "the two are swapped",
    )
    assert "in the base frame" in msg


def test_swapped_soles_of_romeo_are_refused(tmp_path):
    import tomllib

    from hierbal_cli.model import models_dir

    doc = tomllib.loads((models_dir() / "romeo.toml").read_text())
    doc["frames"]["soles"] = doc["frames"]["soles"][::-1]
    urdf = doc["urdf"]
    assert "package" in urdf  # the shipped Romeo TOML names its URDF by package: no file to copy
    with pytest.raises(ConfigError, match="the two are swapped"):
        load_model(write(tmp_path, doc))


def test_soles_in_order_are_left_of_right_at_random_yaws(tmp_path, robot):
    """The check is done in the base frame: seeded hip-yaw stances (both legs turned by one yaw, feet
    kept flat) load, and the same with the soles swapped are refused."""
    pin.seed(SEED)
    rng = np.random.default_rng(SEED)
    m = robot.model
    j = m.joints[m.getJointId("leg_left_1_joint")]
    lo, hi = m.lowerPositionLimit[j.idx_q], m.upperPositionLimit[j.idx_q]
    for k in range(2):
        yaw = float(rng.uniform(max(lo, -0.3), min(hi, 0.3)))
        stance = {**TALOS["stance"]["joints"], "leg_left_1_joint": yaw, "leg_right_1_joint": yaw}
        good = load_model(write(tmp_path, talos(stance__joints=stance), f"ok{k}.toml"))
        assert good.q0 is not None
        with pytest.raises(ConfigError, match="swapped"):
            load_model(
                write(
                    tmp_path,
                    talos(
                        stance__joints=stance, frames__soles=["right_sole_link", "left_sole_link"]
                    ),
                    f"bad{k}.toml",
                )
            )


# --------------------------------------------------------------------------- [urdf] path


@pytest.mark.parametrize(
    "path",
    [
        "talos_reduced.urdf",  # the file name alone
        "robots/talos_reduced.urdf",  # a tail of the path
        "reduced.urdf",  # a tail of the file name
        "talos_data/robots/talos_reduced.urdf",  # a longer tail
        "robots/talos_data/robots/talos.urdf",  # no such file
        "robots/talos_data/robots",  # a folder
    ],
)
def test_urdf_path_must_be_the_whole_path(tmp_path, path):
    msg = refused(
        tmp_path,
        talos(urdf__path=path),
        f"{path!r} is not in the installed 'example-robot-data' wheel",
        f"looked for 'share/example-robot-data/{path}'",
        exc=ModelError,
    )
    if path.endswith("talos_reduced.urdf"):  # the file the user meant is offered
        assert "robots/talos_data/robots/talos_reduced.urdf" in msg


@pytest.mark.parametrize(
    "path",
    [
        "/robots/talos_data/robots/talos_reduced.urdf",
        "../example-robot-data/x.urdf",
        "robots/../robots/talos_data/robots/talos_reduced.urdf",
        ".",
    ],
)
def test_urdf_path_outside_the_share_folder(tmp_path, path):
    refused(tmp_path, talos(urdf__path=path), "must be a relative path inside", exc=ModelError)


def test_urdf_path_written_with_dot_slash_is_the_same_file(tmp_path, robot):
    cfg = parse_config(
        write(tmp_path, talos(urdf__path="./robots/talos_data//robots/talos_reduced.urdf"))
    )
    assert cfg.urdf_path == robot.config.urdf_path
    f, share = locate_package_data(
        "example-robot-data", "robots/talos_data/robots/talos_reduced.urdf"
    )
    assert f == robot.config.urdf_path and (share / "example-robot-data").is_dir()


# --------------------------------------------------------------------------- through the CLI


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"frames__hip": "left_sole_link"}, ["soles[0] and hip both name 'left_sole_link'"]),
        ({"frames__soles": ["right_sole_link", "left_sole_link"]}, ["swapped"]),
        ({"joints__locked": ["root_joint"]}, ["free-flyer root joint"]),
        ({"urdf__path": "talos_reduced.urdf"}, ["looked for"]),
    ],
)
def test_cli_one_error_line_and_nothing_written(tmp_path, monkeypatch, changes, words):
    toml = write(tmp_path, talos(**changes))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    env = {"HIERBAL_CACHE": str(tmp_path / "cache"), "HIERBAL_BUILD_DIR": str(tmp_path / "build")}
    before = sorted(tmp_path.rglob("*"))
    res = CliRunner().invoke(cli, ["codegen", "--model", str(toml)], env=env)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert res.exit_code == 2 and "Traceback" not in res.output + res.stderr, res.stderr
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert sorted(tmp_path.rglob("*")) == before


# --------------------------------------------------------------------------- the URDF's inertials


def _urdf_copy(tmp_path, robot, old: str, new: str, count: int = 1) -> dict:
    """A copy of Talos's URDF beside the TOML with ``old`` replaced by ``new`` (``count`` times),
    and the Talos document naming it (meshes from the wheel)."""
    text = robot.config.urdf_path.read_text()
    assert text.count(old) >= count, old
    (tmp_path / "talos_copy.urdf").write_text(text.replace(old, new, count))
    return talos(
        urdf={
            "file": "talos_copy.urdf",
            "package_dirs": [str(p) for p in robot.config.package_dirs],
        }
    )


@pytest.mark.parametrize(
    "old, new, count, words",
    [
        ('<mass value="', '<mass value="nan" old="', 1, "has mass nan kg: give a finite mass >= 0"),
        ('<mass value="', '<mass value="-', 1, "kg: give a finite mass >= 0"),
        ('<mass value="', '<mass value="abc" old="', 1, "not a number"),
        ('ixx="', 'ixx="-5" old="', 1, "not positive semi-definite"),
        ('<mass value="', '<mass value="0" old="', 10_000, "add up to 0 kg"),
    ],
)
def test_physically_impossible_inertials_are_refused_naming_the_link(
    tmp_path, robot, old, new, count, words
):
    text = robot.config.urdf_path.read_text()
    doc = _urdf_copy(tmp_path, robot, old, new, min(count, text.count(old)))
    refused(tmp_path, doc, words, exc=ModelError)
