"""Progressive solver with equivalent mobility matrices (EMM), seed section 4.

Derived here with forces applied to each substructure (see ``docs/theory.md``):
with ``S_k`` feeling ``f_in = F_k`` and ``f_out = -F_(k+1)``,

    V_k     = m11 F_k - m12 F_(k+1)
    V_(k+1) = m21 F_k - m22 F_(k+1)

and the downstream relation ``V_(k+1) = M_(k+1)e F_(k+1) + N_(k+1) w`` (``w``: the
prescribed end vector), one gets with ``A_k = m22 + M_(k+1)e``

    F_(k+1) = A_k^-1 m21 F_k - A_k^-1 N_(k+1) w
    M_ke    = m11 - m12 A_k^-1 m21          (EMM)
    N_k     = m12 A_k^-1 N_(k+1)            (VTM)

starting from ``M_(n+1)e = 0``, ``N_(n+1) = I`` for a prescribed end velocity.  The seed's
printed ``[m22 - M_(k+1)e]^-1`` is a sign slip.  A series element (compliance ``C``)
gives ``M_ke = C + M_(k+1)e``, ``N_k = N_(k+1)``.  For a prescribed end force the last
substructure starts the recursion with ``M_ne = m11``, ``N_n = -m12``.

Implementation
--------------
Unless the VTMs are kept, only the vector ``u_k = N_k w`` is carried (one extra column
instead of ``r_(n+1)``).  Each step is one :func:`~vibropower.solvers._linalg.schur_step`
of the bordered matrix ``[[A_k, m21, u_(k+1)], [m12, m11, 0]]``, which yields
``[G_k | h_k] = A_k^-1 [m21 | u_(k+1)]``, ``M_ke`` and ``-u_k`` together.  The chain is
solved a frequency chunk at a time (see ``OPTIONS`` in :mod:`._linalg`) so that the stored
``G_k, h_k`` stay within a memory budget.

With numba installed (``vibropower[fast]``), ``OPTIONS["numba"]`` on, ``keep`` False and
interfaces up to ``OPTIONS["numba_r"]`` DOFs, the whole recursion runs instead as one
compiled kernel with the frequency loop inside (:mod:`._numba`, imported on first use).
An exactly singular step raises :class:`numpy.linalg.LinAlgError` naming the substructure
on every path.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import numpy as np

from ..errors import NotApplicableError
from ..substructure import Substructure
from . import _linalg
from ._gather import gather
from ._linalg import (
    OPTIONS,
    chunk_slices,
    eye,
    fro,
    least_cancelling,
    matvec,
    schur_step,
    solve_rcond,
)
from ._sweep import velocity_sweep
from .emm_fl import emm_chunk_fl, fl_blocks

__all__ = ["solve_emm", "emm_chunks", "emm_blocks"]


def emm_blocks(sub: Substructure, sl: slice) -> tuple:
    """The partitions of one substructure on a frequency chunk.

    ``("series", C)`` or ``("mobility", m11, m12, m21, m22, top)`` with ``top`` the input
    rows ``[m11, m12]``, all views: no copies.  (numpy 2's matmul on the strided ``m12``
    view measured faster than copying it first: 192 vs 228 us at nf = 512, r = 6.)
    """
    if sub.form == "series":
        return ("series", sub.compliance()[sl])
    Y = sub.mobility()[sl]
    i = sub.n_in
    return ("mobility", Y[:, :i, :i], Y[:, :i, i:], Y[:, i:, :i], Y[:, i:, i:], Y[:, :i, :])


def _bytes_per_freq(subs, keep: bool) -> float:
    r = [subs[0].n_in] + [s.n_out for s in subs]
    re = r[-1]
    tail = re if keep else 1
    per = sum(r[k + 1] * (r[k] + tail) for k in range(len(subs)))  # stored [G | h]
    per += 2 * sum(r)  # outputs
    if keep:
        per += sum(x * (x + re) for x in r)
    return 16.0 * per


def solve_emm(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool | None = None,
):
    """Solve a chain by the EMM recursion.

    Parameters
    ----------
    subs : tuple of Substructure
        The chain, each in mobility or series form (impedances are inverted).
    start_kind, end_kind : {"force", "velocity"}
        What is prescribed at interface 1 and at interface n+1.
    start, end : numpy.ndarray
        The prescribed values, shapes ``(nf, r_1)`` and ``(nf, r_(n+1))``.
    keep : bool
        Return the EMMs and VTMs too.
    chunk_size : int, optional
        Frequencies solved at a time; default from ``OPTIONS`` (memory budget).
    rcond : bool, optional
        Return ``matrices["rcond"]``; default ``OPTIONS["rcond"]``.

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        ``F_k`` and ``V_k`` for k = 1..n+1, each ``(nf, r_k)``.
    matrices : dict
        ``{"equivalent_mobility": [...], "velocity_transmissibility": [...]}`` (lists
        indexed by k - 1) when ``keep``; ``"rcond"``: ``(nf,)``, the smallest estimated
        reciprocal condition number over the matrices the recursion inverted (small
        values flag a near-singular, untrustworthy solve).
    """
    want_rc = OPTIONS["rcond"] if rcond is None else rcond
    chunks = emm_chunks(subs, start_kind, start, end_kind, end, keep, chunk_size, want_rc)
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    return gather(
        chunks, end.shape[0], sizes, keep, want_rc, ("Me", "N"),
        ("equivalent_mobility", "velocity_transmissibility"),
    )


def emm_chunks(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool = True,
) -> Iterator[tuple[slice, list, list, dict]]:
    """Solve frequency chunk by chunk, yielding ``(slice, forces, velocities, extra)``.

    For streaming reductions over long sweeps (only one chunk is alive at a time).
    ``extra`` has ``"rcond"`` and, with ``keep``, per-interface ``"Me"`` and ``"N"``.
    """
    nf = end.shape[0]
    if end_kind == "force" and subs[-1].form == "series":
        raise NotApplicableError(
            f"EMM: series element {subs[-1].name!r} at a prescribed-force end has no "
            "equivalent mobility"
        )
    for sub in subs:  # raise NotApplicableError before any work if a mobility is missing
        if sub.form != "series":
            sub.mobility()
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    # Small interfaces: the frequency-last recursion (its step arrays are ~3x larger).
    fl = not keep and max(sizes) <= OPTIONS["fl_r"]
    if not keep and max(sizes) <= OPTIONS["numba_r"] and (jit := _numba()) is not None:
        # no max_chunk cap: the kernel's scratch is per lane block, and each call costs
        # ~0.5 ms of set-up (20 capped chunks were 40 % of a 10^4-frequency raft solve)
        slices = chunk_slices(nf, jit.bytes_per_freq(sizes), chunk_size, cap=False)
        if not slices:
            return

        def run(sl):
            return jit.emm_numba(subs, sizes, start_kind, start[sl], end_kind, end[sl], sl,
                                 rcond, OPTIONS["robust_velocity"], _linalg.CANCELLATION)

        try:  # the first call compiles (or loads the cached kernel)
            first = run(slices[0])
        except jit.BUILD_ERRORS as exc:  # numba / LLVM could not build the kernel here
            _kernel_failed(exc)
        else:
            yield (slices[0], *first)
            for sl in slices[1:]:
                yield (sl, *run(sl))
            return
    get_blocks, factor = (fl_blocks, 3.0) if fl else (emm_blocks, 1.0)
    for sl in chunk_slices(nf, factor * _bytes_per_freq(subs, keep), chunk_size, cap=not fl):
        cache: dict = {}
        blocks = []
        for sub in subs:  # repeated (periodic) substructures share one set of blocks
            key = id(sub)
            if key not in cache:
                cache[key] = get_blocks(sub, sl)
            blocks.append(cache[key])
        if fl:
            try:
                out = emm_chunk_fl(blocks, start_kind, start[sl], end_kind, end[sl], rcond)
            except np.linalg.LinAlgError:
                # The frequency-last kernel does not know which step failed: the general
                # path on this chunk names the substructure (or re-raise if it passes).
                general = [emm_blocks(sub, sl) for sub in subs]
                emm_chunk(general, start_kind, start[sl], end_kind, end[sl], False, False,
                          names=[s.name for s in subs])
                raise
        else:
            out = emm_chunk(blocks, start_kind, start[sl], end_kind, end[sl], keep, rcond,
                            names=[s.name for s in subs])
        yield (sl, *out)


_NUMBA: list = []


def _kernel_failed(exc: Exception) -> None:
    """Warn once and use the numpy paths from now on (same results, up to round-off)."""
    _NUMBA[:] = [None]  # first: the warning may be raised as an error (-W error)
    warnings.warn(
        f"vibropower: the compiled kernel (vibropower[fast]) failed to build here "
        f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}); "
        "using the numpy paths", RuntimeWarning, stacklevel=2)


def _numba():
    """The compiled kernels module, or None (numba missing or ``OPTIONS["numba"]`` off).

    Imported on first use only, so ``import vibropower`` never imports numba.
    """
    if not OPTIONS["numba"]:
        return None
    if not _NUMBA:
        try:
            from . import _numba as mod
        except ImportError:
            mod = None
        _NUMBA.append(mod)
    return _NUMBA[0]


def _velocity(b, prev, forces, k):
    """``V_k``, recovered from whichever substructure side cancels less.

    ``V_k = m11 F_k - m12 F_(k+1)`` (``S_k``'s inputs) or ``m21' F_(k-1) - m22' F_k``
    (``S_(k-1)``'s outputs) are equal in exact arithmetic.  Next to an isolator with a
    small mid mass both terms of the first are ~``1/(j w M)`` and cancel, amplifying the
    forces' round-off; where that is detected (cheap norms) the other side is computed
    too and, per frequency, the one with less cancellation kept.
    """
    if not OPTIONS["robust_velocity"]:
        return matvec(b[5], np.concatenate([forces[k], -forces[k + 1]], axis=1))
    t1, t2 = matvec(b[1], forces[k]), matvec(b[2], forces[k + 1])
    if prev is None or prev[0] == "series" or t1.shape[1] == 0:
        return t1 - t2

    def other():
        s1, s2 = matvec(prev[3], forces[k - 1]), matvec(prev[4], forces[k])
        return s1, s2, s1 - s2

    return least_cancelling((t1, t2, t1 - t2), other, fro)


def emm_chunk(blocks, start_kind, start, end_kind, end, keep=False, rcond=True, names=None):
    """The EMM recursion on one chunk of pre-extracted :func:`emm_blocks`.

    ``names`` (of the substructures) name the one whose step is exactly singular in the
    :class:`numpy.linalg.LinAlgError` raised then.
    """
    def name(k):
        return repr(names[k]) if names is not None else f"#{k + 1}"

    n = len(blocks)
    nf, re = end.shape
    matrix_tail = keep  # carry N_k (keep) or only the vector u_k = N_k w
    track = keep or bool(np.any(end != 0))
    X: list = [None] * n  # [G_k | h_k]: F_(k+1) = G_k F_k - h_k (or - H_k w)
    Me_list: list = [None] * (n + 1)
    N_list: list = [None] * (n + 1)
    rc = np.ones(nf) if rcond else None
    w = end

    last = n - 1
    if end_kind == "velocity":
        Me = np.zeros((nf, re, re), dtype=complex)
        tail = np.array(eye(nf, re)) if matrix_tail else w[:, :, None].copy()
        first = last
        Me_list[n], N_list[n] = Me, tail
    else:
        m11, m12 = blocks[last][1:3]
        Me = m11
        tail = -m12 if matrix_tail else -matvec(m12, w)[:, :, None]
        first = last - 1
        Me_list[last], N_list[last] = Me, tail
    if not track:
        tail = tail[:, :, :0]

    for k in range(first, -1, -1):
        b = blocks[k]
        if b[0] == "series":
            Me = b[1] + Me
        else:
            _, m11, m12, m21, m22, _ = b
            rk = m21.shape[2]
            if tail.shape[2]:
                rhs = np.concatenate([m21, tail], axis=2)
            else:
                rhs = np.ascontiguousarray(m21)
            try:
                Xk, P, rck = schur_step(m22 + Me, rhs, m12, fro(Me) if rcond else None)
            except np.linalg.LinAlgError:
                raise np.linalg.LinAlgError(
                    f"substructure {name(k)}: its loaded output matrix m22 + M_e is "
                    "exactly singular at some frequency") from None
            X[k] = Xk
            Me = m11 - P[:, :, :rk]
            tail = P[:, :, rk:]
            if rcond:
                np.minimum(rc, rck, out=rc)
        if keep:  # otherwise only the step matrices are stored
            Me_list[k], N_list[k] = Me, tail

    def tail_w(t):  # u = N w from a carried tail (matrix or vector)
        if not track:
            return np.zeros((nf, t.shape[1]), dtype=complex)
        return matvec(t, w) if matrix_tail else t[:, :, 0]

    if start_kind == "force":
        F1 = start
    else:
        try:
            F1, rc1 = solve_rcond(Me, (start - tail_w(tail))[..., None])
        except np.linalg.LinAlgError:
            raise np.linalg.LinAlgError(
                f"substructure {name(0)}: the equivalent mobility at its input "
                "(interface 1) is exactly singular at some frequency") from None
        F1 = F1[..., 0]
        if rcond:
            np.minimum(rc, rc1, out=rc)

    # Forward sweep: F_(k+1) = [G_k | h_k] @ [F_k; -1] (or [F_k; -w] with kept VTMs),
    # one contiguous matvec per step.
    minus = (-w if matrix_tail else -np.ones((nf, 1), complex)) if track else None
    forces = [F1]
    for k in range(n):
        if blocks[k][0] == "series":
            forces.append(forces[-1])
        elif k == last and end_kind == "force":
            forces.append(w)
        else:
            x = np.concatenate([forces[-1], minus], axis=1) if track else forces[-1]
            forces.append(matvec(X[k], x))

    velocities = velocity_sweep(blocks, forces, w, end_kind, matvec, _velocity)
    extra: dict = {"rcond": rc}
    if keep:
        extra["Me"], extra["N"] = Me_list, N_list
    return forces, velocities, extra
