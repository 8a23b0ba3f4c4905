"""The audited solve: method and backend choice, the solvers, the audit, the fallback.

:func:`~vibropower.engine.chain.solve_chain` (what ``Chain.solve`` runs) and
:func:`~vibropower.engine.assembly.solve_system` (``Assembly.solve``) sit above the
solvers (:mod:`vibropower.solvers`, pure numerics) and the audit
(:mod:`vibropower.audit`), so neither of those imports the other's caller.  The lower
layers reach them through :mod:`vibropower.core.providers`.
"""

from .assembly import resolve_backend, solve_system
from .chain import KEEP, progressive_order, solve_chain

__all__ = ["solve_chain", "solve_system", "resolve_backend", "progressive_order", "KEEP"]
