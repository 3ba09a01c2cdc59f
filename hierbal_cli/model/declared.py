"""The structure a model TOML declares: ``[[contacts]]``, ``[[tasks]]``, ``[hierarchies.NAME]``.

:func:`parse_structure` turns the walked sections into a
:class:`~hierbal_cli.base.structure.Structure` and checks what needs no robot, each refusal one
line naming the key:

* names: contacts and tasks distinct identifiers, frame keys distinct;
* contacts: a known type; a sole (``surface6d``) has ``cop_x``, ``cop_y`` and 6 (or one) ``Q``, a
  point (``point3d``) a unit ``normal`` and 3 (or one) ``Q``; ``f_min < f_max``;
* tasks: a known type; the frames it needs (``com_frame``: one, the hip; ``posture``: none), the
  gains of its type and no others (3 per axis, or one for all; the posture per joint), ``e_max``
  only for a translational spring; exactly one posture;
* no frame both a contact and a task, or in two tasks (a task space on one frame twice is
  singular);
* hierarchies: at least one; every level a known task, no task twice, the posture alone in the
  last level; ``relax_order`` orders exactly the hierarchy's tasks, ``relax_weights`` increase
  strictly along it and each exceeds every contact's ``Q`` (giving up a task must cost more than
  moving the contact forces: the contract's ``relax_weights`` relation); ``protect`` one of its
  tasks.

The loader checks the rest against the robot (:func:`hierbal_cli.model.load_model`): the frames
exist, the posture gains per joint, fewer rows above the posture than ``nv``.
"""

from __future__ import annotations

import math

from hierbal_cli.base.structure import (
    CONTACT_TYPES,
    HIERARCHY_RE,
    NAME_RE,
    TASK_TYPES,
    Contact,
    Hierarchy,
    Structure,
    Task,
    c_name,
)

from .spec import JointValues, Where


def _contact(i: int, c: dict, where: Where) -> Contact:
    w = Where(where.file, f"contacts #{i + 1}")
    kind = CONTACT_TYPES.get(c["type"])
    if kind is None:
        raise w.at("type").wrong(f"one of {', '.join(CONTACT_TYPES)}", c["type"])
    sole = c["type"] == "surface6d"
    for key, needed in (("cop_x", sole), ("cop_y", sole), ("normal", not sole)):
        if needed and c[key] is None:
            raise w.error(f"{w.at(key).label} is missing: a {c['type']} contact needs it")
        if not needed and c[key] is not None:
            raise w.error(f"{w.at(key).label} is not a key of a {c['type']} contact: remove it")
    Q = c["Q"]
    if len(Q) == 1:
        Q = Q * kind.dim
    if len(Q) != kind.dim:
        raise w.at("Q").wrong(
            f"{kind.dim} weights (one per force variable) or one for all", list(Q)
        )
    if not c["f_min"] < c["f_max"]:
        raise w.at("f_max").wrong(f"above f_min ({c['f_min']:g} N)", c["f_max"])
    normal = (0.0, 0.0, 1.0)
    if not sole:
        n = [float(x) for x in c["normal"]]
        if abs(math.sqrt(sum(x * x for x in n)) - 1.0) > 1e-6:
            raise w.at("normal").wrong("a unit vector (world axes)", n)
        normal = (n[0], n[1], n[2])
    return Contact(
        c["name"],
        c["frame"],
        c["type"],
        c["mu"],
        c["f_min"],
        c["f_max"],
        tuple(Q),
        tuple(c["cop_x"]) if sole else (0.0, 0.0),
        tuple(c["cop_y"]) if sole else (0.0, 0.0),
        normal,
    )


def _gain3(jv: JointValues, w: Where, key: str) -> tuple[float, ...]:
    v = jv.value
    if isinstance(v, float):
        return (v, v, v)
    if isinstance(v, tuple) and len(v) == 3:
        return v
    raise w.at(key).wrong("3 numbers (x, y, z) or one for all", v)


def _task(i: int, t: dict, where: Where) -> tuple[Task, dict[str, JointValues]]:
    w = Where(where.file, f"tasks #{i + 1}")
    kind = TASK_TYPES.get(t["type"])
    if kind is None:
        raise w.at("type").wrong(f"one of {', '.join(TASK_TYPES)}", t["type"])
    frames = tuple(t["frames"])
    if t["type"] == "posture" and frames:
        raise w.error(
            f"{w.at('frames').label}: the posture is joint space, it has no frames: remove it"
        )
    if t["type"] == "com_frame" and len(frames) != 1:
        raise w.at("frames").wrong(
            "one frame, the hip whose orientation the CoM frame takes", list(frames)
        )
    if t["type"] in ("frame6d", "position3d", "orientation3d") and not frames:
        raise w.at("frames").wrong("a list of one or more frame names", list(frames))
    keys = t["keys"]
    if keys is None:
        keys = (
            (t["name"],)
            if len(frames) == 1
            else tuple(f"{t['name']}_{k}" for k in range(len(frames)))
        )
    if len(keys) != len(frames):
        raise w.at("keys").wrong(f"{len(frames)} keys, one per frame", list(keys))
    for k in keys:
        if not NAME_RE.match(k):
            raise w.at("keys").wrong("C identifiers in lower case", list(keys))
    gains: dict[str, tuple[float, ...]] = {}
    posture: dict[str, JointValues] = {}
    for g in ("K", "D", "L", "B"):
        if g in kind.gains and t[g] is None:
            raise w.error(
                f"{w.at(g).label} is missing: a {t['type']} task needs {', '.join(kind.gains)}"
            )
        if g not in kind.gains and t[g] is not None:
            raise w.error(
                f"{w.at(g).label} is not a gain of a {t['type']} task ({', '.join(kind.gains)}): remove it"
            )
        if t[g] is None:
            continue
        if t["type"] == "posture":
            posture[g] = t[g]
        else:
            gains[g] = _gain3(t[g], w, g)
    if t["e_max"] is not None and not kind.saturates:
        raise w.error(
            f"{w.at('e_max').label}: a {t['type']} task has no translational spring: remove it"
        )
    e_max = float(t["e_max"]) if t["e_max"] is not None else 0.0
    return Task(t["name"], t["type"], frames, tuple(keys), gains, e_max), posture


