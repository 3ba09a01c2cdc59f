"""The controller's structure as data: contacts, tasks and hierarchies.

A model declares its structure in the model TOML (``[[contacts]]``, ``[[tasks]]``,
``[hierarchies.NAME]``); this module declares, once, what each *kind* of contact and task is
(its force variables, its QP rows, its Jacobian rows, its gains, its reference fields) and holds
the parsed structure of one model (:class:`Structure`). Codegen emits it as tables into the
generated headers and ``manifest.json``; the C core and every Python module loop over it. This
module imports nothing but the standard library.

Level 1 of every hierarchy is the set of contacts (balancing, Sec. II-C); a hierarchy lists the
levels below it, each a list of task names of equal priority (their rows stacked, no priority
between them), and the posture, alone, last. ``J_aug`` stacks the contact rows, then the rows of
each level in level order (inside a level, in task declaration order); the posture is the null
space of all of them (the rows above the posture must be fewer than ``nv``).

Ordering conventions (every buffer follows them):

* **contacts** in declaration order; the force variables ``F_bal`` stack each contact's
  (``surface6d``: ``(f, m)``, 6; ``point3d``: ``f``, 3), world axes at the contact frame;
* **tasks** in declaration order: the columns of ``W``, the entries of ``s`` and of the task
  potentials ``V``; the task rows ``J_t`` stack each non-posture task's rows (``frame6d`` 6 per
  frame, ``position3d`` / ``orientation3d`` 3 per frame, ``com_frame`` 6), the posture is joint
  space;
* **operational frames**: the contacts' frames, then the tasks' frames, in that order (each once):
  the columns of ``p_frames`` and the 3×3 blocks of ``R_frames``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

# --------------------------------------------------------------------------- the kinds


@dataclass(frozen=True)
class ContactType:
    """A kind of contact: its force variables and its rows of the wrench-distribution QP.

    ``rows``: the names of its inequality rows ``C w̃ ≤ c`` in order (the contact frame for a
    sole, the surface frame of ``normal`` for a point), see :func:`contact_row_doc`."""

    name: str
    dim: int
    rows: tuple[str, ...]
    doc: str


#: Rows of a sole, in this order: f_min (13); CoP x max, x min, y max, y min (15); friction
#: pyramid +x, −x, +y, −y (14); f_max (the largest normal force).
SURFACE6D_ROWS = (
    "f_min",
    "cop_x_max",
    "cop_x_min",
    "cop_y_max",
    "cop_y_min",
    "friction_px",
    "friction_mx",
    "friction_py",
    "friction_my",
    "f_max",
)
#: Rows of a point contact: f_min; the friction pyramid +t1, −t1, +t2, −t2; f_max.
POINT3D_ROWS = ("f_min", "friction_px", "friction_mx", "friction_py", "friction_my", "f_max")

CONTACT_TYPES: dict[str, ContactType] = {
    "surface6d": ContactType(
        "surface6d",
        6,
        SURFACE6D_ROWS,
        "a sole: a wrench (f, m) with its CoP in a rectangle of the contact frame (eqs. 13-15)",
    ),
    "point3d": ContactType(
        "point3d",
        3,
        POINT3D_ROWS,
        "a hand or fingertip on a surface: a force in the friction pyramid of the surface normal",
    ),
}


@dataclass(frozen=True)
class TaskType:
    """A kind of task: its Jacobian rows, gains and reference fields.

    ``rows_per_frame``: rows of ``J_t`` per frame (0: the posture, joint space); ``gains``: the
    params fields of the task, each with 3 entries per frame (the posture: one per joint);
    ``refs``: its reference fields ``(kind, size per frame)``; ``saturates``: the translational
    spring has ``e_max``."""

    name: str
    rows_per_frame: int
    gains: tuple[str, ...]
    refs: tuple[tuple[str, int], ...]
    saturates: bool
    doc: str


TASK_TYPES: dict[str, TaskType] = {
    "frame6d": TaskType(
        "frame6d",
        6,
        ("K", "D", "L", "B"),
        (("pos", 3), ("quat", 4), ("twist", 6), ("ff", 6)),
        True,
        "the pose of one or more frames: a translational spring (K, D) and an orientation "
        "potential (L, B) per frame, eq. (7)",
    ),
    "position3d": TaskType(
        "position3d",
        3,
        ("K", "D"),
        (("pos", 3), ("vel", 3), ("ff", 3)),
        True,
        "the position of one or more frames: a translational spring (K, D) per frame",
    ),
    "orientation3d": TaskType(
        "orientation3d",
        3,
        ("L", "B"),
        (("quat", 4), ("omega", 3), ("ff", 3)),
        False,
        "the orientation of one or more frames: an orientation potential (L, B) per frame",
    ),
    "com_frame": TaskType(
        "com_frame",
        6,
        ("K", "D", "L", "B"),
        (("pos", 3), ("quat", 4), ("twist", 6), ("ff", 6)),
        True,
        "the paper's frame C: the CoM position (K, D) and the orientation of one frame, the "
        "hip (L, B)",
    ),
    "posture": TaskType(
        "posture",
        0,
        ("K", "D"),
        (("theta_d", 1),),
        False,
        "the joint angles (K, D per joint), the last level",
    ),
}

#: Units of the task gains by kind (the posture's are per joint: Nm/rad, Nms/rad).
GAIN_UNITS = {"K": "N/m", "D": "Ns/m", "L": "Nm/rad", "B": "Nms/rad"}
POSTURE_GAIN_UNITS = {"K": "Nm/rad", "D": "Nms/rad"}

#: Names of contacts, tasks and frame keys: C identifiers in lower case.
NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
#: Names of hierarchies: the same, dashes allowed (the CLI's spelling; C uses underscores).
HIERARCHY_RE = re.compile(r"^[a-z][a-z0-9_-]{0,31}$")


def c_name(name: str) -> str:
    """A hierarchy's name as a C identifier (``int-over-com`` → ``int_over_com``)."""
    return name.replace("-", "_")


