"""Direct (monolithic) solves: the yardstick for the progressive solvers.

:func:`solve_coo` solves a square system given as COO triplets with values per
frequency: equilibrated (rows, then columns, scaled to unit max-norm), then dense for
small systems (one LU per frequency, with LAPACK's 1-norm condition estimate from it),
sparse one frequency at a time beyond.  :mod:`.assembly_direct` assembles the systems it
solves, for chains and assemblies alike.  It shares no code with the recursions.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from .settings import OPTIONS

__all__ = ["solve_coo", "Triplets", "unit_max_scaling"]

#: Above this many unknowns the direct solver goes sparse, one frequency at a time.
DENSE_LIMIT = 600


class Triplets:
    """Blocks of a global matrix as COO triplets with frequency-dependent values.

    Parameters
    ----------
    nf : int
        Number of frequencies.
    """

    def __init__(self, nf: int) -> None:
        self.nf = nf
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []

    def add(self, r0: int, c0: int, block: np.ndarray | float, shape: tuple[int, int]) -> None:
        """Add ``block`` at row ``r0``, column ``c0``.

        Parameters
        ----------
        r0, c0 : int
            Position of the block's first entry.
        block : numpy.ndarray or float
            ``(nf, a, b)`` values, or a scalar: that multiple of the identity.
        shape : (int, int)
            ``(a, b)``; an empty block adds nothing.
        """
        a, b = shape
        if a == 0 or b == 0:
            return
        if np.isscalar(block):  # a multiple of the identity
            idx = np.arange(a)
            self.rows.append(r0 + idx)
            self.cols.append(c0 + idx)
            self.vals.append(np.full((self.nf, a), block, dtype=complex))
            return
        rr, cc = np.meshgrid(np.arange(a), np.arange(b), indexing="ij")
        self.rows.append(r0 + rr.ravel())
        self.cols.append(c0 + cc.ravel())
        self.vals.append(np.asarray(block).reshape(self.nf, a * b))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows (nnz,), cols (nnz,), values (nf, nnz))`` of every block added."""
        return np.concatenate(self.rows), np.concatenate(self.cols), np.hstack(self.vals)


def solve_coo(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Solve a square system given as COO triplets with values per frequency.

    The system is equilibrated (rows, then columns, to max-norm in [1/2, 1) by powers of
    two), then solved dense, one LU per frequency (on ``OPTIONS["workers"]`` threads),
    for up to :data:`DENSE_LIMIT` unknowns (again with the unknowns scaled to their size
    where the first rcond is below :data:`RESCALE_BELOW`), else sparse one frequency at
    a time.

    Parameters
    ----------
    rows, cols : numpy.ndarray
        ``(nnz,)`` indices; duplicates add.
    vals : numpy.ndarray
        ``(nf, nnz)`` complex values.
    b : numpy.ndarray
        ``(nf, N)`` right-hand side.

    Returns
    -------
    x : numpy.ndarray
        ``(nf, N)``.
    rcond : numpy.ndarray or None
        ``(nf,)`` the estimate of the reciprocal 1-norm condition number
        ``1 / (||A||_1 ||A^-1||_1)`` of the equilibrated matrix: LAPACK's (``?gecon``,
        from the LU) on the dense path, Hager and Higham's on the sparse one.
    """
    nf, N = b.shape
    # equilibrate: rows, then columns, to max-norm in [1/2, 1), by powers of two (exact)
    dr = _pow2_scale(_max_at(np.abs(vals), rows, nf, N))
    vals = vals * dr[:, rows]
    dc = _pow2_scale(_max_at(np.abs(vals), cols, nf, N))
    vals = vals * dc[:, cols]
    b = b * dr
    if N <= DENSE_LIMIT:
        pattern = _Pattern(rows, cols, N, vals)
        y = np.empty((nf, N), dtype=complex)
        rcond = np.empty(nf)
        # a chunk of frequencies at a time (the dense (chunk, N, N) stack stays small),
        # the chunks on OPTIONS["workers"] threads: LAPACK releases the GIL, and each
        # frequency is factored alone on one BLAS thread, so bit for bit as serially
        workers = max(1, min(OPTIONS["workers"], nf))
        most = max(1, int(DENSE_CHUNK_BYTES // (16 * N * N)))
        chunks = workers * -(-nf // (workers * most))  # a multiple of the workers
        step = -(-nf // chunks)
        slices = [slice(lo, min(nf, lo + step)) for lo in range(0, nf, step)]

        def run(sl: slice) -> None:
            y[sl], rcond[sl] = _dense(pattern.dense_t(sl), b[sl], pattern.norm1(sl))

        with _one_blas_thread():
            if workers == 1 or len(slices) == 1:
                for sl in slices:
                    run(sl)
            else:
                list(_pool(min(workers, len(slices))).map(run, slices))
        low = np.nonzero(rcond < RESCALE_BELOW)[0]
        if low.size:
            _rescaled(pattern.dense_t(low).transpose(0, 2, 1), b[low], y, rcond, low)
    else:
        y, rcond = _sparse_solves(rows, cols, vals, b, N)
    x = y * dc
    return x, rcond


#: Below this rcond a dense solve is repeated with its columns scaled by the solution.
RESCALE_BELOW = 1e-8

#: Bytes of the dense matrices built at once by :func:`solve_coo` (a chunk of frequencies).
DENSE_CHUNK_BYTES = 16e6


class _Pattern:
    """The unique entries of a COO pattern, summed per frequency, and dense matrices.

    Parameters
    ----------
    rows, cols : numpy.ndarray
        ``(nnz,)`` indices; duplicates add.
    N : int
        Matrix size.
    vals : numpy.ndarray
        ``(nf, nnz)`` values.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, N: int, vals: np.ndarray) -> None:
        from scipy.sparse import csr_matrix

        key = rows.astype(np.int64) * N + cols
        self.key, inv = np.unique(key, return_inverse=True)
        self.N = N
        gather = csr_matrix((np.ones(key.size), (inv.ravel(), np.arange(key.size))),
                            shape=(self.key.size, key.size))
        self.data = np.ascontiguousarray((gather @ vals.T).T)  # (nf, nnz unique), summed
        self._cols = (self.key % N).astype(np.int64)
        self._key_t = self._cols * N + self.key // N  # where A[i, j] is in A^T, C order

    def dense_t(self, idx) -> np.ndarray:
        """``A^T`` at frequencies ``idx`` (slice or indices), ``(m, N, N)`` C-contiguous:
        each ``[f].T`` is ``A`` in Fortran order, as LAPACK takes it (no copy)."""
        data = self.data[idx]
        At = np.zeros((data.shape[0], self.N * self.N), dtype=complex)
        At[:, self._key_t] = data
        return At.reshape(-1, self.N, self.N)

    def norm1(self, idx) -> np.ndarray:
        """``||A||_1`` (largest column sum of moduli) at frequencies ``idx``: ``(m,)``."""
        mag = np.abs(self.data[idx])
        return _max_or_sum_at(mag, self._cols, self.N, np.add).max(axis=1, initial=0.0)


