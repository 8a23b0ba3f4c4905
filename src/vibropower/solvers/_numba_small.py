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

__all__ = ["schur_batch", "tree_batch", "audit_batch"]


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


# -- the whole tree recursion of mobility parts ---------------------------------------
# Parts outside, a block of frequencies ("lanes") inside.  Every array crossing a call or
# bound to a new name costs two atomic reference counts, as much as a 3x3 step: so a part's
# matrix is fetched from the typed list once per block, the scratch is indexed (never
# sliced) in the lane loops, and the one helper, the batched solve, is called once per step
# and block with its loops written out.

_tj = njit(cache=True, error_model="numpy")


@_tj
def _solve_lanes(Ab, Bb, Xb, extra, probe, rcb, nl, r, m):
    """``Xb[l] = Ab[l]^-1 Bb[l]`` (r x r, r x m) for lanes ``l < nl``, lowering ``rcb[l]``
    to the estimate of :func:`schur_batch`; returns False if one ``Ab[l]`` is exactly
    singular.  ``Ab`` is overwritten by its LU factors."""
    perm = np.empty(r, dtype=np.int64)
    dinv = np.empty(r, dtype=np.complex128)
    out = np.empty(r, dtype=np.complex128)
    pn = 0.0
    for i in range(r):
        pn += probe[i].real * probe[i].real + probe[i].imag * probe[i].imag
    for l in range(nl):
        na = 0.0
        for i in range(r):
            perm[i] = i
            for c in range(r):
                v = Ab[l, i, c]
                na += v.real * v.real + v.imag * v.imag
        pmin, pmax = np.inf, 0.0
        for j in range(r):  # LU with partial pivoting (|re| + |im| ranking), as _factor
            best, pv = -1.0, j
            for i in range(j, r):
                a = abs(Ab[l, i, j].real) + abs(Ab[l, i, j].imag)
                if a > best:
                    best, pv = a, i
            if pv != j:
                for c in range(r):
                    t = Ab[l, j, c]
                    Ab[l, j, c] = Ab[l, pv, c]
                    Ab[l, pv, c] = t
                t2 = perm[j]
                perm[j] = perm[pv]
                perm[pv] = t2
            d = Ab[l, j, j]
            a = abs(d)
            pmin = min(pmin, a)
            pmax = max(pmax, a)
            if a == 0.0:
                return False
            inv = 1.0 / d
            dinv[j] = inv
            for i in range(j + 1, r):
                li = Ab[l, i, j] * inv
                Ab[l, i, j] = li
                for c in range(j + 1, r):
                    Ab[l, i, c] -= li * Ab[l, j, c]
        nb, nx, xp = 0.0, 0.0, 0.0
        for k in range(m + 1):  # the right-hand sides, then the probe
            for i in range(r):
                out[i] = Bb[l, perm[i], k] if k < m else probe[perm[i]]
            for i in range(r):
                acc = out[i]
                for c in range(i):
                    acc -= Ab[l, i, c] * out[c]
                out[i] = acc
            for i in range(r - 1, -1, -1):
                acc = out[i]
                for c in range(i + 1, r):
                    acc -= Ab[l, i, c] * out[c]
                out[i] = acc * dinv[i]
            if k < m:
                for i in range(r):
                    x = out[i]
                    Xb[l, i, k] = x
                    b = Bb[l, i, k]
                    nb += b.real * b.real + b.imag * b.imag
                    nx += x.real * x.real + x.imag * x.imag
            else:
                for i in range(r):
                    xp += out[i].real * out[i].real + out[i].imag * out[i].imag
        est = pmin / pmax
        if xp > 0.0:
            est = min(est, np.sqrt(pn / xp) / np.sqrt(na))
        if nx > 0.0 and nb > 0.0:
            est = min(est, np.sqrt(nb / nx) / (np.sqrt(na) + extra[l]))
        rcb[l] = min(rcb[l], min(est, 1.0))
    return True


