"""Sparse symmetric positive definite solvers, factored once and reused.

The warp (Eq. 3) and the blending weights (Eq. 5) solve a few right-hand
sides per factorization, so they use :class:`SPDSolver`; the transfer solves
hundreds at once and keeps cholespy's Cholesky in :mod:`.transfer`.

Which factorization, by measurement on the warp's L^T L + W (the monster's
surface, 60 markers; this 2-core machine, one run each):

==========  ========  ====================  ===================
unknowns    SuperLU   MKL PARDISO (mtype 2)  residual (both)
==========  ========  ====================  ===================
42,118      1.50 s    2.39 s                1.9e-10, 1.4e-10
499,944     55.2 s    13.1 s                7.7e-9, 5.8e-9
==========  ========  ====================  ===================

so systems from :data:`PARDISO_FROM` unknowns up go to PARDISO (through
pypardiso, where MKL is installed: x86_64), smaller ones and every system
where MKL is missing to SuperLU. cholespy took 42 s on the large one.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.kernels.errors import InvalidInput

# Unknowns from which PARDISO factors faster than SuperLU (between the two sizes
# of the module's table; 169k unknowns measured 3.7 s against 5.4 s).
PARDISO_FROM = 100_000
# PARDISO's matrix type for real symmetric positive definite: a Cholesky
# factorization of the upper triangle.
PARDISO_SPD = 2


class SPDSolver:
    """Factor of a sparse symmetric positive definite matrix, for a few right-hand sides.

    SuperLU in symmetric mode (minimum-degree ordering on A^T + A, no
    pivoting): on these meshes' systems it factors twice as fast as cholespy's
    Cholesky (Elephant face graph 0.20 s against 0.42 s, the warp's L^T L
    0.44 s against 0.68 s) and solves a few right-hand sides about as fast.
    The transfer, which solves hundreds at once, uses cholespy instead. Never
    use SuperLU's default mode on such systems: its partial pivoting destroys
    the sparsity and one factorization takes minutes. From
    :data:`PARDISO_FROM` unknowns up, MKL PARDISO's Cholesky where MKL is
    installed (four times faster at a million triangles, see the module).

    Parameters
    ----------
    matrix : (n, n) scipy.sparse matrix, symmetric positive definite

    Raises
    ------
    InvalidInput
        the matrix is singular (an unconstrained system).

    Attributes
    ----------
    factored : int, class attribute: how many matrices this process has factored,
        so that a test can tell a reused factorization from a new one
    backend : str, "pardiso" or "superlu"
    """

    factored = 0

    def __init__(self, matrix: sp.spmatrix) -> None:
        SPDSolver.factored += 1
        self.n = int(matrix.shape[0])
        pardiso = pardiso_solver_class() if self.n >= PARDISO_FROM else None
        if pardiso is not None:
            self.backend = "pardiso"
            self._factor = _PardisoCholesky(pardiso, matrix)
        else:
            self.backend = "superlu"
            self._factor = _superlu(matrix)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """Solution x of A x = rhs.

        Parameters
        ----------
        rhs : (n,) or (n, c) float array

        Returns
        -------
        float64 array, same shape as ``rhs``
        """
        return self._factor.solve(np.asarray(rhs, dtype=np.float64))


@functools.cache
def pardiso_solver_class() -> type | None:
    """pypardiso's solver class, or None where pypardiso or MKL is not installed."""
    try:
        from pypardiso import PyPardisoSolver

        PyPardisoSolver()  # finds and loads MKL's runtime library
    except (ImportError, OSError):
        return None
    return PyPardisoSolver


def _superlu(matrix: sp.spmatrix):
    from scipy.sparse.linalg import splu

    try:
        return splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A",
                    diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as error:
        raise InvalidInput(f"sparse system of size {matrix.shape[0]} cannot be factored: "
                           f"{error}") from None


class _PardisoCholesky:
    """PARDISO's Cholesky of the upper triangle, factored at construction."""

    def __init__(self, solver_class: type, matrix: sp.spmatrix) -> None:
        from pypardiso.pardiso_wrapper import PyPardisoError

        self._error = PyPardisoError
        self._solver = solver_class(mtype=PARDISO_SPD)
        self._upper = sp.triu(matrix, format="csr")
        self._upper.sort_indices()
        try:
            self._solver.factorize(self._upper)
        except (PyPardisoError, ValueError) as error:
            raise InvalidInput(f"sparse system of size {matrix.shape[0]} cannot be factored "
                               f"(PARDISO: {error})") from None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        try:
            return self._solver.solve(self._upper, rhs)
        except self._error as error:
            raise InvalidInput(f"sparse system of size {self._upper.shape[0]} cannot be "
                               f"solved (PARDISO: {error})") from None

    def __del__(self) -> None:
        # PARDISO keeps its factor in MKL's memory, not in Python's: release it.
        self._solver.free_memory(everything=True)
