"""Direct (monolithic) solve of a whole chain: the yardstick for the progressive solvers.

Unknowns ``x = [F_1, V_1, F_2, V_2, ..., F_(n+1), V_(n+1)]``.  Each substructure
contributes ``r_k + r_(k+1)`` equations in its own form (mobility, impedance or series),
each end one block of boundary equations.  The square system is equilibrated (rows, then
columns, scaled to unit max-norm) and solved: dense and batched over frequency for small
systems, sparse (block-banded) one frequency at a time for long chains.  It shares no
code with the recursions.
"""

from __future__ import annotations

import numpy as np

from ..substructure import Substructure

__all__ = ["solve_direct", "assemble", "solve_coo", "Triplets"]

#: Above this many unknowns the direct solver goes sparse, one frequency at a time.
DENSE_LIMIT = 600


class Triplets:
    """Blocks of a global matrix as COO triplets with frequency-dependent values."""

    def __init__(self, nf: int) -> None:
        self.nf = nf
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []

    def add(self, r0: int, c0: int, block: np.ndarray | float, shape: tuple[int, int]) -> None:
        a, b = shape
        if a == 0 or b == 0:
            return
        if np.isscalar(block):  # a multiple of the identity
            idx = np.arange(a)
            self.rows.append(r0 + idx)
            self.cols.append(c0 + idx)
            self.vals.append(np.full((self.nf, a), block, dtype=complex))
            return
        rr, cc = np.meshgrid(np.arange(a), np.arange(b), indexing="ij")
        self.rows.append(r0 + rr.ravel())
        self.cols.append(c0 + cc.ravel())
        self.vals.append(np.asarray(block).reshape(self.nf, a * b))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.rows), np.concatenate(self.cols), np.hstack(self.vals)


def assemble(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, list[int]]:
    """Global system as COO ``(rows, cols, values (nf, nnz))``, rhs ``(nf, N)``, offsets."""
    r = [subs[0].n_in] + [s.n_out for s in subs]
    off = [int(o) for o in np.concatenate([[0], np.cumsum([2 * x for x in r])])]
    N = off[-1]
    nf = start.shape[0]
    T = Triplets(nf)
    b = np.zeros((nf, N), dtype=complex)
    F = lambda k: off[k]  # noqa: E731  first column of F_k (0-based interface)
    V = lambda k: off[k] + r[k]  # noqa: E731
    row = 0
    for k, s in enumerate(subs):
        ri, ro = r[k], r[k + 1]
        if s.form == "series":
            C = s.compliance()
            T.add(row, F(k + 1), 1.0, (ro, ro))  # F_(k+1) - F_k = 0
            T.add(row, F(k), -1.0, (ro, ri))
            row += ro
            T.add(row, V(k), 1.0, (ri, ri))  # V_k - V_(k+1) - C F_k = 0
            T.add(row, V(k + 1), -1.0, (ri, ro))
            T.add(row, F(k), -C, (ri, ri))
            row += ri
        elif s.form == "mobility":
            m11, m12, m21, m22 = s.blocks("mobility")
            T.add(row, V(k), 1.0, (ri, ri))  # V_k - m11 F_k + m12 F_(k+1) = 0
            T.add(row, F(k), -m11, (ri, ri))
            T.add(row, F(k + 1), m12, (ri, ro))
            row += ri
            T.add(row, V(k + 1), 1.0, (ro, ro))  # V_(k+1) - m21 F_k + m22 F_(k+1) = 0
            T.add(row, F(k), -m21, (ro, ri))
            T.add(row, F(k + 1), m22, (ro, ro))
            row += ro
        else:
            z11, z12, z21, z22 = s.blocks("impedance")
            T.add(row, F(k), 1.0, (ri, ri))  # F_k - z11 V_k - z12 V_(k+1) = 0
            T.add(row, V(k), -z11, (ri, ri))
            T.add(row, V(k + 1), -z12, (ri, ro))
            row += ri
            T.add(row, F(k + 1), -1.0, (ro, ro))  # -F_(k+1) - z21 V_k - z22 V_(k+1) = 0
            T.add(row, V(k), -z21, (ro, ri))
            T.add(row, V(k + 1), -z22, (ro, ro))
            row += ro
    n = len(subs)
    T.add(row, F(0) if start_kind == "force" else V(0), 1.0, (r[0], r[0]))
    b[:, row : row + r[0]] = start
    row += r[0]
    T.add(row, F(n) if end_kind == "force" else V(n), 1.0, (r[-1], r[-1]))
    b[:, row : row + r[-1]] = end
    row += r[-1]
    assert row == N
    return T.arrays(), b, off


