"""A path-shaped assembly handed to the chain solvers: the paper's chain, the fast case.

An assembly is a chain when its parts form a path ``P_1 - P_2 - ... - P_n`` (each
interface joins two parts, joint by joint), every part's DOFs are exactly its two
interfaces' (the ends' other DOFs excepted), no joint carries an external force, and the
sources at each end are all forces (free counts as a zero force) or all prescribed
velocities.  Each part's matrix is then reordered to ``[inputs, outputs]`` and the chain
solved by :func:`~vibropower.engine.chain.solve_chain` (the compiled EMM kernel where it
runs); the interface values are mapped back to the parts' DOFs.
"""

from __future__ import annotations

import numpy as np

from ..core.substructure import Substructure
from ..systems.chain import Chain
from ..systems.system import scatter_interfaces
from .chain import solve_chain

__all__ = ["as_chain", "solve_as_chain"]


def _end_sources(system, p: int, local: list[int], v0: dict):
    """("force", (nf, r)) or ("velocity", (nf, r)) at an end's free DOFs, or None."""
    off = system.offsets[p]
    nf = system.omega.size
    kinds = {off + a in v0 for a in local}
    if len(kinds) > 1:
        return None
    vals = np.zeros((nf, len(local)), dtype=complex)
    if kinds == {True}:
        for c, a in enumerate(local):
            vals[:, c] = v0[off + a]
        return "velocity", vals
    for c, a in enumerate(local):
        node = system.nodes[system.node_of[off + a]]
        if node.force is not None:
            vals[:, c] = node.force
    return "force", vals


def as_chain(system, topo):
    """``(chain, (start_kind, start, end_kind, end), layout)`` or None if not a chain.

    ``layout[k] = (part index, input DOFs, output DOFs)``, local DOF indices in chain
    order.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    topo : vibropower.solvers.tree.Topology
        Its interfaces (:func:`vibropower.solvers.tree.topology`).
    """
    n = len(system.parts)
    itfs = topo.interfaces
    if any(len(itf.parts) != 2 for itf in itfs) or len(itfs) != n - 1:
        return None
    for itf in itfs:
        if any(system.nodes[k].force is not None for k in itf.joints):
            return None
    touching: dict[int, list[int]] = {p: [] for p in range(n)}
    for j, itf in enumerate(itfs):
        for p in itf.parts:
            touching[p].append(j)
    if any(len(v) > 2 for v in touching.values()):
        return None
    ends = [p for p, v in touching.items() if len(v) <= 1]
    if not ends:
        return None
    v0 = {g: node.velocity for node in system.nodes if node.velocity is not None
          for g in node.dofs}
    # walk the path from one end
    order, via = [ends[0]], []
    while len(order) < n:
        p = order[-1]
        nxt = [j for j in touching[p] if not via or j != via[-1]]
        if not nxt:
            return None
        j = nxt[0]
        via.append(j)
        order.append(next(q for q in itfs[j].parts if q != p))
    layout = []
    joint_order = None  # the previous part's output order, as positions in via's joints
    for k, p in enumerate(order):
        sub = system.parts[p]
        if k == 0:
            used = set(itfs[via[0]].local[p]) if via else set()
            inputs = [a for a in range(sub.n_terminals) if a not in used]
        else:
            local = itfs[via[k - 1]].local[p]
            inputs = [local[c] for c in joint_order]
        if sub.form == "series":
            # a series element's outputs are its inputs' partners, pair by pair
            r = sub.n_in
            if sorted(inputs) not in (list(range(r)), list(range(r, 2 * r))):
                return None
            outputs = [a + r if a < r else a - r for a in inputs]
            if k < n - 1:
                local = itfs[via[k]].local[p]
                if sorted(outputs) != sorted(local):
                    return None
                joint_order = [local.index(b) for b in outputs]
        elif k == n - 1:
            outputs = [a for a in range(sub.n_terminals) if a not in set(inputs)]
        else:
            local = itfs[via[k]].local[p]
            joint_order = list(range(len(local)))
            outputs = list(local)
        if len(inputs) + len(outputs) != sub.n_terminals or set(inputs) & set(outputs):
            return None
        # an interior part's DOFs must be its interfaces' only (no free or loaded extras);
        # interface DOFs are never prescribed (a prescribed joint couples nothing)
        layout.append((p, inputs, outputs))
    first, last = layout[0], layout[-1]
    start = _end_sources(system, first[0], first[1], v0)
    end = _end_sources(system, last[0], last[2], v0)
    if start is None or end is None:
        return None
    end_kind, end_vals = end
    if end_kind == "force":  # F_(n+1) is what S_n exerts beyond: minus the force applied
        end_vals = -end_vals
    subs = [_reordered(system.parts[p], inputs, outputs) for p, inputs, outputs in layout]
    return Chain(subs), (start[0], start[1], end_kind, end_vals), layout


def _reordered(sub: Substructure, inputs: list[int], outputs: list[int]) -> Substructure:
    if sub.form == "series":
        r = sub.n_in
        q = [a % r for a in inputs]
        C = sub.matrix[:, q][:, :, q]
        return Substructure(sub.omega, "series", np.ascontiguousarray(C), r, r, sub.name)
    perm = [*inputs, *outputs]
    if perm == list(range(sub.n_terminals)) and len(inputs) == sub.n_in:
        return sub
    m = np.ascontiguousarray(sub.matrix[:, perm][:, :, perm])
    return Substructure(sub.omega, sub.form, m, len(inputs), len(outputs), sub.name)


def solve_as_chain(system, chain_data, method: str, check: bool = True, backend: str = "auto"):
    """Solve with the chain solvers; forces and velocities ``(nf, N)``, rcond, method.

    With ``check`` the chain's own audit runs too (its lost-digits estimate, and under
    ``"auto"`` its fallback to the direct solve where the recursion is in doubt).

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    chain_data : tuple
        What :func:`as_chain` returned for it.
    method : {"auto", "progressive"}
        ``"auto"`` lets the chain solver fall back to its direct solve.
    check : bool
        Run the chain's audit.
    backend : {"auto", "numpy", "numba"}
        The chain solver's backend.
    """
    chain, (sk, s, ek, e), layout = chain_data
    res = solve_chain(chain, sk, s, ek, e, "auto" if method == "auto" else "progressive",
                      False, check, None, backend)
    F, V = scatter_interfaces(system, layout, res.interface_forces,
                              res.interface_velocities)
    rc = res.rcond
    return (F, V, rc, ("direct" if res.method == "direct" else "progressive"), res.notes,
            res.backend)

