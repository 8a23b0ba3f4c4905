"""The whole EMM recursion as one compiled (numba) kernel, frequency loop inside.

Optional: used by :mod:`.emm` when numba is importable (``pip install vibropower[fast]``),
``OPTIONS["numba"]`` is set, the interfaces are at most ``OPTIONS["numba_r"]`` DOFs and
the EMMs / VTMs are not kept.  This module imports numba, so it is only ever imported
lazily (never by ``import vibropower``).

For each frequency the kernel runs, with the formulas of :mod:`.emm`:

* the backward sweep: per mobility substructure ``A = m22 + M_e``, an LU with partial
  pivoting (by ``|z|``) of ``A`` solving ``A [G | h] = [m21 | u]``, then
  ``M_e <- m11 - m12 G`` and ``u <- m12 h``; per series element ``M_e <- C + M_e``; per
  shunt (EIM's dual of a series element, :mod:`.step`) ``X = (I + M_e C)^-1 [M_e | u]``,
  ``M_e <- X[:, :r]``, ``u <- -X[:, r]`` (forward ``F_(k+1) = C (X [F_k; -1]) - F_k``,
  ``V_k = -V_(k+1)``);
* the start solve (prescribed ``V_1``: ``M_1e F_1 = V_1 - u_1``), the forward sweep
  ``F_(k+1) = G_k F_k - h_k`` and the velocity recovery, with the cancellation-guarded
  rule of :func:`.emm._velocity` (``OPTIONS["robust_velocity"]``).  One difference: the
  numpy path, once any frequency of a chunk cancels, keeps the better side at every
  frequency of the chunk; here the other side is computed and compared only at the
  frequencies that cancel (ratio above ``CANCELLATION``).  Both sides are equal in exact
  arithmetic, so the two rules differ by round-off only.

Layout (why it is fast; the lane library :mod:`._lanes`, which the tree kernel shares):
the chain is run on a block of ``LANES`` frequencies at a time.
Inside a block every quantity is held as real and imaginary scratch arrays whose last,
contiguous axis is the frequency, so each complex operation is a short loop over the
lanes that the compiler vectorises; row swaps of the pivoting are selects over the lanes,
done only for rows that some lane pivots on.  A substructure's mobility, frequency-first
``(nf, d, d)``, is gathered into that layout once per sweep (only the rows a sweep needs);
the scratch is per block (``[G_k | h_k]`` for the whole chain on ``LANES`` frequencies),
so memory is the outputs plus a constant.

The rcond estimate has the semantics of the numpy LAPACK path
(:func:`._linalg.schur_step`): per step ``||B|| / ((||A|| + ||M_e||) ||X||)`` (Frobenius,
``B = [m21 | u]``, ``X = A^-1 B``), for the start solve ``||b|| / (||M_1e|| ||F_1||)``,
each capped by the LU's pivot ratio ``min |U_jj| / max |U_jj|`` and, for blocks larger
than ``PROBE_R``, by the probe of :func:`._linalg._probe`, ``||p|| / (||A|| ||U^-1 p||)``
per step (the numpy path solves ``A^-1 p`` in full; ``U^-1 p`` costs half and sees the
ill-conditioning that partial pivoting hides behind unit pivots, which sits in ``U``) and
``||p|| / (||A|| ||A^-1 p||)`` for the start solve.  Both catch a singular but consistent
step (``B`` in the range of a singular ``A``: three collinear rigid-body points moving
together).  NaN (``B = 0``) counts as 1; the minimum over all, capped at 1, per frequency.

Compile time (the first use, from a clean cache): the steps a chain may not need (the
start solve for a prescribed ``V_1``, the end-force steps, the shunt step) are behind
``x is None`` tests on arguments that are None where not needed, which numba prunes
before typing; so a chain compiles only the specialisation it runs (:func:`variant`; at
most 8, in practice the common one), and its helpers are separate cached functions that
LLVM inlines, not numba-IR inlined ones (see :data:`._lanes.inner`).

Subnormal numbers (``|x| < 2.2e-308``) are flushed to zero inside the kernel, on x86-64
(the FTZ and DAZ bits of MXCSR, set on entry and restored on every return, per thread):
x86 handles them in microcode, ~60x slower per operation.  A long damped chain whose
responses underflow (the random 1000-step chain of ``benchmarks/bench_solvers.py``:
its middle 400 interfaces carry exactly zero, a band beside them values below 1e-140)
otherwise spent a third of its time there.  Values that small are zero to every
physical purpose; the numpy path keeps IEEE gradual underflow.

An exactly zero pivot stops the kernel and reports the substructure (its index, or ``n``
for the start solve); the caller raises :class:`numpy.linalg.LinAlgError`, as LAPACK
would.  A NaN pivot does not stop it (the result is NaN there, as with LAPACK).
"""

from __future__ import annotations

import platform
from typing import NamedTuple

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.core.errors import NumbaError
from numba.extending import intrinsic

from ._lanes import (
    FASTMATH,
    LANES,
    NO_CFUNC,
    gather_rows,
    inner,
    lu_factor,
    lu_solve,
    lu_substitute,
    mat,
    prefetch_block,
    table,
)
from .terms import KernelTerms

__all__ = ["emm_numba", "bytes_per_freq", "variant", "BUILD_ERRORS"]

#: What building (compiling, or loading from the cache) the kernel can raise where numba or
#: LLVM do not support it: caught by :mod:`.emm`, which then falls back to numpy.
BUILD_ERRORS = (NumbaError, RuntimeError)

#: The kernel's helpers (its phases too) are the lane library's kind: separate cached
#: functions that LLVM inlines (see :data:`._lanes.inner`).
_inner = inner


@_inner
def _abs2(z):
    return z.real * z.real + z.imag * z.imag


#: Blocks up to this size get the pivot-ratio rcond alone, as on the numpy path
#: (``OPTIONS["small_r"]``): hidden ill-conditioning needs larger blocks.
PROBE_R = 2


#: Compile time of the kernel from a clean cache, s (``benchmarks/bench_compile.py``, to
#: the first result of a fresh process, 2026-12-15, this 2-core machine at load 0.9):
#: 8.5-9.1 for the common specialisation (F_1 and V_(n+1) given, no shunts), 11.7-12.8
#: for the one with every step; the first-use message quotes it.
COMPILE_SECONDS = (9, 13)


class ChainData(NamedTuple):
    """What :func:`_emm_lanes` reads: the distinct matrices as :func:`._lanes.table`'s
    address table, per link its ``kind`` (0 mobility, 1 series, 2 shunt) and its
    matrix's row ``idx`` of ``mats``, the interface sizes ``r`` (n+1) and the chunk's
    boundary values ``start`` and ``end`` (frequency-first)."""

    mats: np.ndarray
    kind: np.ndarray
    idx: np.ndarray
    r: np.ndarray
    start: np.ndarray
    end: np.ndarray


