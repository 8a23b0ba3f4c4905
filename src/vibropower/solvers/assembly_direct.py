"""Direct (monolithic) solve of an assembly of any topology, loops included.

Unknowns: the force applied to each part at each of its DOFs and the DOF's velocity,
``x = [f_0 .. f_(N-1), v_0 .. v_(N-1)]`` over the ``N`` DOFs of all parts.  Rows:

* each part's own equations in its own form: ``v - Y f = 0`` (mobility),
  ``f - Z v = 0`` (impedance), or for a series element ``f_in + f_out = 0`` and
  ``v_in - v_out - C f_in = 0``;
* each node (a joint, or one unjoined DOF): with a prescribed velocity ``v_d = v0`` for
  each of its DOFs; otherwise ``v_d1 - v_di = 0`` for its other DOFs and
  ``sum f_d = F`` (the external force on the node, 0 if none).

That is ``2N`` rows for ``2N`` unknowns.  The COO system is equilibrated and solved by
:func:`~vibropower.solvers.direct.solve_coo` (dense batched up to 600 unknowns, sparse
per frequency beyond).
"""

from __future__ import annotations

import numpy as np

from .direct import Triplets, solve_coo

__all__ = ["solve_assembly_direct", "assemble_system"]


def assemble_system(system) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """COO ``(rows, cols, values (nf, nnz))`` and right-hand side ``(nf, 2N)``.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    """
    nf = system.omega.size
    N = system.n_dofs
    T = Triplets(nf)
    b = np.zeros((nf, 2 * N), dtype=complex)

    def f(g: int) -> int:  # column of the force at global DOF g
        return g

    def v(g: int) -> int:
        return N + g

    row = 0
    for p, off in zip(system.parts, system.offsets, strict=True):
        n = p.n_terminals
        if p.form == "series":
            r = p.n_in
            C = p.compliance()
            T.add(row, f(off), 1.0, (r, r))  # f_in + f_out = 0
            T.add(row, f(off + r), 1.0, (r, r))
            row += r
            T.add(row, v(off), 1.0, (r, r))  # v_in - v_out - C f_in = 0
            T.add(row, v(off + r), -1.0, (r, r))
            T.add(row, f(off), -C, (r, r))
            row += r
        elif p.form == "mobility":
            T.add(row, v(off), 1.0, (n, n))
            T.add(row, f(off), -p.matrix, (n, n))
            row += n
        else:
            T.add(row, f(off), 1.0, (n, n))
            T.add(row, v(off), -p.matrix, (n, n))
            row += n
    for node in system.nodes:
        d = node.dofs
        if node.velocity is not None:
            for g in d:
                T.add(row, v(g), 1.0, (1, 1))
                b[:, row] = node.velocity
                row += 1
            continue
        for g in d[1:]:
            T.add(row, v(d[0]), 1.0, (1, 1))
            T.add(row, v(g), -1.0, (1, 1))
            row += 1
        for g in d:
            T.add(row, f(g), 1.0, (1, 1))
        if node.force is not None:
            b[:, row] = node.force
        row += 1
    assert row == 2 * N
    return T.arrays(), b


def solve_assembly_direct(system) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Solve ``system`` at once: forces ``(nf, N)``, velocities ``(nf, N)``, rcond.

    ``rcond`` is the reciprocal condition number of the equilibrated global matrix per
    frequency (dense path), else None.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    """
    (rows, cols, vals), b = assemble_system(system)
    x, rcond = solve_coo(rows, cols, vals, b)
    N = system.n_dofs
    return x[:, :N], x[:, N:], rcond
