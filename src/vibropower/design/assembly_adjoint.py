"""The adjoint of an :class:`~vibropower.Assembly` of any topology: one transposed solve.

An assembly's monolithic system (:func:`vibropower.solvers.assembly_direct.assemble_system`)
has unknowns ``x = [f (N), v (N)]`` (the force applied to each part at each DOF, and the
DOF's velocity) and rows: each part's own equations in its own form, ``v_p - Y_p f_p = 0``,
``f_p - Z_p v_p = 0`` or, for a series element, ``f_in + f_out = 0`` and
``v_in - v_out - C f_in = 0``; then the node rows (continuity, equilibrium, prescribed
velocities), which hold no parameter.  Every part therefore enters as one
``y_row - M_p y_p = 0`` block of a :class:`~vibropower.design.adjoint.MonolithicSystem`,
and ``K_p = 2 conj(lambda_p) y_p^T`` (``lambda`` from ``A^H lambda = g``) is
``dJ/dM_p``, as for a chain.  The transposed system is solved only on the frequencies
where the objective has weight.  A path-shaped assembly solved progressively takes the
progressive adjoint of the chain it was solved as (:func:`_chain_adjoint`); any other is
by default *reduced*: the transposed direct system in node unknowns, whose rows are
the parts' own, an ``N x N`` batched solve for their multipliers (:func:`_node_adjoint`),
up to :data:`~vibropower.solvers.direct.DENSE_LIMIT`
unknowns, else one sparse LU per frequency; the full ``2N`` dense batched solve is kept as
a cross-check.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError, NotApplicableError
from ..solvers.assembly_direct import assemble_system
from ..solvers.direct import unit_max_scaling
from .adjoint import (
    MonolithicSystem,
    Sensitivity,
    assembly_blocks,
    dense_adjoint,
    monolithic,
    node_monolithic,
    outer_kernel,
)

__all__ = ["assembly_blocks", "assembly_system", "assembly_sensitivities"]


def _coo(system, idx: np.ndarray):
    (rows, cols, vals), _ = assemble_system(system)
    return rows, cols, vals[idx]


def assembly_system(result, idx: np.ndarray) -> MonolithicSystem:
    """The dense monolithic system of a solved assembly on the frequencies ``idx``.

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
    idx : numpy.ndarray
        Sweep indices, ``(nb,)``.

    Returns
    -------
    MonolithicSystem
        ``A`` ``(nb, 2N, 2N)``, ``x = [f, v]`` ``(nb, 2N)``, one block per part.
    """
    return monolithic(result.system, idx, result.dof_forces[idx], result.dof_velocities[idx])


def _sparse_adjoint(rows, cols, vals, g: np.ndarray) -> np.ndarray:
    """``lambda`` with ``A^H lambda = g`` per frequency by sparse LU, equilibrated as the
    forward solve is (rows, then columns, to unit max-norm): ``A' = Dr A Dc`` and
    ``A'^H (Dr^-1 lambda) = Dc g``."""
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import spsolve

    nb, n2 = g.shape
    scaled, dr, dc = unit_max_scaling(rows, cols, vals, n2)
    lam = np.empty((nb, n2), dtype=complex)
    for f in range(nb):  # large assemblies only: the cost per frequency is the sparse LU
        # the conjugate transpose: swap rows and columns, conjugate the values
        AH = csc_matrix((np.conj(scaled[f]), (cols, rows)), shape=(n2, n2))
        lam[f] = dr[f] * spsolve(AH, dc[f] * g[f])
    return lam


def _node_adjoint(result, idx: np.ndarray, g: np.ndarray) -> list[np.ndarray]:
    """The kernels from an ``N x N`` solve: the transposed direct system in node
    unknowns (:func:`~vibropower.design.adjoint.node_monolithic`), whose rows are the
    parts' own, so that its multipliers are the parts' (an eighth of the full ``2N``
    LU's work).  The gradient ``g`` ``(nb, 2N)`` with respect to ``[f, v]`` is taken to
    the unknowns by the transpose of their map."""
    system = result.system.frequency_slice(idx)
    N = system.n_dofs
    ms, unknowns = node_monolithic(system, result.dof_forces[idx], result.dof_velocities[idx])
    return dense_adjoint(ms, unknowns.pull(g[:, :N], g[:, N:]))


