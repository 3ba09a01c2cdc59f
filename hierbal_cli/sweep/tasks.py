"""A study's tasks: one closed-loop run each, keyed by a hash of its parameters.

:func:`build_plan` turns a :class:`~hierbal_cli.sweep.study.Study` into a :class:`Plan`: the
independent :class:`Task` runs (the grid × the random samples) or, when an axis is a bisection,
one :class:`Chain` per point of the rest. A chain's runs depend on each other: run ``k`` tries the
midpoint of the bracket that the runs before it left (:class:`BisectState`), so they are submitted
as a chain of dependent tasks, and a resumed chain is replayed from the runs already stored.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import SimulationError, SweepError
from ..sim import Push, SimOptions
from ..sim.pushes import check_pushes
from .study import AXES, Study, random_values


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One closed-loop run: every axis of :data:`AXES` with its value (``params``, in that
    order), the model, the simulated ``duration`` [s] and ``max_foot_slide`` [m] (a sole that
    slides further counts as a fall; 0: off). ``chain``/``step``: its bisection chain and step
    ("" and -1 when it belongs to none)."""

    params: tuple[tuple[str, Any], ...]  # a value's type is its axis's (AXES): number, name, None
    model: str
    duration: float
    max_foot_slide: float = 0.0
    chain: str = ""
    step: int = -1

    def __getitem__(self, name: str):
        return dict(self.params)[name]

    @property
    def key(self) -> str:
        """16 hex digits of SHA-256 over the parameters, model, duration and slide limit: the
        resume key."""
        return _hash(
            {
                "params": list(self.params),
                "model": self.model,
                "duration": self.duration,
                "max_foot_slide": self.max_foot_slide,
            }
        )

    def with_value(self, name: str, value, **kw) -> Task:
        return replace(
            self, params=tuple((n, value if n == name else v) for n, v in self.params), **kw
        )

    def push(self) -> Push | None:
        """The push of the task (None for a zero magnitude): world force from azimuth/elevation."""
        p = dict(self.params)
        f = float(p["push.magnitude"])
        if f == 0.0:
            return None
        az, el = math.radians(p["push.azimuth"]), math.radians(p["push.elevation"])
        force = f * np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        return Push(p["push.frame"], tuple(force.tolist()), p["push.onset"], p["push.duration"])

    def sim_options(self) -> SimOptions:
        """The run's options; on the rigid plant the contact model left counts as the fall."""
        p = dict(self.params)
        push = self.push()
        return SimOptions(
            plant=p["plant"],
            backend=p["backend"],
            duration=self.duration,
            viscous_friction=p["viscous_friction"],
            coulomb_friction=p["coulomb_friction"],
            mass_scale=p["mass_scale"],
            pushes=(push,) if push else (),
            com_offset=(p["com_offset.x"], p["com_offset.y"], p["com_offset.z"]),
            contact_mu=p["contact_mu"],
            gain_scale_hands=p["gain_scale.hands"],
            gain_scale_com=p["gain_scale.com"],
            gain_scale_posture=p["gain_scale.posture"],
            violation_is_fall=p["plant"] == "rigid",
        )


@dataclass(frozen=True)
class BisectState:
    """The bracket of a chain before run ``step``: ``survives`` (a value survived, or the
    surviving end) and ``falls``; whether a run of the chain fell / survived so far."""

    survives: float
    falls: float
    step: int = 0
    any_fell: bool = False
    any_survived: bool = False

    @property
    def value(self) -> float:
        """The value run ``step`` tries: the midpoint of the bracket."""
        return 0.5 * (self.survives + self.falls)

    def after(self, fell: bool) -> BisectState:
        x = self.value
        if fell:
            return BisectState(self.survives, x, self.step + 1, True, self.any_survived)
        return BisectState(x, self.falls, self.step + 1, self.any_fell, True)


@dataclass(frozen=True)
class Chain:
    """A bisection over ``axis`` at the fixed parameters of ``base`` (whose ``axis`` value is
    None): ``steps`` dependent runs from the bracket ``[survives, falls]``."""

    base: Task
    axis: str
    survives: float
    falls: float
    steps: int

    @property
    def id(self) -> str:
        return _hash(
            {
                "base": self.base.key,
                "axis": self.axis,
                "bracket": [self.survives, self.falls],
                "steps": self.steps,
            }
        )

    def start(self) -> BisectState:
        return BisectState(self.survives, self.falls)

    def task(self, state: BisectState) -> Task:
        """The run of step ``state.step``."""
        return self.base.with_value(self.axis, state.value, chain=self.id, step=state.step)

    def resolution(self) -> float:
        return abs(self.falls - self.survives) / 2**self.steps


