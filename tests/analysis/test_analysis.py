"""``hierbal analyze``: the checks pass on Talos, fail where they must, and the CLI contract."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from hierbal_cli.analysis import analyze, samples, structural_checks
from hierbal_cli.cli.main import cli


def run(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


@pytest.mark.slow
@pytest.mark.closed_loop
@pytest.mark.parametrize("hierarchy", ["int-over-com", "com-over-int"])
def test_all_checks_pass(robot, lib, hierarchy):
    rep = analyze(robot, lib, hierarchy, n_samples=10, seed=1)
    failed = [c.name for c in rep.checks if not c.passed]
    assert not failed, failed
    names = " ".join(c.name for c in rep.checks)
    for word in (
        "idempotent",
        "dynamically consistent",
        "N_1 = I",
        "control law",
        "SVD basis",
        "Z_r spans",
        "full row rank",
        "Jbar invertible",
        "Lambda block diagonal",
        "CoM-frame",
        "upper triangular",
        "Lambda*",
        "energy balance residual halves",
        "passivity",
        "local stability",
        "decoupling in motion",
    ):
        assert word in names
    C = rep.coupling
    assert C[0, 1] < 2e-2 and C[0, 2] < 2e-2 and C[1, 2] < 2e-2
    assert np.max(rep.eigenvalues.real) < 0


@pytest.mark.slow
@pytest.mark.closed_loop
def test_hro_couples(robot, lib):
    rep = analyze(robot, lib, "hro", n_samples=3, seed=1)
    assert rep.passed
    C = rep.coupling
    assert max(C[0, 1], C[0, 2], C[1, 2]) > 5e-2, "HRO should not be decoupled"


class WrongProjector:
    """A test double: the generated library with N_3 replaced by a plain (non dynamically
    consistent) projector onto the null space of J_aug in the Euclidean metric."""

    def __init__(self, lib):
        self.lib = lib

    def __getattr__(self, name):
        return getattr(self.lib, name)

    def hierarchy(self, q, variant, which=("N2", "N3", "N4", "Z", "Jbar", "Lambda")):
        H = {k: np.array(v) for k, v in self.lib.hierarchy(q, variant).items()}
        st = self.lib.contract.structure
        h = st.hierarchy(variant)
        J_bal, J_t = (np.array(x) for x in self.lib.task_jacobians(q))
        rows = st.task_row_slices()
        A = np.vstack([J_bal] + [J_t[rows[t]] for t in h.levels[0]])  # the contacts, level 2
        H["N3"] = np.eye(A.shape[1]) - A.T @ np.linalg.pinv(A.T)  # Euclidean, not M-weighted
        return {k: H[k] for k in which}


def test_wrong_projector_is_caught(robot, lib):
    qs = samples(robot, 3, seed=2)
    checks, _, _ = structural_checks(WrongProjector(lib), robot, "int-over-com", qs)
    by = {c.name: c for c in checks}
    assert not by["N_i dynamically consistent (J_j M^-1 N_i = 0, j < i)"].passed
    assert not by["control law: the core's columns equal N_i J_i^T F_i"].passed, (
        "the core uses the right N_3"
    )


def test_cli_table_json_and_exit_codes(lib, tmp_path, monkeypatch):
    js = tmp_path / "a.json"
    r = run(
        "analyze", "-H", "int-over-com", "--samples", "3", "--no-closed-loop", "--json", str(js)
    )
    assert r.exit_code == 0, r.output
    assert "Lambda block diagonal" in r.output and "all checks passed" in r.output
    d = json.loads(js.read_text())
    assert {"model", "hierarchy", "samples", "seed", "passed", "checks", "singular_samples"} <= set(
        d
    )
    assert all({"check", "worst", "tol", "passed"} <= set(c) for c in d["checks"])
    assert d["nominal"]["force_mapping_blocks"][1][0] < 1e-9  # lower-left block of eq. (8)

    import hierbal_cli.runtime.library as rt

    real = rt.GeneratedLibrary.hierarchy

    def broken(self, q, variant="int-over-com", which=("N2", "N3", "N4", "Z", "Jbar", "Lambda")):
        H = {k: np.array(v) for k, v in real(self, q, variant, which).items()}
        if "N2" in H:
            H["N2"] = H["N2"] + 1e-3
        return H

    monkeypatch.setattr(rt.GeneratedLibrary, "hierarchy", broken)
    r = run("analyze", "--samples", "2", "--no-closed-loop")
    assert r.exit_code == 1 and "SOME CHECKS FAILED" in r.output


def test_bad_inputs(tmp_path):
    r = run("analyze", "-H", "upside-down")
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.output
    assert "upside-down" in lines[0] and "int-over-com, com-over-int, hro" in lines[0], r.output
    r = run("analyze", "-H", "Not A Name")  # not even a name: refused by the option itself
    assert r.exit_code == 2 and "not a hierarchy name" in r.output
    r = run("analyze", "--json", str(tmp_path / "nope" / "a.json"))
    assert r.exit_code == 2 and "does not exist" in r.output
    r = run("analyze", "--model", "asimo")
    assert r.exit_code == 2 and "unknown model" in r.output
    r = run("analyze", "--plant", "mujoco", "--no-closed-loop")  # an option that would do nothing
    assert r.exit_code == 2 and "--no-closed-loop leaves out" in r.output


@pytest.mark.slow
@pytest.mark.closed_loop
def test_rrd_of_the_analysis(lib, tmp_path):
    """``--rrd`` writes the coupling matrix and the energy curves; read back with RrdReader."""
    out = tmp_path / "an.rrd"
    r = run("-q", "analyze", "--samples", "1", "--rrd", str(out))
    assert r.exit_code == 0, r.output
    from rerun.chunk import RrdReader

    paths = {c.entity_path for c in RrdReader(str(out)).stream().to_chunks()}
    assert any("coupling" in p for p in paths) and any("energy" in p for p in paths), sorted(paths)
