"""The study file of ``hierbal sweep``: its schema, validation and parsed form (:class:`Study`).

A study is a TOML file with three tables::

    [study]
    name = "push_recovery"      # names the results
    model = "talos"             # a shipped model or the path of a model TOML
    duration = 2.0              # s simulated per run
    seed = 1                    # seeds every random axis
    samples = 32                # number of random samples (needed when an axis is random)
    max_foot_slide = 0.02       # m: a sole that slides further counts as a fall (0: off)

    [axes]
    hierarchy = ["int-over-com", "com-over-int", "hro"]     # a list: a grid
    plant = "rigid"                                         # a value: fixed
    push.azimuth = { start = 0, stop = 330, step = 30 }     # a range: a grid (stop included)
    push.magnitude = { bisect = [0, 800], steps = 7 }       # a bisection: surviving end first
    mass_scale = { uniform = [0.8, 1.2] }                   # random samples (also normal = [m, s])

    [report]
    heatmap = ["push.azimuth", "hierarchy"]                 # the two axes of the heat maps

Every axis of :data:`AXES` has a default, so a study names only what it varies. The grid axes
form a Cartesian product; the random axes are sampled jointly (``samples`` points, one stream per
axis seeded by ``seed`` and the axis name) and crossed with the grid; at most one axis is a
bisection, which turns every point of the rest into a chain of dependent runs that finds the
largest value of that axis (from its surviving end towards its falling end) that the robot
survives. A run has fallen when the plant says so (MuJoCo), when the contact wrench left the contact
model (the rigid plant, which cannot fall) or when a sole slid further than ``max_foot_slide``
(the feet stepped by sliding: not standing balance any more). A study is refused before anything runs — unknown table, key or axis, empty list or
range, non-finite or out-of-range value — with one :class:`~hierbal_cli.errors.SweepError`.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..arguments import file_problem, shown
from ..control import CONTROLLER_BACKENDS
from ..errors import SweepError
from ..sim import ALL_EXPERIMENTS, PLANTS
from ..sim.plant_base import (
    MASS_SCALE_RANGE,
    MAX_COM_OFFSET,
    MAX_CONTACT_MU,
    MAX_GAIN_SCALE,
    MAX_JOINT_FRICTION,
)
from ..sim.pushes import MAX_PUSH_FORCE, MAX_PUSH_TIME

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class AxisDef:
    """One axis a study may vary: ``kind`` "choice" (one of ``choices``; none given: a name the
    model checks, the hierarchy), "frame" (a frame name of the model) or "float"; ``default`` (None: the model's value, resolved by the task builder); for floats the
    admissible interval ``lo``/``hi`` (open ends where ``open_lo``/``open_hi``) and the unit."""

    name: str
    kind: str
    default: object
    doc: str
    choices: tuple[str, ...] = ()
    lo: float = -math.inf
    hi: float = math.inf
    open_lo: bool = False
    unit: str = ""

    def check(self, value, where: str):
        """``value`` as this axis's type, or a SweepError naming ``where`` and the fix."""
        if self.kind in ("choice", "frame"):
            if not isinstance(value, str):
                raise SweepError(f"{where}: {self.name} takes names, got {value!r}")
            if self.kind == "choice" and self.choices and value not in self.choices:
                raise SweepError(
                    f"{where}: {self.name} = {value!r} is unknown: use one of {', '.join(self.choices)}"
                )
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SweepError(
                f"{where}: {self.name} takes numbers [{self.unit or '-'}], got {value!r}"
            )
        x = float(value)
        if not math.isfinite(x):
            raise SweepError(f"{where}: {self.name} = {x} is not finite: give a finite number")
        if x < self.lo or (self.open_lo and x == self.lo) or x > self.hi:
            raise SweepError(
                f"{where}: {self.name} = {x:g} is out of range: it must be {self.range_text()}"
            )
        return x

    def range_text(self) -> str:
        if math.isinf(self.hi):
            lo = f"> {self.lo:g}" if self.open_lo else f">= {self.lo:g}"
            return lo if math.isfinite(self.lo) else "finite"
        return f"in {'(' if self.open_lo else '['}{self.lo:g}, {self.hi:g}]"


def _float(name, default, doc, unit="", lo=-math.inf, hi=math.inf, open_lo=False) -> AxisDef:
    return AxisDef(name, "float", default, doc, lo=lo, hi=hi, open_lo=open_lo, unit=unit)


#: Every axis of a study, with its default.
AXES: dict[str, AxisDef] = {
    a.name: a
    for a in (
        AxisDef(
            "hierarchy",
            "choice",
            "int-over-com",
            "controller: one of the model's hierarchies (checked against the model)",
        ),
        AxisDef("plant", "choice", "rigid", "simulation plant", tuple(PLANTS)),
        AxisDef("backend", "choice", "embedded", "controller backend", tuple(CONTROLLER_BACKENDS)),
        AxisDef(
            "experiment",
            "choice",
            "stand",
            "experiment (its references and loads)",
            tuple(ALL_EXPERIMENTS),
        ),
        AxisDef("push.frame", "frame", None, "frame pushed (default: the model's hip frame)"),
        _float(
            "push.azimuth",
            0.0,
            "push direction about world z from +x (forward), +90 = +y (left)",
            "deg",
        ),
        _float("push.elevation", 0.0, "push direction above the horizontal", "deg", -90.0, 90.0),
        _float("push.magnitude", 0.0, "push force (0: no push)", "N", 0.0, MAX_PUSH_FORCE),
        _float("push.duration", 0.1, "push duration", "s", 0.0, MAX_PUSH_TIME, open_lo=True),
        _float("push.onset", 0.5, "push start", "s", 0.0, MAX_PUSH_TIME),
        _float("mass_scale", 1.0, "plant masses and inertias times this", "-", *MASS_SCALE_RANGE),
        _float(
            "com_offset.x",
            0.0,
            "plant whole-body CoM offset at the stance, world x",
            "m",
            -MAX_COM_OFFSET,
            MAX_COM_OFFSET,
        ),
        _float(
            "com_offset.y",
            0.0,
            "plant whole-body CoM offset at the stance, world y",
            "m",
            -MAX_COM_OFFSET,
            MAX_COM_OFFSET,
        ),
        _float(
            "com_offset.z",
            0.0,
            "plant whole-body CoM offset at the stance, world z",
            "m",
            -MAX_COM_OFFSET,
            MAX_COM_OFFSET,
        ),
        _float(
            "viscous_friction",
            0.0,
            "plant joint viscous friction",
            "Nms/rad",
            0.0,
            MAX_JOINT_FRICTION,
        ),
        _float(
            "coulomb_friction", 0.0, "plant joint Coulomb friction", "Nm", 0.0, MAX_JOINT_FRICTION
        ),
        _float(
            "contact_mu",
            None,
            "plant ground friction coefficient (default: the model's mu)",
            "-",
            0.0,
            MAX_CONTACT_MU,
            open_lo=True,
        ),
        _float(
            "gain_scale.hands",
            1.0,
            "hand stiffness times this, damping times its root",
            "-",
            0.0,
            MAX_GAIN_SCALE,
            open_lo=True,
        ),
        _float(
            "gain_scale.com",
            1.0,
            "CoM-frame stiffness times this, damping times its root",
            "-",
            0.0,
            MAX_GAIN_SCALE,
            open_lo=True,
        ),
        _float(
            "gain_scale.posture",
            1.0,
            "posture stiffness times this, damping times its root",
            "-",
            0.0,
            MAX_GAIN_SCALE,
            open_lo=True,
        ),
    )
}

_GROUPS = {name.split(".")[0] for name in AXES if "." in name}
#: Limits of a study file, far above any study on one cluster, so that a typo (a step of 1e-300)
#: is an error rather than a list that fills the memory.
MAX_AXIS_VALUES = 10_000
MAX_SAMPLES = 1_000_000
MAX_RUNS = 1_000_000
MAX_SEED = 2**32 - 1

_SPEC_KEYS = {"start", "stop", "num", "step", "uniform", "normal", "bisect", "steps", "values"}
_STUDY_KEYS = {
    "name": str,
    "model": str,
    "duration": float,
    "seed": int,
    "samples": int,
    "description": str,
    "max_foot_slide": float,
}


@dataclass(frozen=True)
class Axis:
    """A parsed axis: ``mode`` "fixed" / "grid" (``values``), "random" (``dist`` "uniform" or
    "normal" with ``params``) or "bisect" (``survives``, ``falls``, ``steps``)."""

    name: str
    mode: str
    values: tuple = ()
    dist: str = ""
    params: tuple[float, float] = (0.0, 0.0)
    survives: float = 0.0
    falls: float = 0.0
    steps: int = 0

    def as_dict(self) -> dict:
        return {
            k: v
            for k, v in self.__dict__.items()
            if v not in ((), "", 0, 0.0, (0.0, 0.0)) or k in ("name", "mode")
        }


@dataclass(frozen=True)
class Study:
    """A validated study: the run settings, the axes (every axis of :data:`AXES`, fixed at its
    default unless the file varies it) and the two heat-map axes."""

    name: str
    model: str
    duration: float
    seed: int
    samples: int
    axes: dict[str, Axis]
    heatmap: tuple[str, str] | None
    description: str = ""
    max_foot_slide: float = 0.02
    source: str = field(default="", compare=False)

    @property
    def varied(self) -> list[str]:
        """The axes that take more than one value, in :data:`AXES` order."""
        return [
            n
            for n, a in self.axes.items()
            if a.mode != "fixed" and not (a.mode == "grid" and len(a.values) < 2)
        ]

    @property
    def bisect_axis(self) -> str | None:
        return next((n for n, a in self.axes.items() if a.mode == "bisect"), None)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "model": self.model,
            "duration": self.duration,
            "seed": self.seed,
            "samples": self.samples,
            "description": self.description,
            "heatmap": self.heatmap,
            "max_foot_slide": self.max_foot_slide,
            "axes": {n: a.as_dict() for n, a in self.axes.items()},
        }

    @property
    def hash(self) -> str:
        """SHA-256 (16 hex) of the parsed study: equal for files that differ only in layout."""
        text = json.dumps(self.as_dict(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def load_study(path) -> Study:
    """Read and validate a study file (see the module docstring)."""
    path = Path(path)
    problem = file_problem(path)
    if problem:
        raise SweepError(f"study file {path} {problem}: give the path of a study TOML")
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError(f"cannot read the study file {path} ({exc}): check the path") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path.name} is not valid TOML ({exc}): fix the syntax") from None
    return parse_study(raw, path.name, source=str(path))


def parse_study(raw: dict, where: str = "study", source: str = "") -> Study:
    """Validate the parsed TOML ``raw`` of a study; ``where`` prefixes the errors."""
    _known(raw, {"study", "axes", "report"}, where, "table")
    head = raw.get("study", {})
    if not isinstance(head, dict):
        raise SweepError(f"{where}: [study] must be a table")
    _known(head, set(_STUDY_KEYS), f"{where} [study]", "key")
    settings = {k: _setting(head, k, where) for k in _STUDY_KEYS}
    flat = _flatten(raw.get("axes", {}), "", where)
    axes = {name: Axis(name, "fixed", (AXES[name].default,)) for name in AXES}
    for name, spec in flat.items():
        axes[name] = _axis(name, spec, where)
    study = Study(
        name=settings["name"] or Path(source).stem or "study",
        model=settings["model"] or "talos",
        duration=settings["duration"] or 2.0,
        seed=settings["seed"] or 0,
        samples=settings["samples"] or 0,
        axes=axes,
        heatmap=None,
        description=settings["description"] or "",
        source=source,
        max_foot_slide=0.02 if settings["max_foot_slide"] is None else settings["max_foot_slide"],
    )
    _check_study(study, where)
    heatmap = _heatmap(raw.get("report", {}), study, where)
    return Study(**{**study.__dict__, "heatmap": heatmap})


def _known(table: dict, allowed: set[str], where: str, what: str) -> None:
    for key in table:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), sorted(allowed), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepError(
                f"{where}: unknown {what} {key!r}{hint}: use one of {', '.join(sorted(allowed))}"
            )