def _chain_adjoint(result, idx: np.ndarray, gF: np.ndarray, gV: np.ndarray):
    """Kernels of every part by the progressive adjoint of the chain the assembly was
    solved as, or None where the assembly is not that chain.

    A path-shaped assembly solved progressively was solved as a chain
    (:func:`~vibropower.engine.assembly_chain.as_chain`): its parts reordered to
    ``[inputs, outputs]``, global DOF ``g`` the interface column ``col_g``, with
    ``f_g = sign_g F[col_g]`` (``-1`` on a part's outputs) and ``v_g = V[col_g]``.  The
    adjoint of that chain is an EMM recursion over its small interfaces
    (:func:`~vibropower.design.adjoint.progressive_adjoint`), a few ``r x r`` solves
    per part, where the reduced adjoint factors the whole ``N x N`` node system at each
    frequency (the two-rafts assembly, ``N = 34``, 600 lines: about 3 ms against 22 ms,
    measured; the equilibrated LU was three quarters of the latter).  The
    objective's sources map to the chain by the chain rule, ``gF_c = sum_(col_g = c)
    sign_g gF_g`` and ``gV_c = sum_(col_g = c) gV_g``, and the chain's kernels, with
    respect to the reordered matrices, back to each part's own DOF order.
    """
    from ..engine.assembly_chain import as_chain
    from ..solvers import tree
    from .adjoint import progressive_adjoint

    system = result.system
    if result.method != "progressive":  # solved directly: the recursion was in doubt
        return None
    topo = tree.topology(system)
    if topo.loop:
        return None
    data = as_chain(system, topo)
    if data is None:
        return None
    chain, (start_kind, _, end_kind, _), layout = data
    subs = chain.substructures
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    nb = idx.size
    chain_gF = [np.zeros((nb, r), dtype=complex) for r in sizes]
    chain_gV = [np.zeros((nb, r), dtype=complex) for r in sizes]
    fields_ = []
    F, V = result.dof_forces[idx], result.dof_velocities[idx]
    for k, (p, inputs, outputs) in enumerate(layout):
        off = system.offsets[p]
        ins = off + np.asarray(inputs, dtype=np.int64)
        outs = off + np.asarray(outputs, dtype=np.int64)
        # interface k + 1 is part k's outputs and part k + 1's inputs: both sources add
        chain_gF[k] += gF[:, ins]
        chain_gV[k] += gV[:, ins]
        chain_gF[k + 1] -= gF[:, outs]
        chain_gV[k + 1] += gV[:, outs]
        dofs = np.concatenate([ins, outs])
        fields_.append((F[:, dofs], V[:, dofs]))  # the force applied to the part, as f_s
    try:
        with np.errstate(all="ignore"):
            kernels = progressive_adjoint(subs, idx, start_kind, end_kind, chain_gF,
                                           chain_gV, fields_)
    except (NotApplicableError, np.linalg.LinAlgError):
        return None
    if not all(np.all(np.isfinite(K)) for K in kernels):
        return None
    out: list = [None] * len(system.parts)
    for (p, inputs, outputs), K in zip(layout, kernels, strict=True):
        sub = system.parts[p]
        # the chain's matrix is M[perm][:, perm] (a series element's C: its first side)
        perm = [a % sub.n_in for a in inputs] if sub.form == "series" else [*inputs, *outputs]
        if perm == list(range(len(perm))):
            out[p] = K
            continue
        inv = np.argsort(perm)
        out[p] = K[:, inv][:, :, inv]
    return out


def assembly_sensitivities(result, objective, method: str = "auto"):
    """Objective value and ``dJ/dM_p`` of every part of a solved assembly.

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
    objective : MeanPower or compatible
        Its ``sources`` give ``(gF, gV)``, each ``(nb, N)`` over the global DOFs.
    method : {"auto", "chain", "reduced", "dense", "sparse"}
        ``"chain"``: a path-shaped assembly solved progressively, by the progressive
        adjoint of the chain it was solved as (:func:`_chain_adjoint`);
        ``"reduced"``: the node multipliers from one batched ``N x N`` solve, the parts'
        rows eliminated (:func:`_node_adjoint`); ``"dense"``: the full ``2N x 2N``
        transposed system batched (:func:`~vibropower.design.adjoint.dense_adjoint`);
        ``"sparse"``: one sparse LU of it per frequency.  ``"auto"``: chain where it
        applies, else reduced up to ``DENSE_LIMIT`` unknowns (``2N``), else sparse.

    Returns
    -------
    value : float
    sensitivities : list of Sensitivity
        One per part, in the system's order (``index`` is the part's index); the kernel
        is with respect to the part's stored matrix (``Y``, ``Z`` or ``C``) and includes
        the dB chain rule.
    """
    from ..solvers.direct import DENSE_LIMIT

    if method == "progressive":
        raise InputError("adjoint='progressive' is for chains; an assembly's adjoint is "
                         "'chain' (a path solved as a chain), 'reduced', 'dense' or "
                         "'sparse' (or 'auto')")
    if not isinstance(method, str) or method not in ("auto", "chain", "reduced", "dense",
                                                      "sparse"):
        raise InputError(
            f"adjoint method must be auto, chain, reduced, dense or sparse, got {method!r}"
        )
    system = result.system
    w = objective.weights(result.omega)
    idx = np.nonzero(w)[0]
    scale = objective.chain_rule(objective.power_value(result))
    value = objective.value(result)
    gF, gV = objective.sources(result, idx)
    g = np.concatenate([gF, gV], axis=1)
    n2 = 2 * system.n_dofs
    blocks = assembly_blocks(system)
    kernels = None
    if method in ("auto", "chain"):
        kernels = _chain_adjoint(result, idx, gF, gV)
        if kernels is None and method == "chain":
            raise NotApplicableError(
                "adjoint='chain' needs a path-shaped assembly solved progressively as a "
                f"chain (this one: method={result.method!r}); use 'auto' or 'reduced'")
    if kernels is None and method == "dense":
        kernels = dense_adjoint(assembly_system(result, idx), g)
    elif kernels is None:
        if method == "reduced" or (method == "auto" and n2 <= DENSE_LIMIT):
            kernels = _node_adjoint(result, idx, g)
        else:
            rows, cols, vals = _coo(system, idx)
            lam = _sparse_adjoint(rows, cols, vals, g)
            x = np.concatenate([result.dof_forces[idx], result.dof_velocities[idx]], axis=1)
            kernels = [outer_kernel(lam[:, r], x[:, c] * s[None, :]) for _, r, c, s in blocks]
    sens = [Sensitivity(p, system.parts[p].name, system.parts[p].form, scale * K, idx)
            for (p, _, _, _), K in zip(blocks, kernels, strict=True)]
    return value, sens
