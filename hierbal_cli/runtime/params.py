"""The checks of a run-time parameter vector (layout ``params``), the same as the library's
``<m>_hb_check_params`` and in the same order, with the fields and ranges read from the manifest
(declared in ``hierbal_cli/base/contract.py``: the TOML schema's ranges).

In order: every entry finite and in its field's range, field by field in the layout's order; then
the contract's relations (``PARAM_RELATIONS``): each sole's CoP intervals with min < max (eq. 15),
each contact's ``f_min`` below its ``f_max``, the ``f_min`` adding up to at most the weight ``m g``
(eq. 13), and per hierarchy the soft-constraint weights (Sec. II-E) strictly increasing along its
relax order and each above every ``Q`` entry. The first failed check is the refusal, as in C.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hierbal_cli.base.contract import relation_problem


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

    tomls = {f.name: f.toml for f in contract.param_fields}
    for field, r in contract.param_ranges.items():
        o, n = off[field]
        x = p[o : o + n]
        finite = np.isfinite(x)
        inside = finite & ((x > r.lo) if r.lo_open else (x >= r.lo)) & (x <= r.hi)
        if inside.all():
            continue
        i = int(np.argmax(~inside))
        where = f"{r.doc}" + (f", TOML {tomls[field]}" if tomls.get(field) else "")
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
    values = {f: p[o : o + n].tolist() for f, (o, n) in off.items()}
    broken = relation_problem(contract.structure, values, contract.mass)
    if broken is None:
        return None
    reason, field, detail = broken
    messages = dict(zip(contract.params_refusals, contract.params_refusal_messages))
    return refusal(
        reason, field, -1, f"parameter {field} refused ({detail}): {messages[reason]}: fix it"
    )
