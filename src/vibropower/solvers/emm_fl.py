"""The EMM recursion for small interfaces with frequency as the last, contiguous axis.

For interface sizes up to ``OPTIONS["fl_r"]`` (default 3) LAPACK's per-matrix cost
(~1 us per 4x4 solve) exceeds the arithmetic, and numpy elementwise operations on
``(nf, r, r)`` arrays run with inner loops only ``r`` long.  Here every array is held
frequency-last: matrices ``(p, q, nf)``, vectors ``(p, nf)``, so every operation is a
long contiguous loop over frequencies, and each step is one Gauss-Jordan sweep
(:func:`~vibropower.solvers.kernels.eliminate`) of the bordered matrix
``[[m22 + M_e, m21, u], [m12, 0, 0]]``, which leaves ``[G | h]`` on top and
``[-m12 G | -m12 h]`` below, so ``M_ke = m11 - m12 G`` and ``u_k = m12 h`` need no
separate product.  The formulas are those of :mod:`.emm`; this module is used for
``keep=False`` only (kept EMMs are returned frequency-first by the general path).
"""

from __future__ import annotations

import numpy as np

from ..substructure import Substructure
from ._linalg import OPTIONS, least_cancelling
from ._sweep import velocity_sweep
from .kernels import eliminate, from_fl, matvec_fl, to_fl

__all__ = ["fl_blocks", "emm_chunk_fl"]


def fl_blocks(sub: Substructure, sl: slice) -> tuple:
    """``("series", C)`` or ``("mobility", m11, m12, m21, m22)``, frequency-last views."""
    if sub.form == "series":
        return ("series", to_fl(sub.compliance()[sl]))
    Y = to_fl(sub.mobility()[sl])  # one transposed copy per substructure and chunk
    i = sub.n_in
    return ("mobility", Y[:i, :i], Y[:i, i:], Y[i:, :i], Y[i:, i:])


def _absmax(a: np.ndarray) -> np.ndarray:
    """Largest ``|re| + |im|`` over the leading axes: (p, q, nf) -> (nf,)."""
    if a.shape[0] == 0 or a.shape[1] == 0:
        return np.zeros(a.shape[-1])
    flat = a.reshape(-1, a.shape[-1])
    return (np.abs(flat.real) + np.abs(flat.imag)).max(axis=0)


def _norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the leading axis: (p, nf) -> (nf,)."""
    return np.sqrt((x.real**2 + x.imag**2).sum(axis=0))


def _velocity(b, prev, forces, k):
    """``V_k`` from whichever side cancels less; see :func:`.emm._velocity`."""
    t1, t2 = matvec_fl(b[1], forces[k]), matvec_fl(b[2], forces[k + 1])
    if not OPTIONS["robust_velocity"] or prev is None or prev[0] == "series" or not t1.shape[0]:
        return t1 - t2

    def other():
        s1, s2 = matvec_fl(prev[3], forces[k - 1]), matvec_fl(prev[4], forces[k])
        return s1, s2, s1 - s2

    return least_cancelling((t1, t2, t1 - t2), other, _norm, column=lambda m: m)


def emm_chunk_fl(blocks, start_kind, start, end_kind, end, rcond=True):
    """EMM on one chunk; ``start``, ``end`` frequency-first; returns as ``emm_chunk``."""
    n = len(blocks)
    nf, re = end.shape
    w = to_fl(end)  # (re, nf)
    track = bool(np.any(end != 0))
    X: list = [None] * n
    rc = np.ones(nf) if rcond else None

    last = n - 1
    if end_kind == "velocity":
        Me = np.zeros((re, re, nf), dtype=complex)
        tail = w[:, None, :] if track else np.zeros((re, 0, nf), complex)
        first = last
    else:
        m11, m12 = blocks[last][1:3]
        Me = m11
        tail = -matvec_fl(m12, w)[:, None, :] if track else np.zeros((m11.shape[0], 0, nf))
        first = last - 1

    for k in range(first, -1, -1):
        b = blocks[k]
        if b[0] == "series":
            Me = b[1] + Me
            continue
        _, m11, m12, m21, m22 = b
        r, rk, m = m22.shape[0], m21.shape[1], tail.shape[1]
        if r == 1:
            # A 1x1 pivot block: no pivoting, one division; ~10 numpy calls per step.
            me0 = Me[0, 0]
            a = m22[0, 0] + me0
            if not np.all(a != 0):
                raise np.linalg.LinAlgError("Singular matrix")
            inv = 1.0 / a
            Xk = np.concatenate([m21, tail], axis=1) if m else m21.copy()
            Xk *= inv
            S = m12[:, 0, None, :] * Xk  # m12 [G | h]
            X[k] = Xk
            Me = m11 - S[:, :rk]
            tail = S[:, rk:]
            if rcond:
                with np.errstate(divide="ignore", invalid="ignore"):
                    rck = np.abs(a) / np.maximum(np.abs(m22[0, 0]), np.abs(me0))
                np.minimum(rc, np.minimum(rck, 1.0), out=rc)
            continue
        M = np.empty((r + rk, r + rk + m, nf), dtype=complex)
        np.add(m22, Me, out=M[:r, :r])
        M[:r, r:r + rk] = m21
        M[:r, r + rk:] = tail
        M[r:, :r] = m12
        M[r:, r:] = 0.0
        if rcond:
            scale = np.maximum(_absmax(M[:r, :r]), _absmax(Me))
        Xk, S, rck = eliminate(M, r, scale if rcond else None)
        if r and not np.all(rck > 0):
            raise np.linalg.LinAlgError("Singular matrix")
        X[k] = Xk  # a view of M: [G_k | h_k]
        Me = m11 + S[:, :rk]  # S = -m12 [G | h]
        tail = -S[:, rk:]
        if rcond and r:
            np.minimum(rc, np.minimum(rck, 1.0), out=rc)

    if start_kind == "force":
        F1 = to_fl(start)
    else:
        r1 = Me.shape[0]
        M = np.empty((r1, r1 + 1, nf), dtype=complex)
        M[:, :r1] = Me
        M[:, r1] = to_fl(start) - (tail[:, 0] if tail.shape[1] else 0.0)
        Xs, _, rc1 = eliminate(M, r1, _absmax(Me) if rcond else None)
        if r1 and not np.all(rc1 > 0):
            raise np.linalg.LinAlgError("Singular matrix")
        F1 = Xs[:, 0]
        if rcond and r1:
            np.minimum(rc, np.minimum(rc1, 1.0), out=rc)

    forces = [F1]
    for k in range(n):
        if blocks[k][0] == "series":
            forces.append(forces[-1])
        elif k == last and end_kind == "force":
            forces.append(w)
        else:
            rk = blocks[k][3].shape[1]
            f = matvec_fl(X[k][:, :rk], forces[-1])
            if track:
                f -= X[k][:, rk]
            forces.append(f)

    velocities = velocity_sweep(blocks, forces, w, end_kind, matvec_fl, _velocity)
    F = [from_fl(f) for f in forces]
    V = [from_fl(v) for v in velocities]
    return F, V, {"rcond": rc}
