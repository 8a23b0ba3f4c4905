"""A ``keep="power"`` solve's chunks gathered into interface powers, audited chunk by chunk.

The solvers stream ``(slice, forces, velocities, extra)`` chunks
(:func:`vibropower.solvers.emm.emm_chunks`); :func:`gather_power` keeps only the powers
and the audit's :class:`~vibropower.audit.checks.AuditSummary`, so memory is the powers
plus one chunk whatever the chain's length.
"""

from __future__ import annotations

import numpy as np

from ..audit import checks
from ..audit.checks import AuditSummary
from ..core.conventions import power
from ..core.substructure import Substructure
from ..solvers._gather import segment_sums, stacked_blocks
from ..systems.results import Result, SolveTerms

__all__ = ["gather_power"]


def gather_power(chunks, omega, subs, names, case: int, method: str, want_rc: bool,
                 audit: bool, out: np.ndarray | None = None):
    """Stream ``(slice, forces, velocities, extra)`` chunks keeping only the interface
    powers ``(nf, n+1)``, the rcond ``(nf,)`` (or None) and, with ``audit``, the
    :class:`~vibropower.audit.checks.AuditSummary` of every chunk's
    :func:`~vibropower.audit.checks.audit_arrays`, or None.

    Each chunk's F and V are dropped once its powers (and audit) are taken, so memory is
    the powers plus one chunk, whatever the chain's length.  A chunk's ``extra["power"]``
    (the kernel's segmented solve) is taken as its powers; its F and V may then be None
    (not gathered), and are read only by the audit.  A chunk with ``extra["norms"]``
    instead is audited from the norms (:func:`~vibropower.audit.checks.audit_from_norms`),
    or, where that needs the values, from ``extra["values"]()``: the chunk solved again
    with them.

    Parameters
    ----------
    chunks : iterable
        ``(slice, forces, velocities, extra)`` of the solvers' streaming API.
    omega : numpy.ndarray
        The sweep, rad/s.
    subs : sequence of Substructure
        The chain's substructures.
    names : tuple of str
        Their names.
    case : int
        The boundary case.
    method : str
        The solver that ran (for the audit's messages).
    want_rc : bool
        Gather the chunks' rcond.
    audit : bool
        Audit every chunk.
    out : numpy.ndarray, optional
        The ``(nf, n+1)`` array to fill (the kernel may have written its rows already:
        ``link_chunks``'s ``power_out``).

    Returns
    -------
    P, rcond, summary, backend
        The powers, the rcond (or None), the audit's summary (or None), the backend.
    """
    nf, n = omega.size, len(subs)
    P = np.empty((nf, n + 1)) if out is None else out
    rc = np.ones(nf) if want_rc else None
    joined = AuditSummary(nf, n)
    backend = "numpy"
    for sl, F, V, extra in chunks:
        backend = extra.get("backend", backend)
        bf = bv = None
        if "power" in extra:  # the kernel's segments took them (emm.segment_chunks)
            if extra["power"].base is not P:  # not already written in place
                P[sl] = extra["power"]
        elif (bf := stacked_blocks(F)) is not None and (bv := stacked_blocks(V)) is not None \
                and np.array_equal(bf[2], bv[2]):
            prod = bf[0].real * bv[0].real  # one pass over the stacked outputs
            prod += bf[0].imag * bv[0].imag
            P[sl] = 0.5 * segment_sums(prod, bf[1], bf[2]).T
        else:
            for k, (f, v) in enumerate(zip(F, V, strict=True)):
                P[sl, k] = power(f, v)
        if rc is not None:
            rc[sl] = extra["rcond"]
        if audit:
            cache: dict = {}
            for s in subs:  # repeated substructures: one view each
                if id(s) not in cache:
                    cache[id(s)] = Substructure(s.omega[sl], s.form, s.matrix[sl], s.n_in,
                                                s.n_out, s.name, dofs=s.dofs)
            views = tuple(cache[id(s)] for s in subs)
            found = None
            if "norms" in extra:  # no F and V: the audit from the kernel's norms
                part = Result(omega[sl], (), (), names, case, method,
                              substructures=views, **_audit_inputs(extra, want_rc))
                found = checks.audit_from_norms(part)
            if found is None:
                if "values" in extra and F is None:  # the chunk again, with its values
                    _, F, V, extra = extra["values"]()
                part = Result(omega[sl], tuple(F), tuple(V), names, case, method,
                              substructures=views, **_audit_inputs(extra, want_rc))
                found = checks.audit_arrays(part)
            joined.add(found, sl)
            del part, found
        del F, V, extra
    return P, rc, joined if audit else None, backend


def _audit_inputs(extra: dict, want_rc: bool) -> dict:
    """The ``matrices`` and ``terms`` of a chunk's
    :class:`~vibropower.systems.results.Result` that the audit reads: the rcond, the
    kernel's terms and its stacked F and V, or their norms (the chunk's ``extra`` is
    left as it is)."""
    picked = {k: extra[k] for k in SolveTerms.KEYS if k in extra}
    return {"matrices": {"rcond": extra["rcond"]} if want_rc else {},
            "terms": SolveTerms.take(picked)}
