"""Assemble per-chunk results of a progressive solver into whole-sweep arrays."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["gather"]


def gather(
    chunks: Iterable[tuple[slice, list, list, dict]],
    nf: int,
    sizes: list[int],
    keep: bool,
    want_rc: bool,
    keys: tuple[str, str],
    names: tuple[str, str],
) -> tuple[list, list, dict]:
    """Stack ``(slice, forces, velocities, extra)`` chunks over the frequency axis.

    Parameters
    ----------
    chunks : iterable
        As yielded by :func:`~vibropower.solvers.emm.emm_chunks` (or the EIM one).
    nf : int
        Number of frequencies in the whole sweep.
    sizes : list of int
        Interface sizes ``r_1 .. r_(n+1)``.
    keep, want_rc : bool
        Whether the chunks carry equivalent matrices, and an ``"rcond"`` array.
    keys : (str, str)
        Names of the kept matrices in ``extra`` (``("Me", "N")`` or ``("Ze", "T")``).
    names : (str, str)
        Their names in the returned ``matrices`` dict.

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        Each ``(nf, r_k)``.
    matrices : dict
        The kept matrices (lists indexed by interface) and ``"rcond"`` ``(nf,)``.
    """
    n_if = len(sizes)
    forces: list = [None] * n_if
    velocities: list = [None] * n_if
    rc_all = np.ones(nf) if want_rc else None
    kept: tuple[list, list] = ([None] * n_if, [None] * n_if)
    for sl, F, V, extra in chunks:
        if sl.start == 0 and sl.stop == nf:  # one chunk: keep its arrays, no copies
            forces, velocities = list(F), list(V)
        else:
            for k in range(n_if):
                if forces[k] is None:
                    forces[k] = np.empty((nf, sizes[k]), dtype=complex)
                    velocities[k] = np.empty((nf, sizes[k]), dtype=complex)
                forces[k][sl] = F[k]
                velocities[k][sl] = V[k]
        if want_rc:
            rc_all[sl] = extra["rcond"]
        if keep:
            for k, pair in enumerate(zip(extra[keys[0]], extra[keys[1]], strict=True)):
                if pair[0] is None:
                    continue
                for store, mat in zip(kept, pair, strict=True):
                    if store[k] is None:
                        store[k] = np.empty((nf, *mat.shape[1:]), dtype=complex)
                    store[k][sl] = mat
    matrices: dict = {}
    if keep:
        matrices = {names[0]: kept[0], names[1]: kept[1]}
    if want_rc:
        matrices["rcond"] = rc_all
    return forces, velocities, matrices
