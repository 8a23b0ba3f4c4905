"""The lane library of the compiled kernels: the chain's (:mod:`._numba`) and the tree's
(:mod:`._numba_small`) run the same layout on the same helpers, kept here once.

A kernel runs a block of lanes at a time (the chain's :data:`LANES` frequencies, the
tree's :data:`TREE_LANES`; the lane helpers take the width ``W`` as their last argument,
an int64 that LLVM sees as the kernel's constant once it inlines them); inside a block every
quantity is held as real and imaginary scratch arrays whose last, contiguous axis is the
frequency lane, so each complex operation is a short loop over the lanes that the compiler
vectorises; row swaps of the pivoting are selects over the lanes.  A part's mobility,
frequency-first ``(nf, d, d)``, is read through an address table (:func:`table`,
:func:`mat`), prefetched a block ahead (:func:`prefetch_block`) and gathered into that
layout (:func:`gather_rows`); :func:`pivot` is the partial pivoting of both kernels' lane
LUs (:func:`lu_solve`, the chain's; the tree's keeps its own elimination, for compile
time: :func:`._numba_small._solve_lanes`), :func:`lu_factor` and :func:`lu_substitute`
their one scalar LU (the chain's start solve, the tree's
:func:`._numba_small.schur_batch`).

Numba's on-disk cache keys a kernel by its own source file only: an edit here does not
invalidate the cached kernels that inline these helpers.  Clear the cache (``__pycache__``
or ``NUMBA_CACHE_DIR``) after changing this module, or touch :mod:`._numba` and
:mod:`._numba_small`.

This module imports numba, so it is only ever imported lazily (never by ``import
vibropower``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["LANES", "TREE_LANES", "FASTMATH", "NO_WRAPPER", "NO_CFUNC", "inner", "prefetch",
           "prefetch_block", "gather_rows", "swap_rows", "pivot", "lu_solve", "inv",
           "lu_factor", "lu_substitute", "table", "mat"]

#: LLVM fast-math flags: contraction (FMA), reassociation and reciprocal division only;
#: not ``nnan`` / ``ninf``, so NaN and inf propagate and compare as IEEE says.
FASTMATH = {"contract", "reassoc", "arcp"}

#: The kernels' helpers: separate (cached) functions that LLVM inlines (``forceinline``:
#: measured 3-5 % faster than leaving it to LLVM's cost model, at the same compile time).
#: Not numba's ``inline="always"``: inlining at numba-IR level re-types the helper
#: inside the caller, which cost ~4 s of the chain kernel's compile (and ~9 s of the tree
#: kernel's) for code that ran no faster (``benchmarks/bench_compile.py``).  No CPython
#: wrapper: they are called from compiled code only, and each wrapper cost compile time
#: (called from Python, such a helper crashes the interpreter rather than raising: a
#: test reaches one through a small ``@njit`` function).  Nor a C wrapper (``cfunc``,
#: for numba's first-class function calls, which no kernel makes): one more function per
#: kernel and helper for LLVM to optimise and emit.
#: (``no_cpython_wrapper`` and ``no_cfunc_wrapper`` are numba target options its type
#: stubs do not list.)
NO_WRAPPER: dict[str, Any] = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
#: The kernels' own options past their CPython wrapper: no C wrapper (see above).
NO_CFUNC: dict[str, Any] = {"no_cfunc_wrapper": True}
inner = njit(cache=True, error_model="numpy", fastmath=FASTMATH, forceinline=True,
             **NO_WRAPPER)

#: Frequencies per block of the chain kernel.  Measured on it at r = 6 (n = 100,
#: nf = 1000): 8 lanes 1.07 us per step and frequency, 16 lanes 0.88-0.95, 32 lanes 0.88-0.95 with
#: twice the scratch; 16 keeps a block's working set (A, B, gathered rows) within L1/L2.
LANES = 16

#: Frequencies per block of the tree kernel (:func:`._numba_small.tree_batch`).  Its step
#: runs many more short loops per part than the chain's (the folds of subtrees, the index
#: lists of a part's DOFs), each a fixed cost of scalar addressing around two vector
#: operations at 16 lanes; on the 80-part binary tree of ``benchmarks/bench_assembly.py``
#: (r = 3, nf = 300, one thread, interleaved) 16 lanes ran 9.4-9.7 ms, 24 lanes 8.5, 32
#: lanes 7.8-8.4 and 48 lanes 7.0 (the chain 5.3-6.0).  32: twice the scratch per lane
#: block, and no more padded lanes than 16 at nf = 50 or 64.
TREE_LANES = 32


@intrinsic
def prefetch(typingctx, arr, i):
    """Hint the CPU to fetch the cache line of ``arr``'s flat element ``i`` (C order) into
    L2; never faults.  ``llvm.prefetch.p0`` needs opaque pointers (LLVM >= 20, numba >=
    0.62, as ``vibropower[fast]`` requires)."""
    if not isinstance(arr, types.Array):
        return None
    sig = types.void(arr, types.intp)

    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
            "llvm.prefetch.p0")
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        # read, locality 2 (L2), data cache
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 2), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


def table(mats: list) -> np.ndarray:
    """A kernel's view of its distinct matrices: per matrix its address and
    shape, ``(n, 4)`` int64 (C-contiguous complex arrays, kept alive by the caller).

    Not a ``numba.typed.List``: building one compiles its methods in every process,
    which measured 60 MB of resident memory and ~0.5 s before the kernel ran.
    """
    out = np.empty((len(mats), 4), np.int64)
    for i, m in enumerate(mats):
        out[i, 0] = m.ctypes.data
        out[i, 1:] = m.shape
    return out


@intrinsic
def _void_ptr(typingctx, addr):
    """The integer ``addr`` as a ``void*`` (for :func:`numba.carray`)."""
    if not isinstance(addr, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return types.voidptr(addr), codegen


@njit(cache=True, forceinline=True, **NO_WRAPPER)
def mat(mats, i):
    """Matrix ``i`` of :func:`table`'s ``mats``: a ``(nf, d, d)`` complex C array view
    of memory the caller owns (no reference counting, unlike a typed list's items)."""
    return carray(_void_ptr(mats[i, 0]), (mats[i, 1], mats[i, 2], mats[i, 3]),
                  np.complex128)


@inner
def prefetch_block(Y, f0, rows, dmax, W):
    """Prefetch rows ``:rows`` of ``Y[f0:f0 + W]``, one hint per 64-byte line; no
    hint where ``Y``'s size ``d`` exceeds ``dmax`` (the chain kernel's
    ``_numba.PREFETCH_D``; the tree kernel's is ``d``: parts of every size).

    Issued for the next step while this one computes: a chain of distinct substructures
    streams its mobilities from memory, and the hardware prefetcher restarts at every
    step (measured: n = 100 distinct 0.87 -> 0.79x the floor, n = 1000 1.22 -> 0.97x).
    """
    nf, d = Y.shape[0], Y.shape[1]
    if d > dmax:
        return
    for f in range(f0, min(f0 + W, nf)):
        a = f * d * d
        for e in range(a, a + rows * d, 4):
            prefetch(Y, e)


@inner
def gather_rows(Y, fw, rows, Yr, Yi, W):
    """Rows ``:rows`` of ``Y[fw[w]]`` into ``Yr, Yi[i, j, w]`` (lane loop innermost: one
    strided read and two contiguous stores per element, measured 4x faster at 32 lanes
    than reading each frequency's rows contiguously and storing with a stride)."""
    d = Y.shape[1]
    for i in range(rows):
        for j in range(d):
            for w in range(W):
                z = Y[fw[w], i, j]
                Yr[i, j, w] = z.real
                Yi[i, j, w] = z.imag


@inner
def swap_rows(Xr, Xi, j, i, c0, c1, piv, W):
    """Swap rows ``j`` and ``i`` (columns ``c0:c1``) on the lanes ``w`` with ``piv[w] == i``,
    as selects, so the lane loop stays vectorised."""
    for c in range(c0, c1):
        for w in range(W):
            s = piv[w] == i
            a, b = Xr[j, c, w], Xr[i, c, w]
            Xr[j, c, w] = b if s else a
            Xr[i, c, w] = a if s else b
            a, b = Xi[j, c, w], Xi[i, c, w]
            Xi[j, c, w] = b if s else a
            Xi[i, c, w] = a if s else b


@inner
def pivot(Ar, Ai, Br, Bi, j, m, nc, piv, best, W):
    """Column ``j``'s partial pivoting on every lane; returns how many lanes' pivots are
    exactly zero (singular).

    ``piv[w]`` gets the row ``>= j`` of ``A[:m, j]`` whose ``|re| + |im|`` is largest (the
    first such, as LAPACK's ``izamax``), ``best[w]`` that magnitude, and rows ``j`` and
    ``piv[w]`` of ``A`` (columns ``j:m``) and ``B`` (columns ``:nc``) are swapped on the
    lanes that pivot, as selects (only rows that some lane pivots on): the partial
    pivoting of both kernels' lane LUs."""
    for w in range(W):
        piv[w] = j
        best[w] = abs(Ar[j, j, w]) + abs(Ai[j, j, w])
    for i in range(j + 1, m):
        for w in range(W):
            a = abs(Ar[i, j, w]) + abs(Ai[i, j, w])
            if a > best[w]:
                best[w] = a
                piv[w] = i
    zero = 0
    for w in range(W):
        zero += best[w] == 0.0
    for i in range(j + 1, m):  # swap rows j and i on the lanes that pivot on i
        need = 0
        for w in range(W):
            need += piv[w] == i
        if need == 0:
            continue
        swap_rows(Ar, Ai, j, i, j, m, piv, W)
        swap_rows(Br, Bi, j, i, j - j, nc, piv, W)  # j - j: int64, not Literal[0] (one
        # specialisation to compile, not two)
    return zero


@inner
def lu_solve(Ar, Ai, Br, Bi, m, nc, Xr, Xi, base, st, piv, T, plo, phi):
    """Solve ``A X = B`` on every lane, ``A`` ``m x m``, ``B`` ``m x nc`` (both overwritten),
    by LU with partial pivoting per lane (:func:`pivot`; each pivot scaled by its
    ``|re| + |im|`` before its reciprocal, so no ``|pivot|^2`` under- or overflows however
    large or small the matrix); ``X`` row ``i`` column ``c`` goes to
    ``Xr, Xi[base + i * st + c]``, and ``A`` is left holding ``U`` (the chain kernel's
    probe reads it).  ``plo, phi`` get the smallest and largest ``|pivot|`` per lane (the
    pivot ratio of both kernels' rcond).  Returns the number of exactly zero pivots
    (0: solved).  ``piv`` (int) and ``T`` (its first 5 rows) are lane scratch.

    The chain kernel's steps and shunts write ``X`` straight into their ``[G_k | h_k]``
    rows (``base``, ``st``).  The tree kernel's :func:`._numba_small._solve_lanes` runs
    the same arithmetic inline (on top of this, one more function level cost it 2-4 s
    of its first compile)."""
    W = np.int64(LANES)  # int64, not Literal[16]: the specialisation of pivot the
    # tree kernel's TREE_LANES shares
    best, ivr, ivi, sr, si = T[0], T[1], T[2], T[3], T[4]
    zero = 0
    for w in range(W):
        plo[w] = np.inf
        phi[w] = 0.0
    for j in range(m):
        zero += pivot(Ar, Ai, Br, Bi, j, m, nc, piv, best, W)
        for w in range(W):  # 1 / pivot, scaled by best = |re| + |im| of it
            t = 1.0 / best[w]
            a = Ar[j, j, w] * t
            b = Ai[j, j, w] * t
            q = a * a + b * b  # in [1/2, 1]
            mod = best[w] * np.sqrt(q)
            plo[w] = min(plo[w], mod)
            phi[w] = max(phi[w], mod)
            d = t / q
            ivr[w] = a * d
            ivi[w] = -b * d
        for i in range(j + 1, m):
            for w in range(W):
                sr[w] = Ar[i, j, w] * ivr[w] - Ai[i, j, w] * ivi[w]
                si[w] = Ar[i, j, w] * ivi[w] + Ai[i, j, w] * ivr[w]
            for c in range(j + 1, m):
                for w in range(W):
                    Ar[i, c, w] -= sr[w] * Ar[j, c, w] - si[w] * Ai[j, c, w]
                    Ai[i, c, w] -= sr[w] * Ai[j, c, w] + si[w] * Ar[j, c, w]
            for c in range(nc):
                for w in range(W):
                    Br[i, c, w] -= sr[w] * Br[j, c, w] - si[w] * Bi[j, c, w]
                    Bi[i, c, w] -= sr[w] * Bi[j, c, w] + si[w] * Br[j, c, w]
    if zero:
        return zero
    for i in range(m - 1, -1, -1):  # back substitution
        for w in range(W):  # 1 / U_ii, scaled as above
            t = 1.0 / (abs(Ar[i, i, w]) + abs(Ai[i, i, w]))
            a = Ar[i, i, w] * t
            b = Ai[i, i, w] * t
            d = t / (a * a + b * b)
            ivr[w] = a * d
            ivi[w] = -b * d
        for c in range(nc):
            for w in range(W):
                sr[w] = Br[i, c, w]
                si[w] = Bi[i, c, w]
            for q in range(i + 1, m):
                row = base + q * st + c
                for w in range(W):
                    sr[w] -= Ar[i, q, w] * Xr[row, w] - Ai[i, q, w] * Xi[row, w]
                    si[w] -= Ar[i, q, w] * Xi[row, w] + Ai[i, q, w] * Xr[row, w]
            row = base + i * st + c
            for w in range(W):
                Xr[row, w] = sr[w] * ivr[w] - si[w] * ivi[w]
                Xi[row, w] = sr[w] * ivi[w] + si[w] * ivr[w]
    return 0


# -- the scalar LU: one complex matrix, same ranking and reciprocal as the lanes' --------


@inner
def inv(z):
    """``1 / z`` as ``conj(z) / |z|^2``, ``z`` scaled by ``|Re z| + |Im z|`` first:
    ``|z|^2`` itself under- or overflows beyond ``|z|`` of about 1e-154 and 1e154."""
    t = 1.0 / (abs(z.real) + abs(z.imag))
    a = z.real * t
    b = z.imag * t
    d = t / (a * a + b * b)
    return complex(a * d, -b * d)


@inner
def lu_factor(A, perm, m):
    """LU with partial pivoting of ``A[:m, :m]`` in place (multipliers below the diagonal,
    ``U`` on and above it; rows ranked by ``|re| + |im|``, as LAPACK's ``izamax``), the
    row order into ``perm[:m]``; returns ``(min, max)`` of ``|U_jj|`` (their ratio is the
    rcond's pivot ratio), ``min`` 0 where a pivot is exactly zero (singular: it stops
    there; a NaN pivot does not stop it, as with LAPACK)."""
    lo = np.inf
    hi = 0.0
    for i in range(m):
        perm[i] = i
    for j in range(m):
        p = j
        best = abs(A[j, j].real) + abs(A[j, j].imag)  # LAPACK's ranking: no squares
        for i in range(j + 1, m):
            a = abs(A[i, j].real) + abs(A[i, j].imag)
            if a > best:
                best = a
                p = i
        if best == 0.0:
            return 0.0, hi
        if p != j:
            for c in range(m):
                t = A[j, c]
                A[j, c] = A[p, c]
                A[p, c] = t
            k = perm[j]
            perm[j] = perm[p]
            perm[p] = k
        a = abs(A[j, j])  # a hypot: no square to under- or overflow
        lo = min(lo, a)
        hi = max(hi, a)
        iv = inv(A[j, j])
        for i in range(j + 1, m):
            ell = A[i, j] * iv
            A[i, j] = ell
            if ell != 0:
                for c in range(j + 1, m):
                    A[i, c] -= ell * A[j, c]
    return lo, hi


@inner
def lu_substitute(A, perm, B, X, m, nc):
    """``X[:m, :nc] = A^-1 B[:m, :nc]`` from :func:`lu_factor`'s ``A`` and ``perm``
    (``B`` is not written)."""
    for c in range(nc):
        for i in range(m):
            s = B[perm[i], c]
            for q in range(i):
                s -= A[i, q] * X[q, c]
            X[i, c] = s
        for i in range(m - 1, -1, -1):
            s = X[i, c]
            for q in range(i + 1, m):
                s -= A[i, q] * X[q, c]
            X[i, c] = s * inv(A[i, i])
