"""Batched small-matrix kernels with frequency as the last, contiguous axis.

LAPACK (``np.linalg.solve``) pays a fixed overhead of a few microseconds per matrix, which
dominates for the small interface sizes of most chains (r <= ~8).  These kernels instead
hold a stack of matrices as ``(rows, cols, nf)`` arrays, so every elimination step is one
vectorised numpy operation over all frequencies, and the Python loop runs over the (few)
pivot columns only, never over frequency.

The central routine, :func:`eliminate`, is Gauss-Jordan elimination with partial pivoting
of a bordered matrix ``[[A, B], [C, D]]``: it returns ``A^-1 B`` and the Schur complement
``D - C A^-1 B`` in one sweep, which is exactly one step of the EMM / EIM recursions (no
separate matrix product is needed), plus the pivot magnitudes for a cheap conditioning
estimate.
"""

from __future__ import annotations

import numpy as np

__all__ = ["to_fl", "from_fl", "eliminate", "solve_fl", "matvec_fl", "matmul_fl"]


def to_fl(a: np.ndarray) -> np.ndarray:
    """``(nf, p, q)`` (or ``(nf, p)``) to a contiguous frequency-last ``(p, q, nf)``.

    Parameters
    ----------
    a : numpy.ndarray
        A frequency-first stack of matrices ``(nf, p, q)`` or of vectors ``(nf, p)``, any
        dtype (kept).

    Returns
    -------
    numpy.ndarray
        ``(p, q, nf)`` or ``(p, nf)``, C-contiguous (a copy unless already so laid out).
    """
    # transpose, not moveaxis: the latter's axis normalisation costs ~5 us per call.
    return np.ascontiguousarray(a.transpose(1, 2, 0) if a.ndim == 3 else a.T)


def from_fl(a: np.ndarray) -> np.ndarray:
    """Frequency-last ``(p, q, nf)`` (or ``(p, nf)``) back to contiguous frequency-first.

    Parameters
    ----------
    a : numpy.ndarray
        ``(p, q, nf)`` or ``(p, nf)``, as made by :func:`to_fl`.

    Returns
    -------
    numpy.ndarray
        ``(nf, p, q)`` or ``(nf, p)``, C-contiguous.
    """
    return np.ascontiguousarray(a.transpose(2, 0, 1) if a.ndim == 3 else a.T)


def eliminate(M: np.ndarray, r: int, scale: np.ndarray | None = None):
    """Gauss-Jordan elimination of the leading ``r`` columns of ``M`` in place.

    Parameters
    ----------
    M : numpy.ndarray
        ``(r + s, r + m, nf)`` complex, frequency last, contiguous; holds
        ``[[A, B], [C, D]]`` with ``A`` of shape ``(r, r)``.  Overwritten.
    r : int
        Size of the pivot block ``A``.  Pivots are searched (per frequency) among the
        first ``r`` rows only, so the bottom rows are eliminated, never swapped in.
    scale : numpy.ndarray, optional
        ``(nf,)`` magnitude of the operands that formed ``A`` (e.g. max-abs entry of
        ``m22`` plus that of ``M_e``); the conditioning estimate is taken relative to it,
        so that cancellation in a 1x1 ``A = m22 + M_e`` is detected too.

    Returns
    -------
    X : numpy.ndarray
        ``A^-1 B``, a view ``M[:r, r:]`` of shape ``(r, m, nf)``.
    S : numpy.ndarray
        ``D - C A^-1 B``, a view ``M[r:, r:]`` of shape ``(s, m, nf)``.
    rcond : numpy.ndarray
        ``(nf,)`` estimate of the reciprocal condition number of ``A``: the smallest
        pivot magnitude over ``scale`` (over the largest pivot when ``scale`` is None).
        Exactly singular gives 0 and non-finite ``X``.
    """
    nf = M.shape[-1]
    if r == 0:
        return M[:0, :], M[:, :], np.ones(nf)
    pmin = np.full(nf, np.inf)
    pmax = np.zeros(nf)
    tmp = np.empty(M.shape, dtype=M.dtype)
    for j in range(r):
        sub = M[j:r, j, :]
        # |re| + |im| ranks pivots as well as |z| for partial pivoting and avoids hypot.
        col = np.abs(sub.real)
        col += np.abs(sub.imag)
        if r - j > 1:
            if r - j == 2:
                # Two candidates: a masked exchange is cheaper than fancy indexing.
                swap = col[1] > col[0]
                if swap.any():
                    a, b = M[j, j:], M[j + 1, j:]
                    new_a = np.where(swap, b, a)
                    M[j + 1, j:] = np.where(swap, a, b)
                    M[j, j:] = new_a
            elif (p := np.argmax(col, axis=0)).any():  # per-frequency pivot row from j
                # Swap row j with row j + p[f] for each frequency f where p[f] != 0;
                # columns < j of the top rows are already unit vectors and are not read.
                f = np.nonzero(p)[0]
                src = j + p[f]
                row = M[src, j:, f]  # fancy index: a copy
                M[src, j:, f] = M[j, j:, f]
                M[j, j:, f] = row
        amax = np.abs(M[j, j, :])
        np.minimum(pmin, amax, out=pmin)
        np.maximum(pmax, amax, out=pmax)
        prow = M[j, j + 1 :, :]
        prow *= 1.0 / M[j, j, :]  # normalise the pivot row (its column j becomes 1)
        # One rank-1 update of every other row over the remaining columns (two views,
        # above and below the pivot row, so no fancy-index copies of M are made).
        for sl in (slice(0, j), slice(j + 1, None)):
            blk = M[sl, j + 1 :, :]
            if blk.shape[0]:
                t = tmp[: blk.shape[0], : blk.shape[1]]
                np.multiply(M[sl, j, None, :], prow[None, :, :], out=t)
                blk -= t
    denom = pmax if scale is None else np.maximum(scale, np.finfo(float).tiny)
    with np.errstate(invalid="ignore", divide="ignore"):
        rc = np.where(np.isfinite(pmin), pmin / denom, 0.0)
    return M[:r, r:], M[r:, r:], rc


