"""One progressive step: condense the interface at a substructure's outputs.

Everything progressive in vibropower (the EMM chain solve, EIM as EMM on the dual chain,
:meth:`vibropower.solvers.incremental.ChainState.extend`,
:func:`vibropower.solvers.subsystem.combine`
and so :mod:`vibropower.studies.periodic`) is this one step, applied to typed records.

For ``S_k`` in mobility form (``f_in = F_k``, ``f_out = -F_(k+1)``) and the downstream
relation ``V_(k+1) = M_(k+1)e F_(k+1) + U_(k+1) x`` (``U x``: the velocity the rest of the
chain gives interface k+1 when it carries no force; ``x`` is 1 for a carried vector
``u = N w``, or ``w`` for a carried matrix ``N``), with ``A = m22 + M_(k+1)e``::

    [G | h] = A^-1 [m21 | U_(k+1)]       F_(k+1) = G F_k - h x     (transfer, source)
    M_ke    = m11 - m12 G                                        (Schur complement)
    U_k     = m12 h                                              (transmitted term)

A series element (compliance ``C``: ``F_(k+1) = F_k``, ``V_k = V_(k+1) + C F_k``) gives
``M_ke = C + M_(k+1)e``, ``U_k = U_(k+1)``.  A *shunt* is what a series element becomes
on the dual chain (``docs/theory.md``): ``V_(k+1) = -V_k``, ``F_k + F_(k+1) = C V_k``,
so with ``D = I + M_(k+1)e C``: ``M_ke = D^-1 M_(k+1)e``, ``U_k = -D^-1 U_(k+1)`` and
``F_(k+1) = (C M_ke - I) F_k + C U_k x``.

An external force ``Q`` applied at interface k+1 (a source inside the chain) enters the
step as ``U_(k+1) <- U_(k+1) + M_(k+1)e Q``: the relation seen from upstream is then in
terms of the force ``F_(k+1) - Q`` that ``S_k``'s outputs carry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ._linalg import fro, matvec, schur_step

__all__ = ["Kind", "Link", "StepBlocks", "StepResult", "condense"]

Kind = Literal["mobility", "series", "shunt"]


@dataclass(frozen=True, eq=False)
class StepBlocks:
    """One substructure's partitions on a frequency chunk, as the step reads them.

    Attributes
    ----------
    kind : {"mobility", "series", "shunt"}
        How the step treats it (see the module docstring).
    name : str
        The substructure's name, for error messages.
    m11, m12, m21, m22 : numpy.ndarray or None
        Mobility partitions, inputs first (views, no copies); None unless ``kind`` is
        ``"mobility"``.
    top : numpy.ndarray or None
        The input rows ``[m11 | m12]`` (one matvec recovers ``V_k``).
    compliance : numpy.ndarray or None
        ``C`` of a series element or shunt, ``(nf, r, r)``.
    """

    kind: Kind
    name: str
    m11: np.ndarray | None = None
    m12: np.ndarray | None = None
    m21: np.ndarray | None = None
    m22: np.ndarray | None = None
    top: np.ndarray | None = None
    compliance: np.ndarray | None = None

    @classmethod
    def from_mobility(cls, Y: np.ndarray, n_in: int, name: str) -> StepBlocks:
        """Views of ``Y`` (numpy 2's matmul on the strided ``m12`` view measured faster
        than copying it first: 192 vs 228 us at nf = 512, r = 6).

        Parameters
        ----------
        Y : numpy.ndarray
            Mobility, ``(nf, n, n)``, inputs first.
        n_in : int
            Number of inputs.
        name : str
            The substructure, for messages.
        """
        i = n_in
        return cls("mobility", name, Y[:, :i, :i], Y[:, :i, i:], Y[:, i:, :i], Y[:, i:, i:],
                   Y[:, :i, :])

    @property
    def r_in(self) -> int:
        """Inputs (DOFs of interface k)."""
        block = self.m11 if self.kind == "mobility" else self.compliance
        assert block is not None  # from_mobility / the series and shunt forms set it
        return block.shape[1]


@dataclass(frozen=True, eq=False)
class Link:
    """One substructure of a chain as the recursion sees it, on the whole sweep.

    Built once per solve (the primal chain: mobilities and series elements; the dual
    chain: impedances read as mobilities and shunts); :meth:`blocks` slices a chunk.

    Parameters
    ----------
    kind : {"mobility", "series", "shunt"}
        How the recursion reads ``matrix``.
    matrix : numpy.ndarray
        The mobility ``(nf, n, n)``, or the compliance ``(nf, r, r)`` of a series element
        or shunt.
    n_in : int
        Number of inputs.
    name : str
        The substructure, for messages.
    """

    kind: Kind
    matrix: np.ndarray
    n_in: int
    name: str

    def blocks(self, sl: slice = slice(None)) -> StepBlocks:
        """The :class:`StepBlocks` of the frequency slice ``sl`` (views).

        Parameters
        ----------
        sl : slice
            Frequencies of the chunk.
        """
        if self.kind == "mobility":
            return StepBlocks.from_mobility(self.matrix[sl], self.n_in, self.name)
        return StepBlocks(self.kind, self.name, compliance=self.matrix[sl])


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one step gives the next one upstream, and the forward sweep.

    Attributes
    ----------
    equivalent_mobility : numpy.ndarray
        ``M_ke``, ``(nf, r_k, r_k)``.
    tail : numpy.ndarray
        ``U_k``, ``(nf, r_k, m)``: the transmitted term (``m = 1``: the vector ``N_k w``;
        ``m = r_e``: the velocity transmissibility ``N_k``; ``m = 0``: nothing carried).
    matrix : numpy.ndarray or None
        ``[G_k | h_k]``, contiguous ``(nf, r_(k+1), r_k + m)``, so that the forward step
        ``F_(k+1) = G_k F_k - h_k x`` is one matvec; None for a series element
        (``F_(k+1) = F_k``).
    rcond : numpy.ndarray or None
        ``(nf,)`` estimate of the reciprocal condition of the matrix the step inverted.
    """

    equivalent_mobility: np.ndarray
    tail: np.ndarray
    matrix: np.ndarray | None
    rcond: np.ndarray | None

    @property
    def transfer(self) -> np.ndarray | None:
        """``G_k``, ``(nf, r_(k+1), r_k)``: ``F_(k+1) = G_k F_k - h_k x``."""
        if self.matrix is None:
            return None
        return self.matrix[:, :, : self.equivalent_mobility.shape[1]]

    @property
    def source(self) -> np.ndarray | None:
        """``h_k``, ``(nf, r_(k+1), m)``."""
        if self.matrix is None:
            return None
        return self.matrix[:, :, self.equivalent_mobility.shape[1]:]

    def forward(self, F: np.ndarray, minus_x: np.ndarray | None) -> np.ndarray:
        """``F_(k+1)`` from ``F_k``.

        Parameters
        ----------
        F : numpy.ndarray
            ``F_k``, ``(nf, r_k)``.
        minus_x : numpy.ndarray or None
            ``-1`` or ``-w`` columns, or None when nothing is carried.

        Returns
        -------
        numpy.ndarray
            ``F_(k+1)``, ``(nf, r_(k+1))``.
        """
        if self.matrix is None:
            return F
        x = np.concatenate([F, minus_x], axis=1) if minus_x is not None else F
        return matvec(self.matrix, x)


