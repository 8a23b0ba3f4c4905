"""Choose and run the solver of an assembly; audit the result.

``"progressive"`` (a path goes to the chain solvers, :mod:`.assembly_chain`; other trees
to :mod:`vibropower.solvers.tree`) or ``"direct"``
(:mod:`vibropower.solvers.assembly_direct`);
``"auto"`` takes the progressive solver on a tree and falls back to the direct solve
where the recursion does not apply, hits an exactly singular step, or gives a result the
audit doubts (the direct result is then kept if its own audit is clean).  Every fallback
is in the result's ``notes`` and its ``method``.

The path taken depends on the system and the options only.  The audit's doubts (lost
digits, estimated) sit at thresholds that round-off crosses, and the numpy and compiled
paths round differently (of 1598 random model chains, 5 fell back on one backend and not
the other: estimated power errors 3.3e-4 against 2.5e-3 around the 1e-3 tolerance).  The
backend of ``backend="auto"`` is therefore chosen here from this solve's own work
(:func:`resolve_backend`), not by the cost model's rent, which counts what the process
solved before.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..core import providers
from ..core.errors import (
    BackendError,
    NotApplicableError,
    NumericalWarning,
    SingularSystemError,
    warn_at_caller,
)
from ..solvers import backends, tree
from ..solvers.assembly_direct import solve_assembly_direct
from ..solvers.settings import OPTIONS, check_backend
from ..systems.assembly_result import AssemblyResult
from .assembly_chain import as_chain, solve_as_chain

__all__ = ["solve_system", "resolve_backend"]


def resolve_backend(system, method: str, backend: str) -> str:
    """``backend``, or for ``"auto"`` the one the options give for this system alone.

    :func:`vibropower.solvers.backends.choose` of an assembly job: this solve's work
    (frequencies times the sum of the parts' sizes cubed) against
    ``OPTIONS["numba_solve_work"]``.  Never what earlier solves in this process did (the
    cost model's rent), which made ``"auto"`` fall back to the direct solve in some
    processes and not in others.  ``method="direct"`` needs none.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly.
    method : {"auto", "progressive", "direct"}
        The solve's method.
    backend : str
        As :meth:`vibropower.Assembly.solve`: ``"auto"`` or a registered backend.

    Returns
    -------
    str
        ``"numpy"`` or ``"numba"`` (or ``backend`` itself when not ``"auto"``).

    Raises
    ------
    InputError
        ``backend`` is not ``"auto"`` nor a registered backend's name.
    """
    check_backend(backend)  # "auto" or a registered backend's name
    if backend != "auto" or method == "direct":
        return backend
    job = backends.Job("assembly", system.omega.size, tuple(p.n_terminals for p in system.parts))
    return backends.choose("auto", job, OPTIONS.snapshot()).name


def solve_system(system, method: str = "auto", check: bool = True, backend: str = "auto"):
    """Solve an :class:`~vibropower.systems.assembly.System`; see :meth:`vibropower.Assembly.solve`.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    method : {"auto", "progressive", "direct"}
        As :meth:`vibropower.Assembly.solve`.
    check : bool
        Audit the result and warn when it is in doubt.
    backend : {"auto", "numpy", "numba"}
        The tree recursion's small solves (chains: the chain solver's backend);
        ``"auto"``: :func:`resolve_backend`.

    Returns
    -------
    vibropower.systems.assembly_result.AssemblyResult
    """
    notes: list[str] = []
    chosen = backend == "auto"
    backend = resolve_backend(system, method, backend)
    topo = tree.topology(system)
    if topo.loop:
        names = ", ".join(repr(system.parts[p].name) for p in topo.loop)
        msg = f"the assembly has a loop through {names}: the progressive solver needs a tree"
        if method == "progressive":
            raise NotApplicableError(f"progressive: {msg}; use method='direct' or 'auto'")
        if method == "auto":
            notes.append(f"progressive: {msg}")
    result = None
    chain = as_chain(system, topo) if method != "direct" and not topo.loop else None
    if chain is not None:
        try:
            try:
                F, V, rc, used, chain_notes, ran = solve_as_chain(system, chain, method,
                                                                  check, backend)
            except BackendError as exc:
                backend = _numpy_after(exc, chosen, backend)
                F, V, rc, used, chain_notes, ran = solve_as_chain(system, chain, method,
                                                                  check, backend)
            notes.extend(chain_notes)
            # audited (and warned about, or solved again directly) by the chain solver
            return AssemblyResult(system, F, V, used, rc, tuple(notes), backend=ran)
        except (NotApplicableError, SingularSystemError) as exc:
            notes.append(f"chain: {exc}")
    if result is None and method != "direct" and not topo.loop:
        try:
            with np.errstate(all="ignore"):
                try:
                    F, V, rc, own, ran = tree.solve_tree_own(system, topo, backend)
                except BackendError as exc:
                    backend = _numpy_after(exc, chosen, backend)
                    F, V, rc, own, ran = tree.solve_tree_own(system, topo, backend)
            result = AssemblyResult(system, F, V, "progressive", rc, tuple(notes), own,
                                    backend=ran)
        except (NotApplicableError, np.linalg.LinAlgError) as exc:
            detail = str(exc) or "a step is exactly singular at some frequency"
            if method == "progressive":
                if isinstance(exc, np.linalg.LinAlgError):
                    at = _singular_frequencies(system, lambda s: tree.solve_tree_own(
                        s, tree.topology(s), backend))
                    raise SingularSystemError(
                        f"progressive: {detail.replace(' at some frequency', '')} at "
                        f"{_where(system, at)} rad/s") from None
                raise
            notes.append(f"progressive: {detail}")
    report = None
    if result is not None and method == "auto" and check:
        report = result.check()
        if report.ok:
            return result
        notes.append("progressive: the audit doubts the result (" + report.messages[0] + ")")
        result = report = None
    if result is None:
        try:
            with np.errstate(all="ignore"):
                F, V, rc = solve_assembly_direct(system)
        except np.linalg.LinAlgError:
            at = _singular_frequencies(system, solve_assembly_direct)
            raise SingularSystemError(
                "; ".join([*notes, f"direct: the assembled system is exactly singular at "
                           f"{_where(system, at)} rad/s (an undamped resonance on the grid, "
                           "or a part or group of parts that nothing holds: a free series "
                           "element, a DOF left undetermined?)"])
            ) from None
        result = AssemblyResult(system, F, V, "direct", rc, tuple(notes))
    if check:
        for msg in (report or result.check()).messages:
            warnings.warn(f"{result.method}: {msg}", NumericalWarning, stacklevel=4)
    return result


def _numpy_after(exc: BackendError, chosen: bool, backend: str) -> str:
    """``"numpy"`` after ``backend``'s kernel failed to build here (it warns once and is
    unavailable from then on, as under the chain solver's ``backend="auto"``), or
    ``exc`` again if the caller named the backend."""
    if not chosen:
        raise exc
    cause = exc.__cause__
    backends.get(backend).failed(cause if isinstance(cause, Exception) else exc)
    return "numpy"


def _where(system, at: list[int]) -> str:
    """The first five frequencies of ``at`` (indices), and how many more."""
    return ", ".join(f"{system.omega[i]:.6g}" for i in at[:5]) + (
        f" and {len(at) - 5} more" if len(at) > 5 else "")


def _singular_frequencies(system, solve, lo: int = 0, hi: int | None = None) -> list[int]:
    """The frequencies at which ``solve`` finds ``system`` exactly singular, by bisection:
    a few solves of halving chunks, only on the error path."""
    hi = system.omega.size if hi is None else hi
    if hi <= lo:
        return []
    try:
        with np.errstate(all="ignore"):
            solve(system.frequency_slice(slice(lo, hi)))
        return []
    except np.linalg.LinAlgError:
        if hi - lo == 1:
            return [lo]
    mid = (lo + hi) // 2
    return (_singular_frequencies(system, solve, lo, mid)
            + _singular_frequencies(system, solve, mid, hi))



#: Bytes of forces and velocities per frequency chunk of ``Assembly.solve(keep="power")``.
POWER_CHUNK_BYTES = 32e6


def solve_system_power(system, method: str, check: bool, backend: str,
                       chunk_size: int | None) -> AssemblyResult:
    """``Assembly.solve(keep="power")``: the system chunk by chunk, only its powers (and
    audits) kept; the backend is chosen once, for the whole sweep
    (:func:`resolve_backend`), so the chunks run what the full solve would.

    Parameters
    ----------
    system : vibropower.systems.system.System
        The evaluated assembly.
    method, check, backend : optional
        As :func:`solve_system`.
    chunk_size : int or None
        Frequencies per chunk; default :data:`POWER_CHUNK_BYTES` of forces and
        velocities.

    Returns
    -------
    AssemblyResult
        ``kept="power"``.
    """
    backend = resolve_backend(system, method, backend)
    nf, N = system.omega.size, system.n_dofs
    step = chunk_size or max(1, int(POWER_CHUNK_BYTES // (32.0 * max(N, 1))))
    dof_p, part_p = np.empty((nf, N)), np.empty((nf, len(system.parts)))
    p_in, rc = np.empty(nf), np.ones(nf)
    methods: list[str] = []
    backends: list[str] = []
    notes: list[str] = []
    reports = []
    caught: list = []
    for i in range(0, nf, step):
        sl = slice(i, min(nf, i + step))
        # each chunk's warnings are said once, at the caller's line: solve_system's
        # stacklevel counts from Assembly.solve, and this loop is one frame more
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            part = solve_system(system.frequency_slice(sl), method, check, backend)
        caught.extend(said)
        dof_p[sl], part_p[sl], p_in[sl] = part.dof_powers(), part.part_powers(), part.input_power()
        if part.rcond is not None:
            rc[sl] = part.rcond
        methods.append(part.method)
        backends.append(part.backend)
        notes.extend(n for n in part.notes if n not in notes)
        if check:
            reports.append(part.check())
    seen = set()
    for w in caught:
        if (w.category, str(w.message)) not in seen:
            seen.add((w.category, str(w.message)))
            # at the caller's line: Assembly.solve may itself be called by vibropower
            # (design, uncertainty), so no fixed stacklevel names it
            warn_at_caller(str(w.message), w.category)
    used = sorted(set(methods))
    empty = np.zeros((nf, 0), dtype=complex)
    return AssemblyResult(system, empty, empty, used[0] if len(used) == 1 else
                          " and ".join(used) + " (by frequency chunk)", rc, tuple(notes),
                          backend=" and ".join(sorted(set(backends))),
                          kept="power", power_values=(dof_p, part_p, p_in),
                          audit=_joined(reports) if reports else None)


def _joined(reports):
    """The chunks' audit reports as one over the sweep (per-frequency arrays joined)."""
    def cat(name):
        arrays = [getattr(r, name) for r in reports]
        return None if any(a is None for a in arrays) else np.concatenate(arrays)

    return dataclasses.replace(
        reports[0], ok=all(r.ok for r in reports),
        messages=tuple(m for r in reports for m in r.messages),
        balance_residual=cat("balance_residual"), absorbed=cat("absorbed"),
        rcond=cat("rcond"), power_error=cat("power_error"))


providers.solve_assembly.provide(solve_system)
providers.solve_assembly_power.provide(solve_system_power)
