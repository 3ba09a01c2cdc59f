"""The controllers as data: a model's hierarchies (Table I and beyond) are declared in its TOML
(``[hierarchies.NAME]``) and carried by its structure (:mod:`hierbal_cli.base.structure`); the
paper's Int-over-CoM, CoM-over-Int and HRO are three such entries of the shipped models."""

from __future__ import annotations

from hierbal_cli.base.structure import Hierarchy, Structure

from ..arguments import shown
from ..errors import ControllerError


def get_hierarchy(structure: Structure, name: str) -> Hierarchy:
    """The hierarchy called ``name`` (``int-over-com`` or its C spelling ``int_over_com``) of a
    model's ``structure``; refused, with the declared names, if unknown."""
    if isinstance(name, str):
        for h in structure.hierarchies:
            if name in (h.name, h.c_name):
                return h
    raise ControllerError(
        f"unknown hierarchy {shown(name)}: this model declares {', '.join(structure.hierarchy_names)}"
    )


def posture_after_qp(h: Hierarchy) -> bool:
    """A hierarchy that is not projected (HRO) adds the posture through ``N_null`` after the
    optimisation (eq. 21)."""
    return not h.projected


__all__ = ["Hierarchy", "get_hierarchy", "posture_after_qp"]