def solve_fl(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A^-1 B`` for frequency-last stacks ``A`` (r, r, nf), ``B`` (r, m, nf).

    Gauss-Jordan elimination with partial pivoting, vectorised over frequency (for small
    ``r``; LAPACK is faster on large blocks).  Neither input is modified.

    Parameters
    ----------
    A : numpy.ndarray
        ``(r, r, nf)``, frequency last, complex or real.
    B : numpy.ndarray
        ``(r, m, nf)``, frequency last (promoted with ``A`` to a common dtype).

    Returns
    -------
    X : numpy.ndarray
        ``A^-1 B``, contiguous ``(r, m, nf)``; non-finite where ``A`` is exactly singular
        (with numpy's RuntimeWarnings unless the caller silences them).
    rcond : numpy.ndarray
        ``(nf,)``: smallest over largest pivot magnitude (see :func:`eliminate`), 0 where
        ``A`` is exactly singular.
    """
    r = A.shape[0]
    M = np.concatenate([A, B], axis=1)
    X, _, rc = eliminate(M, r)
    return np.ascontiguousarray(X), rc


def matvec_fl(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A x`` per frequency: ``A`` (p, q, nf), ``x`` (q, nf) -> (p, nf).

    Parameters
    ----------
    A : numpy.ndarray
        ``(p, q, nf)``, frequency last.
    x : numpy.ndarray
        ``(q, nf)``, frequency last.

    Returns
    -------
    numpy.ndarray
        ``(p, nf)``, a new array of the result dtype of ``A`` and ``x`` (zeros if
        ``q == 0``).
    """
    if A.shape[1] == 0:
        return np.zeros((A.shape[0], x.shape[-1]), dtype=np.result_type(A, x))
    out = A[:, 0, :] * x[0]
    for j in range(1, A.shape[1]):
        out += A[:, j, :] * x[j]
    return out


def matmul_fl(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A B`` per frequency: ``A`` (p, q, nf), ``B`` (q, m, nf) -> (p, m, nf).

    Parameters
    ----------
    A : numpy.ndarray
        ``(p, q, nf)``, frequency last.
    B : numpy.ndarray
        ``(q, m, nf)``, frequency last.

    Returns
    -------
    numpy.ndarray
        ``(p, m, nf)``, a new array.
    """
    return np.einsum("pqf,qmf->pmf", A, B)
