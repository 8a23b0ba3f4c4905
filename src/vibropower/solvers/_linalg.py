"""Batched linear algebra over the frequency axis (leading axis of every array).

The solver settings (:data:`OPTIONS`) live in :mod:`.settings`; they are re-exported here
because callers have long read them from this module.
"""

from __future__ import annotations

import numpy as np

from .kernels import eliminate, from_fl, to_fl
from .settings import OPTIONS, Settings

__all__ = [
    "OPTIONS",
    "solve",
    "matvec",
    "eye",
    "schur_step",
    "solve_rcond",
    "chunk_slices",
    "fro",
    "CANCELLATION",
    "least_cancelling",
]

#: Smallest automatic chunk: below this the per-step Python overhead dominates.
MIN_CHUNK = 64


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for each frequency: ``a`` (nf, n, n), ``b`` (nf, n, m)."""
    if a.shape[-1] == 0 or b.shape[-1] == 0:
        return np.zeros(a.shape[:-1] + b.shape[-1:], dtype=np.result_type(a, b))
    return np.linalg.solve(a, b)


def matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` for each frequency: ``a`` (nf, n, m), ``x`` (nf, m) -> (nf, n).

    For small blocks einsum's C loop is 2-5x faster than stacked BLAS calls (and than
    broadcasting, whose inner loops are only ``m`` long); above that BLAS wins.
    """
    if a.shape[-1] > 16:
        return np.matmul(np.ascontiguousarray(a), x[..., None])[..., 0]
    return np.einsum("fij,fj->fi", a, x)


def eye(nf: int, n: int) -> np.ndarray:
    """Identity stacked over frequency, shape (nf, n, n), complex."""
    return np.broadcast_to(np.eye(n, dtype=complex), (nf, n, n))


def fro(a: np.ndarray) -> np.ndarray:
    """Frobenius norm per frequency: (nf, ...) complex -> (nf,).

    Via the float view and one einsum pass: ``np.abs`` on complex (hypot) costs ~20x more.
    """
    nf = a.shape[0]
    if a.size == 0:
        return np.zeros(nf)
    if a.flags.c_contiguous:
        v = a.view(float).reshape(nf, -1)
        s = np.einsum("fk,fk->f", v, v)
    else:
        # A strided block of a larger matrix: no copy, einsum reads it in place.
        re, im = a.real, a.imag
        s = np.einsum("fij,fij->f", re, re) + np.einsum("fij,fij->f", im, im)
    out = np.sqrt(s)
    # Squares under- or overflow beyond |a| of about 1e-154 and 1e154 (or are 0 where
    # every square underflowed): those frequencies are taken again, scaled by their
    # largest part, so that a ratio of norms (the rcond) does not depend on units.
    redo = np.nonzero(~((s >= _SMALL) & (s <= _BIG)))[0]
    if redo.size:
        x = np.abs(a[redo].reshape(redo.size, -1).view(float) if a.dtype == complex
                   else a[redo].reshape(redo.size, -1))
        m = np.max(x, axis=1, initial=0.0)
        x /= np.where(m > 0, m, 1.0)[:, None]
        out[redo] = m * np.sqrt(np.einsum("fk,fk->f", x, x))
    return out


#: Where a sum of squares is taken again, scaled (:func:`fro`).
_SMALL, _BIG = 1e-280, 1e280


