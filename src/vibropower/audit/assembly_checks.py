"""The audit of an assembly result: power balance per part and overall, passivity, rcond.

As for chains (:mod:`vibropower.audit.checks`), each part's absorbed power is computed twice:
from its own matrix and the solved forces (velocities), and from the power through its
DOFs; and what the sources deliver must equal the sum of what the parts absorb.  A
residual is relative to ``1/2 |f| |v|`` of the part, floored at ``1e-12`` of the whole
assembly's so that a part carrying (almost) nothing is not flagged for round-off.
"""

from __future__ import annotations

import numpy as np

from ..core import providers
from ..core.tolerances import POWER_TOL
from ..solvers import backends
from ..solvers.settings import OPTIONS
from .checks import (
    CheckReport,
    balance_message,
    freq_list,
    near_singular,
    non_finite_message,
    overflow_message,
    own_power,
    passivity_message,
    percent,
)
from .refinement import refine

__all__ = ["check_assembly"]

#: A part's scale is floored at this fraction of the whole assembly's.
SCALE_FLOOR = 1e-12


def _segment_norms(x: np.ndarray, offsets: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """2-norm of each part's block of DOFs, ``(nf, n_parts)``, without overflow."""
    mag = np.abs(x)
    m = np.max(mag, axis=1, initial=0.0)
    safe = np.where(m > 0, m, 1.0)[:, None]
    out = np.zeros((x.shape[0], sizes.size))
    some = sizes > 0
    if x.shape[1]:
        out[:, some] = np.sqrt(np.add.reduceat((mag / safe) ** 2, offsets[some], axis=1))
    return out * safe


def _joint_members(system):
    """Coupling joints: members in one array, each joint's size, start and first DOF, and
    the external force on each ``(nf, n_joints)``; None if there are none."""
    joints = [k for k, node in enumerate(system.nodes)
              if len(node.dofs) > 1 and node.velocity is None]
    if not joints:
        return None
    firsts = np.array([system.nodes[k].dofs[0] for k in joints])
    sizes = [len(system.nodes[k].dofs) for k in joints]  # not an array per joint
    order = np.array([g for k in joints for g in system.nodes[k].dofs])
    starts = np.cumsum([0] + sizes[:-1])
    ext = np.zeros((system.omega.size, len(joints)), dtype=complex)
    for c, k in enumerate(joints):
        if system.nodes[k].force is not None:
            ext[:, c] = system.nodes[k].force
    return firsts, sizes, order, starts, ext


def _joint_residuals(result, jm):
    """Per frequency, the worst velocity and force residual over the joints (numpy)."""
    F, V = result.dof_forces, result.dof_velocities
    firsts, sizes, order, starts, ext = jm
    owner = np.repeat(np.arange(firsts.size), sizes)
    vmax = np.max(np.abs(V), axis=1, initial=0.0)
    tiny = np.finfo(float).tiny
    dv = np.abs(V[:, order] - V[:, firsts[owner]])
    vscale = np.maximum(np.abs(V[:, firsts[owner]]), SCALE_FLOOR * vmax[:, None])
    v_res = np.max(dv / np.maximum(vscale, tiny), axis=1)
    fsum = np.add.reduceat(F[:, order], starts, axis=1)
    fabs = np.add.reduceat(np.abs(F[:, order]), starts, axis=1) + np.abs(ext)
    fmax = np.max(fabs, axis=1, initial=0.0)
    f_res = np.max(np.abs(fsum - ext) / np.maximum(
        np.maximum(fabs, SCALE_FLOOR * fmax[:, None]), tiny), axis=1)
    return v_res, f_res


def _joints(omega, v_res, f_res, finite, tol: float, msgs: list[str]) -> None:
    """Each joint's conditions: equal velocities, forces summing to its external force."""
    worst = np.where(finite, np.maximum(v_res, f_res), np.inf)
    bad = worst > tol
    if np.any(bad):
        msgs.append(
            f"joint conditions do not hold (equal velocities, forces summing to the external "
            f"force; worst residual {np.max(worst):.2g}) at {freq_list(omega, bad)}"
        )


#: A progressive (tree) result whose rcond falls below this at a frequency is re-checked
#: there by one step of iterative refinement with the pivoting direct solve: the tree
#: eliminates without pivoting across parts, so cancellation can cost it digits that
#: the balance does not show; the correction estimates what it lost.
REFINE_RCOND = 1e-6
#: At most this many frequencies are refined, the worst rcond first.
REFINE_MAX = 64


def lost_digits(result, finite: np.ndarray) -> np.ndarray | None:
    """The estimated relative error of each frequency's worst DOF power, ``(nf,)``, where a
    progressive result's rcond is below :data:`REFINE_RCOND` (zero elsewhere), or None
    when nothing is refined.

    One step of iterative refinement (:func:`.refinement.refine`, the chain audit's
    too: the residual of the direct solver's system at the result's forces and
    velocities in extended precision, the correction by the direct solve), and the
    change of every DOF power it makes, relative to that power (floored at
    :data:`SCALE_FLOOR` of the assembly's scale, as the balance is).

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
        The solved assembly.
    finite : numpy.ndarray
        ``(nf,)``: the frequencies whose forces and velocities are finite.
    """
    rc = result.rcond
    if result.method != "progressive" or rc is None:
        return None
    idx = np.flatnonzero(finite & (rc < REFINE_RCOND))
    if not idx.size:
        return None
    idx = np.sort(idx[np.argsort(rc[idx], kind="stable")[:REFINE_MAX]])
    system = result.system.frequency_slice(idx)
    N = system.n_dofs
    f, v = result.dof_forces[idx], result.dof_velocities[idx]
    f1, v1 = refine(system, f, v)
    p0 = 0.5 * np.real(np.conj(f) * v)
    with np.errstate(invalid="ignore"):
        p1 = 0.5 * np.real(np.conj(f1) * v1)
    scale = 0.5 * np.abs(f) * np.abs(v)
    floor = np.maximum(SCALE_FLOOR * np.sum(scale, axis=1), np.finfo(float).tiny)
    err = np.zeros(result.omega.size)
    with np.errstate(invalid="ignore"):
        rel = np.abs(p1 - p0) / np.maximum(np.abs(p1), floor[:, None])
    # exactly singular there: no estimate (the rcond says so already)
    rel[~np.all(np.isfinite(f1) & np.isfinite(v1), axis=1)] = 0.0
    err[idx] = np.max(rel, axis=1) if N else 0.0
    return err


def _solved_by(result):
    """The registered backend that solved ``result``, or None."""
    return backends.get(result.backend) if result.backend in backends.names() else None


def _compiled_passes(result, jm):
    """``scales``, ``through`` and the joint residuals in one compiled pass (the formulas
    of the numpy code above), on the backend that solved ``result``; None where it has
    none (the numpy passes then run)."""
    solved = _solved_by(result)
    small = None if solved is None else solved.small()
    chain = None if solved is None else solved.chain()
    if small is None or chain is None or not hasattr(small, "audit_batch"):
        return None
    audit_batch, run_all, split = small.audit_batch, chain.run_all, chain.split
    system = result.system
    nf = result.omega.size
    n = len(system.parts)
    offs = np.asarray(system.offsets, dtype=np.int64)
    sizes = np.array([p.n_terminals for p in system.parts], dtype=np.int64)
    if jm is None:
        order = starts = firsts = np.zeros(0, np.int64)
        ext = np.zeros((nf, 0), complex)
    else:
        firsts, _, order, starts, ext = jm
        starts = np.append(starts, order.size)
    scales, through = np.empty((nf, n)), np.empty((nf, n))
    v_res, f_res = np.zeros(nf), np.zeros(nf)
    F, V = np.ascontiguousarray(result.dof_forces), np.ascontiguousarray(result.dof_velocities)
    ext = np.ascontiguousarray(ext)
    idx = (offs, sizes, np.asarray(order, np.int64), np.asarray(starts, np.int64),
           np.asarray(firsts, np.int64))
    # every frequency on its own: OPTIONS["workers"] threads on disjoint ranges (the
    # kernel releases the GIL), the same numbers as one pass
    # the first call compiles (or loads) the kernel: on this thread alone
    ranges = split(nf, OPTIONS["workers"]) if getattr(audit_batch, "signatures", None) \
        else [(0, nf)]
    plain = np.zeros(nf, dtype=np.bool_)
    run_all(audit_batch, [((F[a:b], V[a:b], *idx, ext[a:b], SCALE_FLOOR, scales[a:b],
                            through[a:b], v_res[a:b], f_res[a:b], plain[a:b]), {})
                          for a, b in ranges])
    return scales, through, v_res, f_res, plain


def check_assembly(result, balance_tol: float, rcond_tol: float) -> CheckReport:
    """Check an :class:`~vibropower.systems.assembly_result.AssemblyResult`; see the module.

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
        The solved assembly.
    balance_tol : float
        Largest power-balance (and joint-condition) residual accepted, relative to the
        scale of the part, joint or assembly.
    rcond_tol : float
        Reciprocal condition estimate below which a solve is reported as near-singular.

    Returns
    -------
    vibropower.audit.checks.CheckReport
    """
    system = result.system
    omega = result.omega
    nf, n = omega.size, len(system.parts)
    absorbed = np.zeros((nf, n))
    msgs: list[str] = []
    F, V = result.dof_forces, result.dof_velocities
    offsets = np.asarray(system.offsets, dtype=int)
    sizes = np.array([p.n_terminals for p in system.parts], dtype=int)
    jm = _joint_members(system)
    own = getattr(result, "own_power", None)
    fast = None
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if own is not None:
            # a result of the compiled tree kernel: the same quantities, compiled; its
            # own-matrix power 1/2 Re(f^H Y f) formed where the kernel computed Y f
            solved = _solved_by(result)
            try:
                fast = _compiled_passes(result, jm)
            except getattr(None if solved is None else solved.chain(), "BUILD_ERRORS", ()):
                fast = None  # cannot be built here: the numpy passes below
    # finite at the compiled pass's plain frequencies (its sums of squares were): only
    # the other rows are read here
    rows = slice(None) if fast is None else np.flatnonzero(~fast[4])
    finite = np.ones(nf, dtype=bool)
    finite[rows] = np.all(np.isfinite(F[rows]), axis=1) & np.all(np.isfinite(V[rows]), axis=1)
    if not np.all(finite):
        msgs.append(non_finite_message(omega, ~finite))
    with np.errstate(over="ignore", invalid="ignore"):
        # the compiled pass's sums are of the same products (IEEE): finite there, every
        # DOF power and part sum is finite, so the per-DOF pass runs only where they are
        # not (it cost a fifth of the audit)
        over = finite if fast is None or not np.all(np.isfinite(fast[1])) else None
        if over is not None:
            over = over & ~np.all(np.isfinite(result.power_through()), axis=1)
    if over is not None and np.any(over):
        msgs.append(overflow_message(omega, over))
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        if fast is not None:
            scales, through, v_res, f_res, _ = fast
            absorbed[:] = own
        else:
            scales = 0.5 * _segment_norms(F, offsets, sizes) * _segment_norms(V, offsets, sizes)
            through = result.power_through()  # the DOFs' sums, not the own values
            if jm is not None:
                v_res, f_res = _joint_residuals(result, jm)
            for p, (sub, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
                sl = slice(off, off + sub.n_terminals)
                absorbed[:, p] = own_power(sub, F[:, sl], V[:, sl])
        total = np.sum(scales, axis=1)
        floor = np.maximum(SCALE_FLOOR * total, np.finfo(float).tiny)
        with np.errstate(invalid="ignore"):  # inf - inf: an overflow, not a balance
            resid = np.abs(absorbed - through) / np.maximum(scales, floor[:, None])
        resid[~finite] = np.inf
        resid[np.isnan(resid)] = np.inf  # NaN is a failure, as in the chain audit
        over = resid > balance_tol
        gens = absorbed < -1e-9 * np.maximum(scales, floor[:, None])
        for p in np.flatnonzero(np.any(over, axis=0) | np.any(gens, axis=0)).tolist():
            sub = system.parts[p]
            bad = over[:, p]
            if np.any(bad):
                msgs.append(balance_message(sub.name, np.max(resid[:, p]),
                                            freq_list(omega, bad)))
            gen = gens[:, p]
            if np.any(gen):
                msgs.append(passivity_message(sub.name, absorbed[:, p].min(),
                                              freq_list(omega, gen)))
        sources = result.input_power()
        with np.errstate(invalid="ignore"):
            overall = np.abs(sources - np.sum(through, axis=1)) / np.maximum(total, floor)
        overall[~finite | np.isnan(overall)] = np.inf
        bad = overall > balance_tol
        if np.any(bad):
            msgs.append(
                f"the sources' power differs from the power the parts absorb (worst "
                f"{np.max(overall):.2g} of the assembly's scale) at {freq_list(omega, bad)}"
            )
    if jm is not None:
        _joints(omega, v_res, f_res, finite, balance_tol, msgs)
    rcond = result.rcond
    msg = near_singular(omega, rcond, rcond_tol)
    if msg is not None:
        msgs.append(msg)
    err = lost_digits(result, finite)
    if err is not None:
        off = err > POWER_TOL
        if np.any(off):
            msgs.append(
                f"lost digits: DOF powers in doubt (off by up to "
                f"{percent(float(np.max(err)))}, estimated by one refinement with the direct "
                f"solve; worst at {omega[int(np.argmax(err))]:.6g} rad/s) at "
                f"{freq_list(omega, off)}"
            )
    return CheckReport(not msgs, tuple(msgs), resid, absorbed, rcond,
                       None if err is None else err[:, None])


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.check_assembly.provide(check_assembly)
