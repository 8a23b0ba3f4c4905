"""Assemble per-chunk results of a progressive solver into whole-sweep arrays."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

__all__ = ["gather"]


def gather(
    chunks: Iterable[tuple[slice, list, list, dict]],
    nf: int,
    sizes: list[int],
    keep: bool,
    want_rc: bool,
    keys: tuple[str, str],
    names: tuple[str, str],
) -> tuple[list, list, dict]:
    """Stack ``(slice, forces, velocities, extra)`` chunks over the frequency axis.

    Parameters
    ----------
    chunks : iterable
        As yielded by :func:`~vibropower.solvers.emm.emm_chunks` (or the EIM one).
    nf : int
        Number of frequencies in the whole sweep.
    sizes : list of int
        Interface sizes ``r_1 .. r_(n+1)``.
    keep, want_rc : bool
        Whether the chunks carry equivalent matrices, and an ``"rcond"`` array.
    keys : (str, str)
        Names of the kept matrices in ``extra`` (``("Me", "N")`` or ``("Ze", "T")``).
    names : (str, str)
        Their names in the returned ``matrices`` dict.

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        Each ``(nf, r_k)``.
    matrices : dict
        The kept matrices (lists indexed by interface) and ``"rcond"`` ``(nf,)``.
    """
    n_if = len(sizes)
    forces: list = [None] * n_if
    velocities: list = [None] * n_if
    rc_all = np.ones(nf) if want_rc else None
    kept: tuple[list, list] = ([None] * n_if, [None] * n_if)
    own: list = []  # the kernel's audit terms, (n, chunk) pairs
    backend = "numpy"
    for sl, F, V, extra in chunks:
        backend = extra.get("backend", backend)
        if "own" in extra:
            own.append(extra["own"])
        if sl.start == 0 and sl.stop == nf:  # one chunk: keep its arrays, no copies
            forces, velocities = list(F), list(V)
        else:
            for k in range(n_if):
                if forces[k] is None:
                    forces[k] = np.empty((nf, sizes[k]), dtype=complex)
                    velocities[k] = np.empty((nf, sizes[k]), dtype=complex)
                forces[k][sl] = F[k]
                velocities[k][sl] = V[k]
        if rc_all is not None:
            rc_all[sl] = extra["rcond"]
        if keep:
            for k, pair in enumerate(zip(extra[keys[0]], extra[keys[1]], strict=True)):
                if pair[0] is None:
                    continue
                for store, mat in zip(kept, pair, strict=True):
                    if store[k] is None:
                        store[k] = np.empty((nf, *mat.shape[1:]), dtype=complex)
                    store[k][sl] = mat
    matrices: dict = {}
    if keep:
        matrices = {names[0]: kept[0], names[1]: kept[1]}
    if want_rc:
        matrices["rcond"] = rc_all
    matrices["backend"] = backend
    if own and sum(o[0].shape[1] for o in own) == nf:  # every chunk on the kernel
        matrices["own"] = own[0] if len(own) == 1 else tuple(
            np.concatenate([o[i] for o in own], axis=1) for i in range(len(own[0])))
    return forces, velocities, matrices


#: Bytes of interface forces and velocities per frequency chunk of a ``keep="power"``
#: solve (the chunk's F and V live only until its powers and audit are taken).
POWER_CHUNK_BYTES = 32e6

#: Bytes of a ``keep="power"`` chunk's audit terms and findings (about 14 arrays of one
#: float per substructure and frequency: the kernel's terms, the norms, the audit's
#: arrays), bounding the chunk too: at n = 10^4 a chunk of 32 frequencies held 31 MB of
#: them, 16 frequencies 16 MB (peak RSS 320 against 300 MB, issue 21, item 21).
POWER_AUDIT_BYTES = 16e6
AUDIT_BYTES_PER_PART = 112.0


def power_chunk(sizes: list[int], chunk_size: int | None, opt) -> int | None:
    """The chunk of a ``keep="power"`` solve on the kernel whose audit holds the chunk's
    F and V (or their norms, ``emm.segment_chunks``): the caller's or the settings', else
    :data:`POWER_CHUNK_BYTES` of outputs, in whole 16-frequency blocks, at least one per
    worker (``opt.workers``: each runs one block of a segment, ``emm.segment_chunks``)
    as far as ``opt.memory_budget`` holds their outputs, and at most
    :data:`POWER_AUDIT_BYTES` of audit terms (at least one block)."""
    if chunk_size is not None or opt.chunk_size is not None:
        return chunk_size if chunk_size is not None else opt.chunk_size
    per = 32.0 * max(sum(sizes), 1)
    blocks = max(1, min(int(opt.workers), int(opt.memory_budget // (16 * per))))
    audit = int(POWER_AUDIT_BYTES // (AUDIT_BYTES_PER_PART * max(len(sizes) - 1, 1)))
    return max(16, min(max(16 * blocks, int(POWER_CHUNK_BYTES // per) // 16 * 16),
                       audit // 16 * 16))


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
    instead is audited from the norms (:func:`~vibropower.audit.checks.audit_from_norms`), or,
    where that needs the values, from ``extra["values"]()``: the chunk solved again with
    them.  ``out``: the ``(nf, n+1)`` array to fill (the kernel may have written its rows
    already: ``link_chunks``'s ``power_out``).
    """
    from ..audit.checks import AuditSummary, _blocks, _segments, audit_arrays, audit_from_norms
    from ..core.conventions import power
    from ..core.substructure import Substructure
    from ..systems.results import Result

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
        elif (bf := _blocks(F)) is not None and (bv := _blocks(V)) is not None \
                and np.array_equal(bf[2], bv[2]):
            prod = bf[0].real * bv[0].real  # one pass over the stacked outputs
            prod += bf[0].imag * bv[0].imag
            P[sl] = 0.5 * _segments(prod, bf[1], bf[2]).T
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
                              matrices=_audit_inputs(extra, want_rc), substructures=views)
                found = audit_from_norms(part)
            if found is None:
                if "values" in extra and F is None:  # the chunk again, with its values
                    _, F, V, extra = extra["values"]()
                part = Result(omega[sl], tuple(F), tuple(V), names, case, method,
                              matrices=_audit_inputs(extra, want_rc), substructures=views)
                found = audit_arrays(part)
            joined.add(found, sl)
            del part, found
        del F, V, extra
    return P, rc, joined if audit else None, backend


def _audit_inputs(extra: dict, want_rc: bool) -> dict:
    """The ``matrices`` of a chunk's :class:`~vibropower.systems.results.Result` that the audit
    reads: the rcond, the kernel's terms and its stacked F and V, or their norms."""
    mats = {"rcond": extra["rcond"]} if want_rc else {}
    for key in ("own_terms", "stacks", "norms", "counted"):  # but own_terms: segment_chunks'
        if key in extra:
            mats[key] = extra[key]
    return mats
