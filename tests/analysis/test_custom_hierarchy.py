"""``hierbal analyze`` of a hierarchy that is only data: a copy of Talos's TOML that declares
``[hierarchies.custom]`` with the levels of Int-over-CoM gives the same identities, under its own
name, as the shipped ``int-over-com``; ``[hierarchies.merged]`` (the hands and the CoM frame in one
level: two levels below the contacts) has them over its own levels; the CLI takes ``-H custom`` for that model and refuses it,
with the model's hierarchies named, for the shipped one (``analyze``, ``experiments``,
``bench``).

The copy is built once (``hierbal codegen --model PATH``, 2-4 min) into the per-user cache (or
``$HIERBAL_BUILD_DIR``), keyed by its content: later runs reuse it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.analysis import analyze, samples, structural_checks
from hierbal_cli.cli.main import cli
from hierbal_cli.model.resources import models_dir

CUSTOM = """
[hierarchies.custom]
label = "Custom (Int. over CoM)"
levels = [["interaction"], ["com"], ["posture"]]
relax_order = ["posture", "interaction", "com"]
relax_weights = [1e4, 1e6, 1e8]
protect = "com"

[hierarchies.merged]
levels = [["interaction", "com"], ["posture"]]
relax_order = ["posture", "interaction", "com"]
relax_weights = [1e4, 1e6, 1e8]
protect = "com"
"""


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def _one_error_line(r, *words):
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2, r.output
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.output
    for w in words:
        assert w in lines[0], (w, r.output)


@pytest.fixture(scope="module")
def custom_toml(tmp_path_factory):
    """Talos's TOML with ``[hierarchies.custom]`` and ``[hierarchies.merged]`` appended (the model
    renamed ``talos_custom``)."""
    text = (models_dir() / "talos.toml").read_text(encoding="utf-8")
    assert 'name = "talos"' in text
    text = text.replace('name = "talos"', 'name = "talos_custom"', 1)
    # the hierarchies are the last tables before [stance]: the new one goes with them
    head, sep, tail = text.partition("\n[stance]")
    path = tmp_path_factory.mktemp("custom") / "talos_custom.toml"
    path.write_text(head + "\n" + CUSTOM + sep + tail, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def custom(custom_toml):
    """(robot, library) of the copy, built once (the per-user cache keeps it between runs)."""
    from hierbal_cli.model import load_model, workspace
    from hierbal_cli.runtime import GeneratedLibrary
    from hierbal_codegen import run_codegen

    robot = load_model(str(custom_toml))
    ws = workspace(robot)
    run_codegen(robot, ws.generated, ws.build, ws.source_root)
    return robot, GeneratedLibrary(robot, ws=ws)


def test_the_copy_declares_custom(custom_toml):
    from hierbal_cli.model import load_model

    robot = load_model(str(custom_toml))
    st = robot.structure
    assert st.hierarchy_names == ("int-over-com", "com-over-int", "hro", "custom", "merged")
    h, ref = st.hierarchy("custom"), st.hierarchy("int-over-com")
    assert h.levels == ref.levels and h.projected and h.index == 3
    assert st.hierarchy("merged").levels == (("interaction", "com"), ("posture",))


@pytest.mark.slow
@pytest.mark.subprocess  # builds the copy's library once (a compiler in another process)
def test_analyze_a_hierarchy_by_a_new_name(custom):
    """The structural identities of Sec. II hold for ``custom`` and are, check by check, those of
    ``int-over-com`` (the same levels): nothing in the checks depends on the name."""
    robot, lib = custom
    rep = analyze(robot, lib, "custom", n_samples=4, seed=3, closed_loop=False)
    assert rep.hierarchy == "custom"
    failed = [c.name for c in rep.checks if not c.passed]
    assert not failed, failed
    names = " ".join(c.name for c in rep.checks)
    for word in ("idempotent", "control law", "SVD basis", "Lambda block diagonal", "CoM-frame"):
        assert word in names
    qs = samples(robot, 4, seed=3)
    ref, _, ref_nominal = structural_checks(lib, robot, "int-over-com", qs)
    for c, r in zip(rep.checks, ref):
        assert c.name == r.name
        np.testing.assert_allclose(c.worst, r.worst, rtol=1e-9, atol=1e-15, err_msg=c.name)
    np.testing.assert_allclose(
        rep.nominal["force_mapping_blocks"], ref_nominal["force_mapping_blocks"], rtol=1e-12
    )
    assert rep.nominal["levels"] == ["contacts", "interaction", "com", "posture"]


@pytest.mark.slow
@pytest.mark.subprocess
def test_analyze_two_levels_below_the_contacts(custom):
    """``merged``: the hands and the CoM frame of equal priority, the posture below them. The
    library gives N_2 and N_3 only; the identities hold over the three levels (contacts, the
    merged level of 18 rows, the posture), the columns of both tasks of level 2 are N_2 J_i^T F_i,
    and the force mapping is 3 x 3 blocks."""
    robot, lib = custom
    rep = analyze(robot, lib, "merged", n_samples=4, seed=3, closed_loop=False)
    failed = [c.name for c in rep.checks if not c.passed]
    assert not failed, failed
    assert set(lib.hierarchy(robot.q0, "merged")) == {"N2", "N3", "Z", "Jbar", "Lambda"}
    assert rep.nominal["levels"] == ["contacts", "interaction+com", "posture"]
    assert rep.nominal["level_sizes"] == [12, 18, robot.nv - 30]
    assert np.shape(rep.nominal["force_mapping_blocks"]) == (3, 3)


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.closed_loop
def test_decoupling_in_motion_of_the_new_name(custom):
    """The closed-loop decoupling of ``custom`` is that of ``int-over-com``."""
    from hierbal_cli.analysis import decoupling_in_motion

    robot, lib = custom
    check, C, levels = decoupling_in_motion(robot, lib, "custom", duration=0.2)
    _, C_ref, _ = decoupling_in_motion(robot, lib, "int-over-com", duration=0.2)
    assert levels == ["interaction", "com", "posture"] and C.shape == (3, 3)
    np.testing.assert_allclose(C, C_ref, rtol=1e-9, atol=1e-12)
    assert check.passed, check


@pytest.mark.slow
@pytest.mark.subprocess
def test_cli_analyze_custom(custom, custom_toml, tmp_path):
    robot, _ = custom
    js = tmp_path / "a.json"
    r = run(
        "analyze",
        "--model",
        str(custom_toml),
        "-H",
        "custom",
        "--samples",
        "2",
        "--no-closed-loop",
        "--json",
        str(js),
    )
    assert r.exit_code == 0, r.output
    assert "hierarchy custom" in r.output and "all checks passed" in r.output
    d = json.loads(js.read_text())
    assert d["hierarchy"] == "custom" and d["passed"]


def test_cli_refuses_a_hierarchy_the_model_does_not_declare(tmp_path, custom_toml):
    """``-H custom`` is a hierarchy of the copy, not of the shipped Talos: one ``Error:`` line
    naming the model's hierarchies, exit 2, before anything runs (no library is loaded)."""
    names = "int-over-com, com-over-int, hro"
    _one_error_line(run("analyze", "-H", "custom"), "'custom'", names)
    _one_error_line(run("simulate", "-e", "com-step", "-H", "custom"), "'custom'", names)
    _one_error_line(
        run("experiments", "--out", str(tmp_path / "out"), "-H", "custom"), "'custom'", names
    )
    assert not (tmp_path / "out").exists()
    _one_error_line(run("bench", "-H", "custom", "--no-build", "--no-sim"), "'custom'", names)
    # the copy names its own five
    _one_error_line(
        run("analyze", "--model", str(custom_toml), "-H", "nope", "--no-closed-loop"),
        "'nope'",
        names + ", custom, merged",
    )