# --------------------------------------------------------------------------- one model's structure


@dataclass(frozen=True)
class Contact:
    """One declared contact (values are the defaults of its params fields)."""

    name: str
    frame: str
    type: str
    mu: float
    f_min: float
    f_max: float
    Q: tuple[float, ...]
    cop_x: tuple[float, float] = (0.0, 0.0)
    cop_y: tuple[float, float] = (0.0, 0.0)
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @property
    def kind(self) -> ContactType:
        return CONTACT_TYPES[self.type]

    @property
    def dim(self) -> int:
        return self.kind.dim

    @property
    def n_rows(self) -> int:
        return len(self.kind.rows)


@dataclass(frozen=True)
class Task:
    """One declared task. ``frames``: the frame names (``com_frame``: the hip; ``posture``:
    none); ``keys``: their short names (the operational-frame keys). ``gains``: kind → values
    (3 per frame; the posture's are per joint, resolved by the loader); ``e_max`` [m]."""

    name: str
    type: str
    frames: tuple[str, ...] = ()
    keys: tuple[str, ...] = ()
    gains: dict[str, tuple[float, ...]] = field(default_factory=dict, compare=False, hash=False)
    e_max: float = 0.0

    @property
    def kind(self) -> TaskType:
        return TASK_TYPES[self.type]

    @property
    def n_frames(self) -> int:
        return len(self.frames)

    def n_rows(self) -> int:
        """Rows of ``J_t`` (0 for the posture)."""
        return self.kind.rows_per_frame * max(1, self.n_frames) if self.type != "posture" else 0


@dataclass(frozen=True)
class Hierarchy:
    """One declared hierarchy: ``levels`` below the contacts (task names; the posture alone,
    last), ``projected`` (False: the HRO baseline of Sec. II-F), the soft constraints of
    Sec. II-E (``relax_order``: first given up first; ``relax_weights`` in that order) and the
    task the degradation ladder protects."""

    name: str
    index: int
    levels: tuple[tuple[str, ...], ...]
    projected: bool
    relax_order: tuple[str, ...]
    relax_weights: tuple[float, ...]
    protect: str
    label: str = ""

    @property
    def c_name(self) -> str:
        return c_name(self.name)

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(t for lvl in self.levels for t in lvl)


