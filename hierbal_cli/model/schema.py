"""The model TOML: its schema, validation and parsed values (no Pinocchio).

A model TOML (``models/<name>.toml``) says everything hierbal needs to know about one robot:
where its URDF is, which joints are locked, the operational frames of the four hierarchy levels,
the sole rectangles and contact parameters, the gains, the nominal stance and the experiment
amplitudes. :data:`SCHEMA` lists every key once, with its type, shape, range, unit and default;
:func:`parse_config` walks a TOML against it (:mod:`.spec`) into a :class:`ModelConfig`. Unknown
sections and keys are refused with the list of the valid ones, so that a typo cannot pass
silently. The ranges of the run-time parameters (gains, contact model, soft-constraint weights)
are the contract's (``hierbal_cli/base/contract.py`` PARAM_RANGES), the same the controller and the
library check.

What needs the robot is checked by the loader (:func:`hierbal_cli.model.load_model`): joint and
frame names, per-joint values against the actuated joints, stance angles against the joint
limits, f_min against the weight, the CoM of the stance over the support polygon.

**Per-joint values** (``[joints] armature``, ``[gains.posture] K`` and ``D``): one number for
every actuated joint, a list in joint order (the reduced model's, after locking), or a table by
joint name where ``"*"`` gives the value of the joints not named.

**Soft-constraint weights** (``[qp]``): ``relax_order`` lists the lower tasks in the order they
are given up (first = first to go); ``relax_weights`` are their weights in that order, so they
must increase strictly along it, and each must exceed every entry of ``[contact] Q`` (giving up a
task must cost more than redistributing the sole wrenches).

**Experiment amplitudes** (``[experiments]``): an amplitude the TOML does not give is scaled from
the robot by the loader (:func:`hierbal_cli.model.amplitudes.scaled_amplitudes`), with a logged
warning, and listed in :attr:`ModelConfig.experiments_scaled`. The rule, against the paper's TORO
(76.4 kg, CoM about 0.9 m above the soles at its stance): the CoM step (paper 0.05 m), the hand
step (0.1 m) and the hand sine (0.25 m) scale with the robot's CoM height at the stance over
TORO's; the CoM-frame rotation (12°) is kept; the hand load (5 kg) scales with the mass over
TORO's and is capped at 60 % of what the arms hold at the stance (the load at which the first
joint between the base and a hand reaches its torque limit).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hierbal_cli.base.contract import PARAM_RANGES
from hierbal_cli.base.structure import HIERARCHY_RE, Structure

from ..arguments import file_problem
from ..errors import ConfigError, ModelError
from .declared import parse_structure
from .resources import locate_package_data, models_dir
from .spec import (
    REQUIRED,
    Boolean,
    Identifier,
    Interval,
    JointValues,
    Key,
    Levels,
    Names,
    Number,
    NumberList,
    Numbers,
    NumberTable,
    PerJoint,
    Table,
    TableArray,
    TableMap,
    Text,
    Where,
    walk,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


# --------------------------------------------------------------------------- the schema

_TAU = 2 * math.pi


def _param(kind: str) -> Number:
    """The range of one kind of run-time parameter, the same the library and the controller
    check (the contract's PARAM_RANGES)."""
    r = PARAM_RANGES[kind]
    return Number(r.lo, r.hi, r.unit, lo_open=r.lo_open)


_GAIN = Number(PARAM_RANGES["K"].lo, PARAM_RANGES["K"].hi, "", lo_open=True)


class GainValues(PerJoint):
    """A task gain: one number, or a list (a Cartesian task: 3, per axis; the posture: one per
    joint, or a table by joint name)."""

    @property
    def what(self) -> str:
        return (
            f"{self.item.what}, or a list of them (3, x y z, for a Cartesian task; one per joint "
            f'for the posture, or a table joint name = number with "*" for the joints not named)'
        )


#: One ``[[contacts]]`` entry (the keys of every type; :func:`_contact` checks them by type).
CONTACT = Table(
    {
        "name": Key(Identifier(), doc="the contact's name (a C identifier)"),
        "frame": Key(Text(), doc="the frame of the URDF or of [[frames.custom]] in contact"),
        "type": Key(Text(), doc="surface6d (a sole) or point3d (a hand or fingertip)"),
        "mu": Key(_param("mu"), doc="friction coefficient, eq. (14)"),
        "f_min": Key(_param("f_min"), doc="least normal force [N], eq. (13)"),
        "f_max": Key(_param("f_max"), doc="largest normal force [N]"),
        "cop_x": Key(Interval(_param("cop")), None, "surface6d: CoP limits along x [m], eq. (15)"),
        "cop_y": Key(Interval(_param("cop")), None, "surface6d: CoP limits along y [m], eq. (15)"),
        "normal": Key(
            Numbers(3, Number(-1.0, 1.0, "")), None, "point3d: the surface normal (world, unit)"
        ),
        "Q": Key(NumberList(_param("Q")), doc="weights of the forces in eq. (12) (6 or 3, or one)"),
    }
)

#: One ``[[tasks]]`` entry (the keys of every type; :func:`_task` checks them by type).
TASK = Table(
    {
        "name": Key(Identifier(), doc="the task's name (a C identifier)"),
        "type": Key(Text(), doc="frame6d, position3d, orientation3d, com_frame or posture"),
        "frames": Key(Names(noun="frame name"), [], "the task's frames (com_frame: the hip)"),
        "keys": Key(Names(noun="key"), None, "short names of the frames (default: derived)"),
        "K": Key(GainValues(_GAIN), None, "translational stiffness (posture: per joint)"),
        "D": Key(GainValues(_GAIN), None, "translational damping (posture: per joint)"),
        "L": Key(GainValues(_GAIN), None, "rotational stiffness"),
        "B": Key(GainValues(_GAIN), None, "rotational damping"),
        "e_max": Key(_param("e_max"), None, "error at which the spring saturates (0: never)"),
    }
)

#: One ``[hierarchies.NAME]`` entry.
HIERARCHY = Table(
    {
        "label": Key(Text(), None, "the name in figures and reports (default: NAME)"),
        "levels": Key(Levels(), doc="the levels below the contacts, each a list of task names"),
        "projected": Key(Boolean(), True, "false: the HRO baseline of Sec. II-F"),
        "relax_order": Key(Names(noun="task name"), doc="the tasks in the order they are given up"),
        "relax_weights": Key(
            NumberList(_param("relax_w")), doc="their soft-constraint weights, in that order"
        ),
        "protect": Key(
            Text(), None, "the task the degradation ladder protects (default: last of relax_order)"
        ),
    }
)


#: Every key of a model TOML: type, shape, range, unit, default.
SCHEMA = Table(
    {
        "model": Key(
            Table(
                {
                    "name": Key(
                        Identifier(), doc="the model's name: C symbol prefix and folder name"
                    ),
                    "description": Key(Text(), None, "one line for people"),
                }
            ),
            doc="the robot",
        ),
        "urdf": Key(
            Table(
                {
                    "package": Key(
                        Text(), None, "an installed wheel with the URDF in its share folder"
                    ),
                    "path": Key(Text(), None, "the URDF's path inside that share folder"),
                    "file": Key(Text(4096), None, "or: the URDF's path, relative to this TOML"),
                    "package_dirs": Key(
                        Names(noun="folder"), [], "with file: where package:// URIs resolve"
                    ),
                }
            ),
            doc="where the URDF is: package + path, or file",
        ),
        "joints": Key(
            Table(
                {
                    "locked": Key(
                        Names(noun="joint name"), [], "joints locked at their stance angle"
                    ),
                    "armature": Key(
                        PerJoint(Number(0.0, 100.0, "kg m^2")), 0.0, "reflected rotor inertia"
                    ),
                }
            ),
            {},
            "the reduced model",
        ),
        "frames": Key(
            Table(
                {
                    "custom": Key(
                        TableArray(
                            Table(
                                {
                                    "name": Key(Text(), doc="the new frame's name"),
                                    "parent": Key(Text(), doc="an existing frame"),
                                    "xyz": Key(
                                        Numbers(3, Number(-10.0, 10.0, "m")),
                                        [0, 0, 0],
                                        "offset in the parent frame",
                                    ),
                                    "rpy": Key(
                                        Numbers(3, Number(-_TAU, _TAU, "rad")),
                                        [0, 0, 0],
                                        "roll, pitch, yaw to the parent",
                                    ),
                                }
                            )
                        ),
                        [],
                        "frames at an offset from a URDF frame",
                    ),
                }
            ),
            {},
            "frames added to the URDF's",
        ),
        "contacts": Key(TableArray(CONTACT), doc="level 1: the contacts that balance the robot"),
        "tasks": Key(TableArray(TASK), doc="the tasks: frames, gains"),
        "hierarchies": Key(
            TableMap(HIERARCHY, HIERARCHY_RE, "hierarchy name"),
            doc="the controllers: levels of tasks",
        ),
        "stance": Key(
            Table(
                {
                    "joints": Key(
                        NumberTable(Number(-_TAU, _TAU, "rad")), {}, "stance angles (others zero)"
                    ),
                }
            ),
            doc="the nominal stance q0",
        ),
        "experiments": Key(
            Table(
                {
                    "com_step": Key(Number(0.0, 0.5, "m", lo_open=True), None, "vertical CoM step"),
                    "com_rotation_deg": Key(
                        Number(0.0, 45.0, "deg", lo_open=True), None, "CoM-frame rotation"
                    ),
                    "hand_step": Key(
                        Number(0.0, 0.5, "m", lo_open=True), None, "vertical hand step"
                    ),
                    "hand_sine": Key(
                        Number(0.0, 0.5, "m", lo_open=True), None, "antiphase hand amplitude"
                    ),
                    "hand_load": Key(
                        Number(0.0, 50.0, "kg", lo_open=True), None, "mass hung on each hand"
                    ),
                }
            ),
            {},
            "amplitudes of the experiments (scaled from the robot when not given)",
        ),
    }
)

#: The experiment amplitudes, in the order of ``[experiments]``.
AMPLITUDES = tuple(SCHEMA.keys["experiments"].type.keys)


# --------------------------------------------------------------------------- parsed values


@dataclass(frozen=True)
class CustomFrame:
    """An operational frame declared in the TOML at an offset from a URDF frame."""

    name: str
    parent: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class ModelConfig:
    """The validated content of a model TOML.

    As :func:`parse_config` returns it, ``armature``, ``K_pose`` and ``D_pose`` are
    :class:`~.spec.JointValues` (as written), the posture task of ``structure`` has no gains yet,
    and ``experiments`` holds the amplitudes the TOML gives; the config of a loaded
    :class:`~hierbal_cli.model.RobotModel` has them resolved: ``(n,)`` arrays in joint order (and
    in the posture task), and every amplitude, those scaled from the robot listed in
    ``experiments_scaled``.
    """

    name: str
    toml_path: Path
    urdf_path: Path
    package_dirs: tuple[Path, ...]
    locked: tuple[str, ...]
    armature: JointValues | np.ndarray  # kg m^2
    custom_frames: tuple[CustomFrame, ...]
    structure: Structure
    K_pose: JointValues | np.ndarray  # Nm/rad
    D_pose: JointValues | np.ndarray  # Nms/rad
    stance: dict[str, float]
    experiments: dict[str, float]
    raw: dict = field(repr=False)
    description: str = ""
    experiments_scaled: tuple[str, ...] = ()

    @property
    def rebuild_arg(self) -> str:
        """What to pass to ``hierbal codegen --model`` for this model: its name when it is the
        shipped TOML, else the TOML's path."""
        shipped = models_dir() / f"{self.name}.toml"
        try:
            if shipped.is_file() and shipped.resolve() == Path(self.toml_path).resolve():
                return self.name
        except OSError:
            pass
        return str(self.toml_path)


# --------------------------------------------------------------------------- parsing

#: A model TOML is a few kB; anything far larger is not one.
MAX_TOML_BYTES = 1 << 20


def read_toml(toml_path: Path) -> dict:
    """The TOML document of ``toml_path``, refused if unreadable, not UTF-8 or not TOML."""
    name = toml_path.name
    try:
        if toml_path.stat().st_size > MAX_TOML_BYTES:
            raise ConfigError(f"{name} is larger than 1 MiB: give a model TOML")
        data = toml_path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read {toml_path}: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
        if text.startswith("\ufeff"):
            raise ConfigError(
                f"{name} starts with a byte-order mark (BOM), which TOML does not allow: save it "
                "as UTF-8 without BOM"
            )
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{name} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}): "
            f"save it as UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name} is not valid TOML ({exc}): fix the syntax") from None
    except RecursionError:
        raise ConfigError(f"{name} is not valid TOML (nested too deeply): fix the syntax") from None


