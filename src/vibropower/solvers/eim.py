"""Progressive solver with equivalent impedance matrices (EIM), seed section 5.

With ``S_k``'s impedance relating ``f_in = F_k``, ``f_out = -F_(k+1)`` to its terminal
velocities,

    F_k      =  z11 V_k + z12 V_(k+1)
    -F_(k+1) =  z21 V_k + z22 V_(k+1)

and the downstream relation ``F_(k+1) = Z_(k+1)e V_(k+1) + T_(k+1) w``, one gets with
``B_k = z22 + Z_(k+1)e``

    V_(k+1) = -B_k^-1 z21 V_k - B_k^-1 T_(k+1) w
    Z_ke    = z11 - z12 B_k^-1 z21          (EIM)
    T_k     = -z12 B_k^-1 T_(k+1)           (FTM)

from ``Z_(n+1)e = 0``, ``T_(n+1) = I`` for a prescribed end force.  A series element
(compliance ``C``) gives, with ``D = I + Z_(k+1)e C``,
``Z_ke = D^-1 Z_(k+1)e`` and ``T_k = D^-1 T_(k+1)``.  For a prescribed end velocity the
last substructure starts with ``Z_ne = z11``, ``T_n = z12``.

As in :mod:`.emm`, only ``t_k = T_k w`` is carried unless the FTMs are kept, each step is
one Schur-complement sweep of ``[[B_k, z21, t_(k+1)], [z12, z11, 0]]`` (which gives
``[G_k | h_k]``, ``Z_ke`` and ``t_k`` at once), and frequencies are solved in chunks.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from ..substructure import Substructure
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

__all__ = ["solve_eim", "eim_chunks"]


def _blocks(sub: Substructure, sl: slice) -> tuple:
    """``("series", C)`` or ``("impedance", z11, z12, z21, z22, [z11, z12])``."""
    if sub.form == "series":
        return ("series", sub.compliance()[sl])
    return _impedance_blocks(sub, sl)


def _impedance_blocks(sub: Substructure, sl: slice) -> tuple:
    Z = sub.impedance()[sl]
    i = sub.n_in
    # Views only: numpy 2's matmul on the strided z12 beats copying it first.
    return ("impedance", Z[:, :i, :i], Z[:, :i, i:], Z[:, i:, :i], Z[:, i:, i:], Z[:, :i, :])


def _bytes_per_freq(subs, keep: bool) -> float:
    r = [subs[0].n_in] + [s.n_out for s in subs]
    re = r[-1]
    tail = re if keep else 1
    per = sum(r[k + 1] * (r[k] + tail) + r[k] * (r[k] + tail) for k in range(len(subs)))
    per += 2 * sum(r)
    return 16.0 * per


def solve_eim(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool | None = None,
):
    """Solve a chain by the EIM recursion; arguments and returns as :func:`solve_emm`.

    ``matrices`` holds ``"equivalent_impedance"`` and ``"force_transmissibility"`` when
    ``keep``, and ``"rcond"`` (see :func:`~vibropower.solvers.emm.solve_emm`).
    """
    want_rc = OPTIONS["rcond"] if rcond is None else rcond
    chunks = eim_chunks(subs, start_kind, start, end_kind, end, keep, chunk_size, want_rc)
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    return gather(
        chunks, end.shape[0], sizes, keep, want_rc, ("Ze", "T"),
        ("equivalent_impedance", "force_transmissibility"),
    )


def eim_chunks(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool = True,
) -> Iterator[tuple[slice, list, list, dict]]:
    """As :func:`~vibropower.solvers.emm.emm_chunks`, for the EIM recursion."""
    nf = end.shape[0]
    for sub in subs:  # raise NotApplicableError before any work if an impedance is missing
        if sub.form != "series":
            sub.impedance()
    if end_kind == "velocity":
        subs[-1].impedance()
    for sl in chunk_slices(nf, _bytes_per_freq(subs, keep), chunk_size):
        cache: dict = {}
        blocks = []
        for sub in subs:
            if id(sub) not in cache:
                cache[id(sub)] = _blocks(sub, sl)
            blocks.append(cache[id(sub)])
        if end_kind == "velocity" and blocks[-1][0] == "series":
            # A series element at a prescribed-velocity end starts from its impedance.
            blocks[-1] = _impedance_blocks(subs[-1], sl)
        out = _chunk(blocks, start_kind, start[sl], end_kind, end[sl], keep, rcond)
        yield (sl, *out)


def _force(b, prev, velocities, k):
    """``F_k`` from whichever substructure side cancels less.

    ``F_k = z11 V_k + z12 V_(k+1)`` (``S_k``'s inputs) or
    ``-(z21' V_(k-1) + z22' V_k)`` (``S_(k-1)``'s outputs): equal in exact arithmetic,
    but an impedance obtained by inverting a stiff or mass-dominated mobility (a beam,
    a rigid body) makes the first cancel; where that is detected the other side is
    computed too and the one with less cancellation kept, per frequency.
    """
    if not OPTIONS["robust_velocity"]:
        return matvec(b[5], np.concatenate([velocities[k], velocities[k + 1]], axis=1))
    t1, t2 = matvec(b[1], velocities[k]), matvec(b[2], velocities[k + 1])
    if prev is None or prev[0] == "series" or t1.shape[1] == 0:
        return t1 + t2

    def other():
        s1, s2 = matvec(prev[3], velocities[k - 1]), matvec(prev[4], velocities[k])
        return s1, s2, -(s1 + s2)

    return least_cancelling((t1, t2, t1 + t2), other, fro)


def _chunk(blocks, start_kind, start, end_kind, end, keep, rcond):
    n = len(blocks)
    nf, re = end.shape
    matrix_tail = keep
    track = keep or bool(np.any(end != 0))
    X: list = [None] * n  # impedance steps: V_(k+1) = -G_k V_k - h_k
    ZT: list = [None] * n  # series steps: F_k = Z_ke V_k + t_k
    Ze_list: list = [None] * (n + 1)
    T_list: list = [None] * (n + 1)
    rc = np.ones(nf) if rcond else None
    w = end

    last = n - 1
    if end_kind == "force":
        Ze = np.zeros((nf, re, re), dtype=complex)
        tail = np.array(eye(nf, re)) if matrix_tail else w[:, :, None].copy()
        first = last
        Ze_list[n], T_list[n] = Ze, tail
    else:
        z11, z12 = blocks[last][1:3]
        Ze = z11
        tail = z12 if matrix_tail else matvec(z12, w)[:, :, None]
        first = last - 1
        Ze_list[last], T_list[last] = Ze, tail
    if not track:
        tail = tail[:, :, :0]

    for k in range(first, -1, -1):
        b = blocks[k]
        m = tail.shape[2]
        if b[0] == "series":
            C = b[1]
            rk = C.shape[1]
            D = np.eye(rk) + np.matmul(Ze, C)
            rhs = np.concatenate([Ze, tail], axis=2) if m else np.ascontiguousarray(Ze)
            extra = fro(Ze) * fro(C) if rcond else None
            Xk, _, rck = schur_step(D, rhs, np.zeros((nf, 0, rk), complex), extra)
            Ze = np.ascontiguousarray(Xk[:, :, :rk])
            tail = Xk[:, :, rk:]
            ZT[k] = (Ze, tail)
        else:
            _, z11, z12, z21, z22, _ = b
            rk = z21.shape[2]
            rhs = np.concatenate([z21, tail], axis=2) if m else np.ascontiguousarray(z21)
            Xk, P, rck = schur_step(z22 + Ze, rhs, z12, fro(Ze) if rcond else None)
            X[k] = Xk
            Ze = z11 - P[:, :, :rk]
            tail = -P[:, :, rk:]
        if rcond:
            np.minimum(rc, rck, out=rc)
        if keep:  # otherwise only the step matrices are stored
            Ze_list[k], T_list[k] = Ze, tail

    def tail_w(t):
        if not track:
            return np.zeros((nf, t.shape[1]), dtype=complex)
        return matvec(t, w) if matrix_tail else t[:, :, 0]

    if start_kind == "velocity":
        V1 = start
    else:
        V1, rc1 = solve_rcond(Ze, (start - tail_w(tail))[..., None])
        V1 = V1[..., 0]
        if rcond:
            np.minimum(rc, rc1, out=rc)

    plus = (w if matrix_tail else np.ones((nf, 1), complex)) if track else None
    velocities = [V1]
    forces: list = [None] * (n + 1)
    for k in range(n):
        v = velocities[-1]
        if k == last and end_kind == "velocity":
            velocities.append(w)  # the start block: V_(n+1) is prescribed
            continue
        if blocks[k][0] == "series":
            Zk, tk = ZT[k]
            f = matvec(Zk, v)
            if track:
                f += tail_w(tk)
            forces[k] = f
            velocities.append(v - matvec(blocks[k][1], f))
        else:  # V_(k+1) = -[G_k | h_k] @ [V_k; 1] (or [V_k; w] with kept FTMs)
            x = np.concatenate([v, plus], axis=1) if track else v
            velocities.append(-matvec(X[k], x))
    for k in range(n):
        b = blocks[k]
        if b[0] != "series" and forces[k] is None:
            forces[k] = _force(b, blocks[k - 1] if k else None, velocities, k)
    if end_kind == "force":
        forces[n] = w
    else:
        z21, z22 = blocks[last][3:5]
        forces[n] = -(matvec(z21, velocities[last]) + matvec(z22, w))
    extra: dict = {"rcond": rc}
    if keep:
        extra["Ze"], extra["T"] = Ze_list, T_list
    return forces, velocities, extra