def solve_direct(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
):
    """Solve the assembled chain; returns ``(forces, velocities, matrices)``.

    ``matrices`` holds ``"rcond"``, shape ``(nf,)``: the reciprocal 2-norm condition
    number of the equilibrated global matrix (dense path only).
    """
    (rows, cols, vals), b, off = assemble(subs, start_kind, start, end_kind, end)
    x, rcond = solve_coo(rows, cols, vals, b)
    r = [subs[0].n_in] + [s.n_out for s in subs]
    forces = [x[:, off[k] : off[k] + r[k]] for k in range(len(r))]
    velocities = [x[:, off[k] + r[k] : off[k + 1]] for k in range(len(r))]
    return forces, velocities, ({} if rcond is None else {"rcond": rcond})


def solve_coo(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Solve a square system given as COO triplets with values per frequency.

    The system is equilibrated (rows, then columns, to unit max-norm), then solved dense
    and batched for up to :data:`DENSE_LIMIT` unknowns, else sparse one frequency at a
    time.

    Parameters
    ----------
    rows, cols : numpy.ndarray
        ``(nnz,)`` indices; duplicates add.
    vals : numpy.ndarray
        ``(nf, nnz)`` complex values.
    b : numpy.ndarray
        ``(nf, N)`` right-hand side.

    Returns
    -------
    x : numpy.ndarray
        ``(nf, N)``.
    rcond : numpy.ndarray or None
        ``(nf,)`` reciprocal 2-norm condition number of the equilibrated matrix (dense
        path only).
    """
    nf, N = b.shape
    tiny = np.finfo(float).tiny
    # equilibrate: rows, then columns, to unit max-norm
    mag = np.abs(vals)
    dr = np.zeros((nf, N))
    np.maximum.at(dr.T, rows, mag.T)
    dr = 1.0 / np.maximum(dr, tiny)
    vals = vals * dr[:, rows]
    mag = np.abs(vals)
    dc = np.zeros((nf, N))
    np.maximum.at(dc.T, cols, mag.T)
    dc = 1.0 / np.maximum(dc, tiny)
    vals = vals * dc[:, cols]
    b = b * dr
    if N <= DENSE_LIMIT:
        A = np.zeros((nf, N * N), dtype=complex)
        np.add.at(A.T, rows * N + cols, vals.T)
        A = A.reshape(nf, N, N)
        sv = np.linalg.svd(A, compute_uv=False)
        rcond = sv[:, -1] / np.maximum(sv[:, 0], tiny)
        y = np.linalg.solve(A, b[..., None])[..., 0]
    else:
        rcond = None
        y = _sparse_solves(rows, cols, vals, b, N)
    x = y * dc
    return x, rcond


def _sparse_solves(rows, cols, vals, b, N: int) -> np.ndarray:
    """One sparse LU per frequency on a pattern built once (duplicates summed)."""
    from scipy.sparse import csc_matrix, csr_matrix
    from scipy.sparse.linalg import spsolve

    nf = b.shape[0]
    # the CSC pattern of the unique (row, col) pairs, and how the triplets sum into it
    key = cols.astype(np.int64) * N + rows
    uniq, inv = np.unique(key, return_inverse=True)
    gather = csr_matrix((np.ones(key.size), (inv, np.arange(key.size))),
                        shape=(uniq.size, key.size))
    data = (gather @ vals.T).T  # (nf, nnz): the per-frequency values in CSC order
    indices = (uniq % N).astype(np.int32)
    indptr = np.searchsorted(uniq // N, np.arange(N + 1)).astype(np.int32)
    y = np.empty((nf, N), dtype=complex)
    for f in range(nf):  # reference path for long chains and loops: one LU per frequency
        A = csc_matrix((data[f], indices, indptr), shape=(N, N))
        y[f] = spsolve(A, b[f])
    return y