def parse_config(toml_path: Path) -> ModelConfig:
    """Read and validate a model TOML against :data:`SCHEMA` (no Pinocchio yet)."""
    raw = read_toml(toml_path)
    _refuse_old_form(raw, toml_path.name)
    v = walk(raw, SCHEMA, toml_path)
    where = Where(toml_path.name)
    urdf_path, package_dirs = _urdf(v["urdf"], toml_path, where.inside("urdf"))
    fr = v["frames"]
    _check_custom_frames(fr, where.inside("frames"))
    structure, K_pose, D_pose = parse_structure(v, where)
    experiments = {k: a for k, a in v["experiments"].items() if a is not None}
    return ModelConfig(
        name=v["model"]["name"],
        toml_path=toml_path,
        urdf_path=urdf_path,
        package_dirs=package_dirs,
        locked=v["joints"]["locked"],
        armature=v["joints"]["armature"],
        custom_frames=tuple(
            CustomFrame(f["name"], f["parent"], tuple(f["xyz"]), tuple(f["rpy"]))
            for f in fr["custom"]
        ),
        structure=structure,
        K_pose=K_pose,
        D_pose=D_pose,
        stance=v["stance"]["joints"],
        experiments=experiments,
        raw=raw,
        description=v["model"]["description"] or "",
        experiments_scaled=tuple(k for k in AMPLITUDES if k not in experiments),
    )