class ChainOptions(NamedTuple):
    """The kernel's run-time switches: ``track`` (the end values are not all zero),
    ``want_rc``, ``robust`` (the velocity's cancellation guard) and its threshold
    ``cancel``, ``want_own`` (the audit's terms)."""

    track: bool
    want_rc: bool
    robust: bool
    cancel: float
    want_own: bool


class ChainOut(NamedTuple):
    """What :func:`_emm_lanes` writes: forces and velocities (frequency-first, every
    interface's columns), rcond, the audit's terms ``Sz, Dq`` (n, nf) and ``If2, Iv2,
    Ip`` (n+1, nf), and for a backward-only call ``M_e`` and ``u`` at interface 1
    (each empty where not wanted)."""

    Fout: np.ndarray
    Vout: np.ndarray
    rc: np.ndarray
    Sz: np.ndarray
    Dq: np.ndarray
    If2: np.ndarray
    Iv2: np.ndarray
    Ip: np.ndarray
    Meo: np.ndarray
    uo: np.ndarray


class LaneScratch(NamedTuple):
    """One range's lane scratch (:func:`_scratch`), as few arrays as the layout allows
    (each array the CPython wrapper unboxes is code for LLVM on a first use: 45 arrays
    as 12 measured 0.2 s less to compile the wrapper alone): the 3-d lane blocks stacked
    in one 4-d array, the 2-d lanes in three stacks (one block's rows, ``[G_k | h_k]``,
    ``F`` and ``V``), the 1-d floats in one 2-d array, the int offsets, the start solve's
    complex blocks stacked and one complex row."""

    f3: np.ndarray
    f2: tuple
    f1: np.ndarray
    i1: tuple
    c2: np.ndarray
    t1: np.ndarray


def variant(links, start_kind: str, end_kind: str) -> tuple[bool, bool, bool]:
    """Which specialisation of :func:`_emm_lanes` a chain runs: ``(start solve, end
    force, shunts)``, each compiled in only where needed (see :func:`emm_numba`)."""
    return (start_kind != "force", end_kind == "force",
            any(ln.kind == "shunt" for ln in links))


def is_cached(which: tuple[bool, bool, bool] | None = None) -> bool | None:
    """Whether the kernel (specialisation ``which`` of :func:`variant`; None: any) is in
    numba's on-disk cache (None: cannot tell).

    Reads the cache index of :func:`_emm_lanes`, numba's private API (keys start with
    the signature), so any failure means "unknown"; an index of another source revision
    reads as empty (numba checks the source stamp), i.e. as not cached, which is what
    numba will then find.
    """
    try:
        index = _emm_lanes._cache._cache_file._load_index()
        if which is None:
            return bool(index)
        names = _emm_lanes.py_func.__code__.co_varnames
        at = [names.index(a) for a in ("solve_start", "end_force", "shunts")]
        return any(tuple(not isinstance(k[0][i], types.NoneType) for i in at) == which
                   for k in index)
    except Exception:  # noqa: BLE001 - private numba API: unknown, not an error
        return None


def bytes_per_freq(sizes) -> float:
    """Kernel storage per frequency: the outputs (the scratch is per block of lanes)."""
    return 32.0 * sum(sizes)


def emm_numba(links, sizes, start_kind, start, end_kind, end, sl, rcond, robust, cancel,
              terms=("its loaded output matrix m22 + M_e", "the equivalent mobility"),
              workers=1, own=False, back=False, which=None, min_blocks=None):
    """EMM on the frequency slice ``sl`` of the :class:`~.step.Link` chain ``links``
    (mobilities, series elements and shunts); returns ``(forces, velocities, extra)`` as
    :func:`.emm.emm_chunk` (forces and velocities are column views of two arrays).

    ``start`` and ``end`` are the chunk's boundary values.  ``workers`` threads solve
    disjoint ranges of whole lane blocks (the kernel releases the GIL), so the result does
    not depend on it, bit for bit.  With ``own``, ``extra["own"]`` is the
    :class:`~vibropower.solvers.terms.KernelTerms` ``(Sz, Dq, If2, Iv2, Ip)``: ``(n, nf)``
    per mobility link its matrix's Frobenius norm and the power it absorbs by it, ``1/2
    Re(x^H Y x)`` with ``x = [F_k, -F_(k+1)]`` (the audit's two reads of every matrix, made
    while the kernel streams it; NaN for series links), and ``(n+1, nf)`` per interface
    ``|F_k|^2``, ``|V_k|^2`` and ``P_k``.  Raises
    :class:`numpy.linalg.LinAlgError` naming the substructure on an exactly zero pivot
    (``terms`` word the message for the primal or the dual chain).  With ``back``, only
    the backward sweep runs and ``(M_e, u)`` at interface 1 are returned, ``(nf, r_1,
    r_1)`` and ``(nf, r_1)`` (``V_1 = M_e F_1 + u``: a segment of a ``keep="power"``
    solve, :func:`.emm.segment_chunks`); ``start`` is then not read.  ``which``: run in
    that specialisation (:func:`variant`) instead of this chain's own (it must cover it).
    ``min_blocks``: fewest lane blocks per worker (None: :data:`MIN_BLOCKS`).
    """
    n = len(links)
    keep = []  # the matrices the kernel reads through their addresses: alive until it returns
    slot: dict = {}
    idx = np.empty(n, np.int64)
    kind = np.empty(n, np.int64)
    for k, ln in enumerate(links):  # repeated (periodic) substructures share one array
        key = id(ln.matrix)
        if key not in slot:
            slot[key] = len(keep)
            keep.append(np.ascontiguousarray(ln.matrix[sl], dtype=np.complex128))
        idx[k] = slot[key]
        kind[k] = {"series": 1, "shunt": 2}.get(ln.kind, 0)
    r = np.asarray(sizes, dtype=np.int64)
    start = np.ascontiguousarray(start, dtype=np.complex128)
    end = np.ascontiguousarray(end, dtype=np.complex128)
    nf = end.shape[0]
    total = int(r.sum())
    Fout = np.empty((0, 0) if back else (nf, total), np.complex128)
    Vout = np.empty((0, 0) if back else (nf, total), np.complex128)
    Meo = np.empty((nf, r[0], r[0]) if back else (0, 0, 0), np.complex128)
    uo = np.empty((nf, r[0]) if back else (0, 0), np.complex128)
    rc = np.ones(nf)
    track = bool(np.any(end != 0))
    # None for "not needed" (a prescribed start force or end velocity, no shunt links):
    # numba prunes ``x is None`` branches on a None-typed argument before typing, so this
    # specialisation compiles without the start solve, the end-force steps and the shunt
    # step (a first use of the common case, F_1 and V_(n+1) given, compiles ~1/3 less)
    # ``which`` (:func:`variant`) runs this call in another chain's specialisation (the
    # flags as bools, read at run time): a segment of a keep="power" solve runs in the
    # whole chain's, whose compiled code is the one that gives its round-off
    need = variant(links, start_kind, end_kind)
    which = need if which is None else which
    if any(b and not w for b, w in zip(need, which, strict=True)):
        raise ValueError(f"kernel specialisation {which} cannot run {need}")
    solve_start = (start_kind != "force") if which[0] else None
    end_force = (end_kind == "force") if which[1] else None
    data = ChainData(table(keep), kind, idx, r, start, end)
    opts = ChainOptions(track, bool(rcond), bool(robust), float(cancel), bool(own))
    shape = (n, nf) if own else (0, 0)
    Sz = np.full(shape, np.nan)
    Dq = np.full(shape, np.nan)
    shape = (n + 1, nf) if own else (0, 0)
    If2, Iv2, Ip = np.empty(shape), np.empty(shape), np.empty(shape)
    shunts = True if which[2] else None
    out = ChainOut(Fout, Vout, rc, Sz, Dq, If2, Iv2, Ip, Meo, uo)
    # the first call in a process compiles (or loads) the kernel: on this thread alone
    ranges = split(nf, workers if _emm_lanes.signatures else 1,
                   MIN_BLOCKS if min_blocks is None else min_blocks)
    errs = np.full(len(ranges), -1, np.int64)
    dmax = max([1] + [m.shape[1] for m in keep])
    run_all(_emm_lanes, [((data, opts, out, solve_start, end_force, shunts, errs[i:i + 1],
                           lo, hi, _scratch(r, dmax)), {})
                         for i, (lo, hi) in enumerate(ranges)])
    bad = errs[errs >= 0]  # the first range's error: the one a serial run stops at
    if bad.size:
        k = int(bad[0])
        if k == n:
            raise np.linalg.LinAlgError(
                f"substructure {links[0].name!r}: {terms[1]} at its input "
                "(interface 1) is exactly singular at some frequency")
        raise np.linalg.LinAlgError(
            f"substructure {links[k].name!r}: {terms[0]} is exactly singular at some "
            "frequency")
    if back:
        return Meo, uo
    bounds = np.concatenate([[0], np.cumsum(r)])
    F = [Fout[:, bounds[k]:bounds[k + 1]] for k in range(n + 1)]
    V = [Vout[:, bounds[k]:bounds[k + 1]] for k in range(n + 1)]
    extra = {"rcond": rc if rcond else None}
    if own:
        extra["own"] = KernelTerms(Sz, Dq, If2, Iv2, Ip)
    return F, V, extra


