"""Sparse symmetric positive definite solvers, factored once and reused.

The warp (Eq. 3) and the blending weights (Eq. 5) solve a few right-hand
sides per factorization, so they use :class:`SPDSolver`; the transfer solves
hundreds at once and uses :class:`BatchCholesky`.

Which factorization, by measurement on the warp's L^T L + W (the monster's
surface, 60 markers; this 2-core machine, one run each):

==========  ========  ====================  ===================
unknowns    SuperLU   MKL PARDISO (mtype 2)  residual (both)
==========  ========  ====================  ===================
42,118      1.50 s    2.39 s                1.9e-10, 1.4e-10
499,944     55.2 s    13.1 s                7.7e-9, 5.8e-9
==========  ========  ====================  ===================

so systems from :data:`PARDISO_FROM` unknowns up go to PARDISO (through
pypardiso, where MKL is installed: x86_64), smaller ones, every system
where MKL is missing and any system PARDISO refuses to SuperLU. cholespy
took 42 s on the large one.

:class:`DiagonalShifts` serves systems that differ only in their diagonal
(the warp's surface fit), building the pattern they share once.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import sys
import threading

import numpy as np
import scipy.sparse as sp

from animsynth.nodes.kernels.errors import InvalidInput
from animsynth.nodes.kernels.parallel import available_cores

# Unknowns from which PARDISO factors faster than SuperLU (between the two sizes
# of the module's table; 169k unknowns measured 3.7 s against 5.4 s).
PARDISO_FROM = 100_000
# PARDISO's matrix type for real symmetric positive definite: a Cholesky
# factorization of the upper triangle.
PARDISO_SPD = 2
# PARDISO's iparm, by MKL's 0-based numbers: 0 -> 1 uses these instead of every
# default; 1 -> 3 orders by METIS's nested dissection on every core (the analysis of
# the warp's system at a million triangles in 2.3 s instead of 3.5 s sequentially,
# the same factor to the bit, with one thread or two, run after run); 23 -> 1 factors
# in two levels. Measured on that system: its triangular solves of 3 right-hand
# sides take 0.19 s instead of 0.7-1.0 s, thirteen solves a warp; the numeric
# factorization is as fast (1.2-1.5 s) and the analysis, done twice, about 1 s
# slower. The other entries stay 0, their defaults for this matrix type.
PARDISO_SETTINGS = {0: 1, 1: 3, 23: 1}


class SPDSolver:
    """Factor of a sparse symmetric positive definite matrix, for a few right-hand sides.

    SuperLU in symmetric mode (minimum-degree ordering on A^T + A, no
    pivoting): on these meshes' systems it factors twice as fast as cholespy's
    Cholesky (Elephant face graph 0.20 s against 0.42 s, the warp's L^T L
    0.44 s against 0.68 s) and solves a few right-hand sides about as fast.
    The transfer, which solves hundreds at once, uses :class:`BatchCholesky`. Never
    use SuperLU's default mode on such systems: its partial pivoting destroys
    the sparsity and one factorization takes minutes. From
    :data:`PARDISO_FROM` unknowns up, MKL PARDISO's Cholesky where MKL is
    installed (four times faster at a million triangles, see the module).

    Parameters
    ----------
    matrix : (n, n) scipy.sparse matrix, symmetric positive definite
    upper : its upper triangle, as for :meth:`refactor`

    Raises
    ------
    InvalidInput
        the matrix is singular (an unconstrained system).

    Attributes
    ----------
    factored : int, class attribute: how many matrices this process has factored,
        so that a test can tell a reused factorization from a new one
    backend : str, "pardiso" or "superlu": the one of the last factorization. A
        matrix PARDISO refuses goes to SuperLU; the next is offered to PARDISO again.
    """

    factored = 0

    def __init__(self, matrix: sp.spmatrix, upper: sp.csr_matrix | None = None) -> None:
        self.n = int(matrix.shape[0])
        pardiso = pardiso_solver_class() if self.n >= PARDISO_FROM else None
        self._pardiso = None if pardiso is None else _PardisoCholesky(pardiso)
        self.refactor(matrix, upper)

    def refactor(self, matrix: sp.spmatrix, upper: sp.csr_matrix | None = None) -> None:
        """Factor another matrix of the same size in place of this one.

        PARDISO reuses its analysis (the fill-reducing ordering, 60% of a
        factorization at a million triangles) when the matrix has the sparsity
        pattern of the one before, as the warp's fit steps do.

        Parameters
        ----------
        matrix : (n, n) scipy.sparse matrix, symmetric positive definite
        upper : (n, n) scipy.sparse.csr_matrix, the upper triangle of ``matrix``
            with sorted indices, where the caller has it (:class:`DiagonalShifts`);
            by default taken from ``matrix``
        """
        SPDSolver.factored += 1
        if self._pardiso is not None:
            try:
                self._pardiso.factor(_sorted_upper(matrix) if upper is None else upper)
                self._factor, self.backend = self._pardiso, "pardiso"
                return
            except InvalidInput:
                # PARDISO's Cholesky takes pivots that are tiny against the matrix's
                # largest entries for zero (error -4): the Elephant's surface-fit system
                # with closeness 1, condition about 1e12, with every iparm setting
                # tried. SuperLU factors it; at a million triangles it is four times
                # slower, not wrong. A singular system fails in SuperLU as well.
                pass
        self._factor, self.backend = _superlu(matrix), "superlu"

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
    if "PYPARDISO_MKL_RT" not in os.environ:
        # MKL's wheel puts its runtime in the environment's lib folder. pypardiso looks
        # there last, after ldconfig and a search of every file of the environment
        # (0.75 s here, 1.3 s on a loaded machine); the variable is pypardiso's own.
        for path in sorted(glob.glob(os.path.join(sys.prefix, "lib", "libmkl_rt.so*")), key=len):
            try:
                ctypes.CDLL(path)
            except OSError:
                continue
            os.environ["PYPARDISO_MKL_RT"] = path
            break
    try:
        from pypardiso import PyPardisoSolver

        found = PyPardisoSolver()  # finds and loads MKL's runtime library
    except (ImportError, OSError):
        return None
    # Without this, every solver searches for the library again.
    os.environ.setdefault("PYPARDISO_MKL_RT", found.libmkl._name)
    # Factors then come from malloc instead of MKL's own pool, which maps each one
    # afresh; where malloc keeps freed memory, a new factor reuses an old one's pages
    # (a million-triangle warp: 166k page faults -> 7k, 8.7 s -> 2.3 s in the kernel).
    found.libmkl.mkl_disable_fast_mm()
    return PyPardisoSolver


class DiagonalShifts:
    """Factors of M + diag(d): one sparse symmetric M, one diagonal d after another.

    The warp's least squares meshes (Eq. 4) change only the diagonal of their
    normal equations, the weights of their constraints. The sum with a
    diagonal, the upper triangle PARDISO reads and its sorting are the same
    work for every d; here they are done once, for M's pattern with every
    diagonal entry stored, and a new d is a copy of M's values with d added at
    known places (0.07 s instead of 0.9 s at a million triangles, eleven times
    over in the surface fit). The entries are the sum's exactly, so the
    factors are those of :class:`SPDSolver` given M + diag(d).

    Parameters
    ----------
    matrix : (n, n) scipy.sparse matrix, symmetric; M + diag(d) must be
        positive definite for the diagonals given to :meth:`factor`
    """

    def __init__(self, matrix: sp.spmatrix) -> None:
        base = sp.csr_matrix(matrix)
        n = base.shape[0]
        # Adding the identity stores every diagonal entry; its values are then set back.
        self._matrix = (base + sp.identity(n, format="csr")).tocsr()
        self._matrix.sort_indices()
        rows = np.repeat(np.arange(n), np.diff(self._matrix.indptr))
        self._diagonal_at = np.flatnonzero(self._matrix.indices == rows)
        self._matrix.data[self._diagonal_at] = base.diagonal()
        upper = self._matrix.indices >= rows
        self._upper_at = np.flatnonzero(upper)
        self._upper_indptr = np.concatenate([[0], np.cumsum(np.bincount(rows[upper], minlength=n))])
        self._upper_indices = self._matrix.indices[upper]
        self.solver: SPDSolver | None = None

    def factor(self, diagonal: np.ndarray) -> SPDSolver:
        """The solver of M + diag(``diagonal``) ((n,) float array), reusing the one before.

        Raises
        ------
        InvalidInput
            the matrix is singular.
        """
        values = self._matrix.data.copy()
        values[self._diagonal_at] += diagonal
        shape = self._matrix.shape
        matrix = sp.csr_matrix((values, self._matrix.indices, self._matrix.indptr), shape)
        upper = sp.csr_matrix((values[self._upper_at], self._upper_indices, self._upper_indptr),
                              shape)
        if self.solver is None:
            self.solver = SPDSolver(matrix, upper)
        else:
            self.solver.refactor(matrix, upper)
        return self.solver


def _sorted_upper(matrix: sp.spmatrix) -> sp.csr_matrix:
    upper = sp.triu(matrix, format="csr")
    upper.sort_indices()
    return upper


def _superlu(matrix: sp.spmatrix):
    from scipy.sparse.linalg import splu

    try:
        return splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A",
                    diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as error:
        raise InvalidInput(f"sparse system of size {matrix.shape[0]} cannot be factored: "
                           f"{error}") from None


class _PardisoCholesky:
    """PARDISO's Cholesky of the upper triangle, by its phases.

    MKL's ``pardiso`` is called through the entry point pypardiso loads (its
    ``_mkl_pardiso``, ``pt`` and ``iparm``, pinned by the dependency's
    version), not through pypardiso's ``solve``: that compares the matrix
    with the factored one at every call and cannot keep an analysis for a
    new matrix, and its ``_call_pardiso`` makes 1-based indices and a C-ordered
    copy of the solution at every call (8 ms of a 21 ms solve of 48
    right-hand sides at Elephant size). The indices are made here once per
    pattern. A call releases the GIL (ctypes) while MKL works on its own
    threads; a lock keeps two threads from using one factor at once.
    """

    ANALYSIS, NUMERIC, SOLVE, RELEASE = 11, 22, 33, -1

    def __init__(self, solver_class: type) -> None:
        from pypardiso.pardiso_wrapper import PyPardisoError

        self._error_class = PyPardisoError
        self._errors = (PyPardisoError, ValueError)
        self._solver = solver_class(mtype=PARDISO_SPD)
        for index, value in PARDISO_SETTINGS.items():
            self._solver.iparm[index] = value
        self._upper = None
        self._one_based: tuple[np.ndarray, np.ndarray] | None = None
        self._lock = threading.Lock()

    def factor(self, upper: sp.csr_matrix) -> None:
        """Factor the matrix of this upper triangle (CSR, sorted indices)."""
        same_pattern = (self._upper is not None and np.array_equal(upper.indptr, self._upper.indptr)
                        and np.array_equal(upper.indices, self._upper.indices))
        phases = (self.NUMERIC,) if same_pattern else (self.ANALYSIS, self.NUMERIC)
        self._upper = upper
        try:
            self._solver._check_A(upper)  # empty rows, index order, dtype
            if not same_pattern:
                self._one_based = ((upper.indptr + 1).astype(np.int32),
                                   (upper.indices + 1).astype(np.int32))
            for phase in phases:
                self._call(phase, np.zeros((upper.shape[0], 1), order="F"))
        except self._errors as error:
            self._upper = None  # the next matrix is analysed afresh
            raise InvalidInput(f"sparse system of size {upper.shape[0]} cannot be factored "
                               f"(PARDISO: {error})") from None

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A^-1 rhs, (n,) or (n, r) -> the same shape, C-ordered."""
        return np.ascontiguousarray(self.solve_columns(np.asfortranarray(rhs)))

    def solve_columns(self, columns: np.ndarray) -> np.ndarray:
        """A^-1 columns for a Fortran-ordered (n,) or (n, r) float64 array; so ordered."""
        try:
            return self._call(self.SOLVE, columns)
        except self._errors as error:
            raise InvalidInput(f"sparse system of size {self._upper.shape[0]} cannot be "
                               f"solved (PARDISO: {error})") from None

    def _call(self, phase: int, rhs: np.ndarray) -> np.ndarray:
        """One call of ``pardiso`` on the factored matrix; ``rhs`` Fortran-ordered."""
        upper, (rows, columns) = self._upper, self._one_based
        solution = np.empty_like(rhs)
        self._pardiso(phase, upper.shape[0], upper.data, rows, columns, rhs, solution)
        return solution

    def _pardiso(self, phase: int, n: int, values: np.ndarray, rows: np.ndarray,
                 columns: np.ndarray, rhs: np.ndarray, solution: np.ndarray) -> None:
        solver, error = self._solver, ctypes.c_int32(0)

        def pointer(array: np.ndarray, kind: type = ctypes.c_int32) -> ctypes.pointer:
            return array.ctypes.data_as(ctypes.POINTER(kind))

        def integer(value: int) -> ctypes.pointer:
            return ctypes.byref(ctypes.c_int32(value))

        with self._lock:
            # As many threads whatever this process was given (Dask's workers get one), so
            # that a factor and its solutions are the same bits in every process here.
            before = solver.libmkl.MKL_Set_Num_Threads_Local(available_cores())
            try:
                solver._mkl_pardiso(
                    pointer(solver.pt, solver._pt_type[0]), integer(1), integer(1),  # one matrix
                    integer(solver.mtype), integer(phase), integer(n),
                    pointer(values, ctypes.c_double), pointer(rows), pointer(columns),
                    pointer(solver.perm), integer(1 if rhs.ndim == 1 else rhs.shape[1]),
                    pointer(solver.iparm), integer(0),  # no messages
                    pointer(rhs, ctypes.c_double), pointer(solution, ctypes.c_double),
                    ctypes.byref(error))
            finally:
                solver.libmkl.MKL_Set_Num_Threads_Local(before)
        if error.value != 0:
            raise self._error_class(error.value)

    def __del__(self) -> None:
        # PARDISO keeps its factor in MKL's memory, not in Python's: release it. After a
        # failed two-level factorization PARDISO reports an error here (-2), and at the
        # interpreter's exit modules may be gone; either would only reach the user as
        # an "exception ignored" trace.
        try:
            empty = np.zeros(0)
            none = np.zeros(1, dtype=np.int32)
            self._pardiso(self.RELEASE, 0, empty, none, none, empty, empty)
        except Exception:
            pass


