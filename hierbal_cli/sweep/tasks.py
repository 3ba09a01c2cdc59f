"""A study's tasks: one closed-loop run each, keyed by a hash of its parameters.

:func:`build_plan` turns a :class:`~hierbal_cli.sweep.study.Study` into a :class:`Plan`: the
independent :class:`Task` runs (the grid × the random samples) or, when an axis is a bisection,
one :class:`Chain` per point of the rest. A chain's runs depend on each other: run ``k`` tries the
midpoint of the bracket that the runs before it left (:class:`BisectState`), so they are submitted
as a chain of dependent tasks, and a resumed chain is replayed from the runs already stored.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import SweepError
from ..sim import Push, SimOptions
from .study import AXES, Study, random_values


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One closed-loop run: every axis of :data:`AXES` with its value (``params``, in that
    order), the model, the simulated ``duration`` [s] and ``max_foot_slide`` [m] (a sole that
    slides further counts as a fall; 0: off). ``chain``/``step``: its bisection chain and step
    ("" and -1 when it belongs to none)."""

    params: tuple[tuple[str, object], ...]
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


@dataclass(frozen=True)
class Plan:
    """What a study runs: independent ``tasks`` or bisection ``chains`` (one of the two)."""

    study: Study
    tasks: tuple[Task, ...]
    chains: tuple[Chain, ...]

    @property
    def total(self) -> int:
        """The number of runs."""
        return len(self.tasks) + sum(c.steps for c in self.chains)


def _points(study: Study, robot) -> list[dict]:
    """Every point of the grid × random samples (bisection axis None), defaults resolved."""
    defaults = {"push.frame": robot.config.hip, "contact_mu": float(robot.config.contact.mu)}
    grid, random = [], []
    for name, a in study.axes.items():
        if a.mode in ("fixed", "grid"):
            vals = [defaults.get(name) if v is None else v for v in a.values]
            grid.append((name, vals))
        elif a.mode == "random":
            random.append((name, random_values(study, name).tolist()))
    names = [n for n, _ in grid]
    samples = list(zip(*[v for _, v in random])) if random else [()]
    out = []
    for combo in itertools.product(*[v for _, v in grid]):
        for sample in samples:
            point = dict(zip(names, combo)) | {n: float(x) for (n, _), x in zip(random, sample)}
            out.append({n: point.get(n) for n in AXES})
    return out


def _check_point(point: dict, study: Study, robot, checked: set) -> None:
    frame = point["push.frame"]
    if frame not in checked:
        if not robot.model.existFrame(frame):
            raise SweepError(
                f"study axis push.frame = {frame!r} is not a frame of the model {robot.name!r}: "
                "use a frame name of the URDF"
            )
        checked.add(frame)
    b = study.axes[study.bisect_axis] if study.bisect_axis else None
    if point["push.magnitude"] == 0.0 and (b is None or b.name != "push.magnitude"):
        return  # no push: its timing does not matter
    ends = []
    for key in ("push.onset", "push.duration"):
        ends.append([b.survives, b.falls] if b is not None and b.name == key else [point[key]])
    end = max(ends[0]) + max(ends[1])
    if end > study.duration + 1e-9:
        raise SweepError(
            f"study: a push from {max(ends[0]):g} s for {max(ends[1]):g} s ends after the run "
            f"({study.duration:g} s): make [study] duration longer or the push earlier"
        )


def build_plan(study: Study, robot) -> Plan:
    """The tasks (or chains) of ``study`` on ``robot``; refuses a push frame the model does not
    have or a push that ends after the run."""
    checked: set = set()
    tasks, chains = [], []
    bisect = study.bisect_axis
    for point in _points(study, robot):
        _check_point(point, study, robot, checked)
        base = Task(
            tuple(point.items()), robot.name, float(study.duration), float(study.max_foot_slide)
        )
        if bisect is None:
            tasks.append(base)
        else:
            a = study.axes[bisect]
            chains.append(Chain(base, bisect, a.survives, a.falls, a.steps))
    if len({t.key for t in tasks}) != len(tasks) or len({c.id for c in chains}) != len(chains):
        raise SweepError(
            "study: some runs are the same run twice (a grid repeats a value): give distinct values"
        )
    return Plan(study, tuple(tasks), tuple(chains))
