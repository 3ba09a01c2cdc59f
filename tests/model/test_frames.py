"""The model stage's checks of what the TOML names in the URDF: distinct operational frames (the
contacts' and the tasks'), never the world, locked joints that are actuated 1-DoF joints (not the
world, not the free-flyer root, not a fixed joint), and a ``[urdf] path`` that names exactly one
file of the wheel. Each is refused by the API with a one-line ConfigError/ModelError
naming the keys, and by the CLI with one ``Error:`` line, exit code 2 and nothing written."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest
from click.testing import CliRunner
from test_schema import TALOS, refused, talos, write

from hierbal_cli.cli.main import cli
from hierbal_cli.errors import ModelError
from hierbal_cli.model import load_model, locate_package_data, parse_config

SEED = 20261215
#: Where the TOML names each operational frame of Talos: (label in the messages, setter path).
KEYS = [
    ("contacts #1", ("contacts", 0, None)),
    ("contacts #2", ("contacts", 1, None)),
    ("tasks #1", ("tasks", 0, 0)),
    ("tasks #1", ("tasks", 0, 1)),
    ("tasks #2", ("tasks", 1, 0)),
]


def with_frame(doc: dict, k: int, name: str) -> dict:
    """``doc`` with the ``k``-th operational frame of :data:`KEYS` set to ``name``."""
    section, i, j = KEYS[k][1]
    entry = doc[section][i]
    if j is None:
        entry["frame"] = name
    else:
        frames = list(entry["frames"])
        frames[j] = name
        entry["frames"] = frames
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
    "a, b",
    [(a, b) for a, b in itertools.combinations(range(len(KEYS)), 2) if KEYS[a][0] != KEYS[b][0]],
)
def test_two_owners_of_one_frame_are_refused_naming_both(tmp_path, robot, a, b):
    """Each pair of entries (a contact or a task) on a frame drawn (seeded) from the URDF's links."""
    rng = np.random.default_rng([SEED, a, b])
    names = [
        n
        for n in urdf_frames(robot)
        if n
        not in (
            "left_sole_link",
            "right_sole_link",
            "gripper_left_base_link",
            "gripper_right_base_link",
            "base_link",
        )
    ]
    name = str(rng.choice(names))
    doc = with_frame(with_frame(talos(), a, name), b, name)
    kind = "a contact and a task" if KEYS[a][0][:5] != KEYS[b][0][:5] else "twice"
    msg = refused(tmp_path, doc, f"frame {name!r} is {kind}", f"[{KEYS[a][0]}]", f"[{KEYS[b][0]}]")
    assert msg.startswith("robot.toml: ")


def test_one_task_on_one_frame_twice_is_refused(tmp_path):
    refused(
        tmp_path,
        talos(tasks__0__frames=["left_sole_link", "left_sole_link"]),
        "[tasks #1] frames must be a list of distinct frame names",
    )


def test_a_custom_frame_at_no_offset_is_the_same_frame(tmp_path):
    doc = talos(frames__custom=[{"name": "left_palm", "parent": "left_sole_link"}])
    doc = with_frame(doc, 2, "left_palm")
    refused(
        tmp_path,
        doc,
        "[contacts 'sole_l' frame] ('left_sole_link') and [tasks 'interaction' frames] ('left_palm') are the same frame",
    )


def test_a_custom_frame_at_an_offset_is_another_frame(tmp_path):
    doc = talos(
        frames__custom=[
            {"name": "left_palm", "parent": "gripper_left_base_link", "xyz": [0, 0, -0.05]}
        ]
    )
    robot = load_model(write(tmp_path, with_frame(doc, 2, "left_palm")))
    assert robot.model.frames[robot.frame_ids["hand_l"]].name == "left_palm"


# --------------------------------------------------------------------------- the world


@pytest.mark.parametrize(
    "k, label",
    [(0, "contacts 'sole_l' frame"), (3, "tasks 'interaction' frames"), (4, "tasks 'com' frames")],
)
def test_universe_is_not_an_operational_frame(tmp_path, k, label):
    refused(
        tmp_path, with_frame(talos(), k, "universe"), f"[{label}] is 'universe', the world frame"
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
        (
            {"tasks__1__frames": ["left_sole_link"]},
            ["frame 'left_sole_link' is a contact and a task"],
        ),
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
