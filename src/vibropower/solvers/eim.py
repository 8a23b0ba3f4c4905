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
"""

from __future__ import annotations

import numpy as np

from ..substructure import Substructure
from ._linalg import eye, matvec, solve

__all__ = ["solve_eim"]


def solve_eim(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
):
    """Solve a chain by the EIM recursion; arguments and returns as :func:`solve_emm`.

    ``matrices`` holds ``"equivalent_impedance"`` and ``"force_transmissibility"``.
    """
    n = len(subs)
    nf, re = end.shape
    blocks = [None if s.form == "series" else s.blocks("impedance") for s in subs]
    track_w = keep or bool(np.any(end != 0))
    G: list = [None] * n  # V_(k+1) = -G_k V_k - H_k w   (impedance steps)
    H: list = [None] * n
    ZT: list = [None] * n  # F_k = Z_ke V_k + T_k w       (series steps)
    Ze_all: list = [None] * (n + 1)
    T_all: list = [None] * (n + 1)

    last = n - 1
    if end_kind == "force":
        Ze = np.zeros((nf, re, re), dtype=complex)
        T = eye(nf, re)
        first = last
        if keep:
            Ze_all[n], T_all[n] = Ze, T
    else:
        z11, z12, _, _ = subs[last].blocks("impedance")
        Ze, T = z11, z12
        G[last] = np.zeros((nf, re, z11.shape[1]), dtype=complex)
        H[last] = -eye(nf, re)
        blocks[last] = subs[last].blocks("impedance")
        first = last - 1
        if keep:
            Ze_all[last], T_all[last] = Ze, T

    for k in range(first, -1, -1):
        b = blocks[k]
        if b is None:
            C = subs[k].compliance()
            r = C.shape[1]
            rhs = np.concatenate([Ze, T], axis=2) if track_w else Ze
            X = solve(eye(nf, r) + Ze @ C, rhs)
            Ze = X[:, :, :r]
            if track_w:
                T = X[:, :, r:]
            ZT[k] = (Ze, T if track_w else None)
        else:
            z11, z12, z21, z22 = b
            rk = z21.shape[2]
            rhs = np.concatenate([z21, T], axis=2) if track_w else z21
            X = solve(z22 + Ze, rhs)
            G[k] = X[:, :, :rk]
            H[k] = X[:, :, rk:] if track_w else None
            Ze = z11 - z12 @ G[k]
            if track_w:
                T = -z12 @ H[k]
        if keep:
            Ze_all[k], T_all[k] = Ze, T

    w = end
    if start_kind == "velocity":
        V1 = start
    else:
        rhs = start - matvec(T, w) if track_w else start
        V1 = solve(Ze, rhs[..., None])[..., 0]

    velocities = [V1]
    forces: list = [None] * (n + 1)
    for k in range(n):
        v = velocities[-1]
        if blocks[k] is None:
            Zk, Tk = ZT[k]
            f = matvec(Zk, v)
            if track_w:
                f = f + matvec(Tk, w)
            forces[k] = f
            velocities.append(v - matvec(subs[k].compliance(), f))
        else:
            nxt = -matvec(G[k], v)
            if track_w:
                nxt = nxt - matvec(H[k], w)
            velocities.append(nxt)
    if end_kind == "velocity":
        velocities[n] = w
    for k in range(n):
        b = blocks[k]
        if b is not None:
            forces[k] = matvec(b[0], velocities[k]) + matvec(b[1], velocities[k + 1])
    if end_kind == "force":
        forces[n] = w
    else:
        _, _, z21, z22 = blocks[last]
        forces[n] = -(matvec(z21, velocities[last]) + matvec(z22, w))
    matrices = {}
    if keep:
        matrices = {"equivalent_impedance": Ze_all, "force_transmissibility": T_all}
    return forces, velocities, matrices
