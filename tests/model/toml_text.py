"""A small TOML writer for the model tests: a parsed document (dicts, lists, str, numbers, bools)
back to TOML text, so that tests can mutate a parsed model TOML and write it out again."""

from __future__ import annotations

import json
import math
import re

_BARE = re.compile(r"[A-Za-z0-9_-]+\Z")


def key(k: str) -> str:
    return k if _BARE.match(k) else value(k)


def value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(
        v, str
    ):  # JSON string escapes are TOML basic-string escapes; TOML also escapes DEL
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{key(k)} = {value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v).__name__)


def _is_table(v) -> bool:
    return isinstance(v, dict) and bool(v)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def emit(doc: dict) -> str:
    """TOML text whose ``tomllib.loads`` is ``doc``."""
    out: list[str] = []

    def table(path: list[str], d: dict) -> None:
        if path:
            out.append(f"[{'.'.join(key(p) for p in path)}]")
        for k, v in d.items():
            if not _is_table(v) and not _is_table_array(v):
                out.append(f"{key(k)} = {value(v)}")
        for k, v in d.items():
            if _is_table(v):
                table(path + [k], v)
            elif _is_table_array(v):
                for item in v:
                    out.append(f"[[{'.'.join(key(p) for p in path + [k])}]]")
                    out.extend(f"{key(kk)} = {value(vv)}" for kk, vv in item.items())

    table([], doc)
    return "\n".join(out) + "\n"
