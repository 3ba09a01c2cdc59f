"""The null-space basis partition of J_aug: column-pivoted QR with a deterministic tie-break.

Reference: LAPACK's pivoted QR (scipy) where no two norms tie; the documented tie-break (lowest
column index) where they do, whatever the round-off; and the committed partition of every
shipped model."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.linalg

from hierbal_cli.base.paths import project_root
from hierbal_cli.model import known_models, load_model
from hierbal_codegen.model_values import basis_partition, pivot_columns


def test_agrees_with_lapack_without_ties():
    rng = np.random.default_rng(7)
    for _ in range(20):
        A = rng.standard_normal((6, 10)) * rng.uniform(0.1, 10.0, size=10)
        _, _, perm = scipy.linalg.qr(A, pivoting=True, mode="economic")
        assert sorted(pivot_columns(A)) == sorted(int(i) for i in perm[:6])


def test_a_tie_goes_to_the_lowest_index_whatever_the_round_off():
    rng = np.random.default_rng(11)
    B = rng.standard_normal((4, 3))
    # columns 1 and 4 have the same norm (a mirrored copy); 0, 2, 3 are smaller
    A = np.column_stack([0.1 * B[:, 0], B[:, 1], 0.2 * B[:, 2], 0.3 * B[:, 0], -B[:, 1]])
    A = np.vstack([A, np.zeros((0, 5))])
    first = pivot_columns(A[:2])
    assert first[0] == 1
    for scale in (1e-15, -1e-15, 3e-13, -3e-13):
        Ap = A.copy()
        Ap[:, 4] *= 1.0 + scale  # round-off either way: still a tie, still the lowest index
        assert pivot_columns(Ap[:2])[0] == 1
        Aq = A.copy()
        Aq[:, 1] *= 1.0 + scale
        assert pivot_columns(Aq[:2])[0] == 1
    # a real difference (above the tolerance) is not a tie
    Ar = A.copy()
    Ar[:, 4] *= 1.0 + 1e-6
    assert pivot_columns(Ar[:2])[0] == 4


@pytest.mark.parametrize("name", known_models())
def test_every_shipped_model_gets_its_committed_partition(name):
    robot = load_model(name)
    manifest = json.loads((project_root() / "generated" / name / "manifest.json").read_text())
    for h in robot.structure.hierarchies:
        piv, free, cond = basis_partition(robot, h)
        assert manifest["basis_partition"][h.name]["pivots"] == piv
        assert manifest["basis_partition"][h.name]["free"] == free
        assert sorted(piv + free) == list(range(robot.nv))
        assert len(piv) == robot.structure.rows_above_posture(h)
        assert np.isfinite(cond) and cond < 1e4
