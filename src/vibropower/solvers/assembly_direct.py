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

That is ``2N`` rows for ``2N`` unknowns.  :func:`solve_assembly_direct` solves it in
the node unknowns, :func:`assemble_nodes`: the node rows are satisfied by construction
(a free node's DOFs share one velocity unknown, and the force on its first DOF is the
node's external force less the others'; a node of prescribed velocity has its forces
as unknowns), which leaves one unknown per DOF and the parts' own rows, each with its
coefficients copied (a sign at most; added only where a node ties two DOFs of one part).
For a chain these are its interface forces and velocities, the unknowns of the paper's
monolithic system; at an eighth of the full system's dense factorisation cost.  (An
elimination of each part's ``v = Y f`` into the node rows is as small, but its
continuity rows are differences of mobility products, which lose the relative accuracy
of a long chain's small far-end values: 1e-7 against the recursion's 1e-9.)

A rigid two-port (a mobility part whose four blocks are one matrix ``m``: a mass between
two terminals) has the rows ``v_in = v_out`` and ``m^-1 v_in = f_in + f_out`` instead
(:func:`rigid_impedance`): its mobility rows hold the terminals together only through
the bitwise equality of the blocks, which under a stiff neighbour is ill-conditioned in
every scaling.

Chains are solved here too, as their :func:`~vibropower.systems.system.path_system`
(:func:`solve_direct`): this is the one direct assembler of chains and assemblies (the
audit's refinement and the dense adjoints read :func:`assemble_system`).  The COO system
is equilibrated and solved by :func:`~vibropower.solvers.direct.solve_coo` (dense, one LU
per frequency, up to 600 unknowns; sparse per frequency beyond).
"""

from __future__ import annotations

import numpy as np

from ..systems.system import interface_fields, path_system
from .direct import Triplets, solve_coo

__all__ = ["solve_direct", "solve_assembly_direct", "assemble_system", "assemble_nodes",
           "rigid_impedance", "rigid_parts", "Unknowns"]


def rigid_impedance(s) -> np.ndarray | None:
    """``m^-1`` ``(nf, r, r)`` of a rigid two-port (all four mobility blocks one matrix
    ``m``, bit for bit), else None.

    A rigid mass between two terminals has the mobility ``[[m, m], [m, m]]``: its rows
    ``v_in = m (f_in + f_out)`` and ``v_out = m (f_in + f_out)`` hold the terminals
    together only through the equality of the blocks, so that under a stiff spring
    (forces of 1e16 N whose sum is the mass's 1 N) one ulp of an entry moves ``v_out``
    by 100 %.  Written as ``v_in = v_out`` and ``m^-1 v_in = f_in + f_out`` the same
    equations are well conditioned once the unknowns are scaled to their size.

    Parameters
    ----------
    s : Substructure
        Any part; only a mobility with as many inputs as outputs can be rigid.
    """
    if s.form != "mobility" or s.n_in != s.n_out or s.n_in == 0:
        return None
    m11, m12, m21, m22 = s.blocks("mobility")
    if not (np.array_equal(m11, m12) and np.array_equal(m11, m21)
            and np.array_equal(m11, m22)):
        return None
    eye = np.broadcast_to(np.eye(s.n_in, dtype=complex), m11.shape)
    with np.errstate(all="ignore"):
        try:
            z = np.linalg.solve(m11, eye)
        except np.linalg.LinAlgError:
            return None
    return z if np.all(np.isfinite(z)) else None


def rigid_parts(system) -> dict[int, np.ndarray]:
    """``{part index: m^-1}`` of the rigid two-ports of ``system`` (:func:`rigid_impedance`).

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated system.
    """
    return {p: z for p, part in enumerate(system.parts)
            if (z := rigid_impedance(part)) is not None}


def assemble_system(system, rigid: bool = False
                    ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """COO ``(rows, cols, values (nf, nnz))`` and right-hand side ``(nf, 2N)``.

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`) or chain
        (:func:`~vibropower.systems.system.path_system`).
    rigid : bool
        Write rigid two-ports as ``v_in - v_out = 0``, ``m^-1 v_in - f_in - f_out = 0``
        (:func:`rigid_impedance`; the audit's refinement) instead of their mobility rows
        (``False``: every part's rows are ``-M_p`` blocks, as the adjoint reads them).
    """
    stiff = rigid_parts(system) if rigid else {}
    nf = system.omega.size
    N = system.n_dofs
    T = Triplets(nf)
    b = np.zeros((nf, 2 * N), dtype=complex)

    def f(g: int) -> int:  # column of the force at global DOF g
        return g

    def v(g: int) -> int:
        return N + g

    row = 0
    for i, (p, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
        n = p.n_terminals
        if i in stiff:
            r = p.n_in
            T.add(row, v(off), 1.0, (r, r))  # v_in - v_out = 0
            T.add(row, v(off + r), -1.0, (r, r))
            row += r
            T.add(row, v(off), stiff[i], (r, r))  # m^-1 v_in - f_in - f_out = 0
            T.add(row, f(off), -1.0, (r, r))
            T.add(row, f(off + r), -1.0, (r, r))
            row += r
        elif p.form == "series":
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


class Unknowns:
    """The node unknowns: per free node its velocity and the forces on all its DOFs but
    the first (whose force the node's equilibrium gives), per node of prescribed
    velocity the forces on all its DOFs.  ``N`` in all, one per DOF.

    ``v(g)`` and ``f(g)`` are DOF ``g``'s velocity and applied force in them: ``(terms,
    constant)``, ``terms`` a list of ``(column, coefficient)`` and ``constant`` ``(nf,)``
    or None.

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated system whose nodes define the unknowns.
    """

    def __init__(self, system) -> None:
        self.system = system
        N = system.n_dofs
        self.col_v = np.full(len(system.nodes), -1)
        self.col_f = np.full(N, -1)
        c = 0
        for k, node in enumerate(system.nodes):
            d = node.dofs
            if node.velocity is None:
                self.col_v[k] = c
                c += 1
                d = d[1:]
            for g in d:
                self.col_f[g] = c
                c += 1
        assert c == N

    def v(self, g: int):
        """DOF ``g``'s velocity in the unknowns: ``(terms, constant)``.

        Parameters
        ----------
        g : int
            Global DOF index.
        """
        k = int(self.system.node_of[g])
        node = self.system.nodes[k]
        if node.velocity is not None:
            return [], node.velocity
        return [(int(self.col_v[k]), 1.0)], None

    def f(self, g: int):
        """The force applied at DOF ``g`` in the unknowns: ``(terms, constant)``.

        Parameters
        ----------
        g : int
            Global DOF index.
        """
        if self.col_f[g] >= 0:
            return [(int(self.col_f[g]), 1.0)], None
        node = self.system.nodes[int(self.system.node_of[g])]  # sum f_d = F
        return [(int(self.col_f[h]), -1.0) for h in node.dofs[1:]], node.force

    def values(self, x: np.ndarray, homogeneous: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
        """Forces and velocities ``(nf, N)`` at every DOF from the unknowns ``x``.

        Parameters
        ----------
        x : numpy.ndarray
            ``(nf, N)`` values of the unknowns.
        homogeneous : bool
            Without the nodes' given forces and velocities (as for a correction ``dx``).
        """
        nf, N = x.shape
        F = np.zeros((nf, N), dtype=complex)
        V = np.zeros((nf, N), dtype=complex)
        has = self.col_f >= 0
        F[:, has] = x[:, self.col_f[has]]
        for k, node in enumerate(self.system.nodes):
            d = list(node.dofs)
            if node.velocity is not None:
                if not homogeneous:
                    V[:, d] = node.velocity[:, None]
                continue
            V[:, d] = x[:, [int(self.col_v[k])]]
            rest = F[:, d[1:]].sum(axis=1)
            given = 0.0 if node.force is None or homogeneous else node.force
            F[:, d[0]] = given - rest
        return F, V

    def of(self, f: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The unknowns ``(nf, N)`` of given forces and velocities at every DOF.

        Parameters
        ----------
        f, v : numpy.ndarray
            ``(nf, N)`` forces applied to the parts and velocities, which satisfy the
            node rows.
        """
        x = np.empty(f.shape, dtype=complex)
        has = self.col_f >= 0
        x[:, self.col_f[has]] = f[:, has]
        free = self.col_v >= 0
        firsts = [node.dofs[0] for node, ok in zip(self.system.nodes, free, strict=True) if ok]
        x[:, self.col_v[free]] = v[:, firsts]
        return x

    def pull(self, g_f: np.ndarray, g_v: np.ndarray) -> np.ndarray:
        """A gradient with respect to the forces and velocities at every DOF as one with
        respect to the unknowns (the transpose of :meth:`values`).

        Parameters
        ----------
        g_f, g_v : numpy.ndarray
            ``(nb, N)`` each: ``dJ/dconj(f)`` and ``dJ/dconj(v)``.
        """
        N = self.system.n_dofs
        g = np.zeros((g_f.shape[0], N), dtype=complex)
        for dof in range(N):
            for c, a in self.f(dof)[0]:
                g[:, c] += a * g_f[:, dof]
            for c, a in self.v(dof)[0]:
                g[:, c] += a * g_v[:, dof]
        return g


def assemble_nodes(system, stiff: dict | None = None
                   ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, Unknowns]:
    """Each part's own equations in the node unknowns (see the module docstring): COO
    ``(rows, cols, values (nf, nnz))``, right-hand side ``(nf, N)`` and the unknowns.

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated system.
    stiff : dict, optional
        :func:`rigid_parts` of ``system``, if already found.
    """
    nf = system.omega.size
    N = system.n_dofs
    T = Triplets(nf)
    b = np.zeros((nf, N), dtype=complex)
    u = Unknowns(system)
    stiff = rigid_parts(system) if stiff is None else stiff

    def scalar(row: int, expr, sign: float = 1.0) -> None:  # + sign * expr
        terms, const = expr
        for c, a in terms:
            T.add(row, c, sign * a, (1, 1))
        if const is not None:
            b[:, row] -= sign * const

    def matrix(row: int, M: np.ndarray, exprs, sign: float = 1.0) -> None:  # + sign M expr
        n = M.shape[1]
        for j, (terms, const) in enumerate(exprs):
            col = M[:, :, j : j + 1]
            for c, a in terms:
                T.add(row, c, (sign * a) * col, (n, 1))
            if const is not None:
                b[:, row : row + n] -= sign * col[..., 0] * const[:, None]

    row = 0
    for p, (part, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
        n = part.n_terminals
        dofs = range(off, off + n)
        r = part.n_in
        if p in stiff:  # v_in - v_out = 0; m^-1 v_in - f_in - f_out = 0
            for a in range(r):
                scalar(row + a, u.v(off + a))
                scalar(row + a, u.v(off + r + a), -1.0)
            row += r
            matrix(row, stiff[p], [u.v(off + a) for a in range(r)])
            for a in range(r):
                scalar(row + a, u.f(off + a), -1.0)
                scalar(row + a, u.f(off + r + a), -1.0)
            row += r
        elif part.form == "series":  # f_in + f_out = 0; v_in - v_out - C f_in = 0
            for a in range(r):
                scalar(row + a, u.f(off + a))
                scalar(row + a, u.f(off + r + a))
            row += r
            for a in range(r):
                scalar(row + a, u.v(off + a))
                scalar(row + a, u.v(off + r + a), -1.0)
            matrix(row, part.compliance(), [u.f(off + a) for a in range(r)], -1.0)
            row += r
        elif part.form == "mobility":  # v - Y f = 0
            for a, g in enumerate(dofs):
                scalar(row + a, u.v(g))
            matrix(row, part.matrix, [u.f(g) for g in dofs], -1.0)
            row += n
        else:  # f - Z v = 0
            for a, g in enumerate(dofs):
                scalar(row + a, u.f(g))
            matrix(row, part.matrix, [u.v(g) for g in dofs], -1.0)
            row += n
    assert row == N
    return T.arrays(), b, u


def solve_assembly_direct(system) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Solve ``system`` at once: forces ``(nf, N)``, velocities ``(nf, N)``, rcond.

    ``rcond`` is LAPACK's estimate of the reciprocal 1-norm condition number of the
    equilibrated matrix (:func:`assemble_nodes`) per frequency: LAPACK's on the dense
    path, Hager and Higham's on the sparse one (:func:`~vibropower.solvers.direct.solve_coo`).

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`) or chain
        (:func:`~vibropower.systems.system.path_system`).
    """
    (rows, cols, vals), b, unknowns = assemble_nodes(system)
    x, rcond = solve_coo(rows, cols, vals, b)
    F, V = unknowns.values(x)
    return F, V, rcond


def solve_direct(
    subs: tuple,
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
):
    """Solve the chain at once; returns ``(forces, velocities, matrices)``.

    The chain is its :func:`~vibropower.systems.system.path_system`, solved by the
    assemblies' direct solver (:func:`~vibropower.solvers.assembly_direct.solve_assembly_direct`),
    and read back per interface.  ``matrices`` holds ``"rcond"``, shape ``(nf,)``:
    LAPACK's estimate of the reciprocal 1-norm condition number of the equilibrated
    global matrix (see :func:`~vibropower.solvers.direct.solve_coo`).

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
    system = path_system(subs[0].omega, subs, start_kind, start, end_kind, end)
    f, v, rcond = solve_assembly_direct(system)
    forces, velocities = interface_fields(system, f, v)
    return forces, velocities, ({} if rcond is None else {"rcond": rcond})