def _setting(head: dict, key: str, where: str):
    if key not in head:
        return None
    v, kind = head[key], _STUDY_KEYS[key]
    ok = (
        isinstance(v, str)
        if kind is str
        else (isinstance(v, (int, float)) and not isinstance(v, bool))
    )
    if kind is int:
        ok = isinstance(v, int) and not isinstance(v, bool)
    if not ok:
        raise SweepError(
            f"{where} [study]: {key} must be {'a string' if kind is str else 'a number'}, got {v!r}"
        )
    if kind is str:
        if key in ("name", "model") and (not v.isprintable() or len(v) > 200):
            raise SweepError(
                f"{where} [study]: {key} = {shown(v)} must be one line of printable text (at most 200 "
                "characters)"
            )
        if key == "description" and not all(ch.isprintable() or ch == "\n" for ch in v):
            raise SweepError(
                f"{where} [study]: description holds control characters: give plain text"
            )
        return v
    if not math.isfinite(float(v)):
        raise SweepError(f"{where} [study]: {key} = {v} is not finite: give a finite number")
    if key == "duration" and not 0 < v <= 600:
        raise SweepError(f"{where} [study]: duration = {v:g} s must be in (0, 600]")
    if key == "max_foot_slide" and v < 0:
        raise SweepError(
            f"{where} [study]: max_foot_slide = {v:g} m must be >= 0 (0: no slide criterion)"
        )
    if key == "samples" and not 1 <= v <= MAX_SAMPLES:
        raise SweepError(f"{where} [study]: samples = {v} must be in [1, {MAX_SAMPLES}]")
    if key == "seed" and not 0 <= v <= MAX_SEED:
        raise SweepError(f"{where} [study]: seed = {v} must be in [0, 2^32 - 1]")
    return kind(v)


