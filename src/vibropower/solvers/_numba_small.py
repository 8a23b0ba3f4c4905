"""Compiled batched small solves for the tree recursion: ``X = A^-1 B``, ``P = C X``.

LAPACK's per-matrix overhead (about 1 us for a 3x3 complex solve) dominates the tree step,
whose blocks are interface-sized.  This kernel loops over frequency in compiled code:
LU with partial pivoting per frequency, the right-hand sides and one probe column solved,
``P = C X``, and the same conditioning estimate as :func:`._linalg.schur_step` (the
smaller of ``||b|| / ((||A|| + extra) ||x||)`` over the right-hand sides and the probe).
Imported only when used (numba, ``vibropower[fast]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from ._lanes import (
    FASTMATH,
    NO_CFUNC,
    NO_WRAPPER,
    TREE_LANES,
    gather_rows,
    lu_factor,
    lu_substitute,
    mat,
    pivot,
    prefetch_block,
    table,
)

#: ``table``: how a caller hands :func:`tree_batch` its mobilities (the lane library's);
#: ``TREE_LANES``: its frequencies per block (a threaded caller's ranges start on them)
__all__ = ["schur_batch", "tree_batch", "audit_batch", "table", "is_cached", "COMPILE_SECONDS",
           "TREE_LANES"]

#: Compile time of :func:`tree_batch` and :func:`audit_batch` from a clean cache, s (to
#: the first result of a fresh process, ``benchmarks/bench_compile.py``: 10.5-13.5 on this
#: shared 2-core machine at load 1.5-2.8, 2026-12-15); the first-use message of
#: :func:`.emm._announce_compile` quotes it.
COMPILE_SECONDS = (10, 14)


def is_cached() -> bool | None:
    """Whether the tree kernel and its audit are in numba's on-disk cache (None: cannot
    tell), read as :func:`._numba.is_cached` reads the chain kernel's (numba's private
    cache index, so any failure means "unknown")."""
    kernels: tuple[Any, ...] = (tree_batch, audit_batch)
    try:
        return all(bool(k._cache._cache_file._load_index()) for k in kernels)
    except Exception:  # noqa: BLE001 - private numba API: unknown, not an error
        return None


@njit(cache=True, **NO_CFUNC)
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
    rhs = np.empty((r, m + 1), dtype=np.complex128)  # B and the probe
    out = np.empty((r, m + 1), dtype=np.complex128)
    pn = 0.0
    for i in range(r):
        pn += probe[i].real * probe[i].real + probe[i].imag * probe[i].imag
        rhs[i, m] = probe[i]
    for f in range(nf):
        na = 0.0
        for i in range(r):
            for c in range(r):
                v = A[f, i, c]
                lu[i, c] = v
                na += v.real * v.real + v.imag * v.imag
            for k in range(m):
                rhs[i, k] = B[f, i, k]
        pmin, pmax = lu_factor(lu, perm, r)  # the lane library's scalar LU
        if pmin == 0.0:
            return X, P, rc, False
        lu_substitute(lu, perm, rhs, out, r, m + 1)
        scale = np.sqrt(na) + extra[f]
        nb, nx = 0.0, 0.0
        for k in range(m):
            sb, sx = 0.0, 0.0
            for i in range(r):
                z, x = rhs[i, k], out[i, k]
                X[f, i, k] = x
                sb += z.real * z.real + z.imag * z.imag
                sx += x.real * x.real + x.imag * x.imag
            nb += sb
            nx += sx
        est = pmin / pmax
        xp = 0.0
        for i in range(r):
            xp += out[i, m].real * out[i, m].real + out[i, m].imag * out[i, m].imag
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


# -- the whole tree recursion of mobility parts ---------------------------------------
# Parts outside, a block of TREE_LANES frequencies inside, on the chain kernel's lane library
# (:mod:`._lanes`: its layout, gather, prefetch and pivoting): every quantity of a block
# is held as real and imaginary scratch whose last, contiguous axis is the frequency
# lane.  A part's mobility is gathered into that layout once per sweep; padded lanes of the last
# block repeat its last frequency (so no lane sees a spurious zero pivot).

_tj = njit(cache=True, error_model="numpy", fastmath=FASTMATH, nogil=True,  # workers: threads
           **NO_CFUNC)
# helpers as separate cached functions that LLVM inlines (forceinline, as the chain
# kernel's): numba's inline="always" re-typed _solve_lanes at both call sites and doubled
# the kernel's compile (19 -> 10 s, same speed); left to LLVM's cost model _solve_lanes
# stayed a call, and the 80-part binary tree of benchmarks/bench_assembly.py ran 7-18 %
# slower (interleaved, same process)
_inl = njit(cache=True, error_model="numpy", fastmath=FASTMATH, forceinline=True,
            **NO_WRAPPER)
_tja = njit(cache=True, error_model="numpy", nogil=True, **NO_CFUNC)  # the audit: IEEE,
# as numpy; its helpers without the wrappers only a call from Python needs
_tjh = njit(cache=True, error_model="numpy", nogil=True, **NO_WRAPPER)


@_inl
def _solve_lanes(Ar, Ai, Br, Bi, Xr, Xi, ex, pr, pi, rcb, r, m, T, piv):
    """``X = A^-1 B`` (``r x r``, ``r x m``) on every lane, lowering ``rcb`` to the
    estimate of :func:`schur_batch` (pivot ratio, probe ``pr + i pi``, ``||B|| / ((||A||
    + ex) ||X||)``); False if one lane's ``A`` is exactly singular.  ``A`` and ``B`` are
    overwritten (``B``'s column ``m`` holds the probe); ``T``: lane scratch (8 rows).

    The pivoting is the lane library's (:func:`._lanes.pivot`); the elimination is this
    kernel's own, the same arithmetic as :func:`._lanes.lu_solve` (the chain's), which
    it is not built on: called from here, ``lu_solve`` is one more function level that
    LLVM optimises on its own and again inlined (measured: this function's compile 1.6
    -> 3.4-3.7 s, the tree kernel's first use 2-4 s slower, at the same speed and
    results within 8e-16 of these).  It keeps its multipliers in ``A``'s lower part and
    ``1 / U_jj`` on its diagonal (the chain's recomputes ``1 / U_jj`` and keeps ``U`` for
    its probe)."""
    W = np.int64(TREE_LANES)  # int64: the lane helpers' one specialisation
    na, nb, best, ivr, ivi, pmin, pmax, xp = T[0], T[1], T[2], T[3], T[4], T[5], T[6], T[7]
    pn = 0.0
    for i in range(r):
        pn += pr[i] * pr[i] + pi[i] * pi[i]
    for w in range(W):
        na[w] = 0.0
        nb[w] = 0.0
        pmin[w] = np.inf
        pmax[w] = 0.0
        xp[w] = 0.0
    for i in range(r):
        for c in range(r):
            for w in range(W):
                na[w] += Ar[i, c, w] * Ar[i, c, w] + Ai[i, c, w] * Ai[i, c, w]
        for c in range(m):
            for w in range(W):
                nb[w] += Br[i, c, w] * Br[i, c, w] + Bi[i, c, w] * Bi[i, c, w]
        for w in range(W):
            Br[i, m, w] = pr[i]
            Bi[i, m, w] = pi[i]
    for j in range(r):  # LU with the lane library's partial pivoting
        pivot(Ar, Ai, Br, Bi, j, r, m + 1, piv, best, W)  # its zero count: below
        zero = 0
        for w in range(W):  # 1 / U_jj, scaled by |re| + |im| first (no square of it
            # to under- or overflow, however small or large the matrix)
            t = 1.0 / best[w]
            dr, di = Ar[j, j, w] * t, Ai[j, j, w] * t
            d2 = dr * dr + di * di  # in [1/2, 1]
            a = best[w] * np.sqrt(d2)
            zero += best[w] == 0.0  # (a is NaN there)
            pmin[w] = min(pmin[w], a)
            pmax[w] = max(pmax[w], a)
            q = t / d2
            ivr[w] = dr * q
            ivi[w] = -di * q
        if zero:
            return False
        for i in range(j + 1, r):
            for w in range(W):  # the multiplier, kept in A's lower part
                xr, xi = Ar[i, j, w], Ai[i, j, w]
                Ar[i, j, w] = xr * ivr[w] - xi * ivi[w]
                Ai[i, j, w] = xr * ivi[w] + xi * ivr[w]
            for c in range(j + 1, r):
                for w in range(W):
                    sr, si = Ar[i, j, w], Ai[i, j, w]
                    Ar[i, c, w] -= sr * Ar[j, c, w] - si * Ai[j, c, w]
                    Ai[i, c, w] -= sr * Ai[j, c, w] + si * Ar[j, c, w]
            for c in range(m + 1):
                for w in range(W):
                    sr, si = Ar[i, j, w], Ai[i, j, w]
                    Br[i, c, w] -= sr * Br[j, c, w] - si * Bi[j, c, w]
                    Bi[i, c, w] -= sr * Bi[j, c, w] + si * Br[j, c, w]
        for w in range(W):  # 1 / U_jj, for the back substitution
            Ar[j, j, w] = ivr[w]
            Ai[j, j, w] = ivi[w]
    for i in range(r - 1, -1, -1):  # back substitution, the probe as column m
        for c in range(m + 1):
            for q in range(i + 1, r):
                for w in range(W):
                    Br[i, c, w] -= Ar[i, q, w] * Xr[q, c, w] - Ai[i, q, w] * Xi[q, c, w]
                    Bi[i, c, w] -= Ar[i, q, w] * Xi[q, c, w] + Ai[i, q, w] * Xr[q, c, w]
            for w in range(W):
                sr, si = Br[i, c, w], Bi[i, c, w]
                Xr[i, c, w] = sr * Ar[i, i, w] - si * Ai[i, i, w]
                Xi[i, c, w] = sr * Ai[i, i, w] + si * Ar[i, i, w]
    for w in range(W):
        best[w] = 0.0  # now |X|^2
    for i in range(r):
        for c in range(m):
            for w in range(W):
                best[w] += Xr[i, c, w] * Xr[i, c, w] + Xi[i, c, w] * Xi[i, c, w]
        for w in range(W):
            xp[w] += Xr[i, m, w] * Xr[i, m, w] + Xi[i, m, w] * Xi[i, m, w]
    for w in range(W):
        est = pmin[w] / pmax[w]
        if xp[w] > 0.0:
            est = min(est, np.sqrt(pn / xp[w]) / np.sqrt(na[w]))
        if best[w] > 0.0 and nb[w] > 0.0:
            est = min(est, np.sqrt(nb[w] / best[w]) / (np.sqrt(na[w]) + ex[w]))
        rcb[w] = min(rcb[w], min(est, 1.0))
    return True


# tree_batch keeps its 40 positional arguments: as typed records (four NamedTuples, 22
# index arrays in one) its first compile measured 0.7-1.8 s slower (clean cache,
# interleaved, same results); the chain kernel's records cost nothing measurable
@_tj
def tree_batch(mats, midx, post, moff, iptr, iidx, Lptr, Lidx, eptr, eidx, npres,
               bptr, bif, bstart, rif, cptr, cidx, clp, clocal, plp, plocal,
               extoff, hasext, EXT, v0c, V0, sMe, su, sX, sYc, sg, srec, stotal,
               probes, rmax, F, V, rc, absorbed, err):
    """The tree recursion of :mod:`.tree` for parts that are all mobilities.

    ``mats``: the distinct mobilities as :func:`._lanes.table`'s address table, part
    ``p``'s at row ``midx[p]``.  ``post``: parts leaves first (its reverse is the pre-order
    of the forward sweep).  Per part ``p`` its local parent-interface DOFs
    ``iidx[iptr[p]:iptr[p+1]]``, loaded DOFs ``Lidx[..]`` (child-interface blocks
    ``bif``/``bstart`` first, then ``npres[p]`` prescribed ones) and forced ones
    ``eidx[..]``; per interface ``j`` its size ``rif[j]``, children
    ``cidx[cptr[j]:cptr[j+1]]`` with their local DOFs at ``clocal[clp[..]]``, the parent's
    at ``plocal[plp[j]]``, its external forces ``EXT[:, extoff[j]:]``.  ``s*``: offsets into
    the scratch of one lane (``stotal`` entries).  Writes ``F`` (known forces given on
    entry), ``V``, ``rc`` (worst estimate per frequency) and ``absorbed`` = ``1/2 Re(f^H Y
    f)`` per part (the audit's own-matrix power, from the final forces); ``err = [kind,
    index]`` on an exactly singular step (kind 1: the combination at interface index, 2: the
    condensation of part index).
    """
    W = np.int64(TREE_LANES)  # int64, not Literal[32]: the lane helpers' specialisation
    # the chain kernel's shares (LLVM sees the constant once it inlines them)
    nf = F.shape[0]
    n = post.shape[0]
    d = 1
    for k in range(mats.shape[0]):
        d = max(d, mats[k, 3])
    rb = max(rmax, 1)
    Sr = np.empty((max(stotal, 1), W))
    Si = np.empty((max(stotal, 1), W))
    Ar = np.empty((rb, rb, W))
    Ai = np.empty((rb, rb, W))
    Br = np.empty((rb, rb + 2, W))
    Bi = np.empty((rb, rb + 2, W))
    Xr = np.empty((rb, rb + 2, W))
    Xi = np.empty((rb, rb + 2, W))
    Yr = np.empty((d, d, W))
    Yi = np.empty((d, d, W))
    Fr = np.empty((d, W))
    Fi = np.empty((d, W))
    Vr = np.empty((d, W))
    Vi = np.empty((d, W))
    tr = np.empty((rb, W))
    ti = np.empty((rb, W))
    xr = np.empty((rb, W))
    xi = np.empty((rb, W))
    T = np.empty((8, W))
    ex = np.empty(W)
    rcb = np.empty(W)
    ab = np.empty(W)
    accr = np.empty(W)
    acci = np.empty(W)
    piv = np.empty(W, dtype=np.int64)
    fw = np.empty(W, dtype=np.uint64)  # unsigned: no wraparound test on every lane's row
    # of Y, F, V0, EXT (measured 3 % of the kernel)
    pr = probes.real.copy()
    pi = probes.imag.copy()
    for f0 in range(0, nf, W):
        nl = min(W, nf - f0)
        for w in range(W):
            fw[w] = np.uint64(min(f0 + w, nf - 1))
            rcb[w] = 1.0
        # -- backward: leaves first -------------------------------------------------
        for t in range(n):
            p = post[t]
            Y = mat(mats, midx[p])
            off = moff[p]
            if t + 1 < n:
                Yn = mat(mats, midx[post[t + 1]])
                prefetch_block(Yn, f0, Yn.shape[1], Yn.shape[1], W)  # every size
            for q in range(bptr[p], bptr[p + 1]):  # subtrees in parallel at interface j
                j = bif[q]
                r = rif[j]
                ya, ga = sYc[j], sg[j]
                c0 = cidx[cptr[j]]
                for a in range(r * r):
                    for w in range(W):
                        Sr[ya + a, w] = Sr[sMe[c0] + a, w]
                        Si[ya + a, w] = Si[sMe[c0] + a, w]
                for a in range(r):
                    for w in range(W):
                        Sr[ga + a, w] = Sr[su[c0] + a, w]
                        Si[ga + a, w] = Si[su[c0] + a, w]
                for k in range(1, cptr[j + 1] - cptr[j]):
                    cb = cidx[cptr[j] + k]
                    yb, ub = sMe[cb], su[cb]
                    for w in range(W):
                        ex[w] = 0.0
                    for a in range(r):
                        for b in range(r):
                            for w in range(W):
                                yr, yi = Sr[yb + a * r + b, w], Si[yb + a * r + b, w]
                                ex[w] += yr * yr + yi * yi
                                Ar[a, b, w] = Sr[ya + a * r + b, w] + yr
                                Ai[a, b, w] = Si[ya + a * r + b, w] + yi
                                Br[a, b, w] = Sr[ya + a * r + b, w]
                                Bi[a, b, w] = Si[ya + a * r + b, w]
                        for w in range(W):
                            Br[a, r, w] = Sr[ga + a, w] - Sr[ub + a, w]
                            Bi[a, r, w] = Si[ga + a, w] - Si[ub + a, w]
                    for w in range(W):
                        ex[w] = np.sqrt(ex[w])
                    if not _solve_lanes(Ar, Ai, Br, Bi, Xr, Xi, ex, pr[r], pi[r], rcb, r,
                                        r + 1, T, piv):
                        err[0] = 1
                        err[1] = j
                        return
                    rec = srec[j] + (k - 1) * r * (r + 1)
                    for a in range(r):
                        for b in range(r + 1):
                            for w in range(W):
                                Sr[rec + a * (r + 1) + b, w] = Xr[a, b, w]
                                Si[rec + a * (r + 1) + b, w] = Xi[a, b, w]
                    for a in range(r):  # Y_ab = Y_b X[:, :r], u_ab = Y_b X[:, r] + u_b
                        for b in range(r + 1):
                            for w in range(W):
                                accr[w] = 0.0
                                acci[w] = 0.0
                            for c in range(r):
                                o = yb + a * r + c
                                for w in range(W):
                                    yr, yi = Sr[o, w], Si[o, w]
                                    accr[w] += yr * Xr[c, b, w] - yi * Xi[c, b, w]
                                    acci[w] += yr * Xi[c, b, w] + yi * Xr[c, b, w]
                            o = ya + a * r + b if b < r else ga + a
                            if b < r:
                                for w in range(W):
                                    Sr[o, w] = accr[w]
                                    Si[o, w] = acci[w]
                            else:
                                for w in range(W):
                                    Sr[o, w] = accr[w] + Sr[ub + a, w]
                                    Si[o, w] = acci[w] + Si[ub + a, w]
                if hasext[j]:
                    for b in range(r):
                        for w in range(W):
                            z = EXT[fw[w], extoff[j] + b]
                            xr[b, w] = z.real
                            xi[b, w] = z.imag
                    for a in range(r):
                        for w in range(W):
                            accr[w] = 0.0
                            acci[w] = 0.0
                        for b in range(r):
                            o = ya + a * r + b
                            for w in range(W):
                                yr, yi = Sr[o, w], Si[o, w]
                                accr[w] += yr * xr[b, w] - yi * xi[b, w]
                                acci[w] += yr * xi[b, w] + yi * xr[b, w]
                        for w in range(W):
                            Sr[ga + a, w] += accr[w]
                            Si[ga + a, w] += acci[w]
            i0, ni = iptr[p], iptr[p + 1] - iptr[p]
            l0, nL = Lptr[p], Lptr[p + 1] - Lptr[p]
            e0, ne = eptr[p], eptr[p + 1] - eptr[p]
            me, uu, x0 = sMe[p], su[p], sX[p]
            gather_rows(Y, fw, Y.shape[1], Yr, Yi, W)
            for c in range(ne):  # the known forces
                for w in range(W):
                    z = F[fw[w], off + eidx[e0 + c]]
                    Fr[c, w] = z.real
                    Fi[c, w] = z.imag
            if nL == 0:
                for a in range(ni):
                    ia = iidx[i0 + a]
                    for w in range(W):
                        Sr[uu + a, w] = 0.0
                        Si[uu + a, w] = 0.0
                    for c in range(ne):
                        ec = eidx[e0 + c]
                        for w in range(W):
                            Sr[uu + a, w] += Yr[ia, ec, w] * Fr[c, w] - Yi[ia, ec, w] * Fi[c, w]
                            Si[uu + a, w] += Yr[ia, ec, w] * Fi[c, w] + Yi[ia, ec, w] * Fr[c, w]
                    for b in range(ni):
                        ib = iidx[i0 + b]
                        for w in range(W):
                            Sr[me + a * ni + b, w] = Yr[ia, ib, w]
                            Si[me + a * ni + b, w] = Yi[ia, ib, w]
                continue
            for a in range(nL):
                la = Lidx[l0 + a]
                for b in range(nL):
                    lb = Lidx[l0 + b]
                    for w in range(W):
                        Ar[a, b, w] = Yr[la, lb, w]
                        Ai[a, b, w] = Yi[la, lb, w]
                for b in range(ni):
                    ib = iidx[i0 + b]
                    for w in range(W):
                        Br[a, b, w] = Yr[la, ib, w]
                        Bi[a, b, w] = Yi[la, ib, w]
                for w in range(W):
                    accr[w] = 0.0
                    acci[w] = 0.0
                for c in range(ne):
                    ec = eidx[e0 + c]
                    for w in range(W):
                        accr[w] += Yr[la, ec, w] * Fr[c, w] - Yi[la, ec, w] * Fi[c, w]
                        acci[w] += Yr[la, ec, w] * Fi[c, w] + Yi[la, ec, w] * Fr[c, w]
                for w in range(W):
                    Br[a, ni, w] = -accr[w]
                    Bi[a, ni, w] = -acci[w]
            for w in range(W):
                ex[w] = 0.0
            for q in range(bptr[p], bptr[p + 1]):
                j = bif[q]
                s = bstart[q]
                r = rif[j]
                yc, gj = sYc[j], sg[j]
                for a in range(r):
                    for b in range(r):
                        for w in range(W):
                            yr, yi = Sr[yc + a * r + b, w], Si[yc + a * r + b, w]
                            ex[w] += yr * yr + yi * yi
                            Ar[s + a, s + b, w] += yr
                            Ai[s + a, s + b, w] += yi
                    for w in range(W):
                        Br[s + a, ni, w] += Sr[gj + a, w]
                        Bi[s + a, ni, w] += Si[gj + a, w]
            for m in range(nL - npres[p], nL):
                col = v0c[off + Lidx[l0 + m]]
                for w in range(W):
                    z = V0[fw[w], col]
                    Br[m, ni, w] += z.real
                    Bi[m, ni, w] += z.imag
            for w in range(W):
                ex[w] = np.sqrt(ex[w])  # the root's Y_LL + Y_c cancels too
            if not _solve_lanes(Ar, Ai, Br, Bi, Xr, Xi, ex, pr[nL], pi[nL], rcb, nL,
                                ni + 1, T, piv):
                err[0] = 2
                err[1] = p
                return
            for a in range(nL):
                for b in range(ni + 1):
                    for w in range(W):
                        Sr[x0 + a * (ni + 1) + b, w] = Xr[a, b, w]
                        Si[x0 + a * (ni + 1) + b, w] = Xi[a, b, w]
            for a in range(ni):  # M_e = Y_ii - Y_iL X[:, :ni], u = Y_iL X[:, ni] + Y_ie F_e
                ia = iidx[i0 + a]
                for b in range(ni + 1):
                    for w in range(W):
                        accr[w] = 0.0
                        acci[w] = 0.0
                    for m in range(nL):
                        lm = Lidx[l0 + m]
                        for w in range(W):
                            accr[w] += Yr[ia, lm, w] * Xr[m, b, w] - Yi[ia, lm, w] * Xi[m, b, w]
                            acci[w] += Yr[ia, lm, w] * Xi[m, b, w] + Yi[ia, lm, w] * Xr[m, b, w]
                    if b < ni:
                        ib = iidx[i0 + b]
                        o = me + a * ni + b
                        for w in range(W):
                            Sr[o, w] = Yr[ia, ib, w] - accr[w]
                            Si[o, w] = Yi[ia, ib, w] - acci[w]
                    else:
                        for c in range(ne):
                            ec = eidx[e0 + c]
                            for w in range(W):
                                accr[w] += Yr[ia, ec, w] * Fr[c, w] - Yi[ia, ec, w] * Fi[c, w]
                                acci[w] += Yr[ia, ec, w] * Fi[c, w] + Yi[ia, ec, w] * Fr[c, w]
                        for w in range(W):
                            Sr[uu + a, w] = accr[w]
                            Si[uu + a, w] = acci[w]
        for w in range(nl):
            rc[f0 + w] = rcb[w]
        # -- forward: forces from the roots down, then velocities ---------------------
        for t in range(n - 1, -1, -1):
            p = post[t]
            Y = mat(mats, midx[p])
            nt = Y.shape[1]
            if t > 0:
                Yn = mat(mats, midx[post[t - 1]])
                prefetch_block(Yn, f0, Yn.shape[1], Yn.shape[1], W)
            off = moff[p]
            i0, ni = iptr[p], iptr[p + 1] - iptr[p]
            l0, nL = Lptr[p], Lptr[p + 1] - Lptr[p]
            x0 = sX[p]
            gather_rows(Y, fw, Y.shape[1], Yr, Yi, W)
            for a in range(nt):  # parent-interface and known forces (the rest overwritten)
                for w in range(W):
                    z = F[fw[w], off + a]
                    Fr[a, w] = z.real
                    Fi[a, w] = z.imag
            for m in range(nL):
                lm = Lidx[l0 + m]
                row = x0 + m * (ni + 1)
                for w in range(W):
                    accr[w] = Sr[row + ni, w]
                    acci[w] = Si[row + ni, w]
                for a in range(ni):
                    ia = iidx[i0 + a]
                    for w in range(W):
                        accr[w] -= Sr[row + a, w] * Fr[ia, w] - Si[row + a, w] * Fi[ia, w]
                        acci[w] -= Sr[row + a, w] * Fi[ia, w] + Si[row + a, w] * Fr[ia, w]
                for w in range(W):
                    Fr[lm, w] = accr[w]
                    Fi[lm, w] = acci[w]
            for q in range(bptr[p], bptr[p + 1]):
                j = bif[q]
                r = rif[j]
                for a in range(r):
                    pa = plocal[plp[j] + a]
                    for w in range(W):
                        tr[a, w] = -Fr[pa, w]
                        ti[a, w] = -Fi[pa, w]
                    if hasext[j]:
                        for w in range(W):
                            z = EXT[fw[w], extoff[j] + a]
                            tr[a, w] += z.real
                            ti[a, w] += z.imag
                for k in range(cptr[j + 1] - cptr[j] - 1, 0, -1):
                    rec = srec[j] + (k - 1) * r * (r + 1)
                    ck = cptr[j] + k
                    for a in range(r):
                        o = rec + a * (r + 1)
                        for w in range(W):
                            xr[a, w] = Sr[o + r, w]
                            xi[a, w] = Si[o + r, w]
                        for b in range(r):
                            for w in range(W):
                                er, ei = Sr[o + b, w], Si[o + b, w]
                                xr[a, w] += er * tr[b, w] - ei * ti[b, w]
                                xi[a, w] += er * ti[b, w] + ei * tr[b, w]
                    cbase = moff[cidx[ck]]
                    for a in range(r):
                        g = cbase + clocal[clp[ck] + a]
                        for w in range(nl):
                            F[f0 + w, g] = complex(xr[a, w], xi[a, w])
                        for w in range(W):
                            tr[a, w] -= xr[a, w]
                            ti[a, w] -= xi[a, w]
                ck = cptr[j]
                cbase = moff[cidx[ck]]
                for a in range(r):
                    g = cbase + clocal[clp[ck] + a]
                    for w in range(nl):
                        F[f0 + w, g] = complex(tr[a, w], ti[a, w])
            for w in range(W):
                ab[w] = 0.0
            for a in range(nt):
                for w in range(W):
                    Vr[a, w] = 0.0
                    Vi[a, w] = 0.0
                for b in range(nt):
                    for w in range(W):
                        Vr[a, w] += Yr[a, b, w] * Fr[b, w] - Yi[a, b, w] * Fi[b, w]
                        Vi[a, w] += Yr[a, b, w] * Fi[b, w] + Yi[a, b, w] * Fr[b, w]
                for w in range(W):
                    ab[w] += Fr[a, w] * Vr[a, w] + Fi[a, w] * Vi[a, w]
            for m in range(nL - npres[p], nL):
                lm = Lidx[l0 + m]
                col = v0c[off + lm]
                for w in range(W):
                    z = V0[fw[w], col]
                    Vr[lm, w] = z.real
                    Vi[lm, w] = z.imag
            for w in range(nl):
                f = f0 + w
                absorbed[f, p] = 0.5 * ab[w]
                for a in range(nt):
                    F[f, off + a] = complex(Fr[a, w], Fi[a, w])
                    V[f, off + a] = complex(Vr[a, w], Vi[a, w])


# -- the audit's per-DOF passes (assembly_checks), for results of the compiled kernel -----


@_tjh
def _mag(z):
    """``|z|`` without overflow or underflow, and without a libm call (hypot)."""
    a, b = abs(z.real), abs(z.imag)
    s = max(a, b)
    if s == 0.0:  # (most joints' external force: abs would be a libm hypot call)
        return 0.0
    if s != s or s == np.inf:
        return abs(z)
    t = min(a, b) / s  # a quotient, not s times 1/s: 1/s overflows for a subnormal s
    return s * np.sqrt(1.0 + t * t)


@_tjh
def _nanmax(best, x):
    """``max`` that keeps a NaN, as numpy's."""
    if best != best or x != x:
        return np.nan
    return x if x > best else best


