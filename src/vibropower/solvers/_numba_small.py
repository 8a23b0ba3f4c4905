"""Compiled batched small solves for the tree recursion: ``X = A^-1 B``, ``P = C X``.

LAPACK's per-matrix overhead (about 1 us for a 3x3 complex solve) dominates the tree step,
whose blocks are interface-sized.  This kernel loops over frequency in compiled code:
LU with partial pivoting per frequency, the right-hand sides and one probe column solved,
``P = C X``, and the same conditioning estimate as :func:`._linalg.schur_step` (the
smaller of ``||b|| / ((||A|| + extra) ||x||)`` over the right-hand sides and the probe).
Imported only when used (numba, ``vibropower[fast]``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["schur_batch"]


@njit(cache=True)
def _factor(lu, perm, r):
    """In-place LU with partial pivoting (|re| + |im| ranking); returns min, max |pivot|."""
    pmin, pmax = np.inf, 0.0
    for j in range(r):
        best, p = -1.0, j
        for i in range(j, r):
            a = abs(lu[i, j].real) + abs(lu[i, j].imag)
            if a > best:
                best, p = a, i
        if p != j:
            for c in range(r):
                t = lu[j, c]
                lu[j, c] = lu[p, c]
                lu[p, c] = t
            t2 = perm[j]
            perm[j] = perm[p]
            perm[p] = t2
        d = lu[j, j]
        a = abs(d)
        pmin = min(pmin, a)
        pmax = max(pmax, a)
        if a == 0.0:
            return 0.0, pmax
        inv = 1.0 / d
        for i in range(j + 1, r):
            lu[i, j] *= inv
            li = lu[i, j]
            for c in range(j + 1, r):
                lu[i, c] -= li * lu[j, c]
    return pmin, pmax


@njit(cache=True)
def _substitute(lu, perm, rhs, out, r):
    """``out = A^-1 rhs`` from the factors (``rhs``, ``out``: length r)."""
    for i in range(r):
        out[i] = rhs[perm[i]]
    for i in range(r):
        acc = out[i]
        for c in range(i):
            acc -= lu[i, c] * out[c]
        out[i] = acc
    for i in range(r - 1, -1, -1):
        acc = out[i]
        for c in range(i + 1, r):
            acc -= lu[i, c] * out[c]
        out[i] = acc / lu[i, i]


@njit(cache=True)
def _norm2(v):
    s = 0.0
    for x in v:
        s += x.real * x.real + x.imag * x.imag
    return s


@njit(cache=True)
def schur_batch(A, B, C, extra, probe):
    """``X = A^-1 B``, ``P = C X`` and rcond per frequency; ``ok`` False if singular.

    Parameters
    ----------
    A : (nf, r, r) complex128
    B : (nf, r, m) complex128
    C : (nf, s, r) complex128
    extra : (nf,) float64
        Added to ``||A||`` in the conditioning scale.
    probe : (r,) complex128
        A fixed vector in general position.
    """
    nf, r, m = B.shape
    s = C.shape[1]
    X = np.empty((nf, r, m), dtype=np.complex128)
    P = np.zeros((nf, s, m), dtype=np.complex128)
    rc = np.ones(nf)
    lu = np.empty((r, r), dtype=np.complex128)
    perm = np.empty(r, dtype=np.int64)
    col = np.empty(r, dtype=np.complex128)
    out = np.empty(r, dtype=np.complex128)
    pn = _norm2(probe)
    for f in range(nf):
        na = 0.0
        for i in range(r):
            perm[i] = i
            for c in range(r):
                v = A[f, i, c]
                lu[i, c] = v
                na += v.real * v.real + v.imag * v.imag
        pmin, pmax = _factor(lu, perm, r)
        if pmin == 0.0:
            return X, P, rc, False
        scale = np.sqrt(na) + extra[f]
        nb, nx = 0.0, 0.0
        for k in range(m):
            for i in range(r):
                col[i] = B[f, i, k]
            _substitute(lu, perm, col, out, r)
            for i in range(r):
                X[f, i, k] = out[i]
            nb += _norm2(col)
            nx += _norm2(out)
        _substitute(lu, perm, probe, out, r)
        est = pmin / pmax
        xp = _norm2(out)
        if xp > 0.0:
            est = min(est, np.sqrt(pn / xp) / np.sqrt(na))
        if nx > 0.0 and nb > 0.0:
            est = min(est, np.sqrt(nb / nx) / scale)
        rc[f] = min(est, 1.0)
        for i in range(s):
            for k in range(m):
                acc = 0.0j
                for c in range(r):
                    acc += C[f, i, c] * X[f, c, k]
                P[f, i, k] = acc
    return X, P, rc, True
