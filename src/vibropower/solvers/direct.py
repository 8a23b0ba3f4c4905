"""Direct (monolithic) solve of a whole chain: the yardstick for the progressive solvers.

Unknowns ``x = [F_1, V_1, F_2, V_2, ..., F_(n+1), V_(n+1)]``.  Each substructure
contributes ``r_k + r_(k+1)`` equations in its own form (mobility, impedance or series),
each end one block of boundary equations; the square system is equilibrated (rows, then
columns, scaled to unit max-norm) and solved at once for every frequency.  This shares no
code with the recursions.
"""

from __future__ import annotations

import numpy as np

from ..substructure import Substructure

__all__ = ["solve_direct", "assemble"]

#: Above this many unknowns the direct solver goes sparse, one frequency at a time.
DENSE_LIMIT = 800


def assemble(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Global matrix ``(nf, N, N)``, right-hand side ``(nf, N)`` and interface offsets."""
    r = [subs[0].n_in] + [s.n_out for s in subs]
    off = np.concatenate([[0], np.cumsum([2 * x for x in r])]).astype(int)
    N = int(off[-1])
    nf = start.shape[0]
    A = np.zeros((nf, N, N), dtype=complex)
    b = np.zeros((nf, N), dtype=complex)

    def F(k):  # column slice of F_k, k 0-based interface
        return slice(off[k], off[k] + r[k])

    def V(k):
        return slice(off[k] + r[k], off[k + 1])

    row = 0

    def rows(m):
        nonlocal row
        s = slice(row, row + m)
        row += m
        return s

    for k, s in enumerate(subs):
        ri, ro = r[k], r[k + 1]
        if s.form == "series":
            C = s.compliance()
            q = rows(ro)  # F_(k+1) - F_k = 0
            A[:, q, F(k + 1)] += np.eye(ro)
            A[:, q, F(k)] -= np.eye(ri)
            q = rows(ri)  # V_k - V_(k+1) - C F_k = 0
            A[:, q, V(k)] += np.eye(ri)
            A[:, q, V(k + 1)] -= np.eye(ro)
            A[:, q, F(k)] -= C
        elif s.form == "mobility":
            m11, m12, m21, m22 = s.blocks("mobility")
            q = rows(ri)  # V_k - m11 F_k + m12 F_(k+1) = 0
            A[:, q, V(k)] += np.eye(ri)
            A[:, q, F(k)] -= m11
            A[:, q, F(k + 1)] += m12
            q = rows(ro)  # V_(k+1) - m21 F_k + m22 F_(k+1) = 0
            A[:, q, V(k + 1)] += np.eye(ro)
            A[:, q, F(k)] -= m21
            A[:, q, F(k + 1)] += m22
        else:
            z11, z12, z21, z22 = s.blocks("impedance")
            q = rows(ri)  # F_k - z11 V_k - z12 V_(k+1) = 0
            A[:, q, F(k)] += np.eye(ri)
            A[:, q, V(k)] -= z11
            A[:, q, V(k + 1)] -= z12
            q = rows(ro)  # -F_(k+1) - z21 V_k - z22 V_(k+1) = 0
            A[:, q, F(k + 1)] -= np.eye(ro)
            A[:, q, V(k)] -= z21
            A[:, q, V(k + 1)] -= z22
    q = rows(r[0])
    A[:, q, F(0) if start_kind == "force" else V(0)] += np.eye(r[0])
    b[:, q] = start
    q = rows(r[-1])
    A[:, q, F(len(subs)) if end_kind == "force" else V(len(subs))] += np.eye(r[-1])
    b[:, q] = end
    assert row == N
    return A, b, [int(o) for o in off]


def solve_direct(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
):
    """Solve the assembled chain; returns ``(forces, velocities, {})`` as the recursions."""
    A, b, off = assemble(subs, start_kind, start, end_kind, end)
    x = _equilibrated_solve(A, b)
    r = [subs[0].n_in] + [s.n_out for s in subs]
    forces = [x[:, off[k] : off[k] + r[k]] for k in range(len(r))]
    velocities = [x[:, off[k] + r[k] : off[k + 1]] for k in range(len(r))]
    return forces, velocities, {}


def _equilibrated_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    tiny = np.finfo(float).tiny
    dr = 1.0 / np.maximum(np.abs(A).max(axis=2), tiny)  # (nf, N)
    A = A * dr[:, :, None]
    b = b * dr
    dc = 1.0 / np.maximum(np.abs(A).max(axis=1), tiny)
    A = A * dc[:, None, :]
    if A.shape[1] <= DENSE_LIMIT:
        y = np.linalg.solve(A, b[..., None])[..., 0]
    else:
        from scipy.sparse import csr_matrix
        from scipy.sparse.linalg import spsolve

        # Reference path for very long chains: the global matrix is block-banded.
        y = np.stack([spsolve(csr_matrix(A[f]), b[f]) for f in range(A.shape[0])])
    return y * dc
