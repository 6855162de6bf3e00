"""SPDSolver: the two factorizations agree, and either refuses what cannot be solved."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import scipy.sparse as sp

from animsynth.nodes.kernels import linalg
from animsynth.nodes.kernels.errors import InvalidInput

needs_pardiso = pytest.mark.skipif(linalg.pardiso_solver_class() is None,
                                   reason="MKL PARDISO not installed")


def grid_system(side: int, held: int) -> sp.csc_matrix:
    """L^T L + W of a side x side grid's graph Laplacian, ``held`` vertices pulled."""
    path = sp.diags([np.ones(side - 1), -2 * np.ones(side), np.ones(side - 1)], [-1, 0, 1])
    eye = sp.identity(side)
    laplacian = (sp.kron(path, eye) + sp.kron(eye, path)).tocsr()
    pull = np.zeros(side * side)
    pull[np.linspace(0, side * side - 1, held).astype(int)] = 100.0
    return (laplacian.T @ laplacian + sp.diags(pull)).tocsc()


@needs_pardiso
def test_pardiso_and_superlu_solve_the_same_system(monkeypatch):
    matrix = grid_system(40, 12)
    rhs = np.random.default_rng(1).normal(size=(matrix.shape[0], 3))
    superlu = linalg.SPDSolver(matrix)
    monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    pardiso = linalg.SPDSolver(matrix)
    assert (superlu.backend, pardiso.backend) == ("superlu", "pardiso")
    x = pardiso.solve(rhs)
    assert np.linalg.norm(matrix @ x - rhs) / np.linalg.norm(rhs) < 1e-9
    assert np.abs(x - superlu.solve(rhs)).max() < 1e-9 * np.abs(x).max()
    # One factor, many solves: a vector right-hand side too.
    assert np.allclose(pardiso.solve(rhs[:, 0]), x[:, 0], rtol=0, atol=1e-12 * np.abs(x).max())


@needs_pardiso
def test_refactoring_reuses_the_analysis_only_for_the_same_pattern(monkeypatch):
    monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    phases = []
    call = linalg._PardisoCholesky._call
    monkeypatch.setattr(linalg._PardisoCholesky, "_call",
                        lambda self, phase, rhs: phases.append(phase) or call(self, phase, rhs))
    first = grid_system(30, 8)
    solver = linalg.SPDSolver(first)
    rhs = np.random.default_rng(2).normal(size=(900, 3))
    # The warp's fit steps: the diagonal changes, the pattern stays.
    for matrix in (first + sp.diags(np.linspace(1, 50, 900)), grid_system(31, 8)[:900, :900]):
        phases.clear()
        solver.refactor(matrix)
        x = solver.solve(rhs)
        expected = linalg._superlu(matrix).solve(rhs)
        assert np.abs(x - expected).max() < 1e-9 * np.abs(expected).max()
        analysed = linalg._PardisoCholesky.ANALYSIS in phases
        assert analysed == (matrix.nnz != first.nnz)


@pytest.mark.parametrize("backend", ["superlu", pytest.param("pardiso", marks=needs_pardiso)])
@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_an_unconstrained_system_is_refused(monkeypatch, backend):
    import gc

    if backend == "pardiso":
        monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    # A vertex that no equation mentions: an empty row and column.
    singular = sp.block_diag([grid_system(12, 3), sp.csc_matrix((1, 1))], format="csc")
    with pytest.raises(InvalidInput, match="cannot be"):
        linalg.SPDSolver(singular).solve(np.ones(singular.shape[0]))
    gc.collect()  # the failed solver is released here, quietly (no "exception ignored")


def test_without_mkl_every_system_goes_to_superlu(monkeypatch):
    linalg.pardiso_solver_class.cache_clear()
    monkeypatch.setitem(sys.modules, "pypardiso", None)  # import fails
    try:
        assert linalg.pardiso_solver_class() is None
        monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
        matrix = grid_system(20, 5)
        solver = linalg.SPDSolver(matrix)
        assert solver.backend == "superlu"
        assert np.linalg.norm(matrix @ solver.solve(np.ones(400)) - 1) < 1e-8
    finally:
        linalg.pardiso_solver_class.cache_clear()


