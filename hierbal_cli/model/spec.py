"""The value types of a model TOML and the walker that checks a parsed document against them.

A schema is data: a :class:`Table` maps each key to a :class:`Key` (a value type, a default, a
line of documentation); a value type knows its shape, its range and its unit and turns a TOML
value into the parsed one or refuses it. :func:`walk` goes through a document and its schema
together, refusing unknown keys (with the list of the valid ones), filling defaults and naming
the file and the key in every error::

    talos.toml: [gains.hands] D must be 3 positive numbers <= 1e5 [Ns/m], got "x": fix the value

Every number is checked for its type (a TOML boolean is not a number), finiteness and range.
No Pinocchio here: values that need the robot (per-joint values, the stance) are resolved by the
loader.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

#: Default of a key that must be given.
REQUIRED = object()

#: Longest model name: it prefixes every C symbol and names folders.
MAX_NAME = 64
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_BARE_KEY = re.compile(r"[A-Za-z0-9_.*-]{1,64}\Z")


# --------------------------------------------------------------------------- where and how


@dataclass(frozen=True)
class Where:
    """The position of a value in a TOML file: ``file`` (its name), ``section`` (``gains.hands``,
    ``frames.custom #2``) and ``key``."""

    file: str
    section: str = ""
    key: str = ""

    def at(self, key: str) -> Where:
        return Where(self.file, self.section, key_text(key))

    def inside(self, key: str) -> Where:
        key = key_text(key)
        return Where(self.file, f"{self.section}.{key}" if self.section else key)

    @property
    def label(self) -> str:
        if not self.section:
            return f"[{self.key}]"
        return f"[{self.section}] {self.key}" if self.key else f"[{self.section}]"

    def error(self, message: str) -> ConfigError:
        return ConfigError(f"{self.file}: {message}")

    def wrong(self, what: str, value: Any) -> ConfigError:
        return self.error(f"{self.label} must be {what}, got {show(value)}: fix the value")


def key_text(key: str) -> str:
    """A TOML key as written in a message: bare if it is plain ASCII, else quoted and escaped (one
    line, whatever the key holds)."""
    return key if _BARE_KEY.match(key) else show(key)


def show(value: Any, limit: int = 48) -> str:
    """A short, one-line, ASCII rendering of a TOML value for an error message."""
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float) and not math.isfinite(value):
        text = str(value)
    else:
        try:
            text = json.dumps(value, ensure_ascii=True, default=str)
        except (TypeError, ValueError):  # pragma: no cover - TOML values always serialise
            text = type(value).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _fmt(x: float) -> str:
    s = f"{x:g}"
    return s.replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _range_words(lo: float, hi: float, lo_open: bool) -> tuple[str, str]:
    """(adjective, suffix) describing ``lo <(=) x <= hi``."""
    if lo == 0 and lo_open:
        return "positive", f" <= {_fmt(hi)}"
    if lo == 0:
        return "non-negative", f" <= {_fmt(hi)}"
    return "", f" in [{_fmt(lo)}, {_fmt(hi)}]"


def _unit(unit: str) -> str:
    return f" [{unit}]" if unit else ""


# --------------------------------------------------------------------------- value types