def _flatten(table, prefix: str, where: str) -> dict:
    """``[axes]`` with its dotted names (``push.azimuth``) as one flat dict name → spec."""
    if not isinstance(table, dict):
        raise SweepError(f"{where}: [axes] must be a table of axis = value")
    out = {}
    for key, spec in table.items():
        name = f"{prefix}{key}"
        if isinstance(spec, dict) and name in _GROUPS:
            out.update(_flatten(spec, name + ".", where))
            continue
        if name not in AXES:
            close = difflib.get_close_matches(name, list(AXES), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise SweepError(f"{where}: unknown axis {name!r}{hint}: use one of {', '.join(AXES)}")
        out[name] = spec
    return out


def _axis(name: str, spec, where: str) -> Axis:
    d, here = AXES[name], f"{where} [axes]"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{here}: {name} = [] is empty: give at least one value")
        return Axis(name, "grid", tuple(d.check(v, here) for v in spec))
    if not isinstance(spec, dict):
        return Axis(name, "fixed", (d.check(spec, here),))
    _known(spec, _SPEC_KEYS, f"{here} {name}", "key")
    if d.kind != "float" and set(spec) != {"values"}:
        raise SweepError(f"{here}: {name} takes names: give a value or a list of values")
    if "values" in spec:
        return _axis(
            name,
            list(spec["values"]) if isinstance(spec["values"], list) else spec["values"],
            where,
        )
    if "bisect" in spec:
        return _bisect_axis(d, spec, here)
    if "uniform" in spec or "normal" in spec:
        dist = "uniform" if "uniform" in spec else "normal"
        a, b = _pair(spec[dist], f"{name}.{dist}", here)
        if (dist == "uniform" and not a < b) or (dist == "normal" and not b > 0):
            raise SweepError(
                f"{here}: {name} {dist} = [{a:g}, {b:g}] is an empty range: give "
                + ("low < high" if dist == "uniform" else "a standard deviation > 0")
            )
        if dist == "uniform":
            d.check(a, here)
            d.check(b, here)
        return Axis(name, "random", dist=dist, params=(a, b))
    return Axis(name, "grid", tuple(d.check(v, here) for v in _range(name, spec, here)))


def _pair(v, what: str, here: str) -> tuple[float, float]:
    if not (
        isinstance(v, list)
        and len(v) == 2
        and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    ):
        raise SweepError(f"{here}: {what} must be a pair of numbers [a, b], got {v!r}")
    a, b = float(v[0]), float(v[1])
    if not (math.isfinite(a) and math.isfinite(b)):
        raise SweepError(f"{here}: {what} = [{a}, {b}] is not finite: give finite numbers")
    return a, b


def _range(name: str, spec: dict, here: str) -> list[float]:
    """``{start, stop, num}`` (linspace) or ``{start, stop, step}`` (stop included) as a list."""
    if not {"start", "stop"} <= set(spec) or ("num" in spec) == ("step" in spec):
        raise SweepError(
            f"{here}: {name} needs a list, a value, {{start, stop, num}}, {{start, stop, step}}, "
            "{uniform = [a, b]}, {normal = [mean, std]} or {bisect = [survives, falls], steps = n}"
        )
    start, stop = _pair([spec["start"], spec["stop"]], f"{name} start/stop", here)
    if "num" in spec:
        n = spec["num"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise SweepError(f"{here}: {name} num = {n!r} is an empty range: give an integer >= 1")
        if n > MAX_AXIS_VALUES:
            raise SweepError(
                f"{here}: {name} num = {n} is more than {MAX_AXIS_VALUES} values: give fewer"
            )
        return np.linspace(start, stop, n).tolist()
    step = spec["step"]
    if (
        isinstance(step, bool)
        or not isinstance(step, (int, float))
        or not math.isfinite(step)
        or step == 0
    ):
        raise SweepError(f"{here}: {name} step = {step!r} must be a finite non-zero number")
    count = (stop - start) / step
    if not math.isfinite(count) or count + 1 > MAX_AXIS_VALUES:
        raise SweepError(
            f"{here}: {name} from {start:g} to {stop:g} by {step:g} is more than {MAX_AXIS_VALUES} "
            "values: give a larger step"
        )
    n = math.floor(count + 1e-9) + 1
    if n < 1:
        raise SweepError(
            f"{here}: {name} from {start:g} to {stop:g} by {step:g} is an empty range: "
            "fix the sign of step"
        )
    return [start + i * step for i in range(n)]


def _bisect_axis(d: AxisDef, spec: dict, here: str) -> Axis:
    survives, falls = _pair(spec["bisect"], f"{d.name}.bisect", here)
    steps = spec.get("steps", 6)
    if not isinstance(steps, int) or isinstance(steps, bool) or not 1 <= steps <= 30:
        raise SweepError(f"{here}: {d.name} steps = {steps!r} must be an integer in [1, 30]")
    if survives == falls:
        raise SweepError(
            f"{here}: {d.name} bisect = [{survives:g}, {falls:g}] is an empty range: give "
            "[surviving end, falling end], two different values"
        )
    d.check(survives, here)
    d.check(falls, here)
    return Axis(d.name, "bisect", survives=survives, falls=falls, steps=steps)


def _check_study(study: Study, where: str) -> None:
    modes = {n: a.mode for n, a in study.axes.items()}
    bisect = [n for n, m in modes.items() if m == "bisect"]
    if len(bisect) > 1:
        raise SweepError(
            f"{where}: {', '.join(bisect)} are all bisections: bisect at most one axis"
        )
    random = [n for n, m in modes.items() if m == "random"]
    if random and not study.samples:
        raise SweepError(
            f"{where}: {', '.join(random)} {'is' if len(random) == 1 else 'are'} random: "
            "give the number of samples, [study] samples = N"
        )
    runs = (study.samples if random else 1) * math.prod(
        a.steps if a.mode == "bisect" else 1 for a in study.axes.values()
    )
    runs *= math.prod(len(a.values) for a in study.axes.values() if a.mode in ("fixed", "grid"))
    if runs > MAX_RUNS:
        raise SweepError(
            f"{where}: the study has {runs:,} runs, more than {MAX_RUNS:,}: split it into several "
            "studies or give coarser axes"
        )
    for n in random:
        values = random_values(study, n)
        for v in values:
            AXES[n].check(float(v), f"{where} [axes] {n} {study.axes[n].dist} sample")


def random_values(study: Study, name: str) -> np.ndarray:
    """The ``samples`` values of a random axis: its own stream, seeded by the study's seed and
    the axis name (so adding an axis leaves the others' samples as they were)."""
    a = study.axes[name]
    rng = np.random.default_rng([study.seed, zlib.crc32(name.encode())])
    if a.dist == "uniform":
        return rng.uniform(a.params[0], a.params[1], study.samples)
    return rng.normal(a.params[0], a.params[1], study.samples)


def _heatmap(report, study: Study, where: str) -> tuple[str, str] | None:
    if not isinstance(report, dict):
        raise SweepError(f"{where}: [report] must be a table")
    _known(report, {"heatmap"}, f"{where} [report]", "key")
    if "heatmap" not in report:
        varied = [n for n in study.varied if n != "hierarchy"]
        return (varied[0], varied[1]) if len(varied) >= 2 else None
    h = report["heatmap"]
    if not (
        isinstance(h, list) and len(h) == 2 and all(isinstance(x, str) for x in h) and h[0] != h[1]
    ):
        raise SweepError(f"{where} [report]: heatmap must be two different axis names, got {h!r}")
    for n in h:
        if n not in AXES:
            raise SweepError(
                f"{where} [report]: heatmap axis {n!r} is unknown: use one of {', '.join(AXES)}"
            )
        if n not in study.varied:
            raise SweepError(
                f"{where} [report]: heatmap axis {n!r} is not varied by the study: "
                f"use two of {', '.join(study.varied) or '(none)'}"
            )
    return tuple(h)