@_tj
def tree_batch(mats, midx, post, moff, iptr, iidx, Lptr, Lidx, eptr, eidx, npres,
               bptr, bif, bstart, rif, cptr, cidx, clp, clocal, plp, plocal,
               extoff, hasext, EXT, v0c, V0, sMe, su, sX, sYc, sg, srec, stotal,
               probes, rmax, lanes, F, V, rc, absorbed, err):
    """The tree recursion of :mod:`.tree` for parts that are all mobilities.

    ``post``: parts leaves first (its reverse is the pre-order of the forward sweep).  Per
    part ``p`` its local parent-interface DOFs ``iidx[iptr[p]:iptr[p+1]]``, loaded DOFs
    ``Lidx[..]`` (child-interface blocks ``bif``/``bstart`` first, then ``npres[p]``
    prescribed ones) and forced ones ``eidx[..]``; per interface ``j`` its size ``rif[j]``,
    children ``cidx[cptr[j]:cptr[j+1]]`` with their local DOFs at ``clocal[clp[..]]``, the
    parent's at ``plocal[plp[j]]``, its external forces ``EXT[:, extoff[j]:]``.  ``s*``:
    offsets into the scratch row of one frequency (``stotal`` entries; ``lanes``
    frequencies at a time).  Writes ``F`` (known forces given on entry), ``V``, ``rc``
    (worst estimate per frequency) and ``absorbed`` = ``1/2 Re(f^H Y f)`` per part (the
    audit's own-matrix power, from the final forces); ``err = [kind, index]`` on an
    exactly singular step (kind 1: the combination at interface index, 2: the
    condensation of part index).
    """
    nf = F.shape[0]
    n = post.shape[0]
    S = np.zeros((lanes, stotal), dtype=np.complex128)
    Ab = np.empty((lanes, rmax, rmax), dtype=np.complex128)
    Bb = np.empty((lanes, rmax, rmax + 1), dtype=np.complex128)
    Xb = np.empty((lanes, rmax, rmax + 1), dtype=np.complex128)
    ex = np.empty(lanes)
    rcb = np.empty(lanes)
    fe = np.empty(max(rmax, 1), dtype=np.complex128)
    tot = np.empty(rmax, dtype=np.complex128)
    tmp = np.empty(rmax, dtype=np.complex128)
    for f0 in range(0, nf, lanes):
        nl = min(lanes, nf - f0)
        for l in range(nl):
            rcb[l] = 1.0
        # -- backward: leaves first -------------------------------------------------
        for t in range(n):
            p = post[t]
            Y = mats[midx[p]]
            off = moff[p]
            for q in range(bptr[p], bptr[p + 1]):  # subtrees in parallel at interface j
                j = bif[q]
                r = rif[j]
                ya, ga = sYc[j], sg[j]
                c0 = cidx[cptr[j]]
                for l in range(nl):
                    for a in range(r * r):
                        S[l, ya + a] = S[l, sMe[c0] + a]
                    for a in range(r):
                        S[l, ga + a] = S[l, su[c0] + a]
                for k in range(1, cptr[j + 1] - cptr[j]):
                    cb = cidx[cptr[j] + k]
                    yb, ub = sMe[cb], su[cb]
                    for l in range(nl):
                        nyb = 0.0
                        for a in range(r):
                            for b in range(r):
                                w = S[l, yb + a * r + b]
                                nyb += w.real * w.real + w.imag * w.imag
                                Ab[l, a, b] = S[l, ya + a * r + b] + w
                                Bb[l, a, b] = S[l, ya + a * r + b]
                            Bb[l, a, r] = S[l, ga + a] - S[l, ub + a]
                        ex[l] = np.sqrt(nyb)
                    if not _solve_lanes(Ab, Bb, Xb, ex, probes[r], rcb, nl, r, r + 1):
                        err[0] = 1
                        err[1] = j
                        return
                    rec = srec[j] + (k - 1) * r * (r + 1)
                    for l in range(nl):
                        for a in range(r):
                            for b in range(r + 1):
                                S[l, rec + a * (r + 1) + b] = Xb[l, a, b]
                        for a in range(r):  # Y_ab = Y_b X[:, :r], u_ab = Y_b X[:, r] + u_b
                            for b in range(r + 1):
                                acc = 0.0j
                                for c in range(r):
                                    acc += S[l, yb + a * r + c] * Xb[l, c, b]
                                if b < r:
                                    S[l, ya + a * r + b] = acc
                                else:
                                    S[l, ga + a] = acc + S[l, ub + a]
                if hasext[j]:
                    for l in range(nl):
                        for a in range(r):
                            acc = 0.0j
                            for b in range(r):
                                acc += S[l, ya + a * r + b] * EXT[f0 + l, extoff[j] + b]
                            S[l, ga + a] += acc
            i0, ni = iptr[p], iptr[p + 1] - iptr[p]
            l0, nL = Lptr[p], Lptr[p + 1] - Lptr[p]
            e0, ne = eptr[p], eptr[p + 1] - eptr[p]
            me, uu, x0 = sMe[p], su[p], sX[p]
            if nL == 0:
                for l in range(nl):
                    f = f0 + l
                    for a in range(ni):
                        ia = iidx[i0 + a]
                        acc = 0.0j
                        for c in range(ne):
                            acc += Y[f, ia, eidx[e0 + c]] * F[f, off + eidx[e0 + c]]
                        S[l, uu + a] = acc
                        for b in range(ni):
                            S[l, me + a * ni + b] = Y[f, ia, iidx[i0 + b]]
                continue
            for l in range(nl):
                f = f0 + l
                for c in range(ne):
                    fe[c] = F[f, off + eidx[e0 + c]]
                for a in range(nL):
                    la = Lidx[l0 + a]
                    for b in range(nL):
                        Ab[l, a, b] = Y[f, la, Lidx[l0 + b]]
                    for b in range(ni):
                        Bb[l, a, b] = Y[f, la, iidx[i0 + b]]
                    acc = 0.0j
                    for c in range(ne):
                        acc += Y[f, la, eidx[e0 + c]] * fe[c]
                    Bb[l, a, ni] = -acc
                nyc = 0.0
                for q in range(bptr[p], bptr[p + 1]):
                    j = bif[q]
                    s = bstart[q]
                    r = rif[j]
                    for a in range(r):
                        for b in range(r):
                            w = S[l, sYc[j] + a * r + b]
                            nyc += w.real * w.real + w.imag * w.imag
                            Ab[l, s + a, s + b] += w
                        Bb[l, s + a, ni] += S[l, sg[j] + a]
                for m in range(nL - npres[p], nL):
                    Bb[l, m, ni] += V0[f, v0c[off + Lidx[l0 + m]]]
                ex[l] = np.sqrt(nyc) if ni > 0 else 0.0
            if not _solve_lanes(Ab, Bb, Xb, ex, probes[nL], rcb, nl, nL, ni + 1):
                err[0] = 2
                err[1] = p
                return
            for l in range(nl):
                f = f0 + l
                for a in range(nL):
                    for b in range(ni + 1):
                        S[l, x0 + a * (ni + 1) + b] = Xb[l, a, b]
                for a in range(ni):  # M_e = Y_ii - Y_iL X[:, :ni], u = Y_iL X[:, ni] + Y_ie F_e
                    ia = iidx[i0 + a]
                    for b in range(ni + 1):
                        acc = 0.0j
                        for m in range(nL):
                            acc += Y[f, ia, Lidx[l0 + m]] * Xb[l, m, b]
                        if b < ni:
                            S[l, me + a * ni + b] = Y[f, ia, iidx[i0 + b]] - acc
                        else:
                            for c in range(ne):
                                acc += Y[f, ia, eidx[e0 + c]] * F[f, off + eidx[e0 + c]]
                            S[l, uu + a] = acc
        for l in range(nl):
            rc[f0 + l] = rcb[l]
        # -- forward: forces from the roots down, then velocities ---------------------
        for t in range(n - 1, -1, -1):
            p = post[t]
            Y = mats[midx[p]]
            nt = Y.shape[1]
            off = moff[p]
            i0, ni = iptr[p], iptr[p + 1] - iptr[p]
            l0, nL = Lptr[p], Lptr[p + 1] - Lptr[p]
            x0 = sX[p]
            for l in range(nl):
                f = f0 + l
                for a in range(ni):
                    tmp[a] = F[f, off + iidx[i0 + a]]
                for m in range(nL):
                    acc = S[l, x0 + m * (ni + 1) + ni]
                    for a in range(ni):
                        acc -= S[l, x0 + m * (ni + 1) + a] * tmp[a]
                    F[f, off + Lidx[l0 + m]] = acc
                for q in range(bptr[p], bptr[p + 1]):
                    j = bif[q]
                    r = rif[j]
                    for a in range(r):
                        x = -F[f, off + plocal[plp[j] + a]]
                        if hasext[j]:
                            x += EXT[f, extoff[j] + a]
                        tot[a] = x
                    for k in range(cptr[j + 1] - cptr[j] - 1, 0, -1):
                        rec = srec[j] + (k - 1) * r * (r + 1)
                        ck = cptr[j] + k
                        for a in range(r):
                            acc = S[l, rec + a * (r + 1) + r]
                            for b in range(r):
                                acc += S[l, rec + a * (r + 1) + b] * tot[b]
                            tmp[a] = acc
                        for a in range(r):
                            F[f, moff[cidx[ck]] + clocal[clp[ck] + a]] = tmp[a]
                            tot[a] -= tmp[a]
                    ck = cptr[j]
                    for a in range(r):
                        F[f, moff[cidx[ck]] + clocal[clp[ck] + a]] = tot[a]
                ab = 0.0
                for a in range(nt):
                    acc = 0.0j
                    for b in range(nt):
                        acc += Y[f, a, b] * F[f, off + b]
                    V[f, off + a] = acc
                    x = F[f, off + a]
                    ab += x.real * acc.real + x.imag * acc.imag
                absorbed[f, p] = 0.5 * ab
                for m in range(nL - npres[p], nL):
                    V[f, off + Lidx[l0 + m]] = V0[f, v0c[off + Lidx[l0 + m]]]