def _dense(At: np.ndarray, b: np.ndarray, anorm: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """One LU per frequency: the solution ``(m, N)`` and LAPACK's rcond estimate ``(m,)``.

    ``zgetrf`` factors each matrix, ``zgecon`` estimates its reciprocal 1-norm condition
    number from the factors (Higham's estimator: a few O(N^2) triangular solves, so the
    estimate costs a fraction of the factorisation, where the SVD it replaces cost 6x
    the solve), ``zgetrs`` solves.  LAPACK has no batched form of these calls, so they
    run in a loop over frequency: at N = 96 the loop's call overhead is ~10 % of the
    factorisations.  Each ``A`` is factored in place, as the Fortran-ordered view of
    the C-ordered ``A^T`` it is given as (no copy).  It is ``A`` that is factored with
    partial (row) pivoting, not ``A^T``: the two solutions differ, and column pivoting
    of the equilibrated chain systems lost a decade (1.4e-12 against 1e-13 in the
    raft's powers).  The BLAS runs on one thread meanwhile (:func:`_one_blas_thread`).

    Parameters
    ----------
    At : numpy.ndarray
        ``(m, N, N)`` complex: the transposes ``A^T``; overwritten by the factors where
        C-contiguous complex.
    b : numpy.ndarray
        ``(m, N)``.
    anorm : numpy.ndarray, optional
        ``(m,)`` 1-norms of ``A`` (largest column sums of moduli), computed if not given.

    Raises
    ------
    numpy.linalg.LinAlgError
        An exactly singular matrix (a zero pivot), as ``numpy.linalg.solve``.
    """
    from scipy.linalg.lapack import zgecon, zgetrf, zgetrs

    At = np.ascontiguousarray(At, dtype=complex)
    m, N = b.shape
    if anorm is None:
        anorm = np.abs(At).sum(axis=2).max(axis=1, initial=0.0)
    y = np.empty((m, N), dtype=complex)
    rc = np.zeros(m)
    finite = np.isfinite(anorm)
    with _one_blas_thread():
        for f in range(m):
            lu, piv, info = zgetrf(At[f].T, overwrite_a=True)
            if info > 0 and finite[f]:
                raise np.linalg.LinAlgError("Singular matrix")
            if not finite[f]:  # non-finite data: no solution, rcond 0 (flagged)
                y[f] = np.nan
                continue
            rc[f] = zgecon(lu, anorm[f], norm="1")[0]
            y[f] = zgetrs(lu, piv, b[f])[0]
    return y, np.nan_to_num(rc, nan=0.0)


def _rescaled(A: np.ndarray, b: np.ndarray, y: np.ndarray, rcond: np.ndarray,
              idx: np.ndarray) -> None:
    """Solve again with the unknowns scaled to the size of the first solution.

    Forces and velocities of very different sizes (a stiff spring to ground carries
    1e16 N at 1 m/s) make the equilibrated matrix ill-conditioned, so that
    ``eps / rcond`` promises nothing although each unknown may be exact to its own size.
    Partial pivoting is invariant under a power-of-two column scaling ``A D``, and the
    error it leaves in ``D^-1 y`` is bounded by ``eps / rcond(A D)``: with ``D`` the size
    of each unknown (1 where it is zero, e.g. a grounded end's velocity) and the rows
    equilibrated again, that is the relative error of every unknown.  Where it is the
    better estimate, its solution and rcond replace the first ones (in place, at
    ``idx``); a truly near-singular system stays near-singular under any scaling.
    """
    with np.errstate(all="ignore"):
        mag = np.abs(y[idx])
        ok = np.all(np.isfinite(mag), axis=1)
        d = _pow2_scale(np.where(mag > 0, mag, 1.0))
        d = np.where(mag > 0, 1.0 / d, 1.0)  # ~ |y|, a power of two
        AD = A * d[:, None, :]
        r = _pow2_scale(np.max(np.abs(AD), axis=2))
        z, rc = _dense((AD * r[:, :, None]).transpose(0, 2, 1), b * r)
    better = ok & (rc > rcond[idx]) & np.all(np.isfinite(z), axis=1)
    y[idx[better]] = z[better] * d[better]
    rcond[idx[better]] = rc[better]


def unit_max_scaling(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, n: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale a batch of ``n x n`` triplet matrices, rows then columns, to unit max-norm.

    The exact scaling (not by powers of two, as :func:`solve_coo`'s) that the audit's
    refinement step and the assembly adjoint apply before their own solves.

    Parameters
    ----------
    rows, cols : numpy.ndarray
        Triplet indices, ``(nnz,)`` int; duplicates count by their largest modulus.
    vals : numpy.ndarray
        Values, ``(nb, nnz)`` complex, one row per matrix of the batch.
    n : int
        The matrices' size.

    Returns
    -------
    scaled, dr, dc : numpy.ndarray
        ``Dr A Dc``'s values ``(nb, nnz)`` and the diagonals ``dr``, ``dc``, ``(nb, n)``
        (an empty row or column is scaled by ``1 / tiny``).
    """
    tiny = np.finfo(float).tiny
    nb = vals.shape[0]
    dr = np.zeros((nb, n))
    np.maximum.at(dr.T, rows, np.abs(vals).T)
    dr = 1.0 / np.maximum(dr, tiny)
    scaled = vals * dr[:, rows]
    dc = np.zeros((nb, n))
    np.maximum.at(dc.T, cols, np.abs(scaled).T)
    dc = 1.0 / np.maximum(dc, tiny)
    return scaled * dc[:, cols], dr, dc


def _max_at(mag: np.ndarray, idx: np.ndarray, nf: int, N: int) -> np.ndarray:
    """Max of ``mag`` (nf, nnz) over the entries with the same ``idx``: (nf, N)."""
    return _max_or_sum_at(mag, idx, N, np.maximum)


def _max_or_sum_at(mag: np.ndarray, idx: np.ndarray, N: int, ufunc) -> np.ndarray:
    """``ufunc`` (np.maximum or np.add) of ``mag`` (nf, nnz) over the entries with the
    same ``idx``: (nf, N), 0 where no entry.  Sorted and reduced in one call per segment
    boundary (``ufunc.at`` is ~10x slower)."""
    out = np.zeros((mag.shape[0], N))
    if idx.size == 0:
        return out
    order = np.argsort(idx, kind="stable")
    s = idx[order]
    starts = np.flatnonzero(np.concatenate([[True], s[1:] != s[:-1]]))
    out[:, s[starts]] = ufunc.reduceat(mag[:, order], starts, axis=1)
    return out


_POOLS: dict = {}


def _pool(workers: int):
    """A thread pool of ``workers`` threads, made once per size and process (a forked
    child has none of its parent's threads)."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    key = (os.getpid(), workers)
    if key not in _POOLS:
        _POOLS[key] = ThreadPoolExecutor(workers, thread_name_prefix="vibropower-lu")
    return _POOLS[key]


_SET_THREADS: list = []
_BLAS_LOCK = threading.Lock()


class _BlasState:
    """Callers inside :func:`_one_blas_thread`, and the thread counts to restore."""

    depth = 0
    saved: list[int] = []


def _blas_set_threads() -> list:
    """``openblas_set_num_threads_local`` of every OpenBLAS loaded in this process
    (numpy's and scipy's are separate libraries), found once; [] where there is none."""
    if _SET_THREADS:
        return _SET_THREADS[0]
    found = []
    try:
        import ctypes

        import scipy.linalg.lapack  # noqa: F401  loads scipy's BLAS, the one used here

        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps
                            if "openblas" in line.rsplit("/", 1)[-1].lower()})
        for path in paths:
            fn = getattr(ctypes.CDLL(path), "openblas_set_num_threads_local", None)
            if fn is not None:
                fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
                found.append(fn)
    except (OSError, ImportError, AttributeError):  # not Linux, or not OpenBLAS
        found = []
    _SET_THREADS.append(found)
    return found


@contextmanager
def _one_blas_thread() -> Iterator[None]:
    """OpenBLAS on one thread meanwhile (restored after); a no-op for other BLAS.

    The per-frequency factorisations are small (N <= 600): OpenBLAS threads a
    ``zgetrf`` once ``N^2 >= 10^4``, and with the machine's cores busy its spinning
    threads made each call 2-40x slower (measured on 2 shared cores, N = 100..160: 0.11
    -> 1.1 s and 0.18 -> 6.5 s for the same 200 factorisations; the SVD this replaced,
    threaded at any size, 5-8x), never faster.  In the OpenBLAS builds of numpy and
    scipy (0.3.31) the setting holds for the whole process, so nested and concurrent
    uses share one count and the last to leave restores it.
    """
    fns = _blas_set_threads()
    with _BLAS_LOCK:
        if _BlasState.depth == 0:
            _BlasState.saved = [fn(1) for fn in fns]
        _BlasState.depth += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BlasState.depth -= 1
            if _BlasState.depth == 0:
                for fn, old in zip(fns, _BlasState.saved, strict=True):
                    fn(old)


def _pow2_scale(m: np.ndarray) -> np.ndarray:
    """``2**-e`` with ``m = f 2**e``, ``1/2 <= f < 1``: scales ``m`` into [1/2, 1) exactly.

    A zero (an empty row or column) or non-finite maximum is left unscaled.
    """
    _, e = np.frexp(np.where(np.isfinite(m) & (m > 0), m, 1.0))
    return np.ldexp(1.0, -np.clip(e, -1000, 1000))


def _sparse_solves(rows, cols, vals, b, N: int) -> tuple[np.ndarray, np.ndarray]:
    """One sparse LU per frequency on a pattern built once (duplicates summed): the
    solution ``(nf, N)`` and the reciprocal 1-norm condition estimate ``(nf,)``,
    ``1 / (||A||_1 est(||A^-1||_1))``, the inverse's norm by Hager and Higham's estimator
    (:func:`scipy.sparse.linalg.onenormest`) on solves with the LU, so that a
    near-singular system (an undamped resonance just off the grid) is flagged here as on
    the dense path.  An exactly singular frequency gives NaN and rcond 0 (flagged)."""
    from scipy.sparse import csc_matrix, csr_matrix
    from scipy.sparse.linalg import LinearOperator, onenormest, splu

    nf = b.shape[0]
    # the CSC pattern of the unique (row, col) pairs, and how the triplets sum into it
    key = cols.astype(np.int64) * N + rows
    uniq, inv = np.unique(key, return_inverse=True)
    gather = csr_matrix((np.ones(key.size), (inv, np.arange(key.size))),
                        shape=(uniq.size, key.size))
    data = np.ascontiguousarray((gather @ vals.T).T)  # (nf, nnz) values in CSC order
    indices = (uniq % N).astype(np.int32)
    indptr = np.searchsorted(uniq // N, np.arange(N + 1)).astype(np.int32)
    col_of = np.repeat(np.arange(N), np.diff(indptr))
    y = np.empty((nf, N), dtype=complex)
    rc = np.zeros(nf)
    for f in range(nf):  # reference path for long chains and loops: one LU per frequency
        A = csc_matrix((data[f], indices, indptr), shape=(N, N))
        try:
            lu = splu(A)
        except RuntimeError:  # exactly singular
            y[f] = np.nan
            continue
        y[f] = lu.solve(np.ascontiguousarray(b[f]))
        inverse = LinearOperator((N, N), dtype=complex, matvec=lu.solve,
                                 rmatvec=lambda x, lu=lu: lu.solve(x, trans="H"))
        norm_a = np.bincount(col_of, np.abs(data[f]), minlength=N).max(initial=0.0)
        with np.errstate(all="ignore"):
            rc[f] = 1.0 / (norm_a * onenormest(inverse, t=1))  # t = 1: as LAPACK's ?lacon
    return y, np.nan_to_num(rc, nan=0.0, posinf=0.0)
