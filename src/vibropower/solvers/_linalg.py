"""Batched linear algebra over the frequency axis (leading axis of every array).

Also the tuning knobs of the progressive solvers, in :data:`OPTIONS`:

``"chunk_size"``
    Frequencies per chunk, or ``None`` to pick it from ``"memory_budget"``.  The
    recursions store ``O(n r^2)`` numbers per frequency for the back substitution, so a
    long chain is solved a frequency chunk at a time to bound memory.
``"memory_budget"``
    Bytes of recursion storage per chunk when ``chunk_size`` is None.
``"small_r"``
    Largest pivot-block size sent to the frequency-last kernel
    (:mod:`vibropower.solvers.kernels`) instead of LAPACK; LAPACK's per-matrix
    overhead loses to vectorised elimination only for the smallest blocks.
``"rcond"``
    Compute the per-frequency conditioning estimate returned as ``matrices["rcond"]``.
"""

from __future__ import annotations

import numpy as np

from .kernels import eliminate, from_fl, to_fl

__all__ = [
    "OPTIONS",
    "solve",
    "matvec",
    "eye",
    "schur_step",
    "solve_rcond",
    "chunk_slices",
    "norm1",
]

#: Tuning knobs of the progressive solvers; see the module docstring.
OPTIONS: dict = {"chunk_size": None, "memory_budget": 512e6, "small_r": 2, "rcond": True}

#: Smallest automatic chunk: below this the per-step Python overhead dominates.
MIN_CHUNK = 64


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for each frequency: ``a`` (nf, n, n), ``b`` (nf, n, m)."""
    if a.shape[-1] == 0 or b.shape[-1] == 0:
        return np.zeros(a.shape[:-1] + b.shape[-1:], dtype=np.result_type(a, b))
    return np.linalg.solve(a, b)


def matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` for each frequency: ``a`` (nf, n, m), ``x`` (nf, m) -> (nf, n).

    einsum's C loop beats stacked BLAS calls for the small matrices of a chain and,
    unlike ``matmul``, does not slow down on non-contiguous views.
    """
    if a.shape[-1] > 32:
        return np.matmul(a, x[..., None])[..., 0]
    return np.einsum("fij,fj->fi", a, x)


def eye(nf: int, n: int) -> np.ndarray:
    """Identity stacked over frequency, shape (nf, n, n), complex."""
    return np.broadcast_to(np.eye(n, dtype=complex), (nf, n, n))


def norm1(a: np.ndarray) -> np.ndarray:
    """Matrix 1-norm (max column sum of moduli) per frequency: (nf, p, q) -> (nf,)."""
    if a.shape[1] == 0 or a.shape[2] == 0:
        return np.zeros(a.shape[0])
    return np.abs(a).sum(axis=1).max(axis=1)


def _rcond(b: np.ndarray, x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``||b|| / (scale ||x||)`` with ``x = A^-1 b``: an upper bound on 1 / cond(A).

    Since ``||x|| <= ||A^-1|| ||b||``, ``||b|| / (||A|| ||x||) >= 1 / (||A|| ||A^-1||)``;
    for generic ``b`` it is within a small factor of it.  ``scale`` >= ``||A||`` (the sum
    of the norms of the terms that formed ``A``) also flags cancellation, which a 1x1
    ``A`` would otherwise hide.  Undefined (``b = 0``) counts as well conditioned.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        rc = norm1(b) / (scale * norm1(x))
    rc = np.where(np.isnan(rc), 1.0, rc)
    rc[~np.all(np.isfinite(x.reshape(x.shape[0], -1)), axis=1)] = 0.0
    return np.minimum(rc, 1.0)


def schur_step(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    D: np.ndarray,
    scale: np.ndarray | None = None,
    rcond_cols: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``X = A^-1 B`` and the Schur complement ``S = D - C X`` for each frequency.

    Parameters
    ----------
    A : (nf, r, r)
    B : (nf, r, m)
    C : (nf, s, r)
    D : (nf, s, m)
    scale : (nf,), optional
        ``>= ||A||_1``; when given, an rcond estimate of ``A`` is returned.
    rcond_cols : int, optional
        Use only the first ``rcond_cols`` columns of ``B`` for the estimate (the
        substructure block, not the prescribed-end tail, which may be zero).

    Returns
    -------
    X : (nf, r, m), S : (nf, s, m), rcond : (nf,) or None
    """
    nf, r, m = B.shape
    s = C.shape[1]
    if r == 0:
        X = np.zeros((nf, 0, m), dtype=complex)
        S = np.array(D, dtype=complex)
    elif r <= OPTIONS["small_r"]:
        # Frequency-last Gauss-Jordan on the bordered matrix: X and S in one sweep.
        M = np.empty((r + s, r + m, nf), dtype=complex)
        M[:r, :r] = to_fl(A)
        M[:r, r:] = to_fl(B)
        M[r:, :r] = to_fl(C)
        M[r:, r:] = to_fl(D)
        Xf, Sf, piv = eliminate(M, r)
        if not np.all(piv > 0):
            # As LAPACK would: the callers turn this into SingularSystemError.
            raise np.linalg.LinAlgError("Singular matrix")
        X, S = from_fl(Xf), from_fl(Sf)
    else:
        X = np.linalg.solve(A, B)
        S = D - np.matmul(np.ascontiguousarray(C), X) if s else np.zeros((nf, 0, m), complex)
    rc = None
    if scale is not None:
        q = m if rcond_cols is None else rcond_cols
        rc = _rcond(B[:, :, :q], X[:, :, :q], scale) if r else np.ones(nf)
    return X, S, rc


def solve_rcond(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a^-1 b`` with its rcond estimate (relative to ``||a||_1``)."""
    nf = a.shape[0]
    X, _, rc = schur_step(a, b, np.zeros((nf, 0, a.shape[1]), complex),
                          np.zeros((nf, 0, b.shape[2]), complex), scale=norm1(a))
    return X, rc


def chunk_slices(nf: int, bytes_per_freq: float, chunk_size: int | None = None) -> list[slice]:
    """Frequency chunks: ``chunk_size`` (or ``OPTIONS``), else from the memory budget."""
    size = chunk_size if chunk_size is not None else OPTIONS["chunk_size"]
    if size is None:
        size = int(OPTIONS["memory_budget"] // max(bytes_per_freq, 1.0))
        size = max(MIN_CHUNK, size)
    size = max(1, min(int(size), nf))
    return [slice(i, min(nf, i + size)) for i in range(0, nf, size)]