class BatchCholesky:
    """Cholesky factor of a sparse symmetric positive definite matrix, for solving many
    right-hand sides at once.

    The transfer (Eq. 6) solves three right-hand sides a frame, 48 frames
    and more at a time. MKL PARDISO's triangular solves run on every core
    and release the GIL; cholespy's run on one and hold it. On the
    Elephant's transfer system (42,318 unknowns, this 2-core machine,
    medians of 15): 48 right-hand sides in 21 ms against cholespy's 43 ms,
    the three of one frame in 3.1 ms against 2.8 ms, one factorization in
    0.14 s against 0.23 s. cholespy factors where MKL is missing and any
    matrix PARDISO refuses (see :meth:`SPDSolver.refactor`).

    Parameters
    ----------
    matrix : (n, n) scipy.sparse matrix, symmetric positive definite

    Attributes
    ----------
    backend : str, "pardiso" or "cholespy"
    """

    def __init__(self, matrix: sp.spmatrix) -> None:
        self.n = int(matrix.shape[0])
        solver_class = pardiso_solver_class()
        if solver_class is not None:
            pardiso = _PardisoCholesky(solver_class)
            try:
                pardiso.factor(_sorted_upper(matrix))
                self._factor, self.backend = pardiso, "pardiso"
                return
            except InvalidInput:
                pass  # refused: cholespy factors it below
        from cholespy import CholeskySolverD, MatrixType

        system = sp.csc_matrix(matrix).sorted_indices()  # cholespy reads unsorted ones wrong
        self._factor = CholeskySolverD(self.n, system.indptr.astype(np.int32),
                                       system.indices.astype(np.int32), system.data,
                                       MatrixType.CSC)
        self.backend = "cholespy"

    def solve_rows(self, rows: np.ndarray) -> np.ndarray:
        """Solutions x of A x = b for every row b of ``rows``.

        Parameters
        ----------
        rows : (r, n) float array, one right-hand side a row

        Returns
        -------
        (r, n) float64 array; C-ordered with PARDISO (its columns are the rows)
        """
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if self.backend == "pardiso":
            return self._factor.solve_columns(rows.T).T
        columns = np.ascontiguousarray(rows.T)
        solution = np.empty_like(columns)
        self._factor.solve(columns, solution)
        return solution.T