def _scratch(r: np.ndarray, dmax: int) -> LaneScratch:
    """One range's lane scratch for :func:`_emm_lanes`, by type (each tuple one numba
    type): allocated here, not in the kernel, whose every ``np.empty`` and ``np.zeros``
    of another shape or dtype was one more compiled function (0.9 s of a first use)."""
    W = LANES
    n = r.size - 1
    rmax = max(1, int(r.max()))
    off = np.zeros(n + 2, np.int64)
    np.cumsum(r, out=off[1:])
    xoff = np.zeros(n + 1, np.int64)  # [G_k | h_k] of step k: rows of r[k] + 1
    np.cumsum(r[1:] * (r[:-1] + 1), out=xoff[1:])
    xrows = max(int(xoff[n]), 1)
    rows = max(int(off[n + 1]), 1)

    # the gathered input rows [m11 m12] (re, im), A = m22 + M_e, B = [m21 | u], M_e (each
    # of its blocks as wide as the widest: only the leading columns are read)
    f3 = np.zeros((8, rmax, max(dmax, rmax + 1), W))
    # one output row [m21 m22] (the audit's terms), U^-1 p (the rcond probe), u = N w
    # (re, im) and the LU's five rows; [G_k | h_k]; F and V
    f2 = (np.zeros((7, max(dmax, rmax, 5), W)), np.empty((2, xrows, W)),
          np.empty((4, rows, W)))
    f1 = np.empty((15, max(rmax, W)))  # the probe (re, im), then 13 lane rows
    i1 = (off, xoff, np.empty(W, np.int64), np.empty(W, np.int64),
          np.empty(rmax, np.int64))  # the start solve's row permutation
    c2 = np.empty((3, rmax, max(rmax, 2)), np.complex128)  # the start solve
    return LaneScratch(f3, f2, f1, i1, c2, np.empty(rmax, np.complex128))


#: Fewest lane blocks per worker: below this a thread's start-up and the per-call set-up
#: cost more than the split saves.
MIN_BLOCKS = 4