# -- the audit's per-DOF passes (assembly_checks), for results of the compiled kernel -----


@_tj
def _mag(z):
    """``|z|`` without overflow or underflow, and without a libm call (hypot)."""
    a, b = abs(z.real), abs(z.imag)
    s = max(a, b)
    if s == 0.0 or s != s or s == np.inf:
        return abs(z)
    inv = 1.0 / s
    a *= inv
    b *= inv
    return s * np.sqrt(a * a + b * b)


@_tj
def _nanmax(best, x):
    """``max`` that keeps a NaN, as numpy's."""
    if best != best or x != x:
        return np.nan
    return x if x > best else best


@_tj
def audit_batch(F, V, offs, sizes, order, starts, firsts, ext, floor,
                scales, through, vres, fres):
    """The per-DOF quantities of :func:`vibropower.assembly_checks.check_assembly`, one
    pass per frequency, with its formulas: per part ``1/2 ||f|| ||v||`` (``scales``) and
    ``1/2 Re(f^H v)`` (``through``); per frequency the joints' worst velocity residual
    ``|v_m - v_first| / max(|v_first|, floor max|v|, tiny)`` (``vres``) and force residual
    ``|sum f - ext| / max(sum |f| + |ext|, floor max(...), tiny)`` (``fres``).  Joint
    ``k``'s members are ``order[starts[k]:starts[k+1]]``, its first DOF ``firsts[k]``.
    """
    nf = F.shape[0]
    n = sizes.shape[0]
    nj = firsts.shape[0]
    tiny = np.finfo(np.float64).tiny
    fsum = np.empty(nj, dtype=np.complex128)
    fabs = np.empty(nj)
    for f in range(nf):
        vmax = 0.0
        for p in range(n):
            o, m = offs[p], sizes[p]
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
        if nj == 0:
            continue
        worst = 0.0
        fmax = 0.0
        for k in range(nj):
            g0 = firsts[k]
            v0 = V[f, g0]
            vs = max(max(_mag(v0), floor * vmax), tiny)
            acc = 0.0j
            sa = _mag(ext[f, k])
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