@dataclass(frozen=True)
class Number:
    """A finite number in ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``), as a float."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False

    def ok(self, x: Any) -> bool:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return False
        try:
            x = float(x)
        except OverflowError:  # an integer beyond a double
            return False
        return math.isfinite(x) and (x > self.lo if self.lo_open else x >= self.lo) and x <= self.hi

    def words(self, count: str = "a", plural: bool = False) -> str:
        adj, suffix = _range_words(self.lo, self.hi, self.lo_open)
        noun = "numbers" if plural else "number"
        return " ".join(w for w in (count, adj, noun) if w) + suffix + _unit(self.unit)

    @property
    def what(self) -> str:
        return self.words()

    def parse(self, value: Any, where: Where) -> float:
        if not self.ok(value):
            raise where.wrong(self.what, value)
        return float(value)


@dataclass(frozen=True)
class Numbers:
    """``n`` numbers of one range, as an ``(n,)`` array; with ``scalar``, one number stands for
    all ``n``."""

    n: int
    item: Number
    scalar: bool = False

    @property
    def what(self) -> str:
        text = self.item.words(str(self.n), plural=True)
        return text + (" (or one for all)" if self.scalar else "")

    def parse(self, value: Any, where: Where) -> np.ndarray:
        if self.scalar and self.item.ok(value):
            return np.full(self.n, float(value))
        if not (
            isinstance(value, list) and len(value) == self.n and all(self.item.ok(x) for x in value)
        ):
            raise where.wrong(self.what, value)
        return np.array([float(x) for x in value])


@dataclass(frozen=True)
class Interval:
    """``[min, max]`` with ``min < max``, both in the item's range."""

    item: Number

    @property
    def what(self) -> str:
        return f"[min, max] with min < max, {self.item.words('each a', False)}"

    def parse(self, value: Any, where: Where) -> tuple[float, float]:
        if not (
            isinstance(value, list)
            and len(value) == 2
            and all(self.item.ok(x) for x in value)
            and float(value[0]) < float(value[1])
        ):
            raise where.wrong(self.what, value)
        return float(value[0]), float(value[1])


@dataclass(frozen=True)
class Text:
    """A non-empty, printable, one-line string of at most ``max_len`` characters."""

    max_len: int = 256
    noun: str = "string"

    @property
    def what(self) -> str:
        return f"a non-empty {self.noun} (one line, at most {self.max_len} characters)"

    def ok(self, x: Any) -> bool:
        return isinstance(x, str) and 0 < len(x) <= self.max_len and x.isprintable()

    def parse(self, value: Any, where: Where) -> str:
        if not self.ok(value):
            raise where.wrong(self.what, value)
        return value


@dataclass(frozen=True)
class Identifier:
    """A C identifier (ASCII letters, digits, ``_``, not starting with a digit) of at most
    :data:`MAX_NAME` characters: model names prefix C symbols and name folders."""

    @property
    def what(self) -> str:
        return (
            f"a C identifier (ASCII letters, digits and _, not starting with a digit, at most "
            f"{MAX_NAME} characters)"
        )

    def parse(self, value: Any, where: Where) -> str:
        if not is_identifier(value):
            raise where.wrong(self.what, value)
        return value


def is_identifier(value: Any) -> bool:
    """Whether ``value`` can be a model name (see :class:`Identifier`)."""
    return isinstance(value, str) and len(value) <= MAX_NAME and bool(_IDENTIFIER.match(value))


@dataclass(frozen=True)
class Names:
    """A list of distinct names (``n`` of them if given), as a tuple."""

    n: int | None = None
    noun: str = "name"

    @property
    def what(self) -> str:
        count = f"{self.n} " if self.n else ""
        return f"a list of {count}distinct {self.noun}s (strings)"

    def parse(self, value: Any, where: Where) -> tuple[str, ...]:
        if not (
            isinstance(value, list)
            and all(Text().ok(x) for x in value)
            and len(set(value)) == len(value)
            and (self.n is None or len(value) == self.n)
        ):
            raise where.wrong(self.what, value)
        return tuple(value)


@dataclass(frozen=True)
class Permutation:
    """A list ordering exactly the given options."""

    options: tuple[str, ...]

    @property
    def what(self) -> str:
        return "a list ordering exactly " + ", ".join(f'"{o}"' for o in self.options)

    def parse(self, value: Any, where: Where) -> tuple[str, ...]:
        if not (
            isinstance(value, list)
            and all(isinstance(x, str) for x in value)
            and sorted(value) == sorted(self.options)
        ):
            raise where.wrong(self.what, value)
        return tuple(value)


