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

from ..core.substructure import Substructure

__all__ = ["solve_direct", "assemble", "solve_coo", "Triplets"]

#: Above this many unknowns the direct solver goes sparse, one frequency at a time.
DENSE_LIMIT = 600


class Triplets:
    """Blocks of a global matrix as COO triplets with frequency-dependent values.

    Parameters
    ----------
    nf : int
        Number of frequencies.
    """

    def __init__(self, nf: int) -> None:
        self.nf = nf
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []

    def add(self, r0: int, c0: int, block: np.ndarray | float, shape: tuple[int, int]) -> None:
        """Add ``block`` at row ``r0``, column ``c0``.

        Parameters
        ----------
        r0, c0 : int
            Position of the block's first entry.
        block : numpy.ndarray or float
            ``(nf, a, b)`` values, or a scalar: that multiple of the identity.
        shape : (int, int)
            ``(a, b)``; an empty block adds nothing.
        """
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
        """``(rows (nnz,), cols (nnz,), values (nf, nnz))`` of every block added."""
        return np.concatenate(self.rows), np.concatenate(self.cols), np.hstack(self.vals)


def assemble(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, list[int]]:
    """Global system as COO ``(rows, cols, values (nf, nnz))``, rhs ``(nf, N)``, offsets.

    Parameters
    ----------
    subs : tuple of Substructure
        The chain.
    start_kind : {"force", "velocity"}
        What is prescribed at interface 1.
    start : numpy.ndarray
        Its values, ``(nf, r_1)``.
    end_kind : {"force", "velocity"}
        What is prescribed at interface n+1.
    end : numpy.ndarray
        Its values, ``(nf, r_(n+1))``.
    """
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
        elif s.form == "mobility" and (z := _rigid_impedance(s)) is not None:
            T.add(row, V(k), 1.0, (ri, ri))  # V_k - V_(k+1) = 0
            T.add(row, V(k + 1), -1.0, (ri, ro))
            row += ri
            T.add(row, V(k + 1), z, (ro, ro))  # m^-1 V_(k+1) - F_k + F_(k+1) = 0
            T.add(row, F(k), -1.0, (ro, ri))
            T.add(row, F(k + 1), 1.0, (ro, ro))
            row += ro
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


def _rigid_impedance(s: Substructure) -> np.ndarray | None:
    """``m^-1`` of a rigid two-port (all four mobility blocks one matrix ``m``), else None.

    A rigid mass between two terminals has the mobility ``[[m, m], [m, m]]``: its rows
    ``V_k = m (F_k - F_(k+1))`` and ``V_(k+1) = m (F_k - F_(k+1))`` hold the terminals
    together only through the bitwise equality of the blocks, so that under a stiff
    spring (forces of 1e16 N whose difference is the mass's 1 N) one ulp of an entry
    moves ``V_(k+1)`` by 100 %: ill-conditioned in every scaling.  Written as
    ``V_k = V_(k+1)`` and ``m^-1 V_(k+1) = F_k - F_(k+1)`` the same equations are well
    conditioned once the unknowns are scaled to their size (see :func:`solve_coo`).
    """
    if s.n_in != s.n_out or s.n_in == 0:
        return None
    m11, m12, m21, m22 = s.blocks("mobility")
    if not (np.array_equal(m11, m12) and np.array_equal(m11, m21)
            and np.array_equal(m11, m22)):
        return None
    with np.errstate(all="ignore"):
        try:
            z = np.linalg.inv(m11)
        except np.linalg.LinAlgError:
            return None
    return z if np.all(np.isfinite(z)) else None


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

    Parameters
    ----------
    subs : tuple of Substructure
        The chain.
    start_kind : {"force", "velocity"}
        What is prescribed at interface 1.
    start : numpy.ndarray
        Its values, ``(nf, r_1)``.
    end_kind : {"force", "velocity"}
        What is prescribed at interface n+1.
    end : numpy.ndarray
        Its values, ``(nf, r_(n+1))``.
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

    The system is equilibrated (rows, then columns, to max-norm in [1/2, 1) by powers of
    two), then solved dense and batched (again with the unknowns scaled to their size
    where the first rcond is below :data:`RESCALE_BELOW`) for up to :data:`DENSE_LIMIT`
    unknowns, else sparse one frequency at a time.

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
    # equilibrate: rows, then columns, to max-norm in [1/2, 1), by powers of two (exact)
    dr = _pow2_scale(_max_at(np.abs(vals), rows, nf, N))
    vals = vals * dr[:, rows]
    dc = _pow2_scale(_max_at(np.abs(vals), cols, nf, N))
    vals = vals * dc[:, cols]
    b = b * dr
    if N <= DENSE_LIMIT:
        A = np.zeros((nf, N * N), dtype=complex)
        np.add.at(A.T, rows * N + cols, vals.T)
        A = A.reshape(nf, N, N)
        y, rcond = _dense(A, b)
        low = np.nonzero(rcond < RESCALE_BELOW)[0]
        if low.size:
            _rescaled(A[low], b[low], y, rcond, low)
    else:
        rcond = None
        y = _sparse_solves(rows, cols, vals, b, N)
    x = y * dc
    return x, rcond


