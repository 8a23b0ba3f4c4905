"""The audit's default tolerances, where every layer can read them.

:mod:`vibropower.audit.checks` applies them; a result's ``check()`` (``systems``) takes
them as its defaults, and the solvers' fallback compares with them.
"""

from __future__ import annotations

__all__ = ["BALANCE_TOL", "RCOND_TOL", "POWER_TOL", "POWER_FLOOR"]

#: Balance residual (relative to 1/2 |f||v|) above which a result is flagged.
BALANCE_TOL = 1e-6
#: Reciprocal condition number of an inverted matrix below which a result is flagged.
RCOND_TOL = 1e-12
#: Estimated relative error of an interface power above which a result is flagged.
POWER_TOL = 1e-3
#: Powers below this fraction of their interface's 1/2 |F||V| count as zero (round-off):
#: their relative error is measured against that floor.
POWER_FLOOR = 1e-12
