"""The hierarchy of the generated core against the paper's formulas evaluated with NumPy.

The reference uses Pinocchio's M and Jacobians and an SVD null-space basis, independent of the
core's Cholesky-based code and of its column-partition basis. Tolerance 1e-9: the quantities are
O(1) (projectors) or scaled to the largest entry (Λ), and the conditioning of J M⁻¹ Jᵀ at these
stances (< 1e5) bounds the amplification of round-off well below that.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import scipy.linalg as sla

from hierbal_codegen.model_values import stacked_jacobians

TOL = 1e-9
VARIANTS = ("int-over-com", "com-over-int")


def levels(robot, q, variant):
    """M and the row blocks of the hierarchy ``variant`` at ``q`` (Pinocchio): the contacts, each
    level's task rows (inside a level in declaration order), the posture ``[0 I]``."""
    m, d = robot.model, robot.model.createData()
    st = robot.structure
    h = st.hierarchy(variant)
    J_bal, J_t = stacked_jacobians(robot, q)
    J_pose = np.hstack([np.zeros((robot.nv - 6, 6)), np.eye(robot.nv - 6)])
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    Ls = [J_bal] + [
        np.vstack([J_t[t] for t in sorted(lvl, key=st.task_index)]) for lvl in h.levels[:-1]
    ]
    return M, Ls + [J_pose]


def stance_samples(robot, n=12, seed=3):
    rng = np.random.default_rng(seed)
    out = [robot.q0]
    for _ in range(n - 1):
        out.append(pin.integrate(robot.model, robot.q0, 0.15 * rng.normal(size=robot.nv)))
    return out


@pytest.mark.parametrize("variant", VARIANTS)
def test_projectors(robot, lib, variant):
    for q in stance_samples(robot):
        M, Ls = levels(robot, q, variant)
        Mi = np.linalg.inv(M)
        H = {k: np.array(v) for k, v in lib.hierarchy(q, variant).items()}
        for i, key in ((i, f"N{i}") for i in range(2, len(Ls) + 1)):
            N = H[key]
            assert np.abs(N @ N - N).max() < TOL, f"{key} not idempotent ({variant})"
            for j in range(i - 1):
                assert np.abs(Ls[j] @ Mi @ N).max() < TOL, f"J_{j + 1} M^-1 {key} != 0 ({variant})"
            A = np.vstack(Ls[: i - 1])
            N_ref = np.eye(robot.nv) - A.T @ np.linalg.solve(A @ Mi @ A.T, A @ Mi)  # eq. (3)
            assert np.abs(N - N_ref).max() < TOL, f"{key} differs from eq. (3) ({variant})"


@pytest.mark.parametrize("variant", VARIANTS)
def test_bases_jbar_lambda(robot, lib, variant):
    nv = robot.nv
    for q in stance_samples(robot, n=6):
        M, Ls = levels(robot, q, variant)
        Mi = np.linalg.inv(M)
        H = {k: np.array(v) for k, v in lib.hierarchy(q, variant).items()}
        r = len(Ls)
        n_aug = sum(L.shape[0] for L in Ls[:-1])
        sizes = [L.shape[0] for L in Ls[:-1]] + [nv - n_aug]
        starts = np.cumsum([0] + sizes)
        Z = H["Z"]
        # Z_1, eq. (22)
        Z1 = np.linalg.solve(Ls[0] @ Mi @ Ls[0].T, Ls[0] @ Mi)
        assert np.abs(Z[: sizes[0]] - Z1).max() < TOL
        # Z_i for 1 < i < r with an SVD basis Y of null(J_{i-1}^aug) (paper's form) == basis free
        for i in range(1, r - 1):
            A = np.vstack(Ls[:i])
            Y = sla.null_space(A).T
            Zi_paper = Ls[i] @ Y.T @ np.linalg.solve(Y @ M @ Y.T, Y)
            Zi = Z[starts[i] : starts[i + 1]]
            scale = max(1.0, np.abs(Zi_paper).max())
            assert np.abs(Zi - Zi_paper).max() / scale < TOL, f"Z_{i + 1} != J M^-1 N ({variant})"
        # Z_r spans null(J_aug) with full row rank
        Zr = Z[n_aug:]
        A = np.vstack(Ls[:-1])
        assert np.abs(A @ Zr.T).max() < TOL
        assert np.linalg.matrix_rank(Zr) == nv - n_aug
        # Jbar invertible, Λ block diagonal (eq. 8)
        Jb, Lam = H["Jbar"], H["Lambda"]
        assert np.linalg.cond(Jb) < 1e8
        off = Lam.copy()
        for a, b in zip(starts[:-1], starts[1:]):
            off[a:b, a:b] = 0.0
        assert np.abs(off).max() / np.abs(Lam).max() < TOL, "Lambda not block diagonal"
        assert np.abs(Lam - Lam.T).max() / np.abs(Lam).max() < TOL
        # Force mapping Jbar^-T (J_r^aug)^T block upper triangular (eq. 8)
        T = np.linalg.solve(Jb.T, np.vstack(Ls).T)
        col_sizes = [L.shape[0] for L in Ls]
        cstarts = np.cumsum([0] + col_sizes)
        for bi in range(r):
            for bj in range(bi):
                blk = T[starts[bi] : starts[bi + 1], cstarts[bj] : cstarts[bj + 1]]
                assert np.abs(blk).max() / np.abs(T).max() < TOL, (
                    f"block ({bi + 1},{bj + 1}) of eq. (8)"
                )


def test_hro_has_no_projectors(lib, robot):
    from hierbal_cli.errors import ControllerError

    with pytest.raises(ControllerError):
        lib.hierarchy(robot.q0, "hro")
    with pytest.raises(
        ControllerError,
        match="unknown hierarchy 'bottom-up': this model declares int-over-com, com-over-int, hro",
    ):
        lib.hierarchy(robot.q0, "bottom-up")


def test_casadi_external_api(robot, lib):
    """The library is callable through CasADi's standard API, without hierbal's runtime."""
    import casadi as ca

    path = str(lib.lib_path)
    f_M = ca.external("talos_mass_matrix", path)
    assert np.allclose(np.array(f_M(robot.q0)), np.array(lib.mass_matrix(robot.q0)), atol=1e-12)
    f_N = ca.external("talos_projectors_int_over_com", path)
    N2, N3, N4 = (np.array(x) for x in f_N(robot.q0))
    H = lib.hierarchy(robot.q0, "int_over_com")
    for name, N in (("N2", N2), ("N3", N3), ("N4", N4)):
        assert np.allclose(N, H[name], atol=1e-12), name
    f_L = ca.external("talos_lambda_com_over_int", path)
    Lam = np.array(f_L(robot.q0))
    assert np.allclose(Lam, lib.hierarchy(robot.q0, "com_over_int")["Lambda"], atol=1e-9)
