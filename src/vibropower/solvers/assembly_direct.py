"""Direct (monolithic) solve of an assembly of any topology, loops included.

The full system, :func:`assemble_system` (the adjoint's, :mod:`vibropower.design`): the
force applied to each part at each of its DOFs and the DOF's velocity are the unknowns,
``x = [f_0 .. f_(N-1), v_0 .. v_(N-1)]`` over the ``N`` DOFs of all parts.  Rows:

* each part's own equations in its own form: ``v - Y f = 0`` (mobility),
  ``f - Z v = 0`` (impedance), or for a series element ``f_in + f_out = 0`` and
  ``v_in - v_out - C f_in = 0``;
* each node (a joint, or one unjoined DOF): with a prescribed velocity ``v_d = v0`` for
  each of its DOFs; otherwise ``v_d1 - v_di = 0`` for its other DOFs and
  ``sum f_d = F`` (the external force on the node, 0 if none).

That is ``2N`` rows for ``2N`` unknowns.  :func:`solve_assembly_direct` solves it
reduced, :func:`assemble_reduced`: each part's own rows have an identity block, in
``v`` (mobility), ``f`` (impedance) or ``f_out``, ``v_out`` (series), and eliminating
those unknowns with them leaves one unknown per DOF (``f`` of a mobility part, ``v`` of
an impedance part, ``f_in`` and ``v_in`` of a series element) and the node rows alone.
The elimination is exact (a unit pivot, coefficients copied, not combined, unless a node
ties two DOFs of one part), so the reduced system is the full one's Schur complement,
singular exactly where it is, at an eighth of the dense factorisation's cost.  The COO
system is equilibrated and solved by :func:`~vibropower.solvers.direct.solve_coo`
(dense, one LU per frequency, up to 600 unknowns; sparse per frequency beyond).
"""

from __future__ import annotations

import numpy as np

from .direct import Triplets, solve_coo

__all__ = ["solve_assembly_direct", "assemble_system", "assemble_reduced"]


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


def _pieces(system, g: int, which: str) -> list[tuple[int, int, np.ndarray | float]]:
    """``f_g`` or ``v_g`` (``which``) in the reduced unknowns: ``(column, width, values)``
    pieces, values a scalar (one column) or ``(nf, 1, width)`` (a row of a matrix)."""
    p = int(system.owner[g])
    part = system.parts[p]
    off = system.offsets[p]
    a = g - off
    n = part.n_terminals
    if part.form == "mobility":  # u = f; v = Y f
        return [(g, 1, 1.0)] if which == "f" else [(off, n, part.matrix[:, a : a + 1, :])]
    if part.form == "impedance":  # u = v; f = Z v
        return [(g, 1, 1.0)] if which == "v" else [(off, n, part.matrix[:, a : a + 1, :])]
    r = part.n_in  # series, u = [f_in, v_in]: f_out = -f_in, v_out = v_in - C f_in
    if a < r:
        return [(off + a, 1, 1.0)] if which == "f" else [(off + r + a, 1, 1.0)]
    a -= r
    if which == "f":
        return [(off + a, 1, -1.0)]
    return [(off + r + a, 1, 1.0), (off, r, -part.compliance()[:, a : a + 1, :])]


def _add(T: Triplets, row: int, pieces, sign: float = 1.0) -> None:
    for c0, w, val in pieces:
        T.add(row, c0, sign * val, (1, w))


def assemble_reduced(system) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """The node rows in one unknown per DOF (see the module docstring): COO ``(rows,
    cols, values (nf, nnz))`` and right-hand side ``(nf, N)``.

    Unknown ``g`` is DOF ``g``'s force for a mobility part, its velocity for an
    impedance part; a series element's first ``r`` are ``f_in``, its last ``r``
    ``v_in``.  :func:`recover` maps them back to every force and velocity.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    """
    nf = system.omega.size
    N = system.n_dofs
    T = Triplets(nf)
    b = np.zeros((nf, N), dtype=complex)
    row = 0
    for node in system.nodes:
        d = node.dofs
        if node.velocity is not None:
            for g in d:
                _add(T, row, _pieces(system, g, "v"))
                b[:, row] = node.velocity
                row += 1
            continue
        first = _pieces(system, d[0], "v")
        for g in d[1:]:  # v_d1 - v_di = 0
            _add(T, row, first)
            _add(T, row, _pieces(system, g, "v"), -1.0)
            row += 1
        for g in d:  # sum f_d = F
            _add(T, row, _pieces(system, g, "f"))
        if node.force is not None:
            b[:, row] = node.force
        row += 1
    assert row == N
    return T.arrays(), b


def recover(system, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forces and velocities ``(nf, N)`` at every DOF from the reduced unknowns ``u``
    ``(nf, N)`` (:func:`assemble_reduced`): each part's own equation."""
    from ._linalg import matvec

    F = np.empty_like(u)
    V = np.empty_like(u)
    for part, off in zip(system.parts, system.offsets, strict=True):
        n = part.n_terminals
        sl = slice(off, off + n)
        if part.form == "mobility":
            F[:, sl] = u[:, sl]
            V[:, sl] = matvec(part.matrix, u[:, sl])
        elif part.form == "impedance":
            V[:, sl] = u[:, sl]
            F[:, sl] = matvec(part.matrix, u[:, sl])
        else:
            r = part.n_in
            fin, vin = u[:, off : off + r], u[:, off + r : off + 2 * r]
            F[:, off : off + r] = fin
            F[:, off + r : off + 2 * r] = -fin
            V[:, off : off + r] = vin
            V[:, off + r : off + 2 * r] = vin - matvec(part.compliance(), fin)
    return F, V


def solve_assembly_direct(system) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Solve ``system`` at once: forces ``(nf, N)``, velocities ``(nf, N)``, rcond.

    ``rcond`` is LAPACK's estimate of the reciprocal 1-norm condition number of the
    equilibrated reduced matrix (:func:`assemble_reduced`) per frequency (dense path),
    else None.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    """
    (rows, cols, vals), b = assemble_reduced(system)
    u, rcond = solve_coo(rows, cols, vals, b)
    F, V = recover(system, u)
    return F, V, rcond
