"""Code generation pipeline: reproducible sources, one contract, refusal of stale, corrupt or
foreign libraries and manifests before any call, repair by ``hierbal codegen``."""

from __future__ import annotations

import json
import shutil

import pytest

from hierbal_cli.base import contract
from hierbal_cli.base.paths import project_root
from hierbal_cli.model import known_models, load_model
from hierbal_codegen.build import STAMP, is_up_to_date
from hierbal_codegen.generate import formulation_hash, generate
from hierbal_codegen.model_values import params_vector


@pytest.mark.parametrize("name", known_models())
def test_sources_reproduced_byte_for_byte(name, tmp_path):
    """The committed generated/<name>/ of every shipped model is exactly what codegen produces today."""
    robot = load_model(name)
    committed = project_root() / "generated" / name
    assert committed.is_dir(), (
        f"generated/{name}/ is missing: run `hierbal codegen --model {name}` and commit"
    )
    generate(robot, tmp_path)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(p.name for p in committed.iterdir() if p.is_file()), (
        f"{name}: file set differs"
    )
    for fname in names:
        assert (tmp_path / fname).read_bytes() == (committed / fname).read_bytes(), (
            f"{name}/{fname} differs from a fresh codegen: run `hierbal codegen --model {name}` and commit"
        )


def test_manifest_carries_the_contract(robot, lib):
    m = lib.manifest
    assert m["model"] == "talos" and m["nq"] == 35 and m["nv"] == 34
    assert m["hash"] == formulation_hash(robot)
    assert m["model_hash"] == robot.content_hash()
    assert m["params_default"] == params_vector(robot)
    assert [s["name"] for s in m["contract"]["statuses"]] == [s for s, _ in contract.STATUSES]
    assert [h["name"] for h in m["structure"]["hierarchies"]] == list(
        robot.structure.hierarchy_names
    )
    assert m["structure"] == json.loads(
        json.dumps(contract.manifest_structure(robot.structure, robot.nv))
    )
    for lay in contract.layouts(robot.structure, robot.nv):
        assert m["layouts"][lay.name] == lay.as_dict()
    names = {f["name"] for f in m["functions"]}
    for fn in (
        "talos_mass_matrix",
        "talos_gravity",
        "talos_com",
        "talos_task_jacobians",
        "talos_projectors_int_over_com",
        "talos_projectors_com_over_int",
        "talos_lambda_int_over_com",
        "talos_lambda_com_over_int",
    ):
        assert fn in names
    tj = next(f for f in m["functions"] if f["name"] == "talos_task_jacobians")
    assert [o["shape"] for o in tj["outputs"]] == [
        [12, 34],
        [18, 34],
    ]  # J_bal, J_t (hands, CoM frame)
    pj = next(f for f in m["functions"] if f["name"] == "talos_projectors_int_over_com")
    assert [o["name"] for o in pj["outputs"]] == ["N2", "N3", "N4"]


def test_public_header_declares_the_contract(robot):
    """The C enum of the statuses and the layouts in talos_hierbal.h come from the contract."""
    text = (project_root() / "generated" / "talos" / "talos_hierbal.h").read_text()
    for i, (name, _) in enumerate(contract.STATUSES):
        assert f"TALOS_HB_STATUS_{name.upper()} = {i}," in text
    for lay in contract.layouts(robot.structure, robot.nv):
        assert f"#define TALOS_HB_{lay.name.upper()}_SIZE {lay.size} " in text
    assert "#define TALOS_HB_N_CONTACTS 2 " in text and "#define TALOS_HB_MAX_AUG 30 " in text
    assert (
        f'#define TALOS_HB_HASH "{formulation_hash(robot)}"'
        in (project_root() / "generated" / "talos" / "talos_params.h").read_text()
    )


# ----------------------------------------------------------------------------- codegen repairs


def test_codegen_rebuilds_an_empty_library(robot, lib, workspace, tmp_path):
    """A 0-byte or zeroed library is not up to date (it used to be reported so)."""
    h = formulation_hash(robot)
    assert is_up_to_date(robot.name, h, workspace.build)
    bdir = tmp_path / "build"
    bdir.mkdir()
    for how in ("empty", "zeroed"):
        target = bdir / lib.lib_path.name
        data = lib.lib_path.read_bytes()
        target.write_bytes(b"" if how == "empty" else bytes(len(data)))
        shutil.copy2(lib.lib_path.parent / STAMP, bdir / STAMP)
        assert not is_up_to_date(robot.name, h, bdir)


@pytest.mark.slow
def test_codegen_repairs_a_corrupt_manifest_without_force(robot, lib, tmp_path):
    from hierbal_codegen import run_codegen

    root = tmp_path / "root"
    root.mkdir()
    for d in ("csrc",):
        shutil.copytree(project_root() / d, root / d)
    shutil.copy2(project_root() / "CMakeLists.txt", root / "CMakeLists.txt")
    shutil.copytree(project_root() / "generated" / robot.name, root / "generated" / robot.name)
    (root / "build" / robot.name).mkdir(parents=True)
    for f in (lib.lib_path, lib.lib_path.parent / STAMP):
        shutil.copy2(f, root / "build" / robot.name / f.name)
    good = (root / "generated" / robot.name / "manifest.json").read_bytes()
    size = contract.step_layout(robot.structure, robot.nv).size
    edited = good.replace(f'"size": {size}'.encode(), f'"size": {size - 10}'.encode())
    assert edited != good
    for raw in (b"[]", edited, b"\xff"):
        (root / "generated" / robot.name / "manifest.json").write_bytes(raw)
        report = run_codegen(
            robot, root / "generated" / robot.name, root / "build" / robot.name, root
        )
        assert report["generated"] and not report["built"], report
        assert (root / "generated" / robot.name / "manifest.json").read_bytes() == good


def test_warm_codegen_does_nothing(robot, lib, workspace):
    from hierbal_codegen import run_codegen

    report = run_codegen(robot, workspace.generated, workspace.build, workspace.source_root)
    assert not report["generated"] and not report["built"]
    assert report["total_s"] < 3.0
