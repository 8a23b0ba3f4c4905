"""Choose and run the solver of an assembly; audit the result.

``"progressive"`` (a path goes to the chain solvers, :mod:`.assembly_chain`; other trees
to :mod:`.tree`) or ``"direct"`` (:mod:`.assembly_direct`);
``"auto"`` takes the progressive solver on a tree and falls back to the direct solve
where the recursion does not apply, hits an exactly singular step, or gives a result the
audit doubts (the direct result is then kept if its own audit is clean).
"""

from __future__ import annotations

import warnings

import numpy as np

from ..core.errors import NotApplicableError, NumericalWarning, SingularSystemError

__all__ = ["solve_system"]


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
        The tree recursion's small solves (chains: the chain solver's backend).

    Returns
    -------
    vibropower.systems.assembly_result.AssemblyResult
    """
    from ..systems.assembly_result import AssemblyResult
    from .assembly_chain import as_chain, solve_as_chain
    from .assembly_direct import solve_assembly_direct
    from .tree import solve_tree_own, topology

    notes: list[str] = []
    topo = topology(system)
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
            F, V, rc, used, chain_notes = solve_as_chain(system, chain, method, check, backend)
            notes.extend(chain_notes)
            # audited (and warned about, or solved again directly) by the chain solver
            return AssemblyResult(system, F, V, used, rc, tuple(notes))
        except (NotApplicableError, SingularSystemError) as exc:
            notes.append(f"chain: {exc}")
    if result is None and method != "direct" and not topo.loop:
        try:
            with np.errstate(all="ignore"):
                F, V, rc, own = solve_tree_own(system, topo, backend)
            result = AssemblyResult(system, F, V, "progressive", rc, tuple(notes), own)
        except (NotApplicableError, np.linalg.LinAlgError) as exc:
            detail = str(exc) or "a step is exactly singular at some frequency"
            if method == "progressive":
                if isinstance(exc, np.linalg.LinAlgError):
                    raise SingularSystemError(f"progressive: {detail}") from None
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
            raise SingularSystemError(
                "; ".join([*notes, "direct: the assembled system is exactly singular at some "
                           "frequency (a part or group of parts that nothing holds: a free "
                           "series element, a DOF left undetermined?)"])
            ) from None
        result = AssemblyResult(system, F, V, "direct", rc, tuple(notes))
    if check:
        for msg in (report or result.check()).messages:
            warnings.warn(f"{result.method}: {msg}", NumericalWarning, stacklevel=3)
    return result
