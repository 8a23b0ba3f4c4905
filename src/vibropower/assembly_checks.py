"""The audit of an assembly result: power balance per part and overall, passivity, rcond.

As for chains (:mod:`vibropower.checks`), each part's absorbed power is computed twice:
from its own matrix and the solved forces (velocities), and from the power through its
DOFs; and what the sources deliver must equal the sum of what the parts absorb.  A
residual is relative to ``1/2 |f| |v|`` of the part, floored at ``1e-12`` of the whole
assembly's so that a part carrying (almost) nothing is not flagged for round-off.
"""

from __future__ import annotations

import numpy as np

from .checks import CheckReport, _absorbed, _freqs

__all__ = ["check_assembly"]

#: A part's scale is floored at this fraction of the whole assembly's.
SCALE_FLOOR = 1e-12


def check_assembly(result, balance_tol: float, rcond_tol: float) -> CheckReport:
    """Check an :class:`~vibropower.assembly_result.AssemblyResult`; see the module."""
    system = result.system
    omega = result.omega
    nf, n = omega.size, len(system.parts)
    resid = np.zeros((nf, n))
    absorbed = np.zeros((nf, n))
    msgs: list[str] = []
    finite = np.all(np.isfinite(result.forces), axis=1) & np.all(
        np.isfinite(result.velocities), axis=1
    )
    if not np.all(finite):
        msgs.append(f"non-finite forces or velocities at {_freqs(omega, ~finite)}")
    with np.errstate(over="ignore", invalid="ignore"):
        scales = np.zeros((nf, n))
        through = result.powers()
        for p, (sub, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
            sl = slice(off, off + sub.n_terminals)
            f, v = result.forces[:, sl], result.velocities[:, sl]
            i = sub.n_in
            absorbed[:, p], scales[:, p] = _absorbed(sub, f[:, :i], f[:, i:], v[:, :i], v[:, i:])
        total = np.sum(scales, axis=1)
        floor = np.maximum(SCALE_FLOOR * total, np.finfo(float).tiny)
        resid[:] = np.abs(absorbed - through) / np.maximum(scales, floor[:, None])
        resid[~finite] = np.inf
        for p, sub in enumerate(system.parts):
            bad = resid[:, p] > balance_tol
            if np.any(bad):
                msgs.append(
                    f"substructure {sub.name!r}: power balance does not close (worst residual "
                    f"{np.max(resid[:, p]):.2g}) at {_freqs(omega, bad)}"
                )
            gen = absorbed[:, p] < -1e-9 * np.maximum(scales[:, p], floor)
            if np.any(gen):
                msgs.append(
                    f"substructure {sub.name!r} is non-passive: it generates power "
                    f"(down to {absorbed[:, p].min():.3g} W) at {_freqs(omega, gen)}"
                )
        sources = result.input_power()
        overall = np.abs(sources - np.sum(through, axis=1)) / np.maximum(total, floor)
        overall[~finite] = np.inf
        bad = overall > balance_tol
        if np.any(bad):
            msgs.append(
                f"the sources' power differs from the power the parts absorb (worst "
                f"{np.max(overall):.2g} of the assembly's scale) at {_freqs(omega, bad)}"
            )
    rcond = result.rcond
    if rcond is not None:
        low = rcond < rcond_tol
        if np.any(low):
            msgs.append(
                f"near-singular solve (reciprocal condition down to {rcond.min():.2g}) at "
                f"{_freqs(omega, low)}: results there may have lost most of their digits"
            )
    return CheckReport(not msgs, tuple(msgs), resid, absorbed, rcond)