def split(nf: int, workers: int, min_blocks: int = MIN_BLOCKS,
          lanes: int = LANES) -> list[tuple[int, int]]:
    """``workers`` (at most) contiguous ranges of ``0:nf``, each starting on a block of
    ``lanes`` (the kernel's), of whole blocks as evenly as possible, at least
    ``min_blocks`` each."""
    blocks = -(-nf // lanes)
    parts = max(1, min(int(workers), blocks // max(1, min_blocks)))
    edges = [lanes * (blocks * i // parts) for i in range(parts)] + [nf]
    return [(edges[i], min(edges[i + 1], nf)) for i in range(parts)]


_POOLS: dict = {}


def _pool(workers: int):
    """A thread pool of ``workers`` threads, made once per size and process and kept
    (a forked child, e.g. a process pool's worker, has none of its parent's threads:
    submitting to the parent's pool there would wait forever)."""
    import os

    key = (os.getpid(), workers)
    if key not in _POOLS:
        from concurrent.futures import ThreadPoolExecutor

        _POOLS[key] = ThreadPoolExecutor(workers, thread_name_prefix="vibropower")
    return _POOLS[key]


def run_all(fn, calls: list) -> None:
    """``fn(*args, **kwargs)`` for each ``(args, kwargs)`` of ``calls``: inline for one,
    else on :func:`_pool` threads (``fn`` a GIL-releasing kernel on disjoint ranges);
    waits for all and re-raises the first exception."""
    if len(calls) == 1:
        fn(*calls[0][0], **calls[0][1])
        return
    pool = _pool(len(calls))
    jobs = [pool.submit(fn, *args, **kwargs) for args, kwargs in calls]
    for job in jobs:
        job.result()


#: MXCSR's flush-to-zero (bit 15) and denormals-are-zero (bit 6) flags.
FTZ_DAZ = 0x8040
_X86 = platform.machine().lower() in ("x86_64", "amd64")


@intrinsic
def _fp_mode(typingctx, new):
    """Set the SSE/AVX control and status register MXCSR to ``new`` if ``new >= 0``;
    returns its previous value (x86-64; elsewhere a no-op returning 0)."""
    if not isinstance(new, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        if not _X86:
            return ir.Constant(i64, 0)
        i32 = ir.IntType(32)
        i8p = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p])
        stmxcsr = builder.module.declare_intrinsic("llvm.x86.sse.stmxcsr", fnty=fnty)
        ldmxcsr = builder.module.declare_intrinsic("llvm.x86.sse.ldmxcsr", fnty=fnty)
        slot = cgutils.alloca_once(builder, i32)
        ptr = builder.bitcast(slot, i8p)
        builder.call(stmxcsr, [ptr])
        old = builder.load(slot)
        with builder.if_then(builder.icmp_signed(">=", args[0], ir.Constant(i64, 0))):
            builder.store(builder.trunc(args[0], i32), slot)
            builder.call(ldmxcsr, [ptr])
        return builder.zext(old, i64)

    return types.int64(new), codegen


@njit(cache=True)
def fp_mode() -> int:
    """MXCSR of the calling thread (x86-64; elsewhere 0): for tests that the kernel
    leaves it as it found it."""
    return _fp_mode(-1)  # type: ignore[call-arg]  # an intrinsic: typed by numba


@_inner
def _lanes_probe_norm2(Ar, Ai, m, pr, pi, Pr, Pi, nv):
    """``nv[w] = |U^-1 p|^2`` per lane, ``U`` the LU's upper factor left in ``A``.

    The rcond probe (see the module docstring): one back substitution, half the cost of
    solving ``A^-1 p`` as a right-hand side (which measured ~8 % of a step at r = 6);
    ill-conditioning that partial pivoting hides behind unit pivots sits in ``U``.
    """
    W = LANES
    for w in range(W):
        nv[w] = 0.0
    for i in range(m - 1, -1, -1):
        for w in range(W):
            Pr[i, w] = pr[i]
            Pi[i, w] = pi[i]
        for q in range(i + 1, m):
            for w in range(W):
                Pr[i, w] -= Ar[i, q, w] * Pr[q, w] - Ai[i, q, w] * Pi[q, w]
                Pi[i, w] -= Ar[i, q, w] * Pi[q, w] + Ai[i, q, w] * Pr[q, w]
        for w in range(W):  # (sr + i si) / U_ii, U_ii scaled as in _lanes.lu_solve
            t = 1.0 / (abs(Ar[i, i, w]) + abs(Ai[i, i, w]))
            a = Ar[i, i, w] * t
            b = Ai[i, i, w] * t
            d = t / (a * a + b * b)
            sr, si = Pr[i, w], Pi[i, w]
            Pr[i, w] = (sr * a + si * b) * d
            Pi[i, w] = (si * a - sr * b) * d
            nv[w] += Pr[i, w] * Pr[i, w] + Pi[i, w] * Pi[i, w]


@_inner
def _guard_ratio(n1, n2, nv):
    """``(|a| + |b|) / |a - b|`` from the squared norms: how much ``a - b`` cancels."""
    if nv > 0:
        return (np.sqrt(n1) + np.sqrt(n2)) / np.sqrt(nv)
    return np.inf if n1 + n2 > 0 else np.nan


#: Largest mobility size ``d`` whose next block the chain kernel prefetches: a block is
#: ``LANES * d^2 * 16`` bytes, and prefetching more than ~64 kB (r = 12: 147 kB) evicted
#: the working set and measured slower (0.91 -> 1.0x the floor at r = 12).  The tree
#: kernel prefetches parts of every size (the cap was measured on chains only).
PREFETCH_D = 16

#: The phases of :func:`_emm_lanes` (helpers too: see :data:`_inner`).
_phase = _inner


@_phase
def _lanes_of(f0, nf, fw, rcw):
    """The block's frequencies; padded lanes repeat the last one."""
    for w in range(LANES):
        fw[w] = min(f0 + w, nf - 1)
        rcw[w] = 1.0


@_phase
def _end_relation(Y, fw, end, end_force, track, ri, re_, Mr, Mi, ur, ui):
    """Start of the backward sweep, ``V = M_e F + u`` at the last interface it condenses:
    ``(0, w)`` at interface n+1 for a prescribed end velocity, ``(m11, -m12 w)`` of the
    last substructure at interface n for a prescribed end force (``Y`` is its mobility)."""
    W = LANES
    if end_force is None or not end_force:
        for i in range(re_):
            for j in range(re_):
                for w in range(W):
                    Mr[i, j, w] = 0.0
                    Mi[i, j, w] = 0.0
            for w in range(W):
                z = end[fw[w], i] if track else 0.0j
                ur[i, w] = z.real
                ui[i, w] = z.imag
        return
    for w in range(W):
        f = fw[w]
        for i in range(ri):
            for j in range(ri):
                Mr[i, j, w] = Y[f, i, j].real
                Mi[i, j, w] = Y[f, i, j].imag
            s = 0.0j
            if track:
                for j in range(re_):
                    s += Y[f, i, ri + j] * end[f, j]
            ur[i, w] = -s.real
            ui[i, w] = -s.imag


@_phase
def _start_given(start, fw, r0, Fr, Fi):
    """``F_1`` prescribed: copied into the lanes."""
    for w in range(LANES):
        f = fw[w]
        for i in range(r0):
            Fr[i, w] = start[f, i].real
            Fi[i, w] = start[f, i].imag


@_phase
def _start_forces(start, fw, r0, Mr, Mi, ur, ui, pr_, pi_, A1, B1, X1, perm, want_rc,
                  Fr, Fi, rcw):
    """``F_1`` from ``M_1e F_1 = V_1 - u_1`` per lane (scalar: once per block), for a
    prescribed ``V_1``.  False if ``M_1e`` is exactly singular on some lane."""
    for w in range(LANES):
        f = fw[w]
        if not r0:
            continue
        a2 = 0.0
        b2 = 0.0
        for i in range(r0):
            for j in range(r0):
                z = complex(Mr[i, j, w], Mi[i, j, w])
                A1[i, j] = z
                a2 += _abs2(z)
            b = start[f, i] - complex(ur[i, w], ui[i, w])
            B1[i, 0] = b
            B1[i, 1] = complex(pr_[i], pi_[i])
            b2 += _abs2(b)
        probe = want_rc and r0 > PROBE_R
        lo, hi = lu_factor(A1, perm, r0)
        if lo == 0.0:
            return False
        lu_substitute(A1, perm, B1, X1, r0, 2 if probe else 1)
        x2 = 0.0
        for i in range(r0):
            Fr[i, w] = X1[i, 0].real
            Fi[i, w] = X1[i, 0].imag
            x2 += _abs2(X1[i, 0])
        if want_rc:
            # the pivot ratio first: a NaN norm ratio (beyond ~1e+-154) drops out
            ratio = lo / hi if hi > 0 else 1.0
            val = min(ratio, np.sqrt(b2) / (np.sqrt(a2) * np.sqrt(x2)))
            if probe:
                p2 = 0.0
                xp2 = 0.0
                for i in range(r0):
                    p2 += pr_[i] * pr_[i] + pi_[i] * pi_[i]
                    xp2 += _abs2(X1[i, 1])
                val = min(val, np.sqrt(p2) / (np.sqrt(a2) * np.sqrt(xp2)))
            rcw[w] = min(rcw[w], val)
    return True


@_phase
def _shunt_step(Y, fw, ri, track, base, Yr, Yi, Mr, Mi, ur, ui, Ar, Ai, Br, Bi, Xr, Xi,
                piv, T, plo, phi, nv, Pr, Pi, pr_, pi_, want_rc, rcw, nA, nM, nB, nX):
    """A shunt of the dual chain (compliance ``C``, :mod:`.step`): ``X = D^-1 [M_e | u]``
    with ``D = I + M_e C``, then ``M_e <- X[:, :r]``, ``u <- -X[:, r]``; ``X`` is stored
    for the forward sweep.  rcond as :func:`._linalg.schur_step` with ``|M_e| |C|`` added
    to ``|D|``.  Returns the number of exactly zero pivots."""
    W = LANES
    nc = ri + 1 if track else ri
    st = ri + 1
    gather_rows(Y, fw, ri, Yr, Yi, np.int64(W))  # C (nA .. nX: the kernel's, free
    # between steps)
    for w in range(W):
        nA[w] = 0.0
        nM[w] = 0.0
        nB[w] = 0.0
        nX[w] = 0.0  # |C|^2 here, |X|^2 below
    for i in range(ri):
        for j in range(ri):
            for w in range(W):
                nX[w] += Yr[i, j, w] * Yr[i, j, w] + Yi[i, j, w] * Yi[i, j, w]
                mr, mi = Mr[i, j, w], Mi[i, j, w]
                nM[w] += mr * mr + mi * mi
                Br[i, j, w] = mr
                Bi[i, j, w] = mi
        if track:
            for w in range(W):
                Br[i, ri, w] = ur[i, w]
                Bi[i, ri, w] = ui[i, w]
                nB[w] += ur[i, w] * ur[i, w] + ui[i, w] * ui[i, w]
        for j in range(ri):
            for w in range(W):
                Ar[i, j, w] = 1.0 if i == j else 0.0
                Ai[i, j, w] = 0.0
            for q in range(ri):
                for w in range(W):
                    mr, mi = Mr[i, q, w], Mi[i, q, w]
                    cr, ci = Yr[q, j, w], Yi[q, j, w]
                    Ar[i, j, w] += mr * cr - mi * ci
                    Ai[i, j, w] += mr * ci + mi * cr
            for w in range(W):
                nA[w] += Ar[i, j, w] * Ar[i, j, w] + Ai[i, j, w] * Ai[i, j, w]
    for w in range(W):
        nB[w] += nM[w]
        nv[w] = nX[w]  # |C|^2, kept for the rcond
    if lu_solve(Ar, Ai, Br, Bi, ri, nc, Xr, Xi, base, st, piv, T, plo, phi):
        return 1
    if want_rc and ri:
        for w in range(W):
            nX[w] = 0.0
        for i in range(ri):
            for c in range(nc):
                row = base + i * st + c
                for w in range(W):
                    nX[w] += Xr[row, w] * Xr[row, w] + Xi[row, w] * Xi[row, w]
        for w in range(W):
            val = np.sqrt(nB[w]) / ((np.sqrt(nA[w]) + np.sqrt(nM[w]) * np.sqrt(nv[w]))
                                    * np.sqrt(nX[w]))
            # the pivot ratio first: min(x, NaN) is x, so a norm ratio that is NaN (its
            # sums of squares under- and overflowing at once, matrices beyond ~1e+-154)
            # drops out and the scale-free pivot ratio stays
            val = min(plo[w] / phi[w], val)
            rcw[w] = min(rcw[w], val)
        if ri > PROBE_R:  # as the numpy path: small blocks by the pivot ratio alone
            p2 = 0.0
            for i in range(ri):
                p2 += pr_[i] * pr_[i] + pi_[i] * pi_[i]
            _lanes_probe_norm2(Ar, Ai, ri, pr_, pi_, Pr, Pi, nv)
            for w in range(W):
                rcw[w] = min(rcw[w], np.sqrt(p2) / (np.sqrt(nA[w]) * np.sqrt(nv[w])))
    for i in range(ri):
        for j in range(ri):
            row = base + i * st + j
            for w in range(W):
                Mr[i, j, w] = Xr[row, w]
                Mi[i, j, w] = Xi[row, w]
        row = base + i * st + ri
        for w in range(W):
            ur[i, w] = -Xr[row, w] if track else 0.0
            ui[i, w] = -Xi[row, w] if track else 0.0
    return 0


@_phase
def _shunt_forward(C, fw, ri, o, o1, base, track, Xr, Xi, Fr, Fi, sr, si, Tr, Ti):
    """A shunt's forward step ``F_(k+1) = C (X F_k - X_u) - F_k`` from its stored
    ``X = [M_ke | X_u]`` (rows from ``base``)."""
    W = LANES
    for i in range(ri):  # t = X F_k - X_u, into the row scratch Tr, Ti
        row = base + i * (ri + 1)
        for w in range(W):
            sr[w] = -Xr[row + ri, w] if track else 0.0
            si[w] = -Xi[row + ri, w] if track else 0.0
        for q in range(ri):
            for w in range(W):
                gr, gi = Xr[row + q, w], Xi[row + q, w]
                sr[w] += gr * Fr[o + q, w] - gi * Fi[o + q, w]
                si[w] += gr * Fi[o + q, w] + gi * Fr[o + q, w]
        for w in range(W):
            Tr[i, w] = sr[w]
            Ti[i, w] = si[w]
    for i in range(ri):  # F_(k+1) = C t - F_k
        for w in range(W):
            sr[w] = -Fr[o + i, w]
            si[w] = -Fi[o + i, w]
        for q in range(ri):
            for w in range(W):
                z = C[fw[w], i, q]
                sr[w] += z.real * Tr[q, w] - z.imag * Ti[q, w]
                si[w] += z.real * Ti[q, w] + z.imag * Tr[q, w]
        for w in range(W):
            Fr[o1 + i, w] = sr[w]
            Fi[o1 + i, w] = si[w]


@_phase
def _forward(mats, idx, kind, r, off, xoff, end, end_force, track, fw, Xr, Xi, Fr, Fi, sr,
             si, Tr, Ti, shunts):
    """The forward sweep ``F_(k+1) = G_k F_k - h_k`` (a series element passes ``F_k``, a
    shunt gives :func:`_shunt_forward`, compiled only where ``shunts`` is not None; a
    prescribed end force is copied in)."""
    W = LANES
    n = kind.shape[0]
    last = n - 1
    for k in range(n):
        ri = r[k]
        ro = r[k + 1]
        o, o1 = off[k], off[k + 1]
        if shunts is not None and kind[k] == 2:
            _shunt_forward(mat(mats, idx[k]), fw, ri, o, o1, xoff[k], track, Xr, Xi, Fr, Fi,
                           sr, si, Tr, Ti)
            continue
        if kind[k] == 1:
            for i in range(ri):
                for w in range(W):
                    Fr[o1 + i, w] = Fr[o + i, w]
                    Fi[o1 + i, w] = Fi[o + i, w]
        elif end_force is not None and end_force and k == last:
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
                        gr, gi = Xr[row + q, w], Xi[row + q, w]
                        sr[w] += gr * Fr[o + q, w] - gi * Fi[o + q, w]
                        si[w] += gr * Fi[o + q, w] + gi * Fr[o + q, w]
                for w in range(W):
                    Fr[o1 + i, w] = sr[w]
                    Fi[o1 + i, w] = si[w]


@_phase
def _end_velocity(Y, fw, end, end_force, ri, re_, ol, on, Fr, Fi, Vr, Vi):
    """``V_(n+1)``: prescribed, or ``m21 F_n - m22 w`` of the last substructure."""
    W = LANES
    if end_force is None or not end_force:
        for i in range(re_):
            for w in range(W):
                z = end[fw[w], i]
                Vr[on + i, w] = z.real
                Vi[on + i, w] = z.imag
        return
    for w in range(W):
        f = fw[w]
        for i in range(re_):
            s = 0.0j
            for j in range(ri):
                s += Y[f, ri + i, j] * complex(Fr[ol + j, w], Fi[ol + j, w])
            for j in range(re_):
                s -= Y[f, ri + i, ri + j] * end[f, j]
            Vr[on + i, w] = s.real
            Vi[on + i, w] = s.imag


@_phase
def _own_terms(Y, fw, f0, nf, k, ri, ro, o, o1, Yr, Yi, Zr, Zi, Fr, Fi, Vr, Vi, sr, si,
               tr, ti, Sz, Dq):
    """The audit's two reads of mobility ``S_k``'s matrix (:mod:`vibropower.audit.checks`),
    while the velocity recovery has its rows at hand: ``Sz[k] = |Y|`` (Frobenius) and
    ``Dq[k] = 1/2 Re(x^H Y x)``, ``x = [F_k, -F_(k+1)]``, the power it absorbs by its own
    matrix.  ``Yr, Yi`` hold rows ``:ri`` and ``V_k`` is still this side's
    ``m11 F_k - m12 F_(k+1)`` (the top half of ``Y x``); the bottom rows are gathered here."""
    W = LANES
    d = ri + ro
    for w in range(W):
        sr[w] = 0.0  # |Y|^2
        si[w] = 0.0  # Re(x^H Y x)
    for i in range(ri):
        for j in range(d):
            for w in range(W):
                sr[w] += Yr[i, j, w] * Yr[i, j, w] + Yi[i, j, w] * Yi[i, j, w]
        for w in range(W):
            si[w] += Fr[o + i, w] * Vr[o + i, w] + Fi[o + i, w] * Vi[o + i, w]
    for i in range(ro):
        for j in range(d):
            for w in range(W):
                z = Y[fw[w], ri + i, j]
                Zr[j, w] = z.real
                Zi[j, w] = z.imag
        for w in range(W):
            tr[w] = 0.0
            ti[w] = 0.0
        for j in range(ri):
            for w in range(W):
                yr, yi = Zr[j, w], Zi[j, w]
                sr[w] += yr * yr + yi * yi
                tr[w] += yr * Fr[o + j, w] - yi * Fi[o + j, w]
                ti[w] += yr * Fi[o + j, w] + yi * Fr[o + j, w]
        for j in range(ro):
            for w in range(W):
                yr, yi = Zr[ri + j, w], Zi[ri + j, w]
                sr[w] += yr * yr + yi * yi
                tr[w] -= yr * Fr[o1 + j, w] - yi * Fi[o1 + j, w]
                ti[w] -= yr * Fi[o1 + j, w] + yi * Fr[o1 + j, w]
        for w in range(W):  # x_i = -F_(k+1), i
            si[w] -= Fr[o1 + i, w] * tr[w] + Fi[o1 + i, w] * ti[w]
    for w in range(min(W, nf - f0)):
        Sz[k, f0 + w] = np.sqrt(sr[w])
        Dq[k, f0 + w] = 0.5 * si[w]


@_phase
def _interface_terms(off, f0, nf, Fr, Fi, Vr, Vi, sr, si, tr, If2, Iv2, Ip):
    """The audit's per-interface sums from the block's lanes: ``|F_k|^2``, ``|V_k|^2``
    and ``P_k = 1/2 Re(F_k^H V_k)`` into ``If2, Iv2, Ip[k, f]``."""
    W = LANES
    for k in range(off.shape[0] - 1):
        for w in range(W):
            sr[w] = 0.0
            si[w] = 0.0
            tr[w] = 0.0
        for i in range(off[k], off[k + 1]):
            for w in range(W):
                fr, fi, vr, vi = Fr[i, w], Fi[i, w], Vr[i, w], Vi[i, w]
                sr[w] += fr * fr + fi * fi
                si[w] += vr * vr + vi * vi
                tr[w] += fr * vr + fi * vi
        for w in range(min(W, nf - f0)):
            If2[k, f0 + w] = sr[w]
            Iv2[k, f0 + w] = si[w]
            Ip[k, f0 + w] = 0.5 * tr[w]


@_phase
def _write_relation(f0, nf, r0, Mr, Mi, ur, ui, Meo, uo):
    """The block's ``M_e`` and ``u`` at interface 1 into ``Meo, uo[f]`` (a backward-only
    call, :func:`emm_numba`'s ``back``)."""
    for w in range(min(LANES, nf - f0)):
        f = f0 + w
        for i in range(r0):
            for j in range(r0):
                Meo[f, i, j] = complex(Mr[i, j, w], Mi[i, j, w])
            uo[f, i] = complex(ur[i, w], ui[i, w])


@_phase
def _write_out(f0, nf, total, want_rc, Fr, Fi, Vr, Vi, rcw, Fout, Vout, rc):
    """The block's lanes into the frequency-first outputs."""
    for w in range(min(LANES, nf - f0)):
        f = f0 + w
        for i in range(total):
            Fout[f, i] = complex(Fr[i, w], Fi[i, w])
            Vout[f, i] = complex(Vr[i, w], Vi[i, w])
        if want_rc:
            rc[f] = rcw[w]


@njit(cache=True, error_model="numpy", fastmath=FASTMATH, nogil=True, **NO_CFUNC)
def _emm_lanes(data, opts, out, solve_start, end_force, shunts, err, f_lo, f_hi, scratch):
    """The recursion on blocks of ``LANES`` frequencies (see the module docstring): per
    block the backward sweep (assemble, factor and eliminate, rcond, transmit), the start
    solve, the forward sweep, the velocity recovery and the write-out; reads
    :class:`ChainData` and :class:`ChainOptions`, writes :class:`ChainOut` (typed
    records: one numba type each, where 33 positional arguments were).

    ``solve_start``, ``end_force`` and ``shunts`` stay arguments of their own: None
    where a chain does not need the step, which numba prunes before typing only for an
    argument (the module docstring's compile time).  Only frequencies ``f_lo:f_hi`` are
    solved (``f_lo`` a multiple of ``LANES``, so every frequency sits on the lane it
    would have in one call: the results are bit-identical however the range is split),
    an exactly singular step's index into ``err[0]``.  The GIL is released, and every
    scratch array is the range's own (:class:`LaneScratch`, from :func:`_scratch`):
    threads run disjoint ranges in parallel (:func:`emm_numba`'s ``workers``).  With
    ``want_own`` the audit's terms of every mobility step go to ``Sz, Dq[k, f]``
    (:func:`_own_terms`) and of every interface to ``If2, Iv2, Ip[k, f]``
    (:func:`_interface_terms`)."""
    mats, kind, idx, r, start, end = data
    track, want_rc, robust, cancel, want_own = opts
    Fout, Vout, rc, Sz, Dq, If2, Iv2, Ip, Meo, uo = out
    f3, f2, f1, i1, c2, t1 = scratch
    W = LANES
    LW = np.int64(LANES)  # the lane helpers' width: int64, not Literal[16] (the tree
    # kernel's TREE_LANES shares their specialisation)
    nf = f_hi
    n = kind.shape[0]
    Yr, Yi, Ar, Ai, Br, Bi, Mr, Mi = f3[0], f3[1], f3[2], f3[3], f3[4], f3[5], f3[6], f3[7]
    s2, sx, sf = f2
    Zr, Zi, Pr, Pi, ur, ui, T = s2[0], s2[1], s2[2], s2[3], s2[4], s2[5], s2[6]
    Xr, Xi, Fr, Fi, Vr, Vi = sx[0], sx[1], sf[0], sf[1], sf[2], sf[3]
    pr_, pi_, plo, phi, nA, nM, nB = f1[0], f1[1], f1[2], f1[3], f1[4], f1[5], f1[6]
    nX, nv, ratio, sr, si, tr, ti, rcw = (f1[7], f1[8], f1[9], f1[10], f1[11], f1[12],
                                          f1[13], f1[14])
    off, xoff, piv, fw, perm = i1
    A1, B1, X1 = c2[0], c2[1], c2[2]
    for i in range(pr_.shape[0]):  # the probe of _linalg._probe: general position, fixed
        pr_[i] = np.cos(2.3 * (i + 1) + 0.7)
        pi_[i] = np.sin(1.7 * (i + 1) + 0.3)
    total = off[n + 1]
    pd = PREFETCH_D + n - n  # int64, not Literal[16]: the tree's specialisation of
    # prefetch_block, one compiled for both kernels (as _lanes.pivot's j - j)
    csr = _fp_mode(-1)  # subnormals flushed to zero (module docstring); restored on return
    _fp_mode(csr | FTZ_DAZ)
    last = n - 1
    re_ = r[n]
    ext = 1 if track else 0
    first = last - 1 if end_force is not None and end_force else last  # the first step
    for f0 in range(f_lo, nf, W):
        _lanes_of(f0, nf, fw, rcw)
        # -- backward sweep ---------------------------------------------------------------
        _end_relation(mat(mats, idx[last]), fw, end, end_force, track, r[last], re_, Mr, Mi,
                      ur, ui)
        for k in range(first, -1, -1):
            Y = mat(mats, idx[k])
            ri = r[k]
            ro = r[k + 1]
            if k > 0:  # the next step's block, while this one computes
                Yn = mat(mats, idx[k - 1])
                prefetch_block(Yn, f0, Yn.shape[1], pd, LW)
            if kind[k] == 1:  # series: M_e <- C + M_e
                for i in range(ri):
                    for j in range(ri):
                        for w in range(W):
                            z = Y[fw[w], i, j]
                            Mr[i, j, w] += z.real
                            Mi[i, j, w] += z.imag
                continue
            # shunt (EIM's series element): M_e <- (I + M_e C)^-1 M_e; with ``shunts`` None
            # (typed: no shunt in the chain) numba prunes this branch before typing, so
            # the step is compiled only for the chains that have one
            if shunts is not None and kind[k] == 2:
                if _shunt_step(Y, fw, ri, track, xoff[k], Yr, Yi, Mr, Mi, ur, ui, Ar, Ai, Br,
                               Bi, Xr, Xi, piv, T, plo, phi, nv, Pr, Pi, pr_, pi_, want_rc,
                               rcw, nA, nM, nB, nX):
                    _fp_mode(csr)
                    err[0] = k
                    return
                continue
            nc = ri + ext
            # A = m22 + M_e and B = [m21 | u], gathered straight from Y, with their norms
            for w in range(W):
                nA[w] = 0.0
                nM[w] = 0.0
                nB[w] = 0.0
            for i in range(ro):
                for j in range(ri):
                    for w in range(W):
                        z = Y[fw[w], ri + i, j]
                        Br[i, j, w] = z.real
                        Bi[i, j, w] = z.imag
                        nB[w] += z.real * z.real + z.imag * z.imag
                for j in range(ro):
                    for w in range(W):
                        z = Y[fw[w], ri + i, ri + j]
                        mr, mi = Mr[i, j, w], Mi[i, j, w]
                        ar = z.real + mr
                        ai = z.imag + mi
                        Ar[i, j, w] = ar
                        Ai[i, j, w] = ai
                        nA[w] += ar * ar + ai * ai
                        nM[w] += mr * mr + mi * mi
                if track:
                    for w in range(W):
                        Br[i, ri, w] = ur[i, w]
                        Bi[i, ri, w] = ui[i, w]
                        nB[w] += ur[i, w] * ur[i, w] + ui[i, w] * ui[i, w]
            base = xoff[k]
            st = ri + 1
            if lu_solve(Ar, Ai, Br, Bi, ro, nc, Xr, Xi, base, st, piv, T, plo, phi):
                _fp_mode(csr)
                err[0] = k
                return
            if want_rc and ro:
                for w in range(W):
                    nX[w] = 0.0
                for i in range(ro):
                    for c in range(nc):
                        row = base + i * st + c
                        for w in range(W):
                            nX[w] += Xr[row, w] * Xr[row, w] + Xi[row, w] * Xi[row, w]
                p2 = 0.0
                if ro > PROBE_R:  # as the numpy path: small blocks by the pivot ratio alone
                    _lanes_probe_norm2(Ar, Ai, ro, pr_, pi_, Pr, Pi, nv)
                    for i in range(ro):
                        p2 += pr_[i] * pr_[i] + pi_[i] * pi_[i]
                for w in range(W):
                    val = np.sqrt(nB[w]) / ((np.sqrt(nA[w]) + np.sqrt(nM[w])) * np.sqrt(nX[w]))
                    val = min(plo[w] / phi[w], val)  # NaN norms drop out (_shunt_step)
                    if p2 > 0:
                        val = min(val, np.sqrt(p2) / (np.sqrt(nA[w]) * np.sqrt(nv[w])))
                    rcw[w] = min(rcw[w], val)
            # M_e <- m11 - m12 G ; u <- m12 h
            gather_rows(Y, fw, ri, Yr, Yi, LW)
            for i in range(ri):
                for j in range(ri):
                    for w in range(W):
                        sr[w] = Yr[i, j, w]
                        si[w] = Yi[i, j, w]
                    for q in range(ro):
                        row = base + q * st + j
                        for w in range(W):
                            cr, ci = Yr[i, ri + q, w], Yi[i, ri + q, w]
                            sr[w] -= cr * Xr[row, w] - ci * Xi[row, w]
                            si[w] -= cr * Xi[row, w] + ci * Xr[row, w]
                    for w in range(W):
                        Mr[i, j, w] = sr[w]
                        Mi[i, j, w] = si[w]
                for w in range(W):
                    sr[w] = 0.0
                    si[w] = 0.0
                if track:
                    for q in range(ro):
                        row = base + q * st + ri
                        for w in range(W):
                            cr, ci = Yr[i, ri + q, w], Yi[i, ri + q, w]
                            sr[w] += cr * Xr[row, w] - ci * Xi[row, w]
                            si[w] += cr * Xi[row, w] + ci * Xr[row, w]
                for w in range(W):
                    ur[i, w] = sr[w]
                    ui[i, w] = si[w]
        if Meo.shape[0]:  # the backward sweep only: M_e and u at interface 1 out
            _write_relation(f0, nf, r[0], Mr, Mi, ur, ui, Meo, uo)
            continue
        # -- F_1 and the forward sweep ----------------------------------------------------
        if solve_start is None or not solve_start:  # F_1 prescribed (None: no solve)
            _start_given(start, fw, r[0], Fr, Fi)
        elif not _start_forces(start, fw, r[0], Mr, Mi, ur, ui, pr_, pi_, A1, B1, X1, perm,
                               want_rc, Fr, Fi, rcw):
            _fp_mode(csr)
            err[0] = n
            return
        _forward(mats, idx, kind, r, off, xoff, end, end_force, track, fw, Xr, Xi, Fr, Fi, sr,
                 si, Pr, Pi, shunts)
        # -- velocities, last interface first ---------------------------------------------
        _end_velocity(mat(mats, idx[last]), fw, end, end_force, r[last], re_, off[last],
                      off[n], Fr, Fi, Vr, Vi)
        for k in range(n - 1, -1, -1):
            Y = mat(mats, idx[k])
            ri = r[k]
            ro = r[k + 1]
            o, o1 = off[k], off[k + 1]
            if k > 0:
                Yn = mat(mats, idx[k - 1])
                prefetch_block(Yn, f0, Yn.shape[1] if want_own else r[k - 1], pd, LW)
            elif f0 + W < nf and first >= 0:  # the next block's first step
                Yn = mat(mats, idx[first])
                prefetch_block(Yn, f0 + W, Yn.shape[1], pd, LW)
            if kind[k] == 2:  # shunt: V_k = -V_(k+1)
                for i in range(ri):
                    for w in range(W):
                        Vr[o + i, w] = -Vr[o1 + i, w]
                        Vi[o + i, w] = -Vi[o1 + i, w]
                continue
            if kind[k] == 1:  # V_k = V_(k+1) + C F_k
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
            # V_k = a - b with a = m11 F_k, b = m12 F_(k+1)
            gather_rows(Y, fw, ri, Yr, Yi, LW)
            for w in range(W):
                nA[w] = 0.0  # |a|^2, |b|^2, |a - b|^2
                nB[w] = 0.0
                nX[w] = 0.0
            for i in range(ri):
                for w in range(W):
                    sr[w] = 0.0
                    si[w] = 0.0
                    tr[w] = 0.0
                    ti[w] = 0.0
                for j in range(ri):
                    for w in range(W):
                        yr, yi = Yr[i, j, w], Yi[i, j, w]
                        sr[w] += yr * Fr[o + j, w] - yi * Fi[o + j, w]
                        si[w] += yr * Fi[o + j, w] + yi * Fr[o + j, w]
                for j in range(ro):
                    for w in range(W):
                        yr, yi = Yr[i, ri + j, w], Yi[i, ri + j, w]
                        tr[w] += yr * Fr[o1 + j, w] - yi * Fi[o1 + j, w]
                        ti[w] += yr * Fi[o1 + j, w] + yi * Fr[o1 + j, w]
                for w in range(W):
                    vr = sr[w] - tr[w]
                    vi = si[w] - ti[w]
                    Vr[o + i, w] = vr
                    Vi[o + i, w] = vi
                    nA[w] += sr[w] * sr[w] + si[w] * si[w]
                    nB[w] += tr[w] * tr[w] + ti[w] * ti[w]
                    nX[w] += vr * vr + vi * vi
            if want_own:
                _own_terms(Y, fw, f0, nf, k, ri, ro, o, o1, Yr, Yi, Zr, Zi, Fr, Fi, Vr, Vi,
                           sr, si, tr, ti, Sz, Dq)
            if not robust or k == 0 or ri == 0 or kind[k - 1] != 0:
                continue
            anyc = 0
            for w in range(W):
                ratio[w] = _guard_ratio(nA[w], nB[w], nX[w])
                anyc += ratio[w] > cancel
            if not anyc:
                continue
            # the other side, V_k = m21' F_(k-1) - m22' F_k of S_(k-1), where it cancels
            P = mat(mats, idx[k - 1])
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
                    t1[i] = a - b
                    a2 += _abs2(a)
                    b2 += _abs2(b)
                    v2 += _abs2(a - b)
                if _guard_ratio(a2, b2, v2) < ratio[w]:
                    for i in range(ri):
                        Vr[o + i, w] = t1[i].real
                        Vi[o + i, w] = t1[i].imag
        if want_own:
            _interface_terms(off, f0, nf, Fr, Fi, Vr, Vi, sr, si, tr, If2, Iv2, Ip)
        _write_out(f0, nf, total, want_rc, Fr, Fi, Vr, Vi, rcw, Fout, Vout, rc)
    _fp_mode(csr)
