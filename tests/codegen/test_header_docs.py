"""The generated header documents every buffer field beside its layout macro, from the contract;
and names every code of every enum (the tables behind ``<m>_hb_<enum>_name()``)."""

from __future__ import annotations

import re

import pytest

from hierbal_cli.base import contract
from hierbal_cli.base.paths import project_root
from hierbal_cli.model import known_models, load_model
from hierbal_codegen.c_headers import enum_names


@pytest.mark.parametrize("name", known_models())
def test_every_layout_field_is_documented_beside_its_macro(name):
    robot = load_model(name)
    text = (project_root() / "generated" / name / f"{name}_hierbal.h").read_text()
    P = f"{name.upper()}_HB"
    for lay in contract.layouts(robot.structure, robot.nv):
        for field, (off, size) in lay.offsets.items():
            doc = contract.field_doc(robot.structure, robot.n, lay.name, field)
            assert doc.strip(), f"{lay.name}.{field} has no doc"
            line = f"#define {P}_{lay.name.upper()}_{field.upper()} {off}  /* size {size}: {doc} */"
            assert line in text, line
    for conv in contract.BUFFER_CONVENTIONS:
        assert conv in text


def test_every_field_of_core_step_has_a_doc_and_no_other(robot):
    for lay in contract.layouts(robot.structure, robot.nv):
        if lay.name in ("core", "step"):
            assert set(contract.FIELD_DOCS[lay.name]) == {f for f, _ in lay.fields}
        for f, _ in lay.fields:
            assert contract.field_doc(robot.structure, robot.n, lay.name, f).strip()


@pytest.mark.parametrize("name", known_models())
def test_every_enum_has_its_name_table(name):
    text = (project_root() / "generated" / name / f"{name}_hierbal.h").read_text()
    for enum, names in enum_names(load_model(name).structure):
        m = re.search(rf"#define {name.upper()}_HB_{enum.upper()}_NAMES \{{(.*?)\}}", text)
        assert m, enum
        assert m.group(1) == ", ".join(f'"{n}"' for n in names)
        assert f"{name}_hb_{enum}_name(int " in text
        assert len(set(names)) == len(names)
