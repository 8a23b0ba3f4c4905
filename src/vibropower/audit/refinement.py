"""One step of iterative refinement of a solved system: the audit's lost-digits estimate.

The chain's audit (:func:`vibropower.audit.checks.power_error`, per interface) and the
assembly's (:func:`vibropower.audit.assembly_checks.lost_digits`, per DOF) both estimate
what a solve lost by one refinement step of the same system, the direct solver's
(:func:`~vibropower.solvers.assembly_direct.assemble_nodes`: for a chain its
:func:`~vibropower.systems.system.path_system`, whose unknowns are its ``F_k``, ``V_k``):
the residual ``b - A x`` at the stored result, formed in extended precision so that it is
the stored result's true residual, and the correction ``A dx = b - A x`` by the direct
solver (equilibrated, as the solve is).
"""

from __future__ import annotations

import numpy as np

from ..solvers.assembly_direct import assemble_nodes
from ..solvers.direct import solve_coo

__all__ = ["refine"]


def refine(system, f: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The forces and velocities at every DOF after one step of iterative refinement.

    The stored values are read in the direct solver's node unknowns (a free node's
    velocity at its first DOF, the forces on all its DOFs but the first), so the refined
    values also satisfy the node rows exactly; where the stored ones did not (a joint's
    velocities a little apart), the difference is part of the change.

    Parameters
    ----------
    system : vibropower.systems.system.System
        The solved system on the frequencies to refine, ``(nb,)`` of them.
    f, v : numpy.ndarray
        The stored forces applied to the parts and velocities at every DOF, ``(nb, N)``.

    Returns
    -------
    f1, v1 : numpy.ndarray
        ``(nb, N)`` each; ``inf`` at a frequency where the system is exactly singular.
    """
    (rows, cols, vals), b, unknowns = assemble_nodes(system)
    x = unknowns.of(f, v)
    ld = np.clongdouble  # the residual of the stored values, not of their rounding
    r = b.astype(ld)
    np.subtract.at(r.T, rows, vals.T.astype(ld) * x.T[cols].astype(ld))
    r = r.astype(complex)
    try:
        dx, _ = solve_coo(rows, cols, vals, r)
    except np.linalg.LinAlgError:  # singular somewhere: frequency by frequency (rare)
        dx = np.empty_like(r)
        for i in range(r.shape[0]):
            try:
                dx[i] = solve_coo(rows, cols, vals[i : i + 1], r[i : i + 1])[0][0]
            except np.linalg.LinAlgError:
                dx[i] = np.inf
    return unknowns.values(x + dx)