@dataclass(frozen=True)
class JointValues:
    """A per-joint value as the TOML gives it (one number, a list in joint order, or a table by
    joint name with ``"*"`` for the joints not named), resolved against the robot's actuated
    joints by :meth:`resolve`."""

    where: Where
    item: Number
    value: float | tuple[float, ...] | dict[str, float]

    def resolve(self, joints: list[str]) -> np.ndarray:
        """The ``(n,)`` values in the order of ``joints`` (the actuated joints, v order)."""
        v, n = self.value, len(joints)
        if isinstance(v, float):
            return np.full(n, v)
        if isinstance(v, tuple):
            if len(v) != n:
                raise self.where.error(
                    f"{self.where.label} lists {len(v)} values but the robot has {n} actuated joints: give "
                    f"one per joint ({', '.join(joints)}), one number, or a table by joint name"
                )
            return np.array(v)
        unknown = [key_text(k) for k in sorted(set(v) - set(joints) - {"*"})]
        if unknown:
            raise self.where.error(
                f"{self.where.label} names {', '.join(unknown)}, not actuated joints of the robot: "
                f'valid names are {", ".join(joints)} and "*" (every joint not named)'
            )
        missing = [j for j in joints if j not in v]
        if missing and "*" not in v:
            raise self.where.error(
                f'{self.where.label} gives no value for {", ".join(missing)}: add them or "*" = value '
                f"for every joint not named"
            )
        return np.array([v.get(j, v.get("*")) for j in joints], dtype=float)


@dataclass(frozen=True)
class PerJoint:
    """One number for every actuated joint, a list in joint order, or a table by joint name."""

    item: Number

    @property
    def what(self) -> str:
        return (
            f"{self.item.what}, a list of such numbers in joint order, or a table joint name = "
            f'number ("*" for the joints not named)'
        )

    def parse(self, value: Any, where: Where) -> JointValues:
        if self.item.ok(value):
            return JointValues(where, self.item, float(value))
        if isinstance(value, list) and value and all(self.item.ok(x) for x in value):
            return JointValues(where, self.item, tuple(float(x) for x in value))
        if isinstance(value, dict) and value:  # the names are checked at load, the entries here
            for k, x in value.items():
                if not self.item.ok(x):
                    raise Where(where.file, where.section, f"{where.key}.{key_text(k)}").wrong(
                        self.item.what, x
                    )
            return JointValues(where, self.item, {k: float(x) for k, x in value.items()})
        if isinstance(value, list) and value:  # name the first bad entry
            bad = next(i for i, x in enumerate(value) if not self.item.ok(x))
            raise Where(where.file, where.section, f"{where.key}[{bad}]").wrong(
                self.item.what, value[bad]
            )
        raise where.wrong(self.what, value)


@dataclass(frozen=True)
class NumberTable:
    """A table ``name = number`` (any names, checked by the loader), as a dict."""

    item: Number
    noun: str = "joint name"

    @property
    def what(self) -> str:
        return f"a table {self.noun} = number, each {self.item.what}"

    def parse(self, value: Any, where: Where) -> dict[str, float]:
        if not isinstance(value, dict):
            raise where.wrong(self.what, value)
        for k, x in value.items():
            if not self.item.ok(x):
                raise Where(where.file, where.section, f"{where.key}.{key_text(k)}").wrong(
                    self.item.what, x
                )
        return {k: float(x) for k, x in value.items()}


@dataclass(frozen=True)
class Boolean:
    """``true`` or ``false``."""

    what = "true or false"

    def parse(self, value: Any, where: Where) -> bool:
        if not isinstance(value, bool):
            raise where.wrong(self.what, value)
        return value


@dataclass(frozen=True)
class NumberList:
    """One number or a list of 1 to 64 numbers of one range, as a tuple (one number: a tuple of
    one); the length a kind needs is checked where the kind is known."""

    item: Number

    @property
    def what(self) -> str:
        return f"{self.item.what} or a list of such numbers"

    def parse(self, value: Any, where: Where) -> tuple[float, ...]:
        if self.item.ok(value):
            return (float(value),)
        if isinstance(value, list) and 0 < len(value) <= 64 and all(self.item.ok(x) for x in value):
            return tuple(float(x) for x in value)
        raise where.wrong(self.what, value)