@dataclass(frozen=True)
class Structure:
    """The contacts, tasks and hierarchies of one model (see the module docstring)."""

    contacts: tuple[Contact, ...]
    tasks: tuple[Task, ...]
    hierarchies: tuple[Hierarchy, ...]

    # ---- look-ups
    def task(self, name: str) -> Task:
        return next(t for t in self.tasks if t.name == name)

    def task_index(self, name: str) -> int:
        return [t.name for t in self.tasks].index(name)

    def hierarchy(self, name: str) -> Hierarchy:
        for h in self.hierarchies:
            if h.name == name or h.c_name == name:
                return h
        raise KeyError(name)

    @property
    def hierarchy_names(self) -> tuple[str, ...]:
        return tuple(h.name for h in self.hierarchies)

    # ---- sizes
    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    @property
    def n_force(self) -> int:
        """Force variables of the QP (``F_bal``): Σ contact dims."""
        return sum(c.dim for c in self.contacts)

    @property
    def n_contact_rows(self) -> int:
        """Inequality rows of the QP's contact model: Σ contact rows."""
        return sum(c.n_rows for c in self.contacts)

    @property
    def n_task_rows(self) -> int:
        """Rows of the stacked task Jacobian ``J_t`` (every task but the posture)."""
        return sum(t.n_rows() for t in self.tasks)

    def force_slices(self) -> list[slice]:
        """Each contact's slice of ``F_bal``."""
        out, off = [], 0
        for c in self.contacts:
            out.append(slice(off, off + c.dim))
            off += c.dim
        return out

    def task_row_slices(self) -> dict[str, slice]:
        """Each non-posture task's slice of ``J_t`` (and of ``F_t``, ``xdot_t``, ``e_t``)."""
        out, off = {}, 0
        for t in self.tasks:
            if t.type != "posture":
                out[t.name] = slice(off, off + t.n_rows())
                off += t.n_rows()
        return out

    @property
    def frames(self) -> tuple[tuple[str, str], ...]:
        """The operational frames ``(key, frame name)``: contacts', then tasks' (see the module)."""
        out = [(c.name, c.frame) for c in self.contacts]
        for t in self.tasks:
            out += list(zip(t.keys, t.frames))
        return tuple(out)

    @property
    def frame_keys(self) -> tuple[str, ...]:
        return tuple(k for k, _ in self.frames)

    def frame_index(self, key: str) -> int:
        return self.frame_keys.index(key)

    def rows_above_posture(self, h: Hierarchy) -> int:
        used = set(h.tasks)
        return self.n_force_rows + sum(t.n_rows() for t in self.tasks if t.name in used)

    @property
    def n_force_rows(self) -> int:
        """Rows of ``J_bal`` (the contacts' Jacobian rows: 6 per sole, 3 per point)."""
        return self.n_force

    # ---- the manifest's form
    def as_dict(self) -> dict:
        return {
            "contacts": [
                {
                    "name": c.name,
                    "frame": c.frame,
                    "type": c.type,
                    "dim": c.dim,
                    "rows": list(c.kind.rows),
                    "mu": c.mu,
                    "f_min": c.f_min,
                    "f_max": c.f_max,
                    "Q": list(c.Q),
                    "cop_x": list(c.cop_x),
                    "cop_y": list(c.cop_y),
                    "normal": list(c.normal),
                }
                for c in self.contacts
            ],
            "tasks": [
                {
                    "name": t.name,
                    "type": t.type,
                    "frames": list(t.frames),
                    "keys": list(t.keys),
                    "rows": t.n_rows(),
                    "gains": {k: list(v) for k, v in t.gains.items()},
                    "e_max": t.e_max,
                }
                for t in self.tasks
            ],
            "hierarchies": [
                {
                    "name": h.name,
                    "index": h.index,
                    "label": h.label,
                    "levels": [list(lvl) for lvl in h.levels],
                    "projected": h.projected,
                    "relax_order": list(h.relax_order),
                    "relax_weights": list(h.relax_weights),
                    "protect": h.protect,
                }
                for h in self.hierarchies
            ],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Structure:
        contacts = tuple(
            Contact(
                c["name"],
                c["frame"],
                c["type"],
                float(c["mu"]),
                float(c["f_min"]),
                float(c["f_max"]),
                tuple(float(x) for x in c["Q"]),
                tuple(c["cop_x"]),
                tuple(c["cop_y"]),
                tuple(c["normal"]),
            )
            for c in d["contacts"]
        )
        tasks = tuple(
            Task(
                t["name"],
                t["type"],
                tuple(t["frames"]),
                tuple(t["keys"]),
                {k: tuple(v) for k, v in t["gains"].items()},
                float(t["e_max"]),
            )
            for t in d["tasks"]
        )
        hierarchies = tuple(
            Hierarchy(
                h["name"],
                int(h["index"]),
                tuple(tuple(lvl) for lvl in h["levels"]),
                bool(h["projected"]),
                tuple(h["relax_order"]),
                tuple(float(w) for w in h["relax_weights"]),
                h["protect"],
                h.get("label", ""),
            )
            for h in d["hierarchies"]
        )
        return cls(contacts, tasks, hierarchies)


def surface_frame(normal: tuple[float, float, float]) -> tuple[tuple[float, ...], ...]:
    """The rotation (rows = world axes, columns = the surface frame's x, y, z) of a point
    contact's surface: z along ``normal``; x the world x (or y, if x is within 25° of the normal)
    with its normal part removed. Fixed at codegen, so the C core and Python use the same."""
    n = [float(x) for x in normal]
    s = sum(x * x for x in n) ** 0.5
    z = [x / s for x in n]
    a = [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0]
    d = sum(p * q for p, q in zip(a, z))
    x = [p - d * q for p, q in zip(a, z)]
    sx = sum(v * v for v in x) ** 0.5
    x = [v / sx for v in x]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    return tuple(tuple(col[i] for col in (x, y, z)) for i in range(3))