def _hierarchy(
    index: int, name: str, h: dict, st_tasks: dict[str, Task], q_max: float, where: Where
) -> Hierarchy:
    w = Where(where.file, f"hierarchies.{name}")
    used: list[str] = []
    for lvl in h["levels"]:
        for t in lvl:
            if t not in st_tasks:
                raise w.at("levels").wrong(f"levels of declared tasks ({', '.join(st_tasks)})", t)
            if t in used:
                raise w.at("levels").wrong("each task in one level only", t)
            used.append(t)
    posture = next(t for t in st_tasks.values() if t.type == "posture").name
    if h["levels"][-1] != (posture,) or posture not in used[-1:]:
        raise w.at("levels").wrong(
            f'the posture task "{posture}" alone in the last level', [list(x) for x in h["levels"]]
        )
    order = tuple(h["relax_order"])
    if sorted(order) != sorted(used):
        raise w.at("relax_order").wrong(
            f"an order of exactly this hierarchy's tasks ({', '.join(used)})", list(order)
        )
    weights = tuple(h["relax_weights"])
    if len(weights) != len(order):
        raise w.at("relax_weights").wrong(
            f"{len(order)} weights, one per task of relax_order", list(weights)
        )
    if any(not a < b for a, b in zip(weights[:-1], weights[1:])):
        raise w.at("relax_weights").wrong(
            f"increasing along relax_order ({', '.join(order)}: the first given up weighs least)",
            list(weights),
        )
    if not weights[0] > q_max:
        raise w.at("relax_weights").wrong(
            f"above every contact's Q entry (max {q_max:g}: giving up a task must cost more than moving the "
            "contact forces)",
            list(weights),
        )
    protect = h["protect"] if h["protect"] is not None else order[-1]
    if protect not in used:
        raise w.at("protect").wrong(f"one of this hierarchy's tasks ({', '.join(used)})", protect)
    return Hierarchy(
        name,
        index,
        tuple(h["levels"]),
        bool(h["projected"]),
        order,
        weights,
        protect,
        h["label"] if h["label"] is not None else name,
    )


def parse_structure(v: dict, where: Where) -> tuple[Structure, JointValues, JointValues]:
    """The structure of the walked TOML ``v`` (see the module docstring) and the posture gains
    as written (the loader resolves them per joint)."""
    if not v["contacts"]:
        raise where.error(
            "[[contacts]] is empty: declare at least one contact (level 1, balancing)"
        )
    contacts = tuple(_contact(i, c, where) for i, c in enumerate(v["contacts"]))
    parsed = [_task(i, t, where) for i, t in enumerate(v["tasks"])]
    tasks = tuple(t for t, _ in parsed)
    names: dict[str, str] = {}
    for label, n in [
        *((f"contacts #{i + 1}", c.name) for i, c in enumerate(contacts)),
        *((f"tasks #{i + 1}", t.name) for i, t in enumerate(tasks)),
    ]:
        if n in names:
            raise where.error(
                f"[{names[n]}] and [{label}] are both named {n!r}: give each its own name"
            )
        names[n] = label
    postures = [t for t in tasks if t.type == "posture"]
    if len(postures) != 1:
        raise where.error(
            f'[[tasks]] declares {len(postures)} posture tasks: declare exactly one (type = "posture", the last level)'
        )
    frames: dict[str, str] = {}
    keys: dict[str, str] = {}
    for label, key, frame in [
        *((f"contacts #{i + 1}", c.name, c.frame) for i, c in enumerate(contacts)),
        *((f"tasks #{i + 1}", k, f) for i, t in enumerate(tasks) for k, f in zip(t.keys, t.frames)),
    ]:
        if frame in frames:
            what = (
                "a contact and a task"
                if frames[frame].startswith("contacts") != label.startswith("contacts")
                else "twice"
            )
            raise where.error(
                f"frame {frame!r} is {what} ([{frames[frame]}] and [{label}]): a frame is in one contact or one task "
                "(two task spaces on one frame are singular); give each its own frame"
            )
        frames[frame] = label
        if key in keys and keys[key] != label:
            raise where.error(
                f"[{keys[key]}] and [{label}] both use the frame key {key!r}: give each its own"
            )
        keys[key] = label
    if not v["hierarchies"]:
        raise where.error(
            "[hierarchies] is empty: declare at least one, e.g. [hierarchies.int-over-com]"
        )
    by_name = {t.name: t for t in tasks}
    q_max = max(max(c.Q) for c in contacts)
    hierarchies = tuple(
        _hierarchy(i, name, h, by_name, q_max, where)
        for i, (name, h) in enumerate(v["hierarchies"].items())
    )
    cn = [c_name(h.name) for h in hierarchies]
    dup = sorted({n for n in cn if cn.count(n) > 1})
    if dup:
        raise where.error(
            f"[hierarchies] names {', '.join(dup)} twice (a '-' and a '_' spell the same C name): rename one"
        )
    assert all(HIERARCHY_RE.match(h.name) for h in hierarchies)
    posture = parsed[[t.type for t in tasks].index("posture")][1]
    return Structure(contacts, tasks, hierarchies), posture["K"], posture["D"]
