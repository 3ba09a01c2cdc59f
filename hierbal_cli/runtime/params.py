"""The checks of a run-time parameter vector (layout ``params``), the same as the library's
``<m>_hb_check_params`` and in the same order, with the ranges read from the manifest (declared in
``hierbal_cli/base/contract.py``: the TOML schema's ranges).

In order: every entry finite and in its field's range, field by field in the layout's order; the
CoP intervals ``px``, ``py`` with min < max (eq. 15); ``f_min`` at most the weight per sole
``m g / 2`` (eq. 13); the soft-constraint weights (Sec. II-E) distinct — their order is the order
the tasks are given up — and each above every ``Q_sole`` entry. The first failed check is the
refusal, as in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ParamsRefusal:
    """Why a params vector is refused: the reason's code and name (the contract's
    ``params_refusals``), the field and the entry refused (``index`` -1: the field as a whole), and
    one line naming the problem and the fix."""

    code: int
    reason: str
    field: str
    index: int
    message: str


def _g(x: float) -> str:
    return f"{x:g}"


def params_refusal(contract, params: np.ndarray) -> ParamsRefusal | None:
    """None if the library would accept ``params`` (a float64 vector of the layout's size), else
    the refusal the library gives (see the module docstring). ``contract``: a
    :class:`~hierbal_cli.runtime.manifest.Contract`."""
    codes = {name: i for i, name in enumerate(contract.params_refusals)}
    off = contract.offsets["params"]
    p = np.asarray(params, dtype=float)

    def refusal(reason: str, field: str, index: int, message: str) -> ParamsRefusal:
        return ParamsRefusal(codes[reason], reason, field, index, message)

    for field, r in contract.param_ranges.items():
        o, n = off[field]
        x = p[o : o + n]
        finite = np.isfinite(x)
        inside = finite & ((x > r.lo) if r.lo_open else (x >= r.lo)) & (x <= r.hi)
        if inside.all():
            continue
        i = int(np.argmax(~inside))
        where = f"{r.doc}" + (f", TOML {' / '.join(r.toml)}" if r.toml else "")
        if not finite[i]:
            return refusal(
                "nonfinite",
                field,
                i,
                f"parameter {field}[{i}] ({where}) is {x[i]}: give a finite value in {r.text}",
            )
        return refusal(
            "range",
            field,
            i,
            f"parameter {field}[{i}] ({where}) = {_g(x[i])} is outside {r.text}: "
            f"give a value in that range",
        )
    for field in ("px", "py"):
        o, _ = off[field]
        if not p[o] < p[o + 1]:
            return refusal(
                "cop_interval",
                field,
                -1,
                f"parameter {field} = [{_g(p[o])}, {_g(p[o + 1])}] ({contract.param_ranges[field].doc}) "
                f"is not (min, max) with min < max: order or widen it",
            )
    o, _ = off["f_min"]
    if not p[o] <= contract.f_min_max:
        return refusal(
            "f_min_weight",
            "f_min",
            -1,
            f"parameter f_min = {_g(p[o])} N is above {contract.f_min_max:.6g} N, the weight per sole "
            f"m g / 2 (no standing robot can meet it): lower it",
        )
    o, n = off["relax_w"]
    w = p[o : o + n]
    oq, nq = off["Q_sole"]
    q_max = float(np.max(p[oq : oq + nq]))
    if not (np.all(w > q_max) and len(set(w.tolist())) == n):
        tasks = ", ".join(contract.tasks)
        return refusal(
            "relax_weights",
            "relax_w",
            -1,
            f"parameters relax_w = [{', '.join(_g(v) for v in w.tolist())}] ({tasks}) must be distinct (their "
            f"order is the order the tasks are given up) and each above every Q_sole entry (max "
            f"{_g(q_max)}): fix the weights",
        )
    return None