#: Sums of squares between these take :func:`audit_batch`'s one-pass path (a third of
#: its time at r = 3): every component is then under 1e100, so no square overflows and
#: none that underflows matters at the audit's floor.
PLAIN_LO, PLAIN_HI = 1e-200, 1e200


@_tja
def audit_batch(F, V, offs, sizes, order, starts, firsts, ext, floor,
                scales, through, vres, fres, plain_at):
    """The per-DOF quantities of :func:`vibropower.audit.assembly_checks.check_assembly`, one
    pass per frequency, with its formulas: per part ``1/2 ||f|| ||v||`` (``scales``) and
    ``1/2 Re(f^H v)`` (``through``); per frequency the joints' worst velocity residual
    ``|v_m - v_first| / max(|v_first|, floor max|v|, tiny)`` (``vres``) and force residual
    ``|sum f - ext| / max(sum |f| + |ext|, floor max(...), tiny)`` (``fres``).  Joint
    ``k``'s members are ``order[starts[k]:starts[k+1]]``, its first DOF ``firsts[k]``.
    Norms and moduli unscaled at the frequencies where no square can overflow or matter
    in underflow (:data:`PLAIN_LO`), scaled as numpy's elsewhere: the same to rounding;
    ``plain_at[f]`` says which (there, every force and velocity is finite).
    """
    nf = F.shape[0]
    n = sizes.shape[0]
    nj = firsts.shape[0]
    tiny = np.finfo(np.float64).tiny
    fsum = np.empty(nj, dtype=np.complex128)
    fabs = np.empty(nj)
    for f in range(nf):
        vmax = 0.0
        plain = True  # every part's sums of squares in (PLAIN_LO, PLAIN_HI)
        for p in range(n):
            o, m = offs[p], sizes[p]
            sf, sv, pw, big = 0.0, 0.0, 0.0, 0.0
            for a in range(o, o + m):  # plain sums of squares: one pass where they
                # neither overflow nor underflow (the scaled pass below agrees to rounding)
                x, y = F[f, a], V[f, a]
                sf += x.real * x.real + x.imag * x.imag
                w = y.real * y.real + y.imag * y.imag
                sv += w
                big = max(big, w)
                pw += x.real * y.real + x.imag * y.imag
            if PLAIN_LO < sf < PLAIN_HI and PLAIN_LO < sv < PLAIN_HI:  # (not NaN, inf, 0)
                vmax = _nanmax(vmax, np.sqrt(big))
                scales[f, p] = 0.5 * np.sqrt(sf) * np.sqrt(sv)
                through[f, p] = 0.5 * pw
                continue
            plain = False
            sf, sv, pw = 0.0, 0.0, 0.0
            mf, mv = 0.0, 0.0
            for a in range(o, o + m):  # scaled 2-norms: the largest component first
                x, y = F[f, a], V[f, a]
                mf = max(mf, abs(x.real), abs(x.imag))
                mv = max(mv, abs(y.real), abs(y.imag))
                pw += x.real * y.real + x.imag * y.imag
            # scaled by the part's largest component (never overflows; mv = inf or NaN
            # leaves inf or NaN, as numpy's norms do)
            kf = 1.0 / mf if mf > 0.0 else 0.0
            kv = 1.0 / mv if mv > 0.0 else 0.0
            big = 0.0
            for a in range(o, o + m):
                x, y = F[f, a], V[f, a]
                sf += (x.real * kf) ** 2 + (x.imag * kf) ** 2
                w = (y.real * kv) ** 2 + (y.imag * kv) ** 2
                sv += w
                big = _nanmax(big, w)
            if m:
                vmax = _nanmax(vmax, mv * np.sqrt(big) if mv > 0.0 else 0.0)
            scales[f, p] = 0.5 * (mf * np.sqrt(sf)) * (mv * np.sqrt(sv))
            through[f, p] = 0.5 * pw
        plain_at[f] = plain
        if nj == 0:
            continue
        worst = 0.0
        fmax = 0.0
        for k in range(nj):
            g0 = firsts[k]
            v0 = V[f, g0]
            acc = 0.0j
            sa = _mag(ext[f, k])
            if plain:  # every |f|, |v| within 1e100 (the sums' bounds): plain moduli,
                # no scaling (below 1e-154 they lose digits, but such a term is under
                # 1e-40 of the floor's scale)
                vs = max(max(np.sqrt(v0.real * v0.real + v0.imag * v0.imag), floor * vmax),
                         tiny)
                d2 = 0.0  # the joint's largest |v_m - v_first|^2: one root and one
                # division per joint (both monotonic and correctly rounded: the same max)
                for q in range(starts[k], starts[k + 1]):
                    g = order[q]
                    d = V[f, g] - v0
                    d2 = max(d2, d.real * d.real + d.imag * d.imag)
                    x = F[f, g]
                    acc += x
                    sa += np.sqrt(x.real * x.real + x.imag * x.imag)
                worst = max(worst, np.sqrt(d2) / vs)
            else:
                vs = max(max(_mag(v0), floor * vmax), tiny)
                for q in range(starts[k], starts[k + 1]):
                    g = order[q]
                    worst = _nanmax(worst, _mag(V[f, g] - v0) / vs)
                    acc += F[f, g]
                    sa += _mag(F[f, g])
            fsum[k] = acc
            fabs[k] = sa
            fmax = _nanmax(fmax, sa)
        vres[f] = worst
        worst = 0.0
        for k in range(nj):
            den = max(max(fabs[k], floor * fmax), tiny)
            worst = _nanmax(worst, _mag(fsum[k] - ext[f, k]) / den)
        fres[f] = worst
