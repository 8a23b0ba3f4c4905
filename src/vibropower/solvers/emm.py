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
"""

from __future__ import annotations

import numpy as np

from ..errors import NotApplicableError
from ..substructure import Substructure
from ._linalg import eye, matvec, solve

__all__ = ["solve_emm"]


def solve_emm(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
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

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        ``F_k`` and ``V_k`` for k = 1..n+1, each ``(nf, r_k)``.
    matrices : dict
        ``{"equivalent_mobility": [...], "velocity_transmissibility": [...]}`` (lists
        indexed by k - 1) when ``keep``, else empty.
    """
    n = len(subs)
    nf, re = end.shape
    blocks = []
    for s in subs:
        if s.form == "series":
            blocks.append(None)
        else:
            blocks.append(s.blocks("mobility"))
    track_w = keep or bool(np.any(end != 0))
    G: list = [None] * n  # F_(k+1) = G_k F_k - H_k w
    H: list = [None] * n
    Me_all: list = [None] * (n + 1)
    N_all: list = [None] * (n + 1)

    last = n - 1
    if end_kind == "velocity":
        Me = np.zeros((nf, re, re), dtype=complex)
        N = eye(nf, re)
        first = last
    else:
        if blocks[last] is None:
            raise NotApplicableError(
                f"EMM: series element {subs[last].name!r} at a prescribed-force end has no "
                "equivalent mobility"
            )
        m11, m12, _, _ = blocks[last]
        Me, N = m11, -m12
        G[last] = np.zeros((nf, re, m11.shape[1]), dtype=complex)
        H[last] = -eye(nf, re)
        first = last - 1
        if keep:
            Me_all[last], N_all[last] = Me, N
    if keep and end_kind == "velocity":
        Me_all[n], N_all[n] = Me, N

    for k in range(first, -1, -1):
        b = blocks[k]
        if b is None:
            Me = subs[k].compliance() + Me
        else:
            m11, m12, m21, m22 = b
            rk = m21.shape[2]
            rhs = np.concatenate([m21, N], axis=2) if track_w else m21
            X = solve(m22 + Me, rhs)
            G[k] = X[:, :, :rk]
            H[k] = X[:, :, rk:] if track_w else None
            Me = m11 - m12 @ G[k]
            if track_w:
                N = m12 @ H[k]
        if keep:
            Me_all[k], N_all[k] = Me, N

    w = end
    if start_kind == "force":
        F1 = start
    else:
        rhs = start - matvec(N, w) if track_w else start
        F1 = solve(Me, rhs[..., None])[..., 0]

    forces = [F1]
    for k in range(n):
        if blocks[k] is None:
            forces.append(forces[-1])
        else:
            f = matvec(G[k], forces[-1])
            if track_w:
                f = f - matvec(H[k], w)
            forces.append(f)
    if end_kind == "force":
        forces[n] = w

    velocities: list = [None] * (n + 1)
    if end_kind == "velocity":
        velocities[n] = w
    else:
        _, _, m21, m22 = blocks[last]
        velocities[n] = matvec(m21, forces[last]) - matvec(m22, w)
    for k in range(n - 1, -1, -1):
        b = blocks[k]
        if b is None:
            velocities[k] = velocities[k + 1] + matvec(subs[k].compliance(), forces[k])
        else:
            velocities[k] = matvec(b[0], forces[k]) - matvec(b[1], forces[k + 1])
    matrices = {}
    if keep:
        matrices = {"equivalent_mobility": Me_all, "velocity_transmissibility": N_all}
    return forces, velocities, matrices
