"""Adjoint sensitivities of a power objective to every substructure matrix, in one solve.

Derivation in ``docs/theory.md`` ("Adjoint sensitivities").  In short: the solved system
is ``A(p) x = b``; a real objective ``J(x)`` has ``dJ = 2 Re(g^H dx)`` with the Wirtinger
derivative ``g = dJ/dconj(x)``, so ``dJ/dp = -2 Re(lambda^H (dA/dp) x)`` with the one
adjoint solve ``A^H lambda = g``.  Every substructure ``s`` enters ``A`` only through its
own equations ``y_row - M_s y_s = 0`` (``M_s`` its mobility, impedance or compliance and
``y_s`` the unknowns it multiplies), hence

    dJ = Re sum_ij K_s,ij dM_s,ij,      K_s = 2 conj(lambda_s) y_s^T,

the *kernel* ``K_s = dJ/dM_s`` of :class:`Sensitivity`, an ``(nb, n, n)`` array per
substructure.  A parameter's derivative is then ``Re sum K_s * dM_s/dp``, from each
model's matrix alone (:func:`gradient`).

Two adjoint solvers are here:

* ``"progressive"``: the adjoint of a chain is again a chain, of the conjugate
  transposed mobilities ``Y_s^H`` with the same kinds of end conditions made
  homogeneous, driven by a force jump ``g_V`` and a velocity jump ``g_F`` at the
  objective's interfaces.  An EMM recursion with an affine term carries the sources;
  frequency-vectorised, one small solve per substructure.
* ``"dense"``: the transposed monolithic system solved densely, batched over frequency.
  It works for any set of substructure equations plus parameter-free constraint rows
  (:class:`MonolithicSystem`), which is how an ``Assembly`` of any topology plugs in
  (:mod:`.assembly_adjoint`, which also has a reduced and a sparse solve of it).
  A chain's is its path system's (:func:`monolithic`): one assembler,
  :func:`~vibropower.solvers.assembly_direct.assemble_system`, for both.

Both only run on the frequencies where the objective has weight.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.errors import InputError, NotApplicableError
from ..solvers.assembly_direct import Unknowns, assemble_nodes, assemble_system
from ..systems.system import System, chain_path, dof_fields, interface_dofs

__all__ = [
    "Sensitivity",
    "MonolithicSystem",
    "chain_sensitivities",
    "assembly_blocks",
    "monolithic",
    "path_monolithic",
    "node_monolithic",
    "dense_adjoint",
    "gradient",
    "evaluate",
    "Evaluation",
    "model_field_derivatives",
]


@dataclass(frozen=True)
class Sensitivity:
    """``dJ/dM`` of one substructure: ``dJ = Re sum(kernel * dM[freq_index])``.

    Attributes
    ----------
    index : int
        0-based position of the substructure in the chain.
    name : str
    form : {"mobility", "impedance", "series"}
        Which matrix ``M`` the kernel is the derivative with respect to (the
        substructure's own stored form).
    kernel : numpy.ndarray
        Complex, shape ``(nb, n, n)`` (units of J per unit of ``M``).
    freq_index : numpy.ndarray
        Indices into the sweep of the ``nb`` frequencies with objective weight.
    """

    index: int
    name: str
    form: str
    kernel: np.ndarray
    freq_index: np.ndarray
    _conj: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Re(K d) = Kr dr - Ki di: a real dot of conj(K) and d viewed as float pairs.  A
        # real einsum, not a BLAS dot: BLAS threads stall on a loaded machine (20 ms
        # instead of 0.04 ms for the raft, measured).
        k = np.ascontiguousarray(np.conj(self.kernel))
        object.__setattr__(self, "_conj", k.view(float).ravel())

    def contract(self, dM: np.ndarray) -> float:
        """``Re sum(kernel * dM)``: the objective's change for a change of the matrix.

        Parameters
        ----------
        dM : numpy.ndarray
            Derivative of the substructure's matrix, ``(nf, n, n)`` (full sweep) or
            ``(nb, n, n)`` (the kept frequencies).

        Returns
        -------
        float
        """
        d = dM if dM.shape[0] == self.kernel.shape[0] else dM[self.freq_index]
        d = np.ascontiguousarray(d, dtype=complex)
        return float(np.einsum("i,i->", self._conj, d.view(float).ravel()))


# -- forward fields -------------------------------------------------------------------------
def _terminal_fields(result, idx):
    """Per substructure ``(f_s, v_s)``: forces applied to it and its terminal velocities."""
    F = [f[idx] for f in result.interface_forces]
    V = [v[idx] for v in result.interface_velocities]
    out = []
    for k in range(len(result.substructures)):
        out.append((np.concatenate([F[k], -F[k + 1]], axis=1),
                    np.concatenate([V[k], V[k + 1]], axis=1)))
    return F, V, out


def outer_kernel(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``K_ij = 2 conj(left_i) right_j`` per frequency, ``(nb, n, m)`` from ``(nb, n)``
    and ``(nb, m)``: a power's derivative with respect to a matrix's entries."""
    return 2.0 * np.conj(left)[:, :, None] * right[:, None, :]


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.shape[-1] == 0:
        return np.zeros(b.shape, dtype=complex)
    return np.linalg.solve(a, b)


def _ch(m: np.ndarray) -> np.ndarray:
    return np.conj(np.swapaxes(m, -1, -2))


# -- progressive adjoint ---------------------------------------------------------------------
def progressive_adjoint(subs, idx, start_kind, end_kind, gF, gV, fields_):
    """Kernels from the adjoint chain (``Y^H``), by an EMM recursion with sources.

    Adjoint interface quantities ``Phi_k`` (force) and ``Psi_k`` (velocity) follow the
    forward sign convention.  At an interior interface ``k`` the adjoint has the jumps
    ``Phi_k+ = Phi_k- + gV_k`` and ``Psi_k- = Psi_k+ + gF_k``; downstream of any
    interface ``Psi = M Phi + c``.
    """
    n = len(subs)
    nb = idx.size
    r = [subs[0].n_in] + [s.n_out for s in subs]
    mats = []
    for s in subs:
        if s.form == "series":
            mats.append(_ch(s.matrix[idx]))
        else:
            mats.append(_ch(s.mobility()[idx]))  # impedance: Y^H = (Z^H)^-1, may raise
    steps: list = [None] * n
    if end_kind == "velocity":
        M = np.zeros((nb, r[n], r[n]), dtype=complex)
        c = gF[n].copy()  # Psi_(n+1) = gF_(n+1)
        last = n
    else:
        s = subs[n - 1]
        if s.form == "series":
            raise NotApplicableError("a series element at a force-prescribed end")
        p = -gV[n]  # Phi_(n+1) prescribed
        m = mats[n - 1]
        ri = r[n - 1]
        M = m[:, :ri, :ri].copy()
        c = -np.einsum("fij,fj->fi", m[:, :ri, ri:], p)
        steps[n - 1] = ("end", p)
        last = n - 1
    for j in range(last - 1, -1, -1):
        if j + 1 < n:  # an interior interface: its sources jump Phi and Psi
            c = c + np.einsum("fij,fj->fi", M, gV[j + 1]) + gF[j + 1]
        s = subs[j]
        if s.form == "series":
            M = mats[j] + M
            steps[j] = ("series",)
            continue
        ri = r[j]
        m = mats[j]
        m11, m12, m21, m22 = m[:, :ri, :ri], m[:, :ri, ri:], m[:, ri:, :ri], m[:, ri:, ri:]
        X = _solve(m22 + M, np.concatenate([m21, c[:, :, None]], axis=2))
        X1, x2 = X[:, :, :ri], X[:, :, ri]
        M = m11 - m12 @ X1
        c = np.einsum("fij,fj->fi", m12, x2)
        steps[j] = ("mobility", X1, x2)
    if start_kind == "force":
        phi = gV[0].copy()
    else:
        phi = _solve(M, (-gF[0] - c)[:, :, None])[:, :, 0]
    kernels = []
    Phi_plus = phi
    for j, s in enumerate(subs):
        f_s, v_s = fields_[j]
        kind = steps[j][0]
        if kind == "mobility":
            _, X1, x2 = steps[j]
            Phi_minus = np.einsum("fij,fj->fi", X1, Phi_plus) - x2
        elif kind == "series":
            Phi_minus = Phi_plus
        else:  # prescribed at the force end
            Phi_minus = steps[j][1]
        phi_s = np.concatenate([Phi_plus, -Phi_minus], axis=1)
        if s.form == "mobility":
            K = outer_kernel(phi_s, f_s)
        elif s.form == "impedance":
            psi_s = np.einsum("fij,fj->fi", mats[j], phi_s)
            K = -outer_kernel(psi_s, v_s)
        else:
            K = outer_kernel(Phi_plus, f_s[:, : s.n_in])
        kernels.append(K)
        if j + 1 < n:
            Phi_plus = Phi_minus + gV[j + 1]
    return kernels


# -- dense (monolithic) adjoint --------------------------------------------------------------
@dataclass
class MonolithicSystem:
    """``A x = b`` of substructure equations and constraint rows, at ``nb`` frequencies.

    The generic form the dense adjoint works on.  Each substructure contributes rows
    ``y_row - M_s y_s = 0``; everything else (continuity, equilibrium, boundary rows) is
    free of parameters.  An assembly of any topology (unknowns ``f`` and ``v`` per
    substructure DOF plus its constraint rows) provides the same three things.

    Attributes
    ----------
    A : numpy.ndarray
        ``(nb, N, N)`` complex.
    x : numpy.ndarray
        The forward solution, ``(nb, N)``, or (a system in node unknowns,
        :func:`path_monolithic`) the forward ``[f, v]`` at every DOF, which the blocks
        read.
    blocks : list of (int, numpy.ndarray, numpy.ndarray, numpy.ndarray)
        Per substructure ``(index, rows, cols, signs)``: the rows holding ``-M_s`` and
        the values ``y_s = signs * x[cols]`` that ``M_s`` multiplies.
    """

    A: np.ndarray
    x: np.ndarray
    blocks: list = field(default_factory=list)


def assembly_blocks(system) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Per part ``(index, rows, cols, signs)`` of its ``-M_p`` block in ``assemble_system``.

    The row order is that of :func:`~vibropower.solvers.assembly_direct.assemble_system`
    (parts in order, each in its own form); ``M_p`` multiplies ``x[cols]``: the part's
    forces (mobility, and a series element's ``f_in``) or velocities (impedance).

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated assembly (``Assembly.system()``) or chain (``path_system``).
    """
    N = system.n_dofs
    blocks = []
    row = 0
    for p, (sub, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
        n = sub.n_terminals
        if sub.form == "series":
            r = sub.n_in
            row += r  # f_in + f_out = 0: no parameter
            blocks.append((p, np.arange(row, row + r), np.arange(off, off + r), np.ones(r)))
            row += r
        elif sub.form == "mobility":
            blocks.append((p, np.arange(row, row + n), np.arange(off, off + n), np.ones(n)))
            row += n
        else:
            blocks.append((p, np.arange(row, row + n), N + np.arange(off, off + n),
                           np.ones(n)))
            row += n
    return blocks


def monolithic(system, idx: np.ndarray, f: np.ndarray, v: np.ndarray) -> MonolithicSystem:
    """The dense monolithic system of ``system`` on the frequencies ``idx``, with the
    forward solution: unknowns ``x = [f, v]`` per DOF, rows those of
    :func:`~vibropower.solvers.assembly_direct.assemble_system` (the one assembler).

    Parameters
    ----------
    system : vibropower.systems.system.System
        An assembly's or a chain's (``path_system``) evaluated system.
    idx : numpy.ndarray
        Sweep indices, ``(nb,)``.
    f, v : numpy.ndarray
        The forces applied to the parts and the velocities at every DOF on ``idx``,
        ``(nb, N)`` each.

    Returns
    -------
    MonolithicSystem
        ``A`` ``(nb, 2N, 2N)``, ``x`` ``(nb, 2N)``, one block per part.
    """
    (rows, cols, vals), _ = assemble_system(system)
    n2 = 2 * system.n_dofs
    A = np.zeros((idx.size, n2 * n2), dtype=complex)
    np.add.at(A.T, rows * n2 + cols, vals[idx].T)  # duplicates add, as in the forward solve
    return MonolithicSystem(A.reshape(idx.size, n2, n2), np.concatenate([f, v], axis=1),
                            assembly_blocks(system))


def node_monolithic(system, f: np.ndarray, v: np.ndarray
                    ) -> tuple[MonolithicSystem, Unknowns]:
    """The dense direct system of ``system`` in node unknowns
    (:func:`~vibropower.solvers.assembly_direct.assemble_nodes`: one unknown per DOF,
    the size of the reduced system, the parts' own rows), each part in its own rows (no
    rigid rewrite: the kernels are with respect to each part's own matrix).  ``x`` of the
    returned system is the forward ``[f, v]`` at every DOF, which the blocks read;
    ``Unknowns`` maps the node unknowns to it (:meth:`Unknowns.pull` for a gradient).

    Parameters
    ----------
    system : vibropower.systems.system.System
        An assembly's or a chain's evaluated system, on the ``nb`` frequencies wanted.
    f, v : numpy.ndarray
        The forward forces applied to the parts and velocities at every DOF, ``(nb, N)``.
    """
    (rows, cols, vals), _, unknowns = assemble_nodes(system, stiff={})
    N = system.n_dofs
    nb = f.shape[0]
    A = np.zeros((nb, N * N), dtype=complex)
    np.add.at(A.T, rows * N + cols, vals.T)  # duplicates add, as in the forward solve
    ms = MonolithicSystem(A.reshape(nb, N, N), np.concatenate([f, v], axis=1),
                          assembly_blocks(system))
    return ms, unknowns


def path_monolithic(result, idx: np.ndarray) -> tuple[MonolithicSystem, System, Unknowns]:
    """A solved chain's :func:`node_monolithic` on the frequencies ``idx``, of its path
    system (whose node unknowns are its ``F_k``, ``V_k``): ``(system, path, unknowns)``.

    Parameters
    ----------
    result : vibropower.Result
        A solved chain (all fields kept).
    idx : numpy.ndarray
        Sweep indices, ``(nb,)``.
    """
    system = chain_path(result, idx)
    f, v = dof_fields(system, [F[idx] for F in result.interface_forces],
                      [V[idx] for V in result.interface_velocities])
    ms, unknowns = node_monolithic(system, f, v)
    return ms, system, unknowns


def _dense_chain_adjoint(result, idx, gF, gV) -> list[np.ndarray]:
    """The chain's kernels by :func:`dense_adjoint` on its path system in node unknowns:
    the gradient with respect to ``F_k``, ``V_k`` put on the DOFs of interface ``k``,
    then onto the unknowns."""
    ms, system, unknowns = path_monolithic(result, idx)
    N = system.n_dofs
    g_f = np.zeros((idx.size, N), dtype=complex)
    g_v = np.zeros((idx.size, N), dtype=complex)
    for k, (dofs, sign) in enumerate(interface_dofs(system)):
        g_f[:, dofs] += sign * gF[k]
        g_v[:, dofs] += gV[k]
    return dense_adjoint(ms, unknowns.pull(g_f, g_v))


def dense_adjoint(system: MonolithicSystem, g: np.ndarray) -> list[np.ndarray]:
    """Kernels ``K_s = 2 conj(lambda_s) y_s^T`` from one batched solve ``A^H lambda = g``.

    The matrix is equilibrated first (rows, then columns, to unit max-norm), as the direct
    solver does: with ``A' = Dr A Dc``, ``A'^H (Dr^-1 lambda) = Dc g``.

    Parameters
    ----------
    system : MonolithicSystem
    g : numpy.ndarray
        ``dJ/dconj(x)``, shape ``(nb, N)``.

    Returns
    -------
    list of numpy.ndarray
        One kernel per block, in the order of ``system.blocks``.
    """
    A = system.A
    tiny = np.finfo(float).tiny
    dr = 1.0 / np.maximum(np.abs(A).max(axis=2), tiny)
    As = A * dr[:, :, None]
    dc = 1.0 / np.maximum(np.abs(As).max(axis=1), tiny)
    As = As * dc[:, None, :]
    nu = np.linalg.solve(_ch(As), (dc * g)[:, :, None])[:, :, 0]
    lam = dr * nu
    out = []
    for _, rows, cols, signs in system.blocks:
        out.append(outer_kernel(lam[:, rows], system.x[:, cols] * signs[None, :]))
    return out


# -- entry points -----------------------------------------------------------------------------
def chain_sensitivities(result, objective, method: str = "auto"):
    """Objective value and ``dJ/dM_s`` of every substructure of a solved chain.

    Parameters
    ----------
    result : vibropower.Result
        A solved chain (its ``substructures`` are used).
    objective : MeanPower or compatible
        Provides ``weights``, ``power_value``, ``sources``, ``chain_rule``.
    method : {"auto", "progressive", "dense"}
        Adjoint solver; ``"auto"`` runs the progressive one and falls back to the dense
        one where it does not apply (a series element at a force end, a singular start).

    Returns
    -------
    value : float
        The objective (W, or dB).
    sensitivities : list of Sensitivity
        One per substructure; kernels already include the dB chain rule.
    """
    if not isinstance(method, str) or method not in ("auto", "progressive", "dense"):
        raise InputError(f"adjoint method must be auto, progressive or dense, got {method!r}")
    subs = result.substructures
    if not subs:
        raise InputError("the result carries no substructures: solve a Chain")
    w = objective.weights(result.omega)
    idx = np.nonzero(w)[0]
    jw = objective.power_value(result)
    scale = objective.chain_rule(jw)
    value = objective.value(result)
    gF, gV = objective.sources(result, idx)
    start_kind = "force" if result.case in (1, 3) else "velocity"
    end_kind = "velocity" if result.case in (1, 2) else "force"
    kernels = None
    if method in ("auto", "progressive"):
        try:
            _, _, fields_ = _terminal_fields(result, idx)
            with np.errstate(all="ignore"):
                kernels = progressive_adjoint(subs, idx, start_kind, end_kind, gF, gV, fields_)
            if not all(np.all(np.isfinite(k)) for k in kernels):
                raise NotApplicableError("non-finite adjoint")
        except (NotApplicableError, np.linalg.LinAlgError):
            if method == "progressive":
                raise
            kernels = None
    if kernels is None:
        kernels = _dense_chain_adjoint(result, idx, gF, gV)
    sens = [Sensitivity(k, s.name, s.form, scale * K, idx)
            for k, (s, K) in enumerate(zip(subs, kernels, strict=True))]
    return value, sens


@dataclass(frozen=True)
class Evaluation:
    """One objective evaluation with its gradient.

    Attributes
    ----------
    value : float
    grad : dict of str to float
    result : vibropower.Result or vibropower.systems.assembly_result.AssemblyResult
        The forward solve at ``x``.
    timings : dict of str to float
        Seconds spent in ``"build"``, ``"solve"``, ``"adjoint"`` and ``"models"`` (the
        model-only evaluations of the finite-difference derivatives) and
        ``"contract"``.
    """

    value: float
    grad: dict
    result: object
    timings: dict


def _parts(model) -> tuple:
    """The evaluated substructures of a built model: a Chain's, or an Assembly's parts."""
    return _evaluated(model)[0]


def _evaluated(model) -> tuple:
    """``(parts, omega, sources)`` of a built model: what the solve takes from it.

    ``sources`` are an assembly's nodes with a force or a prescribed velocity, ``(dofs,
    force, velocity)`` each; a chain's boundary values are the solve's keywords, so it
    has none here."""
    from ..systems.assembly import Assembly

    if isinstance(model, Assembly):
        system = model.system()
        return system.parts, system.omega, _sources(system)
    return tuple(model.substructures), np.asarray(model.omega), ()


def _sources(system) -> tuple:
    return tuple((n.dofs, n.force, n.velocity) for n in system.nodes
                 if n.force is not None or n.velocity is not None)


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=1e-12, atol=0))


def _check_unchanged(name, value, x0, base, other) -> None:
    """Refuse a build whose grid, parts or sources moved with parameter ``name``: the
    gradient differences the parts' matrices only (one line, naming what changed)."""
    parts, omega, sources = base
    o_parts, o_omega, o_sources = other
    where = f"parameter {name!r}: build(x) at {name} = {value:.10g}"
    at_x = f"at {name} = {x0:.10g}"
    tail = "only the parts' matrices may depend on the parameters"
    if not _same(o_omega, omega):
        raise InputError(f"{where} has a different frequency grid from build(x) {at_x}: "
                         f"{tail}")
    if [p.name for p in o_parts] != [p.name for p in parts]:
        raise InputError(f"{where} has other parts ({', '.join(p.name for p in o_parts)}) "
                         f"than {at_x}: {tail}")
    if len(o_sources) != len(sources) or any(
            a[0] != b[0] or not _same(a[1], b[1]) or not _same(a[2], b[2])
            for a, b in zip(o_sources, sources, strict=True)):
        raise InputError(f"{where} has other forces or prescribed velocities than {at_x}: "
                         f"{tail}")


def _model_derivative(build, x, name, h, base, idx, step: float = 1e-6) -> dict:
    """``{k: dM_k/dx_name}`` on the frequencies ``idx`` from the models alone.

    ``base`` is what :func:`_evaluated` gives for ``build(x)`` (or, as before, its
    substructures alone, or the chain).  Central differences; where ``x - h`` is outside
    what the model accepts (a loss factor or a mass at 0), the one-sided second-order
    difference ``(-3 M(x) + 4 M(x + h) - M(x + 2h)) / 2h``.  Every build must have the
    base's grid, parts and sources, and each part's matrix must vary smoothly over the
    stencil (a second difference small against the first): a build that is random or
    changes between calls is refused rather than differenced.
    """
    def at(value):
        xs = dict(x)
        xs[name] = value
        ev = _evaluated(build(xs))
        if full:
            _check_unchanged(name, value, x[name], base, ev)
        return ev[0]

    if hasattr(base, "substructures"):  # a Chain, as before
        base = _evaluated(base)
    full = isinstance(base, tuple) and len(base) == 3 and isinstance(base[0], tuple)
    parts = base[0] if full else base
    try:
        lo = at(x[name] - h)
        hi = at(x[name] + h)
        stencil: tuple[tuple[Any, float], ...] = ((hi, 1.0), (lo, -1.0))
        second = ((hi, 1.0), (parts, -2.0), (lo, 1.0))
    except InputError as exc:
        if str(exc).startswith(f"parameter {name!r}: build(x)"):
            raise
        hi = at(x[name] + h)
        hi2 = at(x[name] + 2 * h)
        stencil = ((parts, -3.0), (hi, 4.0), (hi2, -1.0))
        second = ((parts, 1.0), (hi, -2.0), (hi2, 1.0))
    out = {}
    eps = np.finfo(float).eps
    for k, s in enumerate(parts):
        for other, _ in stencil:
            o = other[k]
            if o.form != s.form or o.matrix.shape != s.matrix.shape:
                raise InputError(
                    f"parameter {name!r} changes the form or size of substructure "
                    f"{s.name!r} within {h:g} of {x[name]:g}: give it an analytic derivative"
                )
        if all(other[k].matrix is s.matrix for other, _ in stencil):
            continue  # the model shares its matrix: unchanged
        d = sum(c * other[k].matrix[idx] for other, c in stencil) / (2.0 * h)
        # smooth in x: the second difference is O(h) of the first; noise makes it O(1)
        d1 = 2.0 * h * float(np.max(np.abs(d), initial=0.0))
        d2 = float(np.max(np.abs(sum(c * other[k].matrix[idx] for other, c in second)),
                          initial=0.0))
        floor = 64 * eps * max(float(np.max(np.abs(o[k].matrix[idx]), initial=0.0))
                               for o, _ in second)
        if d2 > max(0.1, 10.0 * step) * d1 + floor:
            raise InputError(
                f"parameter {name!r}: substructure {s.name!r} is not a smooth function of "
                f"it between build(x) calls at {name} = {x[name]:.6g} (second difference "
                f"{d2 / max(d1, floor):.2g} of the first over a step of {h:g}): a build "
                "with random noise or state gives no derivative (or the step is too "
                "coarse there)"
            )
        out[k] = d
    return out


def _whole_grid(model) -> bool:
    """A model whose matrix at one frequency depends on the whole sweep (a plate picking
    its modes from the top frequency): its derivatives are taken on the whole grid."""
    from ..core.substructure import Substructure
    from ..models import Group, Plate

    if isinstance(model, Plate):
        return model.n_modes is None
    if isinstance(model, Group):  # a data part lives on the whole grid only
        return any(isinstance(p, Substructure) or _whole_grid(p) for p in model.parts)
    return False


def model_field_derivatives(models, fields: Mapping, omega: np.ndarray,
                            freq_index: np.ndarray) -> dict:
    """``{name: {part: dM (nb, n, n)}}`` from the models' own analytic derivatives.

    Parameters
    ----------
    models : sequence
        What each part was given as (``Chain.models``, ``Assembly.models``): a model
        with ``derivatives(omega, params)``, or a Substructure (no derivatives).
    fields : mapping of str to list of (int, str, float)
        Per design parameter the model fields it moves: ``(part index, the model's
        parameter name, d field / d parameter)``.
    omega : numpy.ndarray
        The sweep, rad/s, ``(nf,)``.
    freq_index : numpy.ndarray
        The frequencies the adjoint kept, ``(nb,)``.

    Returns
    -------
    dict
        Only the parameters every field of which its model differentiates; the others
        are left to the difference of the models.
    """
    usable: dict[str, list] = {}
    for name, entries in fields.items():
        ok = bool(entries)
        for k, key, _ in entries:
            m = models[k] if 0 <= k < len(models) else None
            names = getattr(m, "parameter_names", None)
            if m is None or names is None or not callable(getattr(m, "derivatives", None)) \
                    or key not in names():
                ok = False
                break
        if ok:
            usable[name] = entries
    per_part: dict[int, set] = {}
    for entries in usable.values():
        for k, key, _ in entries:
            per_part.setdefault(k, set()).add(key)
    idx = np.asarray(freq_index)
    dm: dict[int, dict] = {}
    for k, keys in per_part.items():
        m = models[k]
        if _whole_grid(m):
            dm[k] = {key: d[idx] for key, d in m.derivatives(omega, sorted(keys)).items()}
        else:
            dm[k] = m.derivatives(omega[idx], sorted(keys))
    out: dict = {}
    for name, entries in usable.items():
        per: dict = {}
        for k, key, coef in entries:
            term = coef * dm[k][key]
            per[k] = term if k not in per else per[k] + term
        out[name] = per
    return out


#: What :func:`gradient` calls on an objective (:class:`~.objectives.MeanPower`'s protocol).
_OBJECTIVE_METHODS = ("weights", "power_value", "value", "chain_rule", "sources")


def check_objective(objective) -> None:
    """Refuse what is not an objective (a string, a number) in one line."""
    if _composite(objective):
        return
    missing = [m for m in _OBJECTIVE_METHODS if not callable(getattr(objective, m, None))]
    if missing:
        shown = repr(objective) if isinstance(objective, (str, int, float)) else ""
        raise InputError(
            "objective must be a vibropower.design.MeanPower (or an object with "
            f"{', '.join(_OBJECTIVE_METHODS)}), got {type(objective).__name__} {shown}".rstrip()
        )


def _composite(objective) -> bool:
    """An objective that evaluates itself from ``evaluate`` (:class:`Robust`, ...)."""
    return callable(getattr(objective, "evaluate", None)) and not isinstance(objective, type)


def check_parameters(x, what: str = "x") -> dict:
    """``x`` as a dict of floats, or a one-line error: not a mapping, a value not a
    finite number."""
    if not isinstance(x, Mapping):
        raise InputError(f"{what} must be a mapping of parameter names to numbers (e.g. "
                         f"{{'k': 1e4}}), got {type(x).__name__}")
    out = {}
    for k, v in x.items():
        f = None
        if not isinstance(v, (bool, np.bool_, str, bytes)) and np.ndim(v) == 0 \
                and not np.iscomplexobj(v):
            try:
                f = float(v)
            except (TypeError, ValueError):
                f = None
        if f is None or not np.isfinite(f):
            raise InputError(f"{what}[{k!r}] must be a finite number, got {v!r}")
        out[k] = f
    return out


def evaluate(
    build: Callable[[Mapping[str, float]], object],
    x: Mapping[str, float],
    objective,
    *,
    step: float = 1e-6,
    adjoint: str = "auto",
    **solve_kw,
) -> Evaluation:
    """Objective, its gradient and the forward result at ``x``; see :func:`gradient`.

    Parameters
    ----------
    build, x, objective, step, adjoint, **solve_kw
        As :func:`gradient`.

    Returns
    -------
    Evaluation
        The value, the gradient, the forward result and the time each stage took.
    """
    from ..systems.assembly import Assembly

    if isinstance(step, bool) or not isinstance(step, (int, float, np.floating,
                                                       np.integer)) or not step > 0 \
            or not np.isfinite(step):
        raise InputError(f"step must be a finite number > 0 (the relative step of the "
                         f"models' difference), got {step!r}")
    step = float(step)
    x = check_parameters(x)
    check_objective(objective)
    if _composite(objective):  # Robust, WorstCase: built on evaluations of their own
        return objective.evaluate(build, x, step=step, adjoint=adjoint, **solve_kw)
    if not callable(build):
        raise InputError(f"build must be a callable build(x) returning a Chain or an "
                         f"Assembly, got {type(build).__name__}")
    t0 = time.perf_counter()
    chain: Any = build(x)  # duck-typed: checked just below
    is_assembly = isinstance(chain, Assembly)
    if not is_assembly and not (hasattr(chain, "substructures") and hasattr(chain, "solve")):
        raise InputError("build(x) must return a vibropower.Chain or a vibropower.Assembly, "
                         f"got {type(chain).__name__}")
    t1 = time.perf_counter()
    result = chain.solve(**solve_kw)
    t2 = time.perf_counter()
    if is_assembly:
        from .assembly_adjoint import assembly_sensitivities

        value, sens = assembly_sensitivities(result, objective, adjoint)
        # what was solved, in the system's order
        base = (result.system.parts, result.system.omega, _sources(result.system))
    else:
        value, sens = chain_sensitivities(result, objective, adjoint)
        base = (tuple(chain.substructures), np.asarray(chain.omega), ())
    t3 = time.perf_counter()
    analytic = {}
    hook = getattr(build, "matrix_derivatives", None)
    if hook is not None:
        analytic = hook(x, chain, sens[0].freq_index)
    t_models = 0.0
    fields = getattr(build, "model_parameters", None)
    if fields is not None:
        tm = time.perf_counter()
        wanted = {n: e for n, e in fields(x).items() if n in x and n not in analytic}
        grid = np.asarray(result.system.omega if is_assembly else chain.omega)
        analytic.update(model_field_derivatives(chain.models, wanted, grid,
                                                sens[0].freq_index))
        t_models += time.perf_counter() - tm
    grad: dict[str, float] = {}
    t_contract = 0.0
    for name in x:
        if name in analytic:
            tc = time.perf_counter()
            grad[name] = float(sum(sens[k].contract(dM) for k, dM in analytic[name].items()))
            t_contract += time.perf_counter() - tc
            continue
        h = step * max(abs(x[name]), 1e-3)
        tm = time.perf_counter()
        i = sens[0].freq_index
        if i.size and i[-1] - i[0] + 1 == i.size:  # a band: a slice, no gather copy
            i = slice(int(i[0]), int(i[-1]) + 1)
        dms = _model_derivative(build, x, name, h, base, i, step)
        t_models += time.perf_counter() - tm
        tc = time.perf_counter()
        grad[name] = float(sum(sens[k].contract(dM) for k, dM in dms.items()))
        t_contract += time.perf_counter() - tc
    timings = {"build": t1 - t0, "solve": t2 - t1, "adjoint": t3 - t2,
               "models": t_models, "contract": t_contract}
    return Evaluation(value, grad, result, timings)


def gradient(
    build: Callable[[Mapping[str, float]], object],
    x: Mapping[str, float],
    objective,
    *,
    step: float = 1e-6,
    adjoint: str = "auto",
    **solve_kw,
) -> tuple[float, dict]:
    """Objective and its gradient with respect to every named parameter, by one adjoint.

    Parameters
    ----------
    build : callable
        ``build(x)`` returns a :class:`~vibropower.Chain` or a :class:`~vibropower.Assembly`
        for the parameters ``x`` (the same topology and sources for every ``x``: only the
        parts' matrices may depend on it).  It is called once for the solve and, for each
        parameter without an analytic derivative, twice more to difference the *models'
        matrices only* (no solve; for an assembly, ``Assembly.system()`` evaluates them).
        If it has a ``matrix_derivatives(x, model, freq_index)`` attribute returning
        ``{name: {substructure index: dM (nb, n, n)}}``, those parameters use it (an
        assembly's substructure index is the part's position in the order added).  If
        it has a ``model_parameters(x)`` attribute returning ``{name: [(part index,
        field, coefficient), ...]}`` (the model fields a parameter moves, each by
        ``coefficient`` per unit of it, e.g. ``[(2, "outputs[0]", 1.0)]``), those
        parameters use the models' own analytic ``derivatives`` (no rebuild).
    x : mapping of str to float
        Parameter values (any units; the gradient is per unit of each).
    objective : MeanPower or compatible
    step : float
        Relative step of the central model difference, ``h = step * max(|x|, 1e-3)``.
    adjoint : {"auto", "progressive", "chain", "reduced", "dense", "sparse"}
        Adjoint solver: for a chain see :func:`chain_sensitivities`; for an assembly
        (one solve of its transposed monolithic system) ``"chain"`` (a path solved as a
        chain: that chain's progressive adjoint), ``"reduced"`` (the node rows, batched),
        ``"dense"`` (batched), ``"sparse"`` (one sparse LU per frequency) or ``"auto"``
        (chain where it applies, else reduced up to ``DENSE_LIMIT`` unknowns), see
        :func:`~vibropower.design.assembly_adjoint.assembly_sensitivities`.
    **solve_kw
        Passed to :meth:`vibropower.Chain.solve` (boundary values, method, ...) or
        :meth:`vibropower.Assembly.solve` (``method``, ``backend``, ``check``).

    Returns
    -------
    value : float
        The objective at ``x``.
    grad : dict of str to float
        ``d objective / d x_name``.

    Examples
    --------
    The mean power into the grounded spring under a two-stage isolator, and its
    derivative with respect to the upper stiffness (N/m), checked by a central
    difference of two solves:

    >>> import vibropower as vp
    >>> from vibropower.design import MeanPower, gradient
    >>> w = vp.log_sweep(1.0, 1000.0, 60)
    >>> def build(x):
    ...     return vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(x["k"], 0.1, ports=2),
    ...                      vp.Mass(5.0, ports=2), vp.Spring(1e5, 0.1, ports=1)], omega=w)
    >>> objective = MeanPower(4)  # the power into substructure 4, W, mean over the sweep
    >>> value, grad = gradient(build, {"k": 1e4}, objective, force_in=1.0, velocity_out=[])
    >>> def mean(k):
    ...     return objective.value(build({"k": k}).solve(force_in=1.0, velocity_out=[]))
    >>> fd = (mean(1e4 + 1.0) - mean(1e4 - 1.0)) / 2.0
    >>> bool(abs(grad["k"] - fd) < 1e-5 * abs(fd)), bool(abs(value - mean(1e4)) < 1e-15)
    (True, True)
    """
    ev = evaluate(build, x, objective, step=step, adjoint=adjoint, **solve_kw)
    return ev.value, ev.grad