@dataclass(frozen=True)
class Levels:
    """A list of levels, each a non-empty list of names (strings)."""

    what = "a list of levels, each a non-empty list of task names"

    def parse(self, value: Any, where: Where) -> tuple[tuple[str, ...], ...]:
        if not (isinstance(value, list) and value):
            raise where.wrong(self.what, value)
        for i, lvl in enumerate(value):
            if not (isinstance(lvl, list) and lvl and all(Text().ok(x) for x in lvl)):
                raise Where(where.file, where.section, f"{where.key}[{i}]").wrong(
                    "a non-empty list of task names (a level with no task is not a level)", lvl
                )
        return tuple(tuple(lvl) for lvl in value)


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Key:
    """One key of a table: its value type, its default (a TOML value, parsed like a given one;
    :data:`REQUIRED`: none; ``None``: absent, decided by the loader) and what it is."""

    type: Any
    default: Any = REQUIRED
    doc: str = ""


@dataclass(frozen=True)
class Table:
    """A TOML table (section) with a fixed set of keys; unknown keys are refused."""

    keys: dict[str, Key] = field(default_factory=dict)
    doc: str = ""

    what = "a table"

    def parse(self, value: Any, where: Where) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise where.wrong(self.what, value)
        unknown = [k for k in value if k not in self.keys]
        if unknown:
            raise _unknown(unknown[0], self, where)
        out = {}
        for name, key in self.keys.items():
            sub = (
                where.inside(name)
                if isinstance(key.type, (Table, TableArray, TableMap))
                else where.at(name)
            )
            if name in value:
                out[name] = key.type.parse(value[name], sub)
            elif key.default is REQUIRED:
                raise _missing(name, key, where)
            else:  # defaults are TOML values too (None: absent, left to the loader)
                out[name] = None if key.default is None else key.type.parse(key.default, sub)
        return out


@dataclass(frozen=True)
class TableArray:
    """An array of tables (``[[frames.custom]]``), each checked against ``table``."""

    table: Table

    what = "an array of tables ([[...]] entries)"

    def parse(self, value: Any, where: Where) -> tuple[dict[str, Any], ...]:
        if not (isinstance(value, list) and all(isinstance(x, dict) for x in value)):
            raise Where(
                where.file, where.section.rpartition(".")[0], where.section.rpartition(".")[2]
            ).wrong(self.what, value)
        return tuple(
            self.table.parse(x, Where(where.file, f"{where.section} #{i + 1}"))
            for i, x in enumerate(value)
        )


@dataclass(frozen=True)
class TableMap:
    """A table of named tables (``[hierarchies.NAME]``), each checked against ``table``; the
    names are checked by ``name`` (a regular expression) and kept in the TOML's order."""

    table: Table
    name: Any
    noun: str = "name"

    what = "a table of named tables ([section.NAME] entries)"

    def parse(self, value: Any, where: Where) -> dict[str, dict[str, Any]]:
        if not (isinstance(value, dict) and all(isinstance(x, dict) for x in value.values())):
            raise Where(
                where.file, where.section.rpartition(".")[0], where.section.rpartition(".")[2]
            ).wrong(self.what, value)
        out = {}
        for k, x in value.items():
            if not self.name.match(k):
                raise where.error(
                    f"[{where.section}.{key_text(k)}] is not a valid {self.noun}: use lower-case "
                    f"letters, digits, '_' and '-', starting with a letter (at most 32)"
                )
            out[k] = self.table.parse(x, Where(where.file, f"{where.section}.{k}"))
        return out


def _unknown(name: str, table: Table, where: Where) -> ConfigError:
    valid = list(table.keys)
    if not where.section:
        kinds = ", ".join(f"[{k}]" for k in valid)
        return where.error(
            f"unknown section [{key_text(name)}] (a typo?): valid sections are {kinds}"
        )
    return where.error(
        f"unknown key {where.at(name).label} (a typo?): valid keys of [{where.section}] are "
        f"{', '.join(valid)}"
    )


def _missing(name: str, key: Key, where: Where) -> ConfigError:
    if isinstance(key.type, Table):
        sec = where.inside(name).section
        return where.error(f"section [{sec}] is missing: add it (see models/talos.toml)")
    return where.error(
        f"{where.at(name).label} is missing: add it ({key.type.what}; see models/talos.toml)"
    )


def walk(document: dict, schema: Table, toml: Path) -> dict[str, Any]:
    """Check a parsed TOML ``document`` against ``schema``: the parsed values, defaults filled."""
    return schema.parse(document, Where(toml.name))