#: Below this rcond a dense solve is repeated with its columns scaled by the solution.
RESCALE_BELOW = 1e-8


def _dense(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched LU solve ``(nf, N)`` and the reciprocal 2-norm condition number ``(nf,)``."""
    sv = np.linalg.svd(A, compute_uv=False)
    rcond = sv[:, -1] / np.maximum(sv[:, 0], np.finfo(float).tiny)
    return np.linalg.solve(A, b[..., None])[..., 0], rcond


def _rescaled(A: np.ndarray, b: np.ndarray, y: np.ndarray, rcond: np.ndarray,
              idx: np.ndarray) -> None:
    """Solve again with the unknowns scaled to the size of the first solution.

    Forces and velocities of very different sizes (a stiff spring to ground carries
    1e16 N at 1 m/s) make the equilibrated matrix ill-conditioned in the 2-norm, so that
    ``eps / rcond`` promises nothing although each unknown may be exact to its own size.
    Partial pivoting is invariant under a power-of-two column scaling ``A D``, and the
    error it leaves in ``D^-1 y`` is bounded by ``eps / rcond(A D)``: with ``D`` the size
    of each unknown (1 where it is zero, e.g. a grounded end's velocity) and the rows
    equilibrated again, that is the relative error of every unknown.  Where it is the
    better estimate, its solution and rcond replace the first ones (in place, at
    ``idx``); a truly near-singular system stays near-singular under any scaling.
    """
    with np.errstate(all="ignore"):
        mag = np.abs(y[idx])
        ok = np.all(np.isfinite(mag), axis=1)
        d = _pow2_scale(np.where(mag > 0, mag, 1.0))
        d = np.where(mag > 0, 1.0 / d, 1.0)  # ~ |y|, a power of two
        AD = A * d[:, None, :]
        r = _pow2_scale(np.max(np.abs(AD), axis=2))
        z, rc = _dense(AD * r[:, :, None], b * r)
    better = ok & (rc > rcond[idx]) & np.all(np.isfinite(z), axis=1)
    y[idx[better]] = z[better] * d[better]
    rcond[idx[better]] = rc[better]


def _max_at(mag: np.ndarray, idx: np.ndarray, nf: int, N: int) -> np.ndarray:
    """Max of ``mag`` (nf, nnz) over the entries with the same ``idx``: (nf, N)."""
    out = np.zeros((nf, N))
    np.maximum.at(out.T, idx, mag.T)
    return out


def _pow2_scale(m: np.ndarray) -> np.ndarray:
    """``2**-e`` with ``m = f 2**e``, ``1/2 <= f < 1``: scales ``m`` into [1/2, 1) exactly.

    A zero (an empty row or column) or non-finite maximum is left unscaled.
    """
    _, e = np.frexp(np.where(np.isfinite(m) & (m > 0), m, 1.0))
    return np.ldexp(1.0, -np.clip(e, -1000, 1000))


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