#: What an old-form TOML is told: the new form, in one line.
NEW_FORM = (
    '[[contacts]] name = "sole_l", frame = ..., type = "surface6d", mu, f_min, f_max, cop_x, '
    'cop_y, Q; [[tasks]] name = "interaction", type = "frame6d", frames = [...], K, D, L, B, '
    "e_max (and com_frame, posture tasks); [hierarchies.int-over-com] levels = "
    '[["interaction"], ["com"], ["posture"]], relax_order, relax_weights (see models/talos.toml)'
)


def _refuse_old_form(raw: dict, name: str) -> None:
    """A TOML of the form before contacts, tasks and hierarchies were data is refused, with the
    new form shown."""
    frames = raw.get("frames")
    fr: dict = frames if isinstance(frames, dict) else {}
    old = [f"[{k}]" for k in ("contact", "gains", "qp") if k in raw]
    old += [f"[frames] {k}" for k in ("soles", "hands", "hip") if k in fr]
    if old:
        raise ConfigError(
            f"{name} uses the old form ({', '.join(old)}): declare the structure as {NEW_FORM}"
        )


def _urdf(u: dict, toml: Path, where: Where) -> tuple[Path, tuple[Path, ...]]:
    """The URDF file and the folders its ``package://`` URIs resolve against."""
    if u["file"] is not None:
        if u["package"] is not None or u["path"] is not None:
            raise where.error(f"{where.label} gives file and package/path: keep one of the two")
        urdf_path = (toml.parent / u["file"]).resolve()
        problem = file_problem(urdf_path)
        if problem:
            raise ModelError(f"URDF {urdf_path} {problem}: fix [urdf] file in {toml.name}")
        dirs = tuple((toml.parent / p).resolve() for p in u["package_dirs"])
        return urdf_path, dirs or (urdf_path.parent,)
    if u["package"] is None or u["path"] is None:
        raise where.error(
            f"{where.label} needs package + path (an installed wheel) or file (a URDF next to "
            f"the TOML): add them"
        )
    if u["package_dirs"]:
        raise where.error(f"{where.label} package_dirs goes with file, not package: remove it")
    try:
        urdf_path, share = locate_package_data(u["package"], u["path"])
    except ModelError as exc:
        raise where.error(str(exc)) from None
    return urdf_path, (share,)


#: Pinocchio's name of the world: frame 0 and joint 0 of every model, fixed in the world.
UNIVERSE = "universe"


def _check_custom_frames(fr: dict, where: Where) -> None:
    """Unique custom frame names, none hung on the world."""
    custom = [f["name"] for f in fr["custom"]]
    dup = sorted({n for n in custom if custom.count(n) > 1})
    if dup:
        raise where.error(
            f"[[frames.custom]] declares {', '.join(dup)} more than once: give each frame once"
        )
    for i, f in enumerate(fr["custom"]):
        if f["parent"] == UNIVERSE:
            raise where.error(
                f"[frames.custom #{i + 1}] parent is {UNIVERSE!r}, the world frame: hang "
                f"{f['name']!r} on a frame of the robot"
            )


__all__ = [
    "AMPLITUDES",
    "CustomFrame",
    "JointValues",
    "ModelConfig",
    "REQUIRED",
    "SCHEMA",
    "UNIVERSE",
    "parse_structure",
    "parse_config",
    "read_toml",
]