class _Points(Sequence):
    """The points of a plan as a lazy sequence (like ``range``): item ``i`` is built when asked
    for, so that a study of a million runs costs its axis values, not a million objects.

    ``grid``: (name, values) of the fixed and grid axes in :data:`AXES` order (the last varies
    fastest, as in ``itertools.product``); ``random``: (name, samples) of the random axes, crossed
    with every grid point; ``make(point)`` turns a point {axis: value} into the item."""

    def __init__(self, grid, random, n_samples: int, make):
        self._grid, self._random, self._n, self._make = grid, random, n_samples, make
        self._len = math.prod(len(v) for _, v in grid) * n_samples

    def __len__(self) -> int:
        return self._len

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self._len))]
        if i < 0:
            i += self._len
        if not 0 <= i < self._len:
            raise IndexError(i)
        g, j = divmod(i, self._n)
        point = {n: float(v[j]) for n, v in self._random}
        for name, values in reversed(self._grid):
            g, r = divmod(g, len(values))
            point[name] = values[r]
        return self._make({n: point.get(n) for n in AXES})


@dataclass(frozen=True)
class Plan:
    """What a study runs: independent ``tasks`` or bisection ``chains`` (one of the two empty),
    each a lazy sequence (indexable, iterable, sized; items built when asked for)."""

    study: Study
    tasks: Sequence
    chains: Sequence
    #: The model's hierarchies: name -> label (the report's panel titles).
    labels: dict = field(default_factory=dict)

    @property
    def total(self) -> int:
        """The number of runs."""
        axis = self.study.bisect_axis
        steps = self.study.axes[axis].steps if self.chains and axis is not None else 0
        return len(self.tasks) + steps * len(self.chains)

    def axis_values(self, name: str) -> list:
        """Every value the runs take on axis ``name`` (grid values, random samples or the ends
        of its bisection), defaults resolved."""
        a = self.study.axes[name]
        if a.mode == "bisect":
            return [a.survives, a.falls]
        if a.mode == "random":
            return random_values(self.study, name).tolist()
        item = (self.tasks or self.chains)[0]
        base = item if isinstance(item, Task) else item.base
        return list(a.values) if a.values[0] is not None else [base[name]]


def hip_frame(robot) -> str:
    """The frame a push hits by default: the com_frame task's (the hip), else the base's."""
    for t in robot.structure.tasks:
        if t.type == "com_frame":
            return t.frames[0]
    return robot.model.frames[robot.model.getFrameId(robot.model.names[1])].name


def _axes(study: Study, robot) -> tuple[list, list, int]:
    """(grid, random, samples) of :class:`_Points`: defaults resolved."""
    defaults = {"push.frame": hip_frame(robot), "contact_mu": float(robot.structure.contacts[0].mu)}
    grid, random = [], []
    for name, a in study.axes.items():
        if a.mode in ("fixed", "grid"):
            grid.append((name, tuple(defaults.get(name) if v is None else v for v in a.values)))
        elif a.mode == "random":
            random.append((name, random_values(study, name)))
    return grid, random, (study.samples if random else 1)


def _check_axes(study: Study, robot, grid) -> None:
    """Refuse, from the axis values alone (no run is built): a push frame the model does not
    have (or the world), a grid that repeats a value, a push that ends after the run."""
    values = dict(grid)
    names = robot.structure.hierarchy_names
    for h in values["hierarchy"]:
        if h not in names:
            raise SweepError(
                f"study axis hierarchy: {h!r} is not a hierarchy of {robot.name}: use one of "
                f"{', '.join(names)}"
            )
    for frame in values["push.frame"]:
        try:
            check_pushes(robot.model, [Push(frame, (0.0, 0.0, 0.0), 0.0, 0.1)], robot.name)
        except SimulationError as exc:
            raise SweepError(f"study axis push.frame: {exc}") from None
    for name, vals in grid:
        if len(set(vals)) != len(vals):
            raise SweepError(
                f"study: {name} repeats a value, so some runs are the same run twice: give "
                "distinct values"
            )
    b = study.axes[study.bisect_axis] if study.bisect_axis else None

    def extremes(name: str) -> list[float]:
        a = study.axes[name]
        if a.mode == "bisect":
            return [a.survives, a.falls]
        if a.mode == "random":
            return random_values(study, name).tolist()
        return list(values[name])

    if max(extremes("push.magnitude")) == 0.0 and not (
        b is not None and b.name == "push.magnitude"
    ):
        return  # no push: its timing does not matter
    onset, length = max(extremes("push.onset")), max(extremes("push.duration"))
    if onset + length > study.duration + 1e-9:
        raise SweepError(
            f"study: a push from {onset:g} s for {length:g} s ends after the run "
            f"({study.duration:g} s): make [study] duration longer or the push earlier"
        )


def build_plan(study: Study, robot) -> Plan:
    """The tasks (or chains) of ``study`` on ``robot``, as lazy sequences; refuses a push frame
    the model does not have, a grid that repeats a value or a push that ends after the run."""
    grid, random, n = _axes(study, robot)
    _check_axes(study, robot, grid)
    duration, slide = float(study.duration), float(study.max_foot_slide)
    labels = {h.name: h.label for h in robot.structure.hierarchies}

    def task(point: dict) -> Task:
        return Task(tuple(point.items()), robot.name, duration, slide)

    bisect = study.bisect_axis
    if bisect is None:
        return Plan(study, _Points(grid, random, n, task), (), labels)
    a = study.axes[bisect]

    def chain(point: dict) -> Chain:
        return Chain(task(point), bisect, a.survives, a.falls, a.steps)

    return Plan(study, (), _Points(grid, random, n, chain), labels)