def _rcond(b: np.ndarray, x: np.ndarray, a: np.ndarray, extra) -> np.ndarray:
    """``||b|| / ((||a|| + extra) ||x||)`` with ``x = a^-1 b`` (Frobenius): ~ 1 / cond(a).

    Since ``||x|| <= ||a^-1|| ||b||``, ``||b|| / (||a|| ||x||) >= 1 / (||a|| ||a^-1||)``;
    for generic ``b`` it is within a small factor of it.  ``extra`` (e.g. ``||M_e||`` for
    ``a = m22 + M_e``) makes the scale at least the norm of each term that formed ``a``,
    so cancellation is flagged too, which a 1x1 ``a`` would otherwise hide.  All four
    arrays are contiguous, so the norms are cheap.  ``b = 0`` counts as well conditioned.
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        rc = fro(b) / ((fro(a) + extra) * fro(x))
    # fmin drops NaN: 0/0 (b = 0) counts as well conditioned; a non-finite x gives 0.
    return np.fmin(rc, 1.0)


def schur_step(
    A: np.ndarray,
    B: np.ndarray | tuple[np.ndarray, ...],
    C: np.ndarray,
    rcond_extra=None,
    small_r: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``X = A^-1 B`` and ``P = C X`` for each frequency (one recursion step).

    Parameters
    ----------
    A : (nf, r, r), contiguous
    B : (nf, r, m), contiguous, or a tuple of its column blocks (joined here, once)
    C : (nf, s, r)
    rcond_extra : float or (nf,) array, optional
        When given, an rcond estimate of ``A`` is returned, with this added to ``||A||``
        in its scale (see :func:`_rcond`).
    small_r : int, optional
        Pivot blocks up to this size are eliminated frequency-last (no LAPACK call);
        default ``OPTIONS["small_r"]``.

    Returns
    -------
    X : (nf, r, m), P : (nf, s, m), rcond : (nf,) or None
    """
    # column blocks of B are joined below, once (with the probe, if any)
    parts = B if isinstance(B, tuple) else (B,)
    Bj: np.ndarray | None = None if isinstance(B, tuple) else B
    nf, r = parts[0].shape[:2]
    m = sum(p.shape[2] for p in parts)
    s = C.shape[1]
    if Bj is None and (r == 0 or r <= (OPTIONS["small_r"] if small_r is None else small_r)
                      or rcond_extra is None):
        Bj = np.concatenate(parts, axis=2) if len(parts) > 1 else np.ascontiguousarray(parts[0])
    if r == 0:
        X = np.zeros((nf, 0, m), dtype=complex)
        P = np.zeros((nf, s, m), dtype=complex)
    elif r <= (OPTIONS["small_r"] if small_r is None else small_r):
        # Frequency-last Gauss-Jordan on the bordered matrix [[A, B], [C, 0]]: X and
        # -C X in one sweep.
        M = np.zeros((r + s, r + m, nf), dtype=complex)
        assert Bj is not None  # joined above
        M[:r, :r] = to_fl(A)
        M[:r, r:] = to_fl(Bj)
        M[r:, :r] = to_fl(C)
        Xf, Sf, piv = eliminate(M, r)
        if not np.all(piv > 0):
            # As LAPACK would: the callers turn this into SingularSystemError.
            raise np.linalg.LinAlgError("Singular matrix")
        X = from_fl(Xf)
        P = from_fl(Sf)
        np.negative(P, out=P)
        pivots = piv
    else:
        probe = None
        if rcond_extra is not None:
            # One extra right-hand side in general position: ||b|| / (||A|| ||x||) alone
            # misses a singular but consistent system (b in the range of A), whose
            # solution is finite but arbitrary; a fixed pseudo-random b has a component
            # along any near-null direction.
            probe = np.broadcast_to(_probe(r), (nf, r, 1))
            # one join of the blocks and the probe, and C times all columns: no copies of
            # X or B (at r = 50 each is 40 MB per step at 10^3 frequencies)
            B_all = np.concatenate([*parts, probe], axis=2)
            Bj = B_all[:, :, :m]
            X_all = np.linalg.solve(A, B_all)
            X = X_all[:, :, :m]
            pivots = _rcond(np.ascontiguousarray(probe), np.ascontiguousarray(X_all[:, :, m:]),
                            A, 0.0)
            P_all = np.matmul(C, X_all) if s else np.zeros((nf, 0, m + 1), complex)
            P = P_all[:, :, :m]
        else:
            assert Bj is not None  # joined above
            X = np.linalg.solve(A, Bj)
        if probe is None:
            P = np.matmul(C, X) if s else np.zeros((nf, 0, m), complex)
    rc = None
    if rcond_extra is not None:
        assert Bj is not None  # joined above, or the probe's join
        rc = np.fmin(_rcond(Bj, X, A, rcond_extra), pivots) if r else np.ones(nf)
    return X, P, rc


def _probe(r: int) -> np.ndarray:
    """A fixed complex vector in general position, shape ``(r, 1)``."""
    k = np.arange(1, r + 1)
    return (np.cos(2.3 * k + 0.7) + 1j * np.sin(1.7 * k + 0.3))[:, None]


def solve_rcond(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``a^-1 b`` with its rcond estimate."""
    nf = a.shape[0]
    X, _, rc = schur_step(np.ascontiguousarray(a), np.ascontiguousarray(b),
                          np.zeros((nf, 0, a.shape[1]), complex), rcond_extra=0.0)
    assert rc is not None  # rcond_extra given
    return X, rc


def chunk_slices(
    nf: int, bytes_per_freq: float, chunk_size: int | None = None, cap: bool = True,
    settings: Settings | None = None,
) -> list[slice]:
    """Frequency chunks: ``chunk_size`` (or the settings'), else from the memory budget.

    ``cap`` applies ``max_chunk`` to an automatic size (the compiled kernel prefers long
    chunks and passes False).  ``settings`` default to :data:`OPTIONS` now.
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    size = chunk_size if chunk_size is not None else opt.chunk_size
    if size is None:
        size = int(opt.memory_budget // max(bytes_per_freq, 1.0))
        size = max(MIN_CHUNK, size)
        if cap and opt.max_chunk:
            size = min(size, int(opt.max_chunk))
    size = max(1, min(int(size), nf))
    return [slice(i, min(nf, i + size)) for i in range(0, nf, size)]


#: Cancellation ratio (sum of term norms over result norm) above which an interface value
#: recovered from one substructure is also recovered from the other and the better kept.
CANCELLATION = 1e3


def least_cancelling(first: tuple, other, norm, column=lambda m: m[:, None]) -> np.ndarray:
    """A two-term interface value, or per frequency the other side's where that cancels less.

    An interface velocity (EMM) or force (EIM) follows from either substructure next to
    the interface; the two are equal in exact arithmetic, but the one whose two terms
    nearly cancel amplifies their round-off (next to an isolator with a small mid mass,
    or an impedance from inverting a mass-dominated mobility).

    Parameters
    ----------
    first : tuple
        ``(t1, t2, value)``: the value from the first side and its two terms.
    other : callable
        Returns the same triple from the other side; called only if some frequency has
        a cancellation ratio ``(|t1| + |t2|) / |value|`` above :data:`CANCELLATION`.
    norm : callable
        Norm per frequency of one vector array (layout of the caller).
    column : callable
        Shapes the per-frequency choice ``(nf,)`` to broadcast against ``value``
        (default: frequency-first ``(nf, r)`` values; identity for frequency-last).

    Returns
    -------
    numpy.ndarray
        ``value``, with the other side's value where its ratio is the smaller.
    """
    t1, t2, v = first
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = (norm(t1) + norm(t2)) / norm(v)
    if not np.any(ratio > CANCELLATION):
        return v
    s1, s2, o = other()
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_other = (norm(s1) + norm(s2)) / norm(o)
    return np.where(column(ratio_other < ratio), o, v)
