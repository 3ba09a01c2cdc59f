"""The three controllers as data (Table I): the level order and whether the lower levels are
projected, read from the contract's variant table (``hierbal_cli/base/contract.py``)."""

from __future__ import annotations

from dataclasses import dataclass

from hierbal_cli.base.contract import VARIANTS

from ..arguments import shown
from ..errors import ControllerError


@dataclass(frozen=True)
class Hierarchy:
    """A controller variant as data: the level order of Table I and what is projected."""

    name: str
    levels: tuple[str, str, str, str]
    projected: bool  # N_i of eq. (3); False: N_2 = N_3 = I, N_4 = 0 (HRO, Sec. II-F)
    core_variant: int  # index understood by the generated library
    label: str  # the paper's name

    @property
    def posture_after_qp(self) -> bool:
        """HRO adds the posture through N_null after the optimisation (eq. 21)."""
        return not self.projected


HIERARCHIES: dict[str, Hierarchy] = {
    v.cli_name: Hierarchy(v.cli_name, v.levels, v.projected, v.index, v.label) for v in VARIANTS
}


def get_hierarchy(name: str) -> Hierarchy:
    """The hierarchy called ``name`` (``int-over-com`` or ``int_over_com``); refused if unknown."""
    key = name.replace("_", "-").lower() if isinstance(name, str) else None
    if key not in HIERARCHIES:
        raise ControllerError(
            f"unknown hierarchy {shown(name)}: use one of {', '.join(HIERARCHIES)}"
        )
    return HIERARCHIES[key]
