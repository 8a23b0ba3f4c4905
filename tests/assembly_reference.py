"""An independent monolithic solve of an assembly, written from the equations alone.

It shares no code with vibropower's solvers: it reads only the parts' matrices, DOF
labels and the list of joins and sources, builds one dense matrix per frequency in a
Lagrange-multiplier (LM-FBS-like) form with signed Boolean matrices, and solves it with
``numpy.linalg.solve`` one frequency at a time.

Unknowns per frequency: ``v`` (all DOFs), ``f`` (force applied to each part at each DOF).
Rows: each part's own equations (mobility ``v = Y f``, impedance ``f = Z v``, series
``f_out = -f_in``, ``v_in - v_out = C f_in``); ``B v = 0`` (compatibility, one row per
joined pair); ``f = f_ext - B^T lam`` is written as: for every node, the sum of the
applied forces equals the external force; a prescribed velocity fixes each of its DOFs.
"""

from __future__ import annotations

import numpy as np


def reference_solve(parts, joins, forces, velocities):
    """``parts``: list of Substructure; ``joins``: list of lists of (name, dof);
    ``forces`` / ``velocities``: lists of ((name, dof), (nf,) values).

    Returns ``{(name, dof): (f (nf,), v (nf,))}``.
    """
    def key(ref):
        return tuple(ref.split(".", 1)) if isinstance(ref, str) else tuple(ref)

    joins = [[key(r) for r in j] for j in joins]
    forces = [(key(r), v) for r, v in forces]
    velocities = [(key(r), v) for r, v in velocities]
    keys = [(p.name, d) for p in parts for d in p.dofs]
    idx = {k: i for i, k in enumerate(keys)}
    N = len(keys)
    nf = parts[0].omega.size
    # nodes by union of joins (plain Python sets, not the library's union-find)
    groups = [{k} for k in keys]
    for j in joins:
        merged = set()
        rest = []
        for gset in groups:
            if gset & set(j):
                merged |= gset
            else:
                rest.append(gset)
        groups = [*rest, merged | set(j)]
    out_f = np.zeros((nf, N), complex)
    out_v = np.zeros((nf, N), complex)
    for fi in range(nf):
        rows: list = []
        rhs: list = []

        def row(rows=rows, rhs=rhs):
            rows.append(np.zeros(2 * N, complex))
            rhs.append(0.0)
            return len(rows) - 1

        off = 0
        for p in parts:
            n = p.n_terminals
            if p.form == "mobility":
                Y = p.matrix[fi]
                for a in range(n):
                    k = row()
                    rows[k][off + a] = 1.0
                    rows[k][N + off : N + off + n] = -Y[a]
            elif p.form == "impedance":
                Z = p.matrix[fi]
                for a in range(n):
                    k = row()
                    rows[k][N + off + a] = 1.0
                    rows[k][off : off + n] = -Z[a]
            else:
                r = p.n_in
                C = p.matrix[fi]
                for a in range(r):
                    k = row()
                    rows[k][N + off + a] = 1.0
                    rows[k][N + off + r + a] = 1.0
                    k = row()
                    rows[k][off + a] = 1.0
                    rows[k][off + r + a] = -1.0
                    rows[k][N + off : N + off + r] -= C[a]
            off += n
        for gset in groups:
            members = sorted(idx[k] for k in gset)
            vel = [v for (ref, v) in velocities if ref in gset]
            if vel:
                for m in members:
                    k = row()
                    rows[k][m] = 1.0
                    rhs[k] = vel[0][fi]
                continue
            for m in members[1:]:
                k = row()
                rows[k][members[0]] = 1.0
                rows[k][m] = -1.0
            k = row()
            for m in members:
                rows[k][N + m] = 1.0
            rhs[k] = sum(val[fi] for (ref, val) in forces if ref in gset)
        A = np.array(rows)
        # scale the force columns so that both kinds of unknown are O(1)
        s = np.max(np.abs(A[:, :N])) / max(np.max(np.abs(A[:, N:])), 1e-300)
        A[:, N:] *= s
        x = np.linalg.solve(A, np.array(rhs, complex))
        out_v[fi] = x[:N]
        out_f[fi] = x[N:] * s
    return {k: (out_f[:, i], out_v[:, i]) for k, i in idx.items()}
