"""Sparse symmetric positive definite solvers, factored once and reused.

The warp (Eq. 3) and the blending weights (Eq. 5) solve a few right-hand
sides per factorization, so they use :class:`SPDSolver`; the transfer solves
hundreds at once and keeps cholespy's Cholesky in :mod:`.transfer`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.kernels.errors import InvalidInput


class SPDSolver:
    """Factor of a sparse symmetric positive definite matrix, for a few right-hand sides.

    SuperLU in symmetric mode (minimum-degree ordering on A^T + A, no
    pivoting): on these meshes' systems it factors twice as fast as cholespy's
    Cholesky (Elephant face graph 0.20 s against 0.42 s, the warp's L^T L
    0.44 s against 0.68 s) and solves a few right-hand sides about as fast.
    The transfer, which solves hundreds at once, uses cholespy instead. Never
    use SuperLU's default mode on such systems: its partial pivoting destroys
    the sparsity and one factorization takes minutes.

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
    """

    factored = 0

    def __init__(self, matrix: sp.spmatrix) -> None:
        from scipy.sparse.linalg import splu

        SPDSolver.factored += 1
        self.n = int(matrix.shape[0])
        try:
            self._factor = splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A",
                                diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        except RuntimeError as error:
            raise InvalidInput(f"sparse system of size {self.n} cannot be factored: {error}") from None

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
