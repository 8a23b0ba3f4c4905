"""The chain audit's per-frequency arithmetic (:mod:`vibropower.audit.checks`) as two compiled
passes over the compiled kernel's audit terms.

Used only where :mod:`._numba` solved the chain with ``own=True`` (so numba is loaded
already) and every term is finite and of normal size; anywhere else
:func:`vibropower.audit.checks.audit_arrays` runs its numpy code.  The formulas, and the order
of every operation, are those of ``checks._Norms``, ``checks._balance`` and
``checks.doubtful_frequencies``, in IEEE arithmetic (no fast-math), so the findings are
those of the numpy code; ``tests/test_audit_terms.py`` holds the two side by side.

Arrays are substructure- or interface-first, ``(n, nf)`` and ``(n+1, nf)``, as the kernel
returns them: the inner loop runs over contiguous frequencies.  Both passes release the
GIL and take a frequency range, so :func:`._numba.run_all` runs them on the kernel's
thread pool.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import _numba
from ._lanes import NO_CFUNC, NO_WRAPPER

__all__ = ["audit", "interface_norms", "compiled", "work", "is_cached", "COMPILE_SECONDS",
           "CALL_WORK"]

#: Compile time of the passes from a clean cache, s (about, after the kernel's: 2.2-2.5
#: on the machine of docs/benchmarks.md).
COMPILE_SECONDS = (2, 3)

#: The numpy audit's fixed work per call and substructure, in frequencies' worth of the
#: units of :attr:`vibropower.solvers.backends.CostModel.audit_price` (substructures times
#: frequencies; the cost model decides when the passes are compiled): a ``keep="power"``
#: solve audits one chunk of ~32
#: frequencies per call, and there the passes save ~6x as much per substructure and
#: frequency as on one call over a whole sweep (n = 2000, nf = 256: 630 against ~105 ns).
CALL_WORK = 160

_TINY = np.finfo(float).tiny
_EPS = np.finfo(float).eps
#: Below this a sum of squares may have lost digits to underflow (checks._norms).
_SMALL = 1e-280
_BIG = np.finfo(float).max
#: Frequencies per tile of the underflow pass of :func:`_norms`.
_TILE = 8
#: Fewest interface-frequencies a thread of :func:`audit` is given (~0.1 ms of work).
_MIN_RANGE = 20_000

_jit = njit(cache=True, nogil=True, error_model="numpy", **NO_CFUNC)
#: Helpers as separate cached functions that LLVM inlines (as :mod:`._numba`'s: numba's
#: own IR inlining re-types them in the caller and costs compile time), without the
#: wrappers only a call from Python needs (:data:`._lanes.NO_WRAPPER`).
_inner = njit(cache=True, error_model="numpy", forceinline=True, **NO_WRAPPER)


@_inner
def _norms(If2, Iv2, Fb, Vb, off, f, v, fmax, vmax, lo, hi):
    """Interface norms ``f, v`` (n+1, nf) and their chain maxima ``fmax, vmax`` (nf,) on
    frequencies ``lo:hi``; returns ``(non-finite, small)``: how many sums were not finite
    (the caller then takes the numpy path) and how many were below ``_SMALL`` but not 0
    (those norms, and those of zero sums, are taken from the values, scaled, as
    ``checks._norm`` does: squares of tiny values underflow).  ``Fb, Vb``
    ``(nf, sum r_k)``: the kernel's stacked forces and velocities, interface ``k`` in
    columns ``off[k]:off[k+1]``.

    Written as plain element loops over contiguous frequencies, selects not branches,
    so that LLVM vectorises them (sqrt and division included)."""
    n1 = If2.shape[0]
    nonfinite = 0
    small = 0
    zeros = 0
    for j in range(lo, hi):
        fmax[j] = 0.0
        vmax[j] = 0.0
    for k in range(n1):
        a_ = If2[k]
        b_ = Iv2[k]
        f_ = f[k]
        v_ = v[k]
        for j in range(lo, hi):
            a = a_[j]
            b = b_[j]
            nonfinite += (not (a <= _BIG)) + (not (b <= _BIG))  # inf and NaN
            small += ((a != 0.0) & (a < _SMALL)) + ((b != 0.0) & (b < _SMALL))
            zeros += (a == 0.0) + (b == 0.0)
            # below _SMALL the norm is retaken from the values (below): no sqrt of a
            # subnormal here, which costs a microcode assist (~100x a plain one)
            x = math.sqrt(a if a >= _SMALL else 0.0)
            y = math.sqrt(b if b >= _SMALL else 0.0)
            f_[j] = x
            v_[j] = y
            m = fmax[j]
            fmax[j] = x if x > m else m
            m = vmax[j]
            vmax[j] = y if y > m else m
    if small or zeros:
        # checks._norms: where a sum of squares is below _SMALL (or 0: its squares may
        # have underflowed) the norm is taken from the values, scaled by their largest
        # in tiles of frequencies: Fb, Vb are frequency-first, so k inner reads each
        # row on in order (k outer strode a whole row per value: 0.27 s at n = 1000)
        fixed = 0
        for t in range(lo, hi, _TILE):
            for k in range(n1):
                for j in range(t, min(t + _TILE, hi)):
                    if If2[k, j] < _SMALL:
                        f[k, j] = _scaled_norm(Fb, j, off[k], off[k + 1])
                        fixed += 1
                    if Iv2[k, j] < _SMALL:
                        v[k, j] = _scaled_norm(Vb, j, off[k], off[k + 1])
                        fixed += 1
        if fixed:
            for j in range(lo, hi):
                fmax[j] = 0.0
                vmax[j] = 0.0
            for k in range(n1):
                for j in range(lo, hi):
                    fmax[j] = max(fmax[j], f[k, j])
                    vmax[j] = max(vmax[j], v[k, j])
    return nonfinite, small


@_inner
def _scaled_norm(X, j, c0, c1):
    """``checks._norm`` of row ``j``, columns ``c0:c1`` of the complex ``X``, to within
    rounding: the real and imaginary parts scaled by the largest of them before
    squaring.  Not numpy's order of operations (``np.abs`` first): numba's complex
    ``abs`` is not numpy's either (they differ in the last bit), and its ``hypot`` per
    value made this pass 0.2 s at n = 1000, where half the sums underflow; these norms are
    the scales of tolerances, for which an ulp does not matter."""
    m = 0.0
    for i in range(c0, c1):
        z = X[j, i]
        m = max(m, abs(z.real), abs(z.imag))
    if m == 0.0:
        return 0.0
    t = 0.0
    for i in range(c0, c1):
        z = X[j, i]
        a = z.real / m
        b = z.imag / m
        t += a * a + b * b
    return m * math.sqrt(t)


@_inner
def _joints(f, v, fj, vj, lo, hi):
    """``checks._joint``: the joint norms ``fj, vj`` (n, nf) of consecutive interfaces."""
    n1 = f.shape[0]
    hyp = 0
    for k in range(n1 - 1):
        f0, f1, v0, v1 = f[k], f[k + 1], v[k], v[k + 1]
        fj_, vj_ = fj[k], vj[k]
        for j in range(lo, hi):
            a, b = f0[j], f1[j]
            s = a * a + b * b
            fj_[j] = math.sqrt(s)
            hyp += (s < _SMALL) | (s > _BIG)
            a, b = v0[j], v1[j]
            s = a * a + b * b
            vj_[j] = math.sqrt(s)
            hyp += (s < _SMALL) | (s > _BIG)
    if hyp:  # checks._joint: hypot where the plain sum over- or underflows (rare)
        for k in range(n1 - 1):
            for j in range(lo, hi):
                a, b = f[k, j], f[k + 1, j]
                s = a * a + b * b
                if not (s >= _SMALL and s <= _BIG):
                    fj[k, j] = math.hypot(a, b)
                a, b = v[k, j], v[k + 1, j]
                s = a * a + b * b
                if not (s >= _SMALL and s <= _BIG):
                    vj[k, j] = math.hypot(a, b)


@_inner
def _balance(Dq, Sz, valid, form, d_in, scale_in, noised_in, Ip, f, v, fj, vj, fmax, vmax,
             rcond, tol, ptol, res, d, bad, gen, doubt, lost, amp, lo, hi):
    """``checks._balance`` and ``checks.doubtful_frequencies`` on ``lo:hi``: per
    substructure the residual ``res``, own-matrix power ``d`` and flags ``bad``, ``gen``;
    per frequency ``doubt``.  Rows of ``valid`` substructures come from the kernel's
    ``Dq, Sz``, the others from ``d_in, scale_in, noised_in`` (and ``Sz``, which the
    caller filled with their matrices' norms).  ``form``: 0 mobility, 1 impedance,
    2 series.  ``rcond`` of size 0: not estimated."""
    n = Dq.shape[0]
    noise_c = 16 * _EPS
    floor_c = 1e-12 * 0.5  # checks.POWER_FLOOR * 0.5, in that order
    for j in range(lo, hi):
        lost[j] = 0.0
        amp[j] = 1.0
    for k in range(n):
        fk = form[k]
        fj_, vj_, sz_, ip0, ip1 = fj[k], vj[k], Sz[k], Ip[k], Ip[k + 1]
        f0, f1, v0, v1 = f[k], f[k + 1], v[k], v[k + 1]
        res_, d_, bad_, gen_ = res[k], d[k], bad[k], gen[k]
        if valid[k]:
            dq_ = Dq[k]
            mob = fk == 0
            for j in range(lo, hi):
                a_f, a_v = fj_[j], vj_[j]
                d_[j] = dq_[j]
                lost[j] += _cost(fk, sz_[j], a_f, a_v, f0[j], v0[j], v1[j])
                sc = 0.5 * a_f * a_v
                nd = 0.5 * (sz_[j] * (a_f * a_f if mob else a_v * a_v))
                _flags(d_, res_, bad_, gen_, j, sc, nd, ip0[j] - ip1[j], fmax[j],
                       vmax[j], f0[j], f1[j], v0[j], v1[j], noise_c, tol)
        else:
            di, si, ni = d_in[k], scale_in[k], noised_in[k]
            for j in range(lo, hi):
                d_[j] = di[j]
                lost[j] += _cost(fk, sz_[j], fj_[j], vj_[j], f0[j], v0[j], v1[j])
                _flags(d_, res_, bad_, gen_, j, si[j], ni[j], ip0[j] - ip1[j], fmax[j],
                       vmax[j], f0[j], f1[j], v0[j], v1[j], noise_c, tol)
    for k in range(n + 1):
        f_, v_, ip_ = f[k], v[k], Ip[k]
        for j in range(lo, hi):
            x, y = f_[j], v_[j]
            reactive = 0.5 * x * y
            fl = floor_c * (fmax[j] * y + x * vmax[j])
            p = abs(ip_[j])
            den = p if p > fl else fl
            den = den if den > _TINY else _TINY
            ratio = 1.0 if reactive == 0.0 else reactive / den
            m = amp[j]
            amp[j] = ratio if ratio > m else m
    has_rc = rcond.shape[0] > 0
    for j in range(lo, hi):
        tot = lost[j]
        if has_rc:
            rc = rcond[j]
            tot += 1.0 / (rc if rc > _TINY else _TINY)
        est = _EPS * tot * amp[j]
        doubt[j] = not (est <= ptol)  # NaN and inf are doubtful


@_inner
def _flags(d_, res_, bad_, gen_, j, sc, nd, inter, fmax, vmax, f0, f1, v0, v1, noise_c,
           tol):
    """One residual of checks._balance: ``res``, ``bad``, ``gen`` at ``j``."""
    dk = d_[j]
    noise_p = 0.5 * (fmax * (v0 + v1) + vmax * (f0 + f1))
    noise = noise_c * (noise_p + nd)
    q = noise / tol
    den = sc if sc > q else q
    den = den if den > _TINY else _TINY
    r = abs(dk - inter) / den
    res_[j] = r
    bad_[j] = r > tol
    g = sc if sc > _TINY else _TINY
    g = 1e-9 * g
    g = g if g > noise else noise
    gen_[j] = dk < -g


@_inner
def _cost(fk, size, a_f, a_v, f0, v0, v1):
    """One substructure's term of doubtful_frequencies' cancellation indicator."""
    if fk == 2:
        num = size * f0 + v1
        den = v0 if v0 > _TINY else _TINY
        return 1.0 if (v0 == 0.0) & (num == 0.0) else num / den
    top = a_f if fk == 0 else a_v
    low = a_v if fk == 0 else a_f
    num = size * top
    den = low if low > _TINY else _TINY
    return 1.0 if num == 0.0 else num / den


@_jit
def _audit(If2, Iv2, Fb, Vb, off, Dq, Sz, valid, form, d_in, scale_in, noised_in, Ip, f,
           v, fj, vj, fmax, vmax, rcond, tol, ptol, res, d, bad, gen, doubt, lost, amp,
           stage, lo, hi):
    """The passes on ``lo:hi`` (each frequency depends on its own column alone):
    ``stage`` 0 the norms, then (if every sum was finite) the rest; 1 the rest only, on
    the norms given; 2 the norms only.  Returns the counts of :func:`_norms` (``(0, 0)``
    from stage 1)."""
    codes = (0, 0)
    if stage != 1:
        codes = _norms(If2, Iv2, Fb, Vb, off, f, v, fmax, vmax, lo, hi)
        if codes[0]:
            return codes
    _joints(f, v, fj, vj, lo, hi)  # stage 1 recomputes them: cheap, and one code path
    if stage != 2:
        _balance(Dq, Sz, valid, form, d_in, scale_in, noised_in, Ip, f, v, fj, vj, fmax,
                 vmax, rcond, tol, ptol, res, d, bad, gen, doubt, lost, amp, lo, hi)
    return codes


def audit(If2, Iv2, stacks, Dq, Sz, valid, form, d_in, scale_in, noised_in, Ip, rcond,
          tol: float, ptol: float, workers: int = 1, nrm=None, norms_only: bool = False):
    """The chain audit's arrays from the kernel's terms, in one compiled call per
    frequency range: ``(nrm, (res, d, bad, gen, doubt))``, or None if a sum of squares is
    not finite (the numpy code handles non-finite results).

    ``nrm = (f, v, fj, vj, fmax, vmax)`` are the norms ``checks._Norms`` holds, computed
    here unless given; with ``norms_only`` only they are (the second item is then None).
    ``stacks = (Fb, Vb, off)``: the kernel's stacked outputs ``(nf, sum r_k)`` and the
    interfaces' column offsets, from which the norms whose sums of squares underflow (far
    down a long damped chain, say) are taken.  ``Dq, Sz`` ``(n, nf)``: the kernel's
    own-matrix powers and matrix norms, used where ``valid``; elsewhere ``d_in, scale_in,
    noised_in`` ``(n, nf)`` (the numpy code's values for series elements and impedances,
    whose norms the caller wrote into ``Sz``); ``form`` 0 mobility, 1 impedance,
    2 series; ``If2, Iv2, Ip`` ``(n+1, nf)``; ``rcond`` ``(nf,)`` or None; ``tol`` the
    balance tolerance, ``ptol`` the power's.
    """
    n1, nf = If2.shape
    n = n1 - 1
    if nrm is None:
        f, v = np.empty((n1, nf)), np.empty((n1, nf))
        fj, vj = np.empty((n, nf)), np.empty((n, nf))
        fmax, vmax = np.empty(nf), np.empty(nf)
        stage = 2 if norms_only else 0
    else:
        f, v, fj, vj, fmax, vmax = nrm
        stage = 1
    shape = (0, 0) if norms_only else (n, nf)
    res, d = np.empty(shape), np.empty(shape)
    bad, gen = np.empty(shape, np.bool_), np.empty(shape, np.bool_)
    doubt = np.empty(0 if norms_only else nf, np.bool_)
    lost, amp = np.empty(nf), np.empty(nf)
    rc = np.empty(0) if rcond is None else np.ascontiguousarray(rcond, dtype=float)
    args = (If2, Iv2, *stacks, Dq, Sz, valid, form, d_in, scale_in, noised_in, Ip, f, v,
            fj, vj, fmax, vmax, rc, float(tol), float(ptol), res, d, bad, gen, doubt, lost,
            amp)
    # by work, not by lane blocks alone: a keep="power" chunk of 2 blocks at n = 10^4 is
    # 35 ms of audit, worth a second thread
    ranges = _numba.split(nf, workers, max(1, -(-_MIN_RANGE // (n1 * _numba.LANES))))
    codes = np.zeros((len(ranges), 2), np.int64)

    def one(i, lo, hi):
        codes[i] = _audit(*args, stage, lo, hi)

    _numba.run_all(one, [((i, lo, hi), {}) for i, (lo, hi) in enumerate(ranges)])
    if np.any(codes[:, 0]):
        return None
    nrm = (f, v, fj, vj, fmax, vmax)
    return nrm, None if norms_only else (res, d, bad, gen, doubt)


def interface_norms(If2, Iv2, stacks, workers: int = 1):
    """The interfaces' force and velocity norms ``(f, v)``, each ``(m, nf)``, from the
    kernel's sums of squares ``If2, Iv2`` ``(m, nf)`` and, where those underflow, its
    stacked values ``stacks = (Fb, Vb, off)`` (``off`` of length ``m + 1``): the norms of
    :func:`audit`, bit for bit, for a ``keep="power"`` segment whose values are dropped
    once they are taken (:func:`.emm.segment_chunks`).  None if a sum is not finite."""
    m, nf = If2.shape
    none = np.empty((0, nf))  # not read by the norms: of the types the passes take
    got = audit(If2, Iv2, stacks, none, none, np.ones(0, np.bool_), np.zeros(0, np.int64),
                none, none, none, If2, None, 0.0, 0.0, workers, norms_only=True)
    return None if got is None else got[0][:2]


def is_cached() -> bool | None:
    """Whether the passes are in numba's on-disk cache (None: cannot tell); as
    :func:`._numba.is_cached` (numba's private API)."""
    try:
        return bool(_audit._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - private numba API: unknown, not an error
        return None


def work(n: int, nf: int, calls: int = 1) -> float:
    """The numpy audit's work, in cost-model audit units, of ``calls`` audits of
    ``n`` substructures over ``nf`` frequencies in all."""
    return float(n) * (nf + CALL_WORK * calls)


def compiled() -> bool:
    """Whether the passes are compiled in this process already."""
    return bool(_audit.signatures)
