"""CLI: exit codes, one-line errors for bad input, nothing half-written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from hierbal_cli.cli.main import cli
from hierbal_cli.model import models_dir

TALOS = (models_dir() / "talos.toml").read_text()


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def one_line_error(res, *words):
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line, got: {res.output!r}"
    assert lines[0].startswith("Error: ")
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"


def test_version():
    res = run("--version")
    assert res.exit_code == 0 and "hierbal" in res.output


def test_codegen_up_to_date_json(lib, tmp_path):
    out = tmp_path / "cg.json"
    res = run("codegen", "--model", "talos", "--json", str(out))
    assert res.exit_code == 0, res.output
    rep = json.loads(out.read_text())
    assert rep["library"].endswith("libhierbal_talos.so")
    assert "talos_mass_matrix" in rep["functions"]
    assert {"codegen_s", "total_s", "build"} <= set(rep)


def test_unknown_model():
    one_line_error(run("codegen", "--model", "atlas"), "unknown model 'atlas'", "talos")


def _toml(tmp_path: Path, text: str) -> str:
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return str(p)


def test_unknown_frame(tmp_path):
    bad = TALOS.replace('frames = ["base_link"]', 'frames = ["pelvis_link"]')
    assert bad != TALOS
    one_line_error(
        run("codegen", "--model", _toml(tmp_path, bad)), "pelvis_link", "tasks 'com' frames"
    )


def test_missing_urdf(tmp_path):
    bad = TALOS.replace(
        'package = "example-robot-data"\npath = "robots/talos_data/robots/talos_reduced.urdf"',
        'file = "no_such_robot.urdf"',
    )
    assert bad != TALOS
    one_line_error(run("codegen", "--model", _toml(tmp_path, bad)), "no_such_robot.urdf")


def test_urdf_that_does_not_load(tmp_path):
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'></robot>")
    bad = TALOS.replace(
        'package = "example-robot-data"\npath = "robots/talos_data/robots/talos_reduced.urdf"',
        'file = "broken.urdf"',
    )
    one_line_error(run("codegen", "--model", _toml(tmp_path, bad)), "does not load")


def test_malformed_toml(tmp_path):
    one_line_error(run("codegen", "--model", _toml(tmp_path, "[model\nname = ")), "not valid TOML")


def test_incomplete_toml(tmp_path):
    bad = TALOS[: TALOS.index("[[contacts]]")] + TALOS[TALOS.index("[[tasks]]") :]  # no contacts
    one_line_error(run("codegen", "--model", _toml(tmp_path, bad)), "[contacts] is missing")


def test_misspelt_section(tmp_path):
    bad = TALOS.replace("[[tasks]]", "[[task]]")
    assert bad != TALOS
    one_line_error(run("codegen", "--model", _toml(tmp_path, bad)), "[task]")


@pytest.mark.parametrize("gain", ["K = [600.0, 600.0, 600.0]", "D = [60.0, 60.0, 60.0]"])
def test_non_positive_gain(tmp_path, gain):
    bad = TALOS.replace(gain, gain.split("=")[0] + "= [600.0, -1.0, 600.0]", 1)
    assert bad != TALOS
    one_line_error(run("codegen", "--model", _toml(tmp_path, bad)), "positive")


def test_unwritable_json_path(tmp_path):
    one_line_error(
        run("codegen", "--json", str(tmp_path / "no" / "dir" / "x.json")), "does not exist"
    )


@pytest.mark.closed_loop
def test_experiments_run_the_hierarchies_asked_for(lib, tmp_path):
    """``-H`` (repeatable) chooses which of the model's hierarchies ``hierbal experiments`` runs;
    the report names just those, and the paper's claims, which compare all three, are not
    checked."""
    out = tmp_path / "e"
    res = run(
        "-q",
        "experiments",
        "--out",
        str(out),
        "-e",
        "com-step",
        "--duration-scale",
        "0.02",
        "-H",
        "hro",
        "-H",
        "int_over_com",
    )
    assert res.exit_code == 0, res.output
    rep = json.loads((out / "report.json").read_text())
    assert [r["hierarchy"] for r in rep["runs"]] == ["hro", "int-over-com"]
    (finding,) = rep["findings"]
    assert finding["hierarchies"] == ["hro", "int-over-com"]
    assert finding["claims_checked"] is False and finding["reproduced"] is None
    text = (out / "report.md").read_text()
    assert "| HRO | Int. over CoM |" in text and "CoM over Int." not in text.split("## rigid")[1]
