"""The whole EMM recursion as one compiled (numba) kernel, frequency loop inside.

Optional: used by :mod:`.emm` when numba is importable (``pip install vibropower[fast]``),
``OPTIONS["numba"]`` is set, the interfaces are at most ``OPTIONS["numba_r"]`` DOFs and
the EMMs / VTMs are not kept.  This module imports numba, so it is only ever imported
lazily (never by ``import vibropower``).

For each frequency the kernel runs, with the formulas of :mod:`.emm`:

* the backward sweep: per mobility substructure ``A = m22 + M_e``, an LU with partial
  pivoting (by ``|z|``) of ``A`` solving ``A [G | h] = [m21 | u]``, then
  ``M_e <- m11 - m12 G`` and ``u <- m12 h``; per series element ``M_e <- C + M_e``;
* the start solve (prescribed ``V_1``: ``M_1e F_1 = V_1 - u_1``), the forward sweep
  ``F_(k+1) = G_k F_k - h_k`` and the velocity recovery, with the cancellation-guarded
  rule of :func:`.emm._velocity` (``OPTIONS["robust_velocity"]``).  One difference: the
  numpy path, once any frequency of a chunk cancels, keeps the better side at every
  frequency of the chunk; here the other side is computed and compared only at the
  frequencies that cancel (ratio above ``CANCELLATION``).  Both sides are equal in exact
  arithmetic, so the two rules differ by round-off only.

Two kernels, equal up to round-off: :func:`_emm_lanes` (default) runs the whole chain
on a block of ``LANES`` frequencies at a time, with real and imaginary parts in scratch
arrays whose last, contiguous axis is the frequency (the compiler vectorises the
complex arithmetic over it; pivoting is per frequency); its scratch is per block
(``[G_k | h_k]`` for the block), so memory is the outputs alone.  :func:`_emm_kernel`
runs substructure outer, frequency inner and stores ``[G_k | h_k]`` per frequency (the
caller chunks, :func:`bytes_per_freq`).

The rcond estimate has the semantics of the numpy LAPACK path
(:func:`._linalg._rcond`): per step ``||B|| / ((||A|| + ||M_e||) ||X||)`` (Frobenius,
``B = [m21 | u]``, ``X = A^-1 B``), for the start solve ``||b|| / (||M_1e|| ||F_1||)``;
NaN (``B = 0``) counts as 1; the minimum over all, capped at 1, per frequency.

An exactly zero pivot stops the kernel and reports the substructure (its index, or ``n``
for the start solve); the caller raises :class:`numpy.linalg.LinAlgError`, as LAPACK
would.  A NaN pivot does not stop it (the result is NaN there, as with LAPACK).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.typed import List

__all__ = ["emm_numba", "bytes_per_freq"]

#: LLVM fast-math flags: contraction (FMA), reassociation and reciprocal division only;
#: not ``nnan`` / ``ninf``, so NaN and inf propagate and compare as IEEE says.
_FM = {"contract", "reassoc", "arcp"}


@njit(cache=True, error_model="numpy", fastmath=_FM, inline="always")
def _inv(z):
    """``1 / z`` as ``conj(z) / |z|^2`` (numba's complex division guards overflow)."""
    d = 1.0 / (z.real * z.real + z.imag * z.imag)
    return complex(z.real * d, -z.imag * d)


@njit(cache=True, error_model="numpy", fastmath=_FM, inline="always")
def _abs2(z):
    return z.real * z.real + z.imag * z.imag


@njit(cache=True, error_model="numpy", fastmath=_FM, inline="always")
def _pivot_ratio(A, m):
    """``min |U_jj| / max |U_jj|`` of an LU factor held in ``A[:m, :m]``.

    A cheap near-singularity flag that, unlike ``||b|| / (||A|| ||x||)``, does not miss a
    singular but consistent system (``b`` in the range of ``A``: e.g. three collinear
    points of a rigid body moving together), whose solution is finite but arbitrary.
    """
    lo = np.inf
    hi = 0.0
    for j in range(m):
        a = _abs2(A[j, j])
        lo = min(lo, a)
        hi = max(hi, a)
    return np.sqrt(lo / hi) if hi > 0 else 1.0


@njit(cache=True, error_model="numpy", fastmath=_FM)
def _lu_solve(A, B, m, nc, X):
    """Solve ``A[:m, :m] X = B[:m, :nc]`` in place (A, B overwritten); False if singular."""
    for j in range(m):
        p = j
        best = _abs2(A[j, j])
        for i in range(j + 1, m):
            a = _abs2(A[i, j])
            if a > best:
                best = a
                p = i
        if best == 0.0:
            return False
        if p != j:
            for c in range(j, m):
                t = A[j, c]
                A[j, c] = A[p, c]
                A[p, c] = t
            for c in range(nc):
                t = B[j, c]
                B[j, c] = B[p, c]
                B[p, c] = t
        inv = _inv(A[j, j])
        for i in range(j + 1, m):
            ell = A[i, j] * inv
            if ell != 0:
                for c in range(j + 1, m):
                    A[i, c] -= ell * A[j, c]
                for c in range(nc):
                    B[i, c] -= ell * B[j, c]
    for i in range(m - 1, -1, -1):
        inv = _inv(A[i, i])
        for c in range(nc):
            s = B[i, c]
            for q in range(i + 1, m):
                s -= A[i, q] * X[q, c]
            X[i, c] = s * inv
    return True


@njit(cache=True, error_model="numpy", fastmath=_FM)
def _emm_kernel(mats, kind, idx, r, start, end, start_force, end_force, track, want_rc,
                robust, cancel, Fout, Vout, rc, err):
    # Substructure outer, frequency inner: each substructure's array is fetched once per
    # sweep (a typed-list access per frequency and step cost ~0.2 us), and the state
    # (M_e, u) and the step results [G_k | h_k] are held per frequency.
    nf = end.shape[0]
    n = kind.shape[0]
    rmax = 1
    for k in range(n + 1):
        rmax = max(rmax, r[k])
    off = np.zeros(n + 2, np.int64)
    for k in range(n + 1):
        off[k + 1] = off[k] + r[k]
    xoff = np.zeros(n + 1, np.int64)
    for k in range(n):
        xoff[k + 1] = xoff[k] + r[k + 1] * (r[k] + 1)
    Xbuf = np.empty((nf, max(xoff[n], 1)), np.complex128)
    A = np.empty((rmax, rmax), np.complex128)
    B = np.empty((rmax, rmax + 1), np.complex128)
    X = np.empty((rmax, rmax + 1), np.complex128)
    Me = np.zeros((nf, rmax, rmax), np.complex128)
    u = np.zeros((nf, rmax), np.complex128)
    t1 = np.empty(rmax, np.complex128)
    t2 = np.empty(rmax, np.complex128)
    last = n - 1
    re_ = r[n]
    ext = 1 if track else 0
    for f in range(nf):
        rc[f] = 1.0
    # -- backward sweep -------------------------------------------------------------------
    if not end_force:
        first = last
        if track:
            for f in range(nf):
                for i in range(re_):
                    u[f, i] = end[f, i]
    else:
        Y = mats[idx[last]]
        ri = r[last]
        for f in range(nf):
            for i in range(ri):
                for j in range(ri):
                    Me[f, i, j] = Y[f, i, j]
                s = 0.0j
                if track:
                    for j in range(re_):
                        s += Y[f, i, ri + j] * end[f, j]
                u[f, i] = -s
        first = last - 1
    for k in range(first, -1, -1):
        Y = mats[idx[k]]
        ri = r[k]
        ro = r[k + 1]
        if kind[k] == 1:  # series: M_e <- C + M_e
            for f in range(nf):
                for i in range(ri):
                    for j in range(ri):
                        Me[f, i, j] += Y[f, i, j]
            continue
        nc = ri + ext
        base = xoff[k]
        for f in range(nf):
            nA = 0.0
            nM = 0.0
            nB = 0.0
            for i in range(ro):
                for j in range(ro):
                    m = Me[f, i, j]
                    a = Y[f, ri + i, ri + j] + m
                    A[i, j] = a
                    nA += _abs2(a)
                    nM += _abs2(m)
                for j in range(ri):
                    b = Y[f, ri + i, j]
                    B[i, j] = b
                    nB += _abs2(b)
                if track:
                    B[i, ri] = u[f, i]
                    nB += _abs2(u[f, i])
            if ro:
                if not _lu_solve(A, B, ro, nc, X):
                    err[0] = k
                    return
                nX = 0.0
                for i in range(ro):
                    for c in range(nc):
                        x = X[i, c]
                        Xbuf[f, base + i * (ri + 1) + c] = x
                        nX += _abs2(x)
                if want_rc:
                    val = np.sqrt(nB) / ((np.sqrt(nA) + np.sqrt(nM)) * np.sqrt(nX))
                    val = min(val, _pivot_ratio(A, ro))
                    if val < rc[f]:
                        rc[f] = val
            # M_e <- m11 - m12 G ; u <- m12 h
            for i in range(ri):
                for j in range(ri):
                    s = Y[f, i, j]
                    for q in range(ro):
                        s -= Y[f, i, ri + q] * X[q, j]
                    Me[f, i, j] = s
                s = 0.0j
                if track:
                    for q in range(ro):
                        s += Y[f, i, ri + q] * X[q, ri]
                u[f, i] = s
    # -- F_1 ------------------------------------------------------------------------------
    r0 = r[0]
    for f in range(nf):
        if start_force:
            for i in range(r0):
                Fout[f, i] = start[f, i]
        elif r0:
            nA = 0.0
            nB = 0.0
            for i in range(r0):
                for j in range(r0):
                    A[i, j] = Me[f, i, j]
                    nA += _abs2(Me[f, i, j])
                b = start[f, i] - u[f, i]
                B[i, 0] = b
                nB += _abs2(b)
            if not _lu_solve(A, B, r0, 1, X):
                err[0] = n
                return
            nX = 0.0
            for i in range(r0):
                Fout[f, i] = X[i, 0]
                nX += _abs2(X[i, 0])
            if want_rc:
                val = np.sqrt(nB) / (np.sqrt(nA) * np.sqrt(nX))
                val = min(val, _pivot_ratio(A, r0))
                if val < rc[f]:
                    rc[f] = val
    # -- forward sweep --------------------------------------------------------------------
    for k in range(n):
        ri = r[k]
        ro = r[k + 1]
        o, o1 = off[k], off[k + 1]
        base = xoff[k]
        for f in range(nf):
            if kind[k] == 1:
                for i in range(ri):
                    Fout[f, o1 + i] = Fout[f, o + i]
            elif k == last and end_force:
                for i in range(ro):
                    Fout[f, o1 + i] = end[f, i]
            else:
                for i in range(ro):
                    row = base + i * (ri + 1)
                    s = -Xbuf[f, row + ri] if track else 0.0j
                    for q in range(ri):
                        s += Xbuf[f, row + q] * Fout[f, o + q]
                    Fout[f, o1 + i] = s
    # -- velocities -----------------------------------------------------------------------
    on = off[n]
    if not end_force:
        for f in range(nf):
            for i in range(re_):
                Vout[f, on + i] = end[f, i]
    else:
        Y = mats[idx[last]]
        ri = r[last]
        ol = off[last]
        for f in range(nf):
            for i in range(re_):
                s = 0.0j
                for j in range(ri):
                    s += Y[f, ri + i, j] * Fout[f, ol + j]
                for j in range(re_):
                    s -= Y[f, ri + i, ri + j] * end[f, j]
                Vout[f, on + i] = s
    for k in range(n - 1, -1, -1):
        Y = mats[idx[k]]
        ri = r[k]
        ro = r[k + 1]
        o, o1 = off[k], off[k + 1]
        if kind[k] == 1:
            for f in range(nf):
                for i in range(ri):
                    s = Vout[f, o1 + i]
                    for j in range(ri):
                        s += Y[f, i, j] * Fout[f, o + j]
                    Vout[f, o + i] = s
            continue
        check = robust and k > 0 and ri > 0 and kind[k - 1] == 0
        P = mats[idx[k - 1]] if k > 0 else Y
        rp = r[k - 1] if k > 0 else 0
        op = off[k - 1] if k > 0 else 0
        for f in range(nf):
            n1 = 0.0
            n2 = 0.0
            nv = 0.0
            for i in range(ri):
                a = 0.0j
                for j in range(ri):
                    a += Y[f, i, j] * Fout[f, o + j]
                b = 0.0j
                for j in range(ro):
                    b += Y[f, i, ri + j] * Fout[f, o1 + j]
                Vout[f, o + i] = a - b
                n1 += _abs2(a)
                n2 += _abs2(b)
                nv += _abs2(a - b)
            if not check:
                continue
            ratio = (np.sqrt(n1) + np.sqrt(n2)) / np.sqrt(nv) if nv > 0 else (
                np.inf if n1 + n2 > 0 else np.nan)
            if not ratio > cancel:
                continue
            # the other side: V_k = m21' F_(k-1) - m22' F_k of S_(k-1)
            n1 = 0.0
            n2 = 0.0
            nv = 0.0
            for i in range(ri):
                a = 0.0j
                for j in range(rp):
                    a += P[f, rp + i, j] * Fout[f, op + j]
                b = 0.0j
                for j in range(ri):
                    b += P[f, rp + i, rp + j] * Fout[f, o + j]
                t1[i] = a
                t2[i] = b
                n1 += _abs2(a)
                n2 += _abs2(b)
                nv += _abs2(a - b)
            other = (np.sqrt(n1) + np.sqrt(n2)) / np.sqrt(nv) if nv > 0 else (
                np.inf if n1 + n2 > 0 else np.nan)
            if other < ratio:
                for i in range(ri):
                    Vout[f, o + i] = t1[i] - t2[i]


#: Use the lane-blocked kernel :func:`_emm_lanes` (True, measured 5-15 % faster) or
#: :func:`_emm_kernel` (False: the simpler reference, substructure outer, frequency inner).
LANES_ON = [True]


def bytes_per_freq(sizes) -> float:
    """Kernel storage per frequency: the outputs, plus (one frequency at a time kernel)
    ``[G_k | h_k]`` and the state; the lane kernel's scratch is per block of lanes."""
    out = 32.0 * sum(sizes)
    if LANES_ON[0]:
        return out
    step = sum(sizes[k + 1] * (sizes[k] + 1) for k in range(len(sizes) - 1))
    rmax = max(sizes)
    return out + 16.0 * (step + rmax * (rmax + 1))


def emm_numba(subs, sizes, start_kind, start, end_kind, end, sl, rcond, robust, cancel):
    """EMM on the frequency slice ``sl``; returns ``(forces, velocities, extra)`` as
    :func:`.emm.emm_chunk` (forces and velocities are column views of two arrays).

    ``start`` and ``end`` are the chunk's boundary values.  Raises
    :class:`numpy.linalg.LinAlgError` naming the substructure on an exactly zero pivot.
    """
    n = len(subs)
    mats = List()
    slot: dict = {}
    idx = np.empty(n, np.int64)
    kind = np.empty(n, np.int64)
    for k, sub in enumerate(subs):  # repeated (periodic) substructures share one array
        key = id(sub)
        if key not in slot:
            a = sub.compliance() if sub.form == "series" else sub.mobility()
            slot[key] = len(mats)
            mats.append(np.ascontiguousarray(a[sl], dtype=np.complex128))
        idx[k] = slot[key]
        kind[k] = 1 if sub.form == "series" else 0
    r = np.asarray(sizes, dtype=np.int64)
    start = np.ascontiguousarray(start, dtype=np.complex128)
    end = np.ascontiguousarray(end, dtype=np.complex128)
    nf = end.shape[0]
    total = int(r.sum())
    Fout = np.empty((nf, total), np.complex128)
    Vout = np.empty((nf, total), np.complex128)
    rc = np.ones(nf)
    err = np.full(1, -1, np.int64)
    track = bool(np.any(end != 0))
    kernel = _emm_lanes if LANES_ON[0] else _emm_kernel
    kernel(mats, kind, idx, r, start, end, start_kind == "force", end_kind == "force",
                track, bool(rcond), bool(robust), float(cancel), Fout, Vout, rc, err)
    if err[0] >= 0:
        k = int(err[0])
        if k == n:
            raise np.linalg.LinAlgError(
                f"substructure {subs[0].name!r}: the equivalent mobility at its input "
                "(interface 1) is exactly singular at some frequency")
        raise np.linalg.LinAlgError(
            f"substructure {subs[k].name!r}: its loaded output matrix m22 + M_e is "
            "exactly singular at some frequency")
    bounds = np.concatenate([[0], np.cumsum(r)])
    F = [Fout[:, bounds[k]:bounds[k + 1]] for k in range(n + 1)]
    V = [Vout[:, bounds[k]:bounds[k + 1]] for k in range(n + 1)]
    return F, V, {"rcond": rc if rcond else None}


#: Frequencies per lane block of :func:`_emm_lanes` (AVX-512 holds 8 doubles).
LANES = 8


@njit(cache=True, error_model="numpy", fastmath=_FM)
def _emm_lanes(mats, kind, idx, r, start, end, start_force, end_force, track, want_rc,
               robust, cancel, Fout, Vout, rc, err):
    """As :func:`_emm_kernel`, on blocks of ``LANES`` frequencies held as the last
    (contiguous) axis of real and imaginary scratch arrays, so that every complex
    operation is a short loop over frequencies that the compiler vectorises; pivoting is
    per frequency (lane)."""
    W = LANES
    nf = end.shape[0]
    n = kind.shape[0]
    rmax = 1
    for k in range(n + 1):
        rmax = max(rmax, r[k])
    off = np.zeros(n + 2, np.int64)
    for k in range(n + 1):
        off[k + 1] = off[k] + r[k]
    xoff = np.zeros(n + 1, np.int64)
    for k in range(n):
        xoff[k + 1] = xoff[k] + r[k + 1] * (r[k] + 1)
    Xr = np.empty((max(xoff[n], 1), W))
    Xi = np.empty((max(xoff[n], 1), W))
    Ar = np.empty((rmax, rmax, W))
    Ai = np.empty((rmax, rmax, W))
    Br = np.empty((rmax, rmax + 1, W))
    Bi = np.empty((rmax, rmax + 1, W))
    Sr = np.empty((rmax, rmax + 1, W))  # A^-1 B of the step
    Si = np.empty((rmax, rmax + 1, W))
    Cr = np.empty((rmax, rmax, W))  # m12 of the step
    Ci = np.empty((rmax, rmax, W))
    Mr = np.zeros((rmax, rmax, W))  # M_e
    Mi = np.zeros((rmax, rmax, W))
    ur = np.zeros((rmax, W))
    ui = np.zeros((rmax, W))
    total = off[n + 1]
    Fr = np.empty((max(total, 1), W))
    Fi = np.empty((max(total, 1), W))
    Vr = np.empty((max(total, 1), W))
    Vi = np.empty((max(total, 1), W))
    t1r = np.empty((rmax, W))
    t1i = np.empty((rmax, W))
    fw = np.empty(W, np.int64)
    nA = np.empty(W)
    nM = np.empty(W)
    nB = np.empty(W)
    nX = np.empty(W)
    n1 = np.empty(W)
    n2 = np.empty(W)
    nv = np.empty(W)
    ratio = np.empty(W)
    best = np.empty(W)
    piv = np.empty(W, np.int64)
    plo = np.empty(W, np.float64)  # smallest and largest |pivot|^2 per lane
    phi = np.empty(W, np.float64)
    ivr = np.empty(W)
    ivi = np.empty(W)
    sr = np.empty(W)
    si = np.empty(W)
    rcw = np.empty(W)
    last = n - 1
    re_ = r[n]
    ext = 1 if track else 0
    for f0 in range(0, nf, W):
        for w in range(W):
            fw[w] = min(f0 + w, nf - 1)  # padded lanes repeat the last frequency
            rcw[w] = 1.0
        # -- backward sweep -------------------------------------------------------------
        if not end_force:
            first = last
            for i in range(re_):
                for j in range(re_):
                    for w in range(W):
                        Mr[i, j, w] = 0.0
                        Mi[i, j, w] = 0.0
                for w in range(W):
                    z = end[fw[w], i] if track else 0.0j
                    ur[i, w] = z.real
                    ui[i, w] = z.imag
        else:
            Y = mats[idx[last]]
            ri = r[last]
            for i in range(ri):
                for j in range(ri):
                    for w in range(W):
                        z = Y[fw[w], i, j]
                        Mr[i, j, w] = z.real
                        Mi[i, j, w] = z.imag
                for w in range(W):
                    s = 0.0j
                    if track:
                        for j in range(re_):
                            s += Y[fw[w], i, ri + j] * end[fw[w], j]
                    ur[i, w] = -s.real
                    ui[i, w] = -s.imag
            first = last - 1
        for k in range(first, -1, -1):
            Y = mats[idx[k]]
            ri = r[k]
            ro = r[k + 1]
            if kind[k] == 1:  # series: M_e <- C + M_e
                for i in range(ri):
                    for j in range(ri):
                        for w in range(W):
                            z = Y[fw[w], i, j]
                            Mr[i, j, w] += z.real
                            Mi[i, j, w] += z.imag
                continue
            nc = ri + ext
            for w in range(W):
                nA[w] = 0.0
                nM[w] = 0.0
                nB[w] = 0.0
            for i in range(ro):
                for j in range(ro):
                    for w in range(W):
                        z = Y[fw[w], ri + i, ri + j]
                        ar = z.real + Mr[i, j, w]
                        ai = z.imag + Mi[i, j, w]
                        Ar[i, j, w] = ar
                        Ai[i, j, w] = ai
                        nA[w] += ar * ar + ai * ai
                        nM[w] += Mr[i, j, w] * Mr[i, j, w] + Mi[i, j, w] * Mi[i, j, w]
                for j in range(ri):
                    for w in range(W):
                        z = Y[fw[w], ri + i, j]
                        Br[i, j, w] = z.real
                        Bi[i, j, w] = z.imag
                        nB[w] += z.real * z.real + z.imag * z.imag
                if track:
                    for w in range(W):
                        Br[i, ri, w] = ur[i, w]
                        Bi[i, ri, w] = ui[i, w]
                        nB[w] += ur[i, w] * ur[i, w] + ui[i, w] * ui[i, w]
            # LU with partial pivoting per lane, applied to B as it goes
            for w in range(W):
                plo[w] = np.inf
                phi[w] = 0.0
            for j in range(ro):
                for w in range(W):
                    piv[w] = j
                    best[w] = Ar[j, j, w] * Ar[j, j, w] + Ai[j, j, w] * Ai[j, j, w]
                for i in range(j + 1, ro):
                    for w in range(W):
                        a = Ar[i, j, w] * Ar[i, j, w] + Ai[i, j, w] * Ai[i, j, w]
                        if a > best[w]:
                            best[w] = a
                            piv[w] = i
                for w in range(W):
                    if best[w] == 0.0:
                        err[0] = k
                        return
                    plo[w] = min(plo[w], best[w])
                    phi[w] = max(phi[w], best[w])
                    p = piv[w]
                    if p != j:
                        for c in range(j, ro):
                            t = Ar[j, c, w]
                            Ar[j, c, w] = Ar[p, c, w]
                            Ar[p, c, w] = t
                            t = Ai[j, c, w]
                            Ai[j, c, w] = Ai[p, c, w]
                            Ai[p, c, w] = t
                        for c in range(nc):
                            t = Br[j, c, w]
                            Br[j, c, w] = Br[p, c, w]
                            Br[p, c, w] = t
                            t = Bi[j, c, w]
                            Bi[j, c, w] = Bi[p, c, w]
                            Bi[p, c, w] = t
                    d = 1.0 / best[w]
                    ivr[w] = Ar[j, j, w] * d
                    ivi[w] = -Ai[j, j, w] * d
                for i in range(j + 1, ro):
                    for w in range(W):
                        lr = Ar[i, j, w] * ivr[w] - Ai[i, j, w] * ivi[w]
                        li = Ar[i, j, w] * ivi[w] + Ai[i, j, w] * ivr[w]
                        sr[w] = lr
                        si[w] = li
                    for c in range(j + 1, ro):
                        for w in range(W):
                            Ar[i, c, w] -= sr[w] * Ar[j, c, w] - si[w] * Ai[j, c, w]
                            Ai[i, c, w] -= sr[w] * Ai[j, c, w] + si[w] * Ar[j, c, w]
                    for c in range(nc):
                        for w in range(W):
                            Br[i, c, w] -= sr[w] * Br[j, c, w] - si[w] * Bi[j, c, w]
                            Bi[i, c, w] -= sr[w] * Bi[j, c, w] + si[w] * Br[j, c, w]
            for i in range(ro - 1, -1, -1):
                for w in range(W):
                    d = 1.0 / (Ar[i, i, w] * Ar[i, i, w] + Ai[i, i, w] * Ai[i, i, w])
                    ivr[w] = Ar[i, i, w] * d
                    ivi[w] = -Ai[i, i, w] * d
                for c in range(nc):
                    for w in range(W):
                        sr[w] = Br[i, c, w]
                        si[w] = Bi[i, c, w]
                    for q in range(i + 1, ro):
                        for w in range(W):
                            sr[w] -= Ar[i, q, w] * Sr[q, c, w] - Ai[i, q, w] * Si[q, c, w]
                            si[w] -= Ar[i, q, w] * Si[q, c, w] + Ai[i, q, w] * Sr[q, c, w]
                    for w in range(W):
                        Sr[i, c, w] = sr[w] * ivr[w] - si[w] * ivi[w]
                        Si[i, c, w] = sr[w] * ivi[w] + si[w] * ivr[w]
            if ro:
                base = xoff[k]
                for w in range(W):
                    nX[w] = 0.0
                for i in range(ro):
                    for c in range(nc):
                        row = base + i * (ri + 1) + c
                        for w in range(W):
                            Xr[row, w] = Sr[i, c, w]
                            Xi[row, w] = Si[i, c, w]
                            nX[w] += Sr[i, c, w] * Sr[i, c, w] + Si[i, c, w] * Si[i, c, w]
                if want_rc:
                    for w in range(W):
                        val = np.sqrt(nB[w]) / (
                            (np.sqrt(nA[w]) + np.sqrt(nM[w])) * np.sqrt(nX[w]))
                        if ro:
                            val = min(val, np.sqrt(plo[w] / phi[w]))
                        if val < rcw[w]:
                            rcw[w] = val
            # M_e <- m11 - m12 G ; u <- m12 h
            for i in range(ri):
                for q in range(ro):
                    for w in range(W):
                        z = Y[fw[w], i, ri + q]
                        Cr[i, q, w] = z.real
                        Ci[i, q, w] = z.imag
            for i in range(ri):
                for j in range(ri):
                    for w in range(W):
                        z = Y[fw[w], i, j]
                        sr[w] = z.real
                        si[w] = z.imag
                    for q in range(ro):
                        for w in range(W):
                            sr[w] -= Cr[i, q, w] * Sr[q, j, w] - Ci[i, q, w] * Si[q, j, w]
                            si[w] -= Cr[i, q, w] * Si[q, j, w] + Ci[i, q, w] * Sr[q, j, w]
                    for w in range(W):
                        Mr[i, j, w] = sr[w]
                        Mi[i, j, w] = si[w]
                for w in range(W):
                    sr[w] = 0.0
                    si[w] = 0.0
                if track:
                    for q in range(ro):
                        for w in range(W):
                            sr[w] += Cr[i, q, w] * Sr[q, ri, w] - Ci[i, q, w] * Si[q, ri, w]
                            si[w] += Cr[i, q, w] * Si[q, ri, w] + Ci[i, q, w] * Sr[q, ri, w]
                for w in range(W):
                    ur[i, w] = sr[w]
                    ui[i, w] = si[w]
        # -- F_1 (per lane, scalar: once per block) ---------------------------------------
        r0 = r[0]
        for w in range(W):
            f = fw[w]
            if start_force:
                for i in range(r0):
                    Fr[i, w] = start[f, i].real
                    Fi[i, w] = start[f, i].imag
                continue
            if not r0:
                continue
            A = np.empty((r0, r0), np.complex128)
            B = np.empty((r0, 1), np.complex128)
            X = np.empty((r0, 1), np.complex128)
            a2 = 0.0
            b2 = 0.0
            for i in range(r0):
                for j in range(r0):
                    z = complex(Mr[i, j, w], Mi[i, j, w])
                    A[i, j] = z
                    a2 += _abs2(z)
                b = start[f, i] - complex(ur[i, w], ui[i, w])
                B[i, 0] = b
                b2 += _abs2(b)
            if not _lu_solve(A, B, r0, 1, X):
                err[0] = n
                return
            x2 = 0.0
            for i in range(r0):
                Fr[i, w] = X[i, 0].real
                Fi[i, w] = X[i, 0].imag
                x2 += _abs2(X[i, 0])
            if want_rc:
                val = np.sqrt(b2) / (np.sqrt(a2) * np.sqrt(x2))
                val = min(val, _pivot_ratio(A, r0))
                if val < rcw[w]:
                    rcw[w] = val
        # -- forward sweep --------------------------------------------------------------
        for k in range(n):
            ri = r[k]
            ro = r[k + 1]
            o, o1 = off[k], off[k + 1]
            if kind[k] == 1:
                for i in range(ri):
                    for w in range(W):
                        Fr[o1 + i, w] = Fr[o + i, w]
                        Fi[o1 + i, w] = Fi[o + i, w]
            elif k == last and end_force:
                for i in range(ro):
                    for w in range(W):
                        z = end[fw[w], i]
                        Fr[o1 + i, w] = z.real
                        Fi[o1 + i, w] = z.imag
            else:
                base = xoff[k]
                for i in range(ro):
                    row = base + i * (ri + 1)
                    for w in range(W):
                        sr[w] = -Xr[row + ri, w] if track else 0.0
                        si[w] = -Xi[row + ri, w] if track else 0.0
                    for q in range(ri):
                        for w in range(W):
                            sr[w] += Xr[row + q, w] * Fr[o + q, w] - Xi[row + q, w] * Fi[o + q, w]
                            si[w] += Xr[row + q, w] * Fi[o + q, w] + Xi[row + q, w] * Fr[o + q, w]
                    for w in range(W):
                        Fr[o1 + i, w] = sr[w]
                        Fi[o1 + i, w] = si[w]
        # -- velocities -----------------------------------------------------------------
        on = off[n]
        if not end_force:
            for i in range(re_):
                for w in range(W):
                    z = end[fw[w], i]
                    Vr[on + i, w] = z.real
                    Vi[on + i, w] = z.imag
        else:
            Y = mats[idx[last]]
            ri = r[last]
            ol = off[last]
            for i in range(re_):
                for w in range(W):
                    f = fw[w]
                    s = 0.0j
                    for j in range(ri):
                        s += Y[f, ri + i, j] * complex(Fr[ol + j, w], Fi[ol + j, w])
                    for j in range(re_):
                        s -= Y[f, ri + i, ri + j] * end[f, j]
                    Vr[on + i, w] = s.real
                    Vi[on + i, w] = s.imag
        for k in range(n - 1, -1, -1):
            Y = mats[idx[k]]
            ri = r[k]
            ro = r[k + 1]
            o, o1 = off[k], off[k + 1]
            if kind[k] == 1:
                for i in range(ri):
                    for w in range(W):
                        sr[w] = Vr[o1 + i, w]
                        si[w] = Vi[o1 + i, w]
                    for j in range(ri):
                        for w in range(W):
                            z = Y[fw[w], i, j]
                            sr[w] += z.real * Fr[o + j, w] - z.imag * Fi[o + j, w]
                            si[w] += z.real * Fi[o + j, w] + z.imag * Fr[o + j, w]
                    for w in range(W):
                        Vr[o + i, w] = sr[w]
                        Vi[o + i, w] = si[w]
                continue
            for w in range(W):
                n1[w] = 0.0
                n2[w] = 0.0
                nv[w] = 0.0
            for i in range(ri):
                for w in range(W):
                    ar = 0.0
                    ai = 0.0
                    f = fw[w]
                    for j in range(ri):
                        z = Y[f, i, j]
                        ar += z.real * Fr[o + j, w] - z.imag * Fi[o + j, w]
                        ai += z.real * Fi[o + j, w] + z.imag * Fr[o + j, w]
                    br = 0.0
                    bi = 0.0
                    for j in range(ro):
                        z = Y[f, i, ri + j]
                        br += z.real * Fr[o1 + j, w] - z.imag * Fi[o1 + j, w]
                        bi += z.real * Fi[o1 + j, w] + z.imag * Fr[o1 + j, w]
                    Vr[o + i, w] = ar - br
                    Vi[o + i, w] = ai - bi
                    n1[w] += ar * ar + ai * ai
                    n2[w] += br * br + bi * bi
                    nv[w] += (ar - br) * (ar - br) + (ai - bi) * (ai - bi)
            if not robust or k == 0 or ri == 0 or kind[k - 1] == 1:
                continue
            anyc = False
            for w in range(W):
                if nv[w] > 0:
                    ratio[w] = (np.sqrt(n1[w]) + np.sqrt(n2[w])) / np.sqrt(nv[w])
                else:
                    ratio[w] = np.inf if n1[w] + n2[w] > 0 else np.nan
                if ratio[w] > cancel:
                    anyc = True
            if not anyc:
                continue
            # the other side: V_k = m21' F_(k-1) - m22' F_k of S_(k-1), where it cancels
            P = mats[idx[k - 1]]
            rp = r[k - 1]
            op = off[k - 1]
            for w in range(W):
                if not ratio[w] > cancel:
                    continue
                f = fw[w]
                a2 = 0.0
                b2 = 0.0
                v2 = 0.0
                for i in range(ri):
                    a = 0.0j
                    for j in range(rp):
                        a += P[f, rp + i, j] * complex(Fr[op + j, w], Fi[op + j, w])
                    b = 0.0j
                    for j in range(ri):
                        b += P[f, rp + i, rp + j] * complex(Fr[o + j, w], Fi[o + j, w])
                    t1r[i, w] = (a - b).real
                    t1i[i, w] = (a - b).imag
                    a2 += _abs2(a)
                    b2 += _abs2(b)
                    v2 += _abs2(a - b)
                other = (np.sqrt(a2) + np.sqrt(b2)) / np.sqrt(v2) if v2 > 0 else (
                    np.inf if a2 + b2 > 0 else np.nan)
                if other < ratio[w]:
                    for i in range(ri):
                        Vr[o + i, w] = t1r[i, w]
                        Vi[o + i, w] = t1i[i, w]
        # -- out ------------------------------------------------------------------------
        for w in range(min(W, nf - f0)):
            f = f0 + w
            for i in range(total):
                Fout[f, i] = complex(Fr[i, w], Fi[i, w])
                Vout[f, i] = complex(Vr[i, w], Vi[i, w])
            if want_rc:
                rc[f] = rcw[w]