@pytest.mark.parametrize("backend", ["superlu", pytest.param("pardiso", marks=needs_pardiso)])
def test_diagonal_shifts_factor_the_same_matrices_as_their_sums(monkeypatch, backend):
    phases = []
    if backend == "pardiso":
        monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
        call = linalg._PardisoCholesky._call
        monkeypatch.setattr(linalg._PardisoCholesky, "_call",
                            lambda self, phase, rhs: phases.append(phase) or call(self, phase, rhs))
    # L^T L of a grid, with one vertex that no equation mentions (an empty row).
    base = sp.block_diag([grid_system(15, 0), sp.csr_matrix((1, 1))], format="csr")
    n = base.shape[0]
    shifts = linalg.DiagonalShifts(base)
    rhs = np.random.default_rng(3).normal(size=(n, 3))
    for seed in range(3):
        diagonal = np.random.default_rng(seed).uniform(0.5, 50.0, n)
        solver = shifts.factor(diagonal)
        assert solver.backend == backend and solver is shifts.solver
        expected = linalg._superlu(base + sp.diags(diagonal)).solve(rhs)
        assert np.abs(solver.solve(rhs) - expected).max() < 1e-9 * np.abs(expected).max()
    if backend == "superlu":  # the very matrix of the sum: the same factor, bit for bit
        assert np.array_equal(solver.solve(rhs), expected)
    else:  # one pattern: PARDISO analysed it once for the three factorizations
        assert phases.count(linalg._PardisoCholesky.ANALYSIS) == 1
        assert phases.count(linalg._PardisoCholesky.NUMERIC) == 3
    with pytest.raises(InvalidInput, match="cannot be"):
        diagonal[-1] = 0.0  # the empty row left unheld
        shifts.factor(diagonal).solve(rhs)


@needs_pardiso
def test_a_matrix_pardiso_refuses_goes_to_superlu_and_the_next_back_to_pardiso(monkeypatch):
    monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    factor = linalg._PardisoCholesky.factor
    refused = grid_system(20, 5)

    def refusing(self, upper):
        if upper.nnz == sp.triu(refused).nnz and np.allclose(upper.diagonal(), refused.diagonal()):
            raise InvalidInput("sparse system cannot be factored (PARDISO: error -4)")
        factor(self, upper)

    monkeypatch.setattr(linalg._PardisoCholesky, "factor", refusing)
    solver = linalg.SPDSolver(refused)
    assert solver.backend == "superlu"
    assert np.linalg.norm(refused @ solver.solve(np.ones(400)) - 1) < 1e-8
    accepted = refused + sp.identity(400)
    solver.refactor(accepted)
    assert solver.backend == "pardiso"
    assert np.linalg.norm(accepted @ solver.solve(np.ones(400)) - 1) < 1e-8


@pytest.mark.slow
@needs_pardiso
def test_the_elephants_ill_conditioned_fit_system_is_solved(monkeypatch):
    # L^T L + I of Sumner's elephant (condition about 1e12), the surface fit's first
    # step: PARDISO refuses it (error -4), SuperLU solves it.
    from pathlib import Path

    from animsynth.nodes.kernels.mesh import bounding_box_diagonal
    from animsynth.nodes.kernels.warp import mean_value_laplacian

    path = Path(__file__).resolve().parents[2] / "shared" / "data" / "gallop" / "elephant-gallop.npz"
    if not path.is_file():
        pytest.skip("the shared data are not beside the checkout")
    elephant = np.load(path)
    vertices, faces = elephant["reference"], elephant["faces"]
    laplacian = mean_value_laplacian(vertices / bounding_box_diagonal(vertices), faces)
    monkeypatch.setattr(linalg, "PARDISO_FROM", 0)
    matrix = (laplacian.T @ laplacian + sp.identity(len(vertices))).tocsc()
    solver = linalg.SPDSolver(matrix)
    rhs = np.random.default_rng(4).normal(size=len(vertices))
    assert np.linalg.norm(matrix @ solver.solve(rhs) - rhs) / np.linalg.norm(rhs) < 1e-6


def test_batch_cholesky_solves_every_row_with_either_factor(monkeypatch):
    matrix = grid_system(30, 9)
    rows = np.random.default_rng(5).normal(size=(7, matrix.shape[0]))
    expected = linalg._superlu(matrix).solve(rows.T).T
    solvers = [linalg.BatchCholesky(matrix)]
    monkeypatch.setattr(linalg, "pardiso_solver_class", lambda: None)  # no MKL
    solvers.append(linalg.BatchCholesky(matrix))
    assert solvers[-1].backend == "cholespy"
    for solver in solvers:
        x = solver.solve_rows(rows)
        assert x.shape == rows.shape
        assert np.abs(x - expected).max() < 1e-9 * np.abs(expected).max()


@needs_pardiso
@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_batch_cholesky_uses_pardiso_and_cholespy_where_it_refuses(monkeypatch):
    import gc

    matrix = grid_system(20, 5)
    assert linalg.BatchCholesky(matrix).backend == "pardiso"

    def refusing(self, upper):
        raise InvalidInput("sparse system cannot be factored (PARDISO: error -4)")

    monkeypatch.setattr(linalg._PardisoCholesky, "factor", refusing)
    solver = linalg.BatchCholesky(matrix)
    assert solver.backend == "cholespy"
    assert np.linalg.norm(matrix @ solver.solve_rows(np.ones((1, 400)))[0] - 1) < 1e-8
    gc.collect()  # the refused PARDISO solver is released quietly