def condense(
    b: StepBlocks,
    Me: np.ndarray,
    tail: np.ndarray,
    rcond: bool = True,
    force: np.ndarray | None = None,
    small_r: int | None = None,
    solve: Callable[..., tuple] | None = None,
) -> StepResult:
    """One progressive step through ``b``: see the module docstring.

    Parameters
    ----------
    b : StepBlocks
        The substructure ``S_k``.
    Me : numpy.ndarray
        ``M_(k+1)e``, ``(nf, r, r)``, ``r = r_(k+1)``.
    tail : numpy.ndarray
        ``U_(k+1)``, ``(nf, r, m)``.
    rcond : bool
        Return the step's rcond estimate.
    force : numpy.ndarray, optional
        External force ``Q`` at interface k+1, ``(nf, r)``; needs a vector tail
        (``m = 1``).
    small_r : int, optional
        Pivot blocks up to this size use frequency-last elimination
        (``OPTIONS["small_r"]``).
    solve : callable, optional
        ``solve(A, B, C, extra) -> (X, P, rcond)``, the batched small solve of a mobility
        step (the tree's, which may run on the compiled kernel); default
        :func:`._linalg.schur_step`.

    Returns
    -------
    StepResult

    Raises
    ------
    numpy.linalg.LinAlgError
        If the matrix to invert is exactly singular at some frequency.
    """
    if force is not None:
        if tail.shape[2] != 1:
            raise ValueError("an interface force needs the vector tail (keep=False)")
        tail = tail + matvec(Me, force)[:, :, None]
    if b.kind == "series":
        assert b.compliance is not None
        return StepResult(b.compliance + Me, tail, None, None)
    nf = Me.shape[0]
    m = tail.shape[2]
    if b.kind == "mobility":
        assert b.m11 is not None and b.m12 is not None and b.m21 is not None
        assert b.m22 is not None
        rk = b.m21.shape[2]
        rhs = (b.m21, tail) if m else b.m21  # joined once by schur_step (with its probe)
        if solve is not None:
            B = np.concatenate(rhs, axis=2) if m else b.m21
            X, P, rc = solve(b.m22 + Me, B, b.m12, fro(Me))
        else:
            X, P, rc = schur_step(b.m22 + Me, rhs, b.m12, fro(Me) if rcond else None, small_r)
        return StepResult(b.m11 - P[:, :, :rk], P[:, :, rk:], X, rc)
    # shunt (the dual of a series element)
    C = b.compliance
    assert C is not None
    rk = C.shape[1]
    D = np.eye(rk) + np.matmul(Me, C)
    rhs = np.concatenate([Me, tail], axis=2) if m else np.ascontiguousarray(Me)
    extra = fro(Me) * fro(C) if rcond else None
    X, _, rc = schur_step(D, rhs, np.zeros((nf, 0, rk), complex), extra, small_r)
    Me_k = np.ascontiguousarray(X[:, :, :rk])
    G = np.matmul(C, Me_k) - np.eye(rk)
    h = np.matmul(C, X[:, :, rk:])  # -C U_k, with U_k = -D^-1 U_(k+1)
    return StepResult(Me_k, -X[:, :, rk:], np.concatenate([G, h], axis=2), rc)
