"""Chain solvers: progressive EMM (section 4), progressive EIM (section 5), direct."""

from __future__ import annotations

import numpy as np

from ..errors import InputError, NotApplicableError
from .direct import solve_direct
from .eim import solve_eim
from .emm import solve_emm

__all__ = ["solve_chain", "solve_emm", "solve_eim", "solve_direct", "METHODS"]

METHODS = ("auto", "progressive", "emm", "eim", "direct")


def solve_chain(chain, start_kind, start, end_kind, end, method="auto", keep=False):
    """Solve ``chain`` with the given boundary values; see :meth:`vibropower.Chain.solve`."""
    from ..results import Result

    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    subs = chain.substructures
    case = {("force", "velocity"): 1, ("velocity", "velocity"): 2,
            ("force", "force"): 3, ("velocity", "force"): 4}[(start_kind, end_kind)]
    if method in ("auto", "progressive"):
        order = ["emm", "eim"] if case in (1, 2) else ["eim", "emm"]
        if method == "auto":
            order.append("direct")
    else:
        order = [method]
    reasons = []
    for m in order:
        try:
            with np.errstate(all="ignore"):
                if m == "emm":
                    F, V, mats = solve_emm(subs, start_kind, start, end_kind, end, keep)
                elif m == "eim":
                    F, V, mats = solve_eim(subs, start_kind, start, end_kind, end, keep)
                else:
                    F, V, mats = solve_direct(subs, start_kind, start, end_kind, end)
        except NotApplicableError as exc:
            reasons.append(f"{m}: {exc}")
            continue
        return Result(
            omega=chain.omega,
            forces=tuple(F),
            velocities=tuple(V),
            names=chain.names,
            case=case,
            method=m,
            matrices=mats,
            notes=tuple(reasons),
        )
    raise NotApplicableError("; ".join(reasons))
