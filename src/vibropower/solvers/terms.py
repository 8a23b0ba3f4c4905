"""The audit terms the compiled kernel computes while it solves: typed records.

The kernel streams every substructure matrix and every interface's forces and
velocities once; it returns, per chunk, the sums the audit needs
(:class:`KernelTerms`), so that the audit need not read them again.  The chain solver
adds which substructures' own-matrix powers are valid (:class:`AuditTerms`) and the
engine hands them to :mod:`vibropower.audit.checks` in the result's typed ``terms``
(:class:`vibropower.systems.results.SolveTerms`).
Arrays are substructure- or interface-first, frequency last (the kernel's order).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["KernelTerms", "AuditTerms"]


class KernelTerms(NamedTuple):
    """A chunk's audit terms as the compiled kernel returns them (``extra["own"]``).

    Attributes
    ----------
    size : numpy.ndarray
        ``(n, nf)``: each substructure matrix's Frobenius norm.
    own : numpy.ndarray
        ``(n, nf)``: the power each absorbs by its own matrix, ``1/2 Re(x^H Y x)``, W.
    f2, v2 : numpy.ndarray or None
        ``(n+1, nf)``: each interface's ``|F_k|^2`` and ``|V_k|^2``; None in a
        ``keep="power"`` chunk that carries their norms instead (``emm.segment_chunks``).
    p : numpy.ndarray
        ``(n+1, nf)``: each interface's power ``P_k``, W.
    """

    size: np.ndarray
    own: np.ndarray
    f2: np.ndarray | None
    v2: np.ndarray | None
    p: np.ndarray


class AuditTerms(NamedTuple):
    """:class:`KernelTerms` with the substructures whose ``own`` the audit may use.

    Attributes
    ----------
    size, own : numpy.ndarray
        As :class:`KernelTerms`.
    valid : numpy.ndarray
        ``(n,)`` bool: ``own[k]`` is the kernel's (a mobility step), else the audit
        computes it from the matrix.
    f2, v2, p : numpy.ndarray
        As :class:`KernelTerms`.
    """

    size: np.ndarray
    own: np.ndarray
    valid: np.ndarray
    f2: np.ndarray
    v2: np.ndarray
    p: np.ndarray
