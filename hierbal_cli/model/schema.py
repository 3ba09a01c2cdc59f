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

from ..arguments import file_problem
from ..errors import ConfigError, ModelError
from .resources import locate_package_data, models_dir
from .spec import (
    REQUIRED,
    Identifier,
    Interval,
    JointValues,
    Key,
    Names,
    Number,
    Numbers,
    NumberTable,
    PerJoint,
    Permutation,
    Table,
    TableArray,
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


def _param(field: str) -> Number:
    """The range of one run-time parameter, the same the library and the controller check
    (``hierbal_cli/base/contract.py`` PARAM_RANGES)."""
    r = PARAM_RANGES[field]
    return Number(r.lo, r.hi, r.unit, lo_open=r.lo_open)


def _cartesian(doc: str, frame: str) -> Key:
    def gains3(kind: str) -> Numbers:
        return Numbers(3, _param(f"{kind}_{frame}"), scalar=True)

    return Key(
        Table(
            {
                "K": Key(gains3("K"), doc="translational stiffness (x, y, z)"),
                "L": Key(gains3("L"), doc="rotational stiffness"),
                "D": Key(gains3("D"), doc="translational damping"),
                "B": Key(gains3("B"), doc="rotational damping"),
                "e_max": Key(
                    _param("e_max"), 0.0, "error at which the spring saturates (0: never)"
                ),
            }
        ),
        doc=doc,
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
                    "soles": Key(Names(2, "frame name"), doc="level 1: left, right sole"),
                    "hands": Key(Names(2, "frame name"), doc="level 2: left, right hand"),
                    "hip": Key(
                        Text(), doc="level 3: the frame whose orientation the CoM frame takes"
                    ),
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
            doc="the operational frames of the hierarchy levels",
        ),
        "contact": Key(
            Table(
                {
                    "f_min": Key(_param("f_min"), doc="least normal force per sole, eq. (13)"),
                    "mu": Key(_param("mu"), doc="friction coefficient, eq. (14)"),
                    "px": Key(
                        Interval(_param("px")), doc="CoP limits along the sole x axis, eq. (15)"
                    ),
                    "py": Key(
                        Interval(_param("py")), doc="CoP limits along the sole y axis, eq. (15)"
                    ),
                    "Q": Key(
                        Numbers(6, _param("Q_sole"), scalar=True), doc="weights of (f, m), eq. (12)"
                    ),
                }
            ),
            doc="the contact model of each sole, in the sole frame",
        ),
        "gains": Key(
            Table(
                {
                    "hands": _cartesian("interaction task, Table II", "h"),
                    "com": _cartesian("CoM frame task", "c"),
                    "posture": Key(
                        Table(
                            {
                                "K": Key(PerJoint(_param("K_pose")), doc="joint stiffness"),
                                "D": Key(PerJoint(_param("D_pose")), doc="joint damping"),
                            }
                        ),
                        doc="posture task (level 4), per joint",
                    ),
                }
            ),
            doc="impedances of the task levels",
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
        "qp": Key(
            Table(
                {
                    "relax_order": Key(
                        Permutation(("posture", "interaction", "com")),
                        ["posture", "interaction", "com"],
                        "order in which the lower tasks are given up",
                    ),
                    "relax_weights": Key(
                        Numbers(3, _param("relax_w")),
                        [1e4, 1e6, 1e8],
                        "their weights, increasing along relax_order",
                    ),
                }
            ),
            {},
            "soft constraints of Sec. II-E",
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
class ContactParams:
    """Contact model of each sole, eqs. (13)-(15), in the sole frame."""

    f_min: float  # N
    mu: float
    px: tuple[float, float]  # m
    py: tuple[float, float]  # m
    Q: np.ndarray  # (6,) weights of (f, m), eq. (12)


@dataclass(frozen=True)
class CartesianGains:
    """Cartesian impedance: translational K [N/m], D [Ns/m]; rotational L [Nm/rad], B [Nms/rad];
    ``e_max`` [m]: error at which the translational spring saturates (0: never)."""

    K: np.ndarray
    D: np.ndarray
    L: np.ndarray
    B: np.ndarray
    e_max: float = 0.0


@dataclass(frozen=True)
class Gains:
    """The task gains of the model TOML: hands, CoM frame, posture."""

    hands: CartesianGains
    com: CartesianGains
    K_pose: np.ndarray  # (n,) Nm/rad
    D_pose: np.ndarray  # (n,) Nms/rad


@dataclass(frozen=True)
class ModelConfig:
    """The validated content of a model TOML.

    As :func:`parse_config` returns it, ``armature``, ``K_pose`` and ``D_pose`` are
    :class:`~.spec.JointValues` (as written) and ``experiments`` holds the amplitudes the TOML
    gives; the config of a loaded :class:`~hierbal_cli.model.RobotModel` has them resolved:
    ``(n,)`` arrays in joint order, and every amplitude, those scaled from the robot listed in
    ``experiments_scaled``.
    """

    name: str
    toml_path: Path
    urdf_path: Path
    package_dirs: tuple[Path, ...]
    locked: tuple[str, ...]
    armature: JointValues | np.ndarray  # kg m^2
    soles: tuple[str, str]
    hands: tuple[str, str]
    hip: str
    custom_frames: tuple[CustomFrame, ...]
    contact: ContactParams
    hand_gains: CartesianGains
    com_gains: CartesianGains
    K_pose: JointValues | np.ndarray  # Nm/rad
    D_pose: JointValues | np.ndarray  # Nms/rad
    stance: dict[str, float]
    relax_order: tuple[str, ...]
    relax_weights: tuple[float, ...]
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
    v = walk(raw, SCHEMA, toml_path)
    where = Where(toml_path.name)
    urdf_path, package_dirs = _urdf(v["urdf"], toml_path, where.inside("urdf"))
    _check_frames(v["frames"], where.inside("frames"))
    _check_relax(v["qp"], v["contact"]["Q"], where.inside("qp"))
    c, g, fr = v["contact"], v["gains"], v["frames"]
    experiments = {k: a for k, a in v["experiments"].items() if a is not None}
    return ModelConfig(
        name=v["model"]["name"],
        toml_path=toml_path,
        urdf_path=urdf_path,
        package_dirs=package_dirs,
        locked=v["joints"]["locked"],
        armature=v["joints"]["armature"],
        soles=fr["soles"],
        hands=fr["hands"],
        hip=fr["hip"],
        custom_frames=tuple(
            CustomFrame(f["name"], f["parent"], tuple(f["xyz"]), tuple(f["rpy"]))
            for f in fr["custom"]
        ),
        contact=ContactParams(c["f_min"], c["mu"], c["px"], c["py"], c["Q"]),
        hand_gains=CartesianGains(**g["hands"]),
        com_gains=CartesianGains(**g["com"]),
        K_pose=g["posture"]["K"],
        D_pose=g["posture"]["D"],
        stance=v["stance"]["joints"],
        relax_order=v["qp"]["relax_order"],
        relax_weights=tuple(float(w) for w in v["qp"]["relax_weights"]),
        experiments=experiments,
        raw=raw,
        description=v["model"]["description"] or "",
        experiments_scaled=tuple(k for k in AMPLITUDES if k not in experiments),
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


#: The TOML keys of the five operational frames, in the order of the loader's frame ids.
FRAME_KEYS = (
    ("sole_l", "soles[0]"),
    ("sole_r", "soles[1]"),
    ("hand_l", "hands[0]"),
    ("hand_r", "hands[1]"),
    ("hip", "hip"),
)
#: Pinocchio's name of the world: frame 0 and joint 0 of every model, fixed in the world.
UNIVERSE = "universe"


def operational_frames(fr: dict) -> list[tuple[str, str, str]]:
    """``(id key, TOML key, frame name)`` of the five operational frames of ``[frames]`` (the
    soles, the hands, the hip)."""
    names = [*fr["soles"], *fr["hands"], fr["hip"]]
    return [(k, label, n) for (k, label), n in zip(FRAME_KEYS, names)]


def _check_frames(fr: dict, where: Where) -> None:
    """Five distinct operational frames, none of them the world; unique custom frame names, none
    hung on the world.

    Each level's task Jacobian is a frame of its own: two levels on one frame would make their
    task space singular, and a frame fixed in the world (``universe``) has no Jacobian at all."""
    custom = [f["name"] for f in fr["custom"]]
    dup = sorted({n for n in custom if custom.count(n) > 1})
    if dup:
        raise where.error(
            f"[[frames.custom]] declares {', '.join(dup)} more than once: give each frame once"
        )
    seen: dict[str, str] = {}
    for _, key, name in operational_frames(fr):
        if name == UNIVERSE:
            raise where.error(
                f"[frames] {key} is {UNIVERSE!r}, the world frame (it does not move with the robot): "
                f"name a frame of the robot"
            )
        if name in seen:
            raise where.error(
                f"[frames] {seen[name]} and {key} both name {name!r}: the five operational frames "
                f"(soles, hands, hip) must be distinct, give each its own frame"
            )
        seen[name] = key
    for i, f in enumerate(fr["custom"]):
        if f["parent"] == UNIVERSE:
            raise where.error(
                f"[frames.custom #{i + 1}] parent is {UNIVERSE!r}, the world frame: hang "
                f"{f['name']!r} on a frame of the robot"
            )


def _check_relax(qp: dict, Q: np.ndarray, where: Where) -> None:
    """Weights increasing along ``relax_order``, each above every sole weight Q."""
    w = qp["relax_weights"]
    if not all(a < b for a, b in zip(w[:-1], w[1:])):
        raise where.at("relax_weights").wrong(
            f"increasing along relax_order ({', '.join(qp['relax_order'])}: the first given up weighs least)",
            [float(x) for x in w],
        )
    if w[0] <= float(np.max(Q)):
        raise where.at("relax_weights").wrong(
            f"above every [contact] Q entry (max {float(np.max(Q)):g}: giving up a task must cost more than "
            f"moving the sole wrenches)",
            [float(x) for x in w],
        )


__all__ = [
    "AMPLITUDES",
    "CartesianGains",
    "ContactParams",
    "CustomFrame",
    "Gains",
    "JointValues",
    "ModelConfig",
    "FRAME_KEYS",
    "REQUIRED",
    "SCHEMA",
    "UNIVERSE",
    "operational_frames",
    "parse_config",
    "read_toml",
]
