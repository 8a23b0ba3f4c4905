"""Progressive solver with equivalent mobility matrices (EMM), seed section 4.

Derived here with forces applied to each substructure (see ``docs/theory.md``):
with ``S_k`` feeling ``f_in = F_k`` and ``f_out = -F_(k+1)``,

    V_k     = m11 F_k - m12 F_(k+1)
    V_(k+1) = m21 F_k - m22 F_(k+1)

and the downstream relation ``V_(k+1) = M_(k+1)e F_(k+1) + N_(k+1) w`` (``w``: the
prescribed end vector), one gets with ``A_k = m22 + M_(k+1)e``

    F_(k+1) = A_k^-1 m21 F_k - A_k^-1 N_(k+1) w
    M_ke    = m11 - m12 A_k^-1 m21          (EMM)
    N_k     = m12 A_k^-1 N_(k+1)            (VTM)

starting from ``M_(n+1)e = 0``, ``N_(n+1) = I`` for a prescribed end velocity.  The seed's
printed ``[m22 - M_(k+1)e]^-1`` is a sign slip.  A series element (compliance ``C``)
gives ``M_ke = C + M_(k+1)e``, ``N_k = N_(k+1)``.  For a prescribed end force the last
substructure starts the recursion with ``M_ne = m11``, ``N_n = -m12``.

This module is the one recursion driver: EIM (:mod:`.eim`) runs it on the dual chain.
Each step is :func:`.step.condense`; unless the VTMs are kept, only the vector
``u_k = N_k w`` is carried (one extra column instead of ``r_(n+1)``).  The chain is solved
a frequency chunk at a time (see :mod:`.settings`) so that the stored ``[G_k | h_k]`` stay
within a memory budget.

Backends: ``"numpy"`` (batched LAPACK and frequency-last elimination for the smallest
blocks), ``"numba"`` (the whole recursion as one compiled kernel, :mod:`._numba`, for
``keep=False`` and interfaces up to ``numba_r`` DOFs) and ``"auto"`` (the kernel when numba
is installed and ``OPTIONS["numba"]`` is on, else numpy; with the default
``OPTIONS["numba"] = "auto"`` the cost model of :mod:`.backends` imports numba only once
the measured numpy time pays for it; a kernel that fails to build warns once and numpy is
used from then on).
``backend="numba"`` without a usable kernel raises
:class:`~vibropower.core.errors.BackendError`; solves the kernel does not cover (kept matrices,
larger interfaces, interface forces) run on numpy under every backend.  An exactly
singular step raises :class:`numpy.linalg.LinAlgError` naming the substructure on every
path.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence

import numpy as np

from ..core.errors import BackendError, InputError, NotApplicableError
from ..core.substructure import Substructure
from . import _linalg, backends
from ._gather import gather, power_chunk, segment_sums
from ._linalg import chunk_slices, eye, fro, least_cancelling, matvec, solve_rcond
from .settings import OPTIONS, Settings, check_backend
from .step import Link, StepBlocks, StepResult, condense
from .terms import AuditTerms, KernelTerms

__all__ = ["solve_emm", "emm_chunks", "emm_blocks", "primal_links", "link_chunks",
           "solve_links"]

#: Wording of the singular-step errors, by chain (primal EMM, or EIM's dual).
MOBILITY_TERMS = ("its loaded output matrix m22 + M_e", "the equivalent mobility")


def emm_blocks(sub: Substructure, sl: slice) -> StepBlocks:
    """The :class:`~.step.StepBlocks` of one substructure on a frequency chunk (views).

    Parameters
    ----------
    sub : Substructure
        In mobility or series form (an impedance is inverted, a copy).
    sl : slice
        The chunk's frequency indices, into ``sub.omega``.
    """
    if sub.form == "series":
        return StepBlocks("series", sub.name, compliance=sub.compliance()[sl])
    return StepBlocks.from_mobility(sub.mobility()[sl], sub.n_in, sub.name)


def primal_links(subs: Sequence[Substructure]) -> list[Link]:
    """The chain as EMM reads it: mobilities (impedances inverted) and series elements.

    Repeated (periodic) substructures share one link, so their blocks are sliced once.
    Raises :class:`~vibropower.core.errors.NotApplicableError` before any work if a mobility
    is missing.

    Parameters
    ----------
    subs : sequence of Substructure
        The chain ``S_1 .. S_n`` in order.

    Returns
    -------
    list of Link
        One per substructure: ``"series"`` links hold the compliance ``(nf, r, r)``,
        ``"mobility"`` links the mobility ``(nf, n, n)`` (the substructure's own matrix,
        or its inverted impedance).
    """
    cache: dict = {}
    links = []
    for sub in subs:
        if id(sub) not in cache:
            if sub.form == "series":
                cache[id(sub)] = Link("series", sub.compliance(), sub.n_in, sub.name)
            else:
                cache[id(sub)] = Link("mobility", sub.mobility(), sub.n_in, sub.name)
        links.append(cache[id(sub)])
    return links


def _sizes(links: Sequence[Link]) -> list[int]:
    """Interface sizes ``r_1 .. r_(n+1)``."""
    out = [links[0].n_in]
    for ln in links:
        out.append(ln.matrix.shape[1] - ln.n_in if ln.kind == "mobility" else ln.n_in)
    return out


def _bytes_per_freq(sizes: list[int], keep: bool) -> float:
    re = sizes[-1]
    tail = re if keep else 1
    per = sum(sizes[k + 1] * (sizes[k] + tail) for k in range(len(sizes) - 1))  # [G | h]
    per += 2 * sum(sizes)  # outputs
    if keep:
        per += sum(x * (x + re) for x in sizes)
    return 16.0 * per


def solve_emm(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool | None = None,
    *,
    backend: str = "auto",
    interface_forces: Mapping[int, np.ndarray] | None = None,
    settings: Settings | None = None,
    own: bool = False,
):
    """Solve a chain by the EMM recursion.

    Parameters
    ----------
    subs : tuple of Substructure
        The chain, each in mobility or series form (impedances are inverted).
    start_kind, end_kind : {"force", "velocity"}
        What is prescribed at interface 1 and at interface n+1.
    start, end : numpy.ndarray
        The prescribed values, shapes ``(nf, r_1)`` and ``(nf, r_(n+1))``.
    keep : bool
        Return the EMMs and VTMs too.
    chunk_size : int, optional
        Frequencies solved at a time; default from the settings (memory budget).
    rcond : bool, optional
        Return ``matrices["rcond"]``; default ``settings.rcond``.
    backend : {"auto", "numpy", "numba"}
        See the module docstring.
    interface_forces : mapping, optional
        ``{k: Q}``: an external force ``Q`` (``(r_k,)`` or ``(nf, r_k)``) applied at the
        inner interface ``k`` (``2 <= k <= n``), e.g. a second machine on a raft.
        ``F_k`` is then the force on ``S_k``; ``S_(k-1)``'s outputs carry ``F_k - Q``
        (returned as ``matrices["upstream_forces"]``).  Needs ``keep=False``.
    settings : Settings, optional
        Frozen solver settings; default :data:`~.settings.OPTIONS` now.
    own : bool
        Where the compiled kernel runs, return the audit's terms of every substructure
        in its own form as ``matrices["own_terms"]`` (see :func:`own_terms`).

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        ``F_k`` and ``V_k`` for k = 1..n+1, each ``(nf, r_k)``.
    matrices : dict
        ``{"equivalent_mobility": [...], "velocity_transmissibility": [...]}`` (lists
        indexed by k - 1) when ``keep``; ``"rcond"``: ``(nf,)``, the smallest estimated
        reciprocal condition number over the matrices the recursion inverted (small
        values flag a near-singular, untrustworthy solve).
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    _check_force_end(subs, end_kind)
    links = primal_links(subs)
    F, V, mats = solve_links(links, start_kind, start, end_kind, end, keep, chunk_size,
                             rcond, backend=backend, interface_forces=interface_forces,
                             settings=opt, own=own)
    own_terms(mats, subs, links)
    return F, V, mats


def own_valid(subs: Sequence[Substructure], links: Sequence[Link]) -> np.ndarray:
    """Which links' kernel audit terms are the audit's: a mobility link that is the
    substructure's own matrix (not an inverted impedance, not a series element)."""
    return np.array([ln.kind == "mobility" and s.form != "series" and ln.matrix is s.matrix
                     for s, ln in zip(subs, links, strict=True)], dtype=bool)


def own_terms(mats: dict, subs, links) -> None:
    """Turn the kernel's ``mats["own"]`` (:class:`.terms.KernelTerms`) into
    ``mats["own_terms"]`` (:class:`.terms.AuditTerms`, with which substructures' own
    powers are valid) for :mod:`vibropower.audit.checks`."""
    own = mats.pop("own", None)
    if own is not None:
        mats["own_terms"] = AuditTerms(own.size, own.own, own_valid(subs, links), own.f2,
                                       own.v2, own.p)


def _check_force_end(subs, end_kind: str) -> None:
    if end_kind == "force" and subs[-1].form == "series":
        raise NotApplicableError(
            f"EMM: series element {subs[-1].name!r} at a prescribed-force end has no "
            "equivalent mobility"
        )


def solve_links(
    links: Sequence[Link],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool | None = None,
    *,
    backend: str = "auto",
    interface_forces: Mapping[int, np.ndarray] | None = None,
    settings: Settings | None = None,
    terms: tuple[str, str] = MOBILITY_TERMS,
    own: bool = False,
):
    """:func:`solve_emm` on prepared links (the primal or the dual chain).

    Parameters
    ----------
    links : sequence of Link
        The chain as :func:`primal_links` or :func:`.eim.dual_links` make it.
    start_kind, start, end_kind, end, keep, chunk_size, rcond, backend : optional
        As :func:`solve_emm`, for the chain the links describe (on the dual chain a
        ``"force"`` is a prescribed dual force, i.e. a primal velocity).
    interface_forces : mapping, optional
        ``{k: Q}``, 1-based inner interfaces ``2 <= k <= n``, ``Q`` of shape ``(r_k,)``
        or ``(nf, r_k)``, validated here; as :func:`solve_emm`.  Needs ``keep=False``.
    settings : Settings, optional
        Frozen solver settings; default :data:`~.settings.OPTIONS` now.
    terms : (str, str)
        Wording of the singular-step errors: the loaded output matrix and the
        equivalent matrix at interface 1; default the primal's (:data:`MOBILITY_TERMS`).
    own : bool
        Where the compiled kernel runs, return its audit terms as ``matrices["own"]``
        ``(Sz, Dq, If2, Iv2, Ip)`` (the caller turns them into ``"own_terms"``,
        :func:`own_terms`).

    Returns
    -------
    forces, velocities, matrices
        As :func:`solve_emm`; ``"upstream_forces"`` too with ``interface_forces``.
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    want_rc = opt.rcond if rcond is None else rcond
    sizes = _sizes(links)
    forces = _interface_forces(interface_forces, sizes, end.shape[0], keep)
    chunks = link_chunks(links, start_kind, start, end_kind, end, keep, chunk_size, want_rc,
                         backend=backend, settings=opt, interface_forces=forces, terms=terms,
                         own=own)
    F, V, mats = gather(chunks, end.shape[0], sizes, keep, want_rc, ("Me", "N"),
                        ("equivalent_mobility", "velocity_transmissibility"))
    if forces:
        mats["upstream_forces"] = [f - forces[k] if k in forces else f
                                   for k, f in enumerate(F)]
    return F, V, mats


def _interface_forces(given, sizes, nf, keep) -> dict[int, np.ndarray]:
    """``{0-based interface: (nf, r) complex}`` from the 1-based mapping, validated."""
    if not given:
        return {}
    if keep:
        raise InputError("interface_forces needs keep=False (the VTMs relate only w)")
    n = len(sizes) - 1
    out = {}
    for k, q in given.items():
        if not isinstance(k, int | np.integer) or not 2 <= k <= n:
            raise InputError(f"interface_forces: interface {k!r} is not an inner interface "
                             f"(2..{n}); prescribe end forces as boundary values")
        try:
            v = np.broadcast_to(np.asarray(q, dtype=complex), (nf, sizes[k - 1]))
        except ValueError:
            raise InputError(f"interface_forces[{k}] must have shape ({sizes[k - 1]},) or "
                             f"({nf}, {sizes[k - 1]}), got {np.shape(q)}") from None
        out[int(k) - 1] = v
    return out


def emm_chunks(
    subs: tuple[Substructure, ...],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool = True,
    *,
    backend: str = "auto",
    settings: Settings | None = None,
    own: bool = False,
    power: str | None = None,
    power_out: np.ndarray | None = None,
) -> Iterator[tuple[slice, list, list, dict]]:
    """Solve frequency chunk by chunk, yielding ``(slice, forces, velocities, extra)``.

    For streaming reductions over long sweeps (only one chunk is alive at a time).
    ``extra`` has ``"rcond"`` and, with ``keep``, per-interface ``"Me"`` and ``"N"``;
    with ``own``, where the kernel ran, ``"own_terms"`` (:func:`own_terms`).

    Parameters
    ----------
    subs, start_kind, start, end_kind, end, keep : optional
        As :func:`solve_emm`.
    chunk_size : int, optional
        Frequencies per chunk; default from ``settings`` (the memory budget).
    rcond : bool
        Compute ``extra["rcond"]``, ``(nf_chunk,)``; False gives None there.  Default
        True (not ``settings.rcond``).
    backend : {"auto", "numpy", "numba"}
        As :func:`solve_emm`.
    settings : Settings, optional
        Frozen solver settings; default :data:`~.settings.OPTIONS` when iteration starts.
    own : bool
        Return the kernel's audit terms, as :func:`solve_emm`.
    power : {None, "only", "fv"}
        ``keep="power"``'s streaming, as :func:`link_chunks`; with ``own``, ``"fv"``
        becomes ``"norms"`` where every step's audit terms are the kernel's (a chain of
        mobilities): the chunks then carry the norms of their F and V, not the values.
    power_out : numpy.ndarray, optional
        Where the powers go, as :func:`link_chunks`.

    Yields
    ------
    slice, forces, velocities, extra
        The chunk's frequency indices, its ``F_k`` and ``V_k`` (``k = 1..n+1``, each
        ``(nf_chunk, r_k)``) and its ``extra``.

    Raises
    ------
    NotApplicableError
        A series element at a prescribed-force end, or a missing mobility.  As this is a
        generator, this and the solver's other errors (:class:`numpy.linalg.LinAlgError`,
        :class:`~vibropower.core.errors.BackendError`, a bad ``backend``) are raised on the
        first ``next()``, not at the call.
    """
    _check_force_end(subs, end_kind)
    links = primal_links(subs)
    if power == "fv" and own and np.all(own_valid(subs, links)):
        # every step's audit terms are the kernel's: the audit needs the values' norms
        # only (segment_chunks), not the chunk's F and V
        power = "norms"
    for sl, F, V, extra in link_chunks(links, start_kind, start, end_kind, end, keep,
                                       chunk_size, rcond, backend=backend, settings=settings,
                                       own=own, power=power, power_out=power_out):
        own_terms(extra, subs, links)
        if "values" in extra:
            extra["values"] = _owned(extra["values"], subs, links)
        yield sl, F, V, extra


def _owned(values, subs, links):
    """``segment_chunks``' ``extra["values"]``, its audit terms made the audit's
    (:func:`own_terms`)."""
    def again():
        sl, F, V, extra = values()
        own_terms(extra, subs, links)
        return sl, F, V, extra
    return again


def link_chunks(
    links: Sequence[Link],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    chunk_size: int | None = None,
    rcond: bool = True,
    *,
    backend: str = "auto",
    settings: Settings | None = None,
    interface_forces: dict[int, np.ndarray] | None = None,
    terms: tuple[str, str] = MOBILITY_TERMS,
    own: bool = False,
    power: str | None = None,
    power_out: np.ndarray | None = None,
) -> Iterator[tuple[slice, list, list, dict]]:
    """:func:`emm_chunks` on prepared links; the backend is chosen here, once.  With
    ``own`` the kernel's chunks carry ``extra["own"] = (Sz, Dq, If2, Iv2, Ip)`` (the
    numpy path's do not: the audit then reads the matrices itself).

    Parameters
    ----------
    links : sequence of Link
        The chain as :func:`primal_links` or :func:`.eim.dual_links` make it.
    start_kind, start, end_kind, end, keep : optional
        As :func:`solve_emm`, for the chain the links describe.
    chunk_size, rcond, backend, settings : optional
        As :func:`emm_chunks`.
    interface_forces : dict, optional
        Already validated: ``{0-based interface: Q}``, ``Q`` of shape ``(nf, r)`` complex
        over the whole sweep (what :func:`solve_links` makes of its 1-based mapping);
        forces the numpy path.  Needs ``keep=False``, which is not checked here
        (:func:`solve_links` checks it).
    terms : (str, str)
        Wording of the singular-step errors, as :func:`solve_links`.
    own : bool
        Return the kernel's audit terms as ``extra["own"]``.
    power : {None, "only", "fv", "norms"}
        ``keep="power"``: where the kernel runs, solve the chain in segments
        (:func:`segment_chunks`: its lane scratch is a segment's, not the whole chain's)
        and add ``extra["power"]``, ``(nf_chunk, n+1)``; with ``"only"`` and ``"norms"``
        forces and velocities are not gathered (None; ``"norms"`` gathers their norms,
        :func:`segment_chunks`).  Unless ``chunk_size`` (or ``settings.chunk_size``) is
        given, the chunks are :data:`POWER_LANE_CHUNK` frequencies with ``"only"`` and
        :func:`._gather.power_chunk`'s otherwise.  The numpy path ignores it (its chunks
        are ``keep="all"``'s, within the memory budget).
    power_out : numpy.ndarray, optional
        ``(nf, n+1)``: with ``power``, where the kernel runs, the powers are written
        there (``extra["power"]`` is then its chunk's rows, a view): no chunk copy.

    Yields
    ------
    slice, forces, velocities, extra
        As :func:`emm_chunks`, with ``"own"`` instead of ``"own_terms"``.
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    check_backend(backend)
    nf = end.shape[0]
    sizes = _sizes(links)
    forces = interface_forces or {}
    covered = not keep and not forces and max(sizes) <= opt.numba_r
    chosen = (backends.choose(backend, backends.Job(
        "chain", nf, tuple(ln.matrix.shape[-1] for ln in links)), opt) if covered
        else backends.get("numpy"))
    jit = chosen.chain()
    if backend not in ("auto", "numpy") and covered and jit is None:
        raise BackendError(f"backend={backend!r} provides no chain kernel")
    if jit is not None:
        # no max_chunk cap: the kernel's scratch is per lane block, and each call costs
        # ~0.5 ms of set-up (20 capped chunks were 40 % of a 10^4-frequency raft solve)
        numpy_chunk = chunk_size
        if power is not None and chunk_size is None and opt.chunk_size is None:
            # no F, V per chunk ("only"): enough lane blocks for the workers; else the
            # F and V (or their norms) the audit holds set it (_gather.power_chunk)
            chunk_size = (POWER_LANE_CHUNK if power == "only"
                          else power_chunk(sizes, None, opt))
        slices = chunk_slices(nf, jit.bytes_per_freq(sizes), chunk_size, cap=False,
                              settings=opt)
        if not slices:
            return

        workers = _workers(opt, sizes if power is None else None, jit.LANES)

        def run(sl):
            return (sl, *jit.emm_numba(links, sizes, start_kind, start[sl], end_kind,
                                       end[sl], sl, rcond, opt.robust_velocity,
                                       _linalg.CANCELLATION, terms, workers, own))

        chosen.announce(jit, jit.variant(links, start_kind, end_kind))
        chunks = (segment_chunks(jit, links, sizes, start_kind, start, end_kind, end,
                                 slices, rcond, opt, terms, workers, own, power, power_out)
                  if power is not None else (run(sl) for sl in slices))
        try:  # the first call compiles (or loads the cached kernel)
            first = [next(chunks)]
        except jit.BUILD_ERRORS as exc:  # numba / LLVM could not build the kernel here
            if backend != "auto":
                raise BackendError(f"backend={backend!r}: the compiled kernel failed to "
                                   f"build here ({type(exc).__name__}: {exc})") from exc
            chosen.failed(exc)
        else:
            yield _ran(first.pop(), chosen.name)  # popped: no reference held to its arrays
            for chunk in chunks:
                yield _ran(chunk, chosen.name)
            return
        chunk_size = numpy_chunk
    # the cost model's rent: measured, per chunk, where the model chose numpy
    rent = covered and backend == "auto" and opt.numba == "auto"
    for sl in chunk_slices(nf, _bytes_per_freq(sizes, keep), chunk_size, settings=opt):
        t0 = time.perf_counter()
        cache: dict = {}
        blocks = []
        for ln in links:  # repeated (periodic) substructures share one set of blocks
            if id(ln) not in cache:
                cache[id(ln)] = ln.blocks(sl)
            blocks.append(cache[id(ln)])
        q = {k: v[sl] for k, v in forces.items()}
        out = emm_chunk(blocks, start_kind, start[sl], end_kind, end[sl], keep, rcond,
                        settings=opt, interface_forces=q, terms=terms)
        if rent:
            opt.cost_model.pay(time.perf_counter() - t0)
        yield _ran((sl, *out), "numpy")


def _ran(chunk: tuple, backend: str) -> tuple:
    """A chunk ``(slice, forces, velocities, extra)`` with ``extra["backend"]`` said."""
    chunk[3]["backend"] = backend
    return chunk


#: Frequencies per chunk of a ``keep="power"`` solve without its forces and velocities:
#: enough lane blocks for two workers (:data:`._numba.MIN_BLOCKS` each); the boundary
#: relations of a chunk are ``m (r^2 + r) 16`` bytes per frequency.
POWER_LANE_CHUNK = 128

#: Bytes of one segment's kernel call in a ``keep="power"`` solve: its lane scratch
#: (``[G_k | h_k]``, ``F``, ``V`` for 16 lanes) and its outputs on the chunk.  Sets the
#: segment length; the calls' set-up (~0.3 ms each, two per segment and chunk) is what
#: longer segments save.
SEGMENT_BYTES = 4e6


def segment_bounds(links: Sequence[Link], sizes: list[int], nf: int, lanes: int) -> list[int]:
    """Interfaces ``0 = b_0 < b_1 < .. < b_m = n`` (0-based) where a ``keep="power"``
    solve cuts the chain into segments of about :data:`SEGMENT_BYTES` each.

    A cut ``b`` is placed only after a mobility (``links[b - 1]``), whose velocity
    ``V_(b-1)`` then depends on forces only: every velocity is computed inside one
    segment's call exactly as in one pass over the whole chain (a series element's needs
    ``V_(b)``, which the segment's end would give by another formula); and never at an
    interface of no DOFs.
    """
    n = len(links)
    per = [16.0 * lanes * (sizes[k + 1] * (sizes[k] + 1) + 4 * sizes[k]) + 32.0 * nf * sizes[k]
           for k in range(n)]
    length = max(4, int(SEGMENT_BYTES // max(sum(per) / max(n, 1), 1.0)))
    bounds = [0]
    b = length
    while b < n - 1:
        while b < n - 1 and (links[b - 1].kind != "mobility" or sizes[b] == 0):
            b += 1
        if b >= n - 1:
            break
        bounds.append(b)
        b += length
    bounds.append(n)
    return bounds


def segment_chunks(jit, links, sizes, start_kind, start, end_kind, end, slices, rcond,
                   opt: Settings, terms, workers: int, own: bool, mode: str = "fv",
                   power_out: np.ndarray | None = None):
    """The kernel's chunks of a ``keep="power"`` solve, the chain in segments.

    Per chunk, segments last to first, a backward-only call (:func:`._numba.emm_numba`'s
    ``back``) gives ``V_b = M_e F_b + u`` at each cut ``b``; a segment's loaded end is
    then exactly a series element of compliance ``M_e`` with the end velocity ``u`` (the
    kernel starts the sweep there with ``M_e``, ``u`` bit for bit).  Then first to last,
    each segment is solved from the force the previous one found, one step earlier than
    its cut (so the velocity at the cut has its neighbour for the cancellation guard, as
    in one pass).  Each interface's F and V, each step's audit terms and the rcond are
    taken from the one call that computes them as the whole-chain call does, so the
    powers are the whole chain's bit for bit; the extra cost is one more backward sweep.
    Memory: the segments' lane scratch, the chunk's cut relations and its powers (and,
    with ``mode="fv"``, its stacked F and V), however long the chain.  The powers go to
    ``power_out[sl]`` if given.

    ``mode``, with ``own``: ``"fv"`` yields the chunk's F and V (as ``extra["stacks"]``
    too) for the audit; ``"norms"`` yields instead their norms ``extra["norms"] = (f, v)``
    ``(n+1, nf_chunk)``, taken from each segment's values as it is solved
    (:func:`._numba_audit.interface_norms`, once the audit's passes are built; ``"fv"``
    until then), and ``extra["values"]``, which solves the chunk again in ``"fv"`` mode
    for an audit that needs the values after all (a doubtful frequency, a sum that is not
    finite).  ``"only"``: neither.
    """
    n = len(links)
    bounds = segment_bounds(links, sizes, slices[0].stop - slices[0].start, jit.LANES)
    m = len(bounds) - 1
    offs = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    robust, cancel = opt.robust_velocity, _linalg.CANCELLATION

    which = jit.variant(links, start_kind, end_kind)  # every call in the chain's code
    counted = mode == "norms" and own
    if counted:  # the norms need the audit's passes: rent or buy, for all the chunks
        numba = backends.get("numba")
        _numba_audit = numba.audit()
        nf_all = sum(sl.stop - sl.start for sl in slices)
        if _numba_audit is None or not numba.audit_ready(
                _numba_audit.work(n, nf_all, len(slices)), opt.cost_model):
            mode = "fv"
    elif mode == "norms":
        mode = "fv"
    fv = mode == "fv"
    norms = mode == "norms"

    def call(seg, seg_sizes, sk, sv, ek, ev, back=False):
        # a segment's call does ~100 steps: one lane block per worker pays for its thread
        # (the audited chunks are a few blocks: their F and V are held for the audit)
        return jit.emm_numba(seg, seg_sizes, sk, sv, ek, ev, slice(None), rcond and not back,
                             robust, cancel, terms, workers, own and not back, back, which,
                             min_blocks=1)

    for sl in slices:
        nfc = sl.stop - sl.start
        views: dict = {}

        def local(ln, views=views, sl=sl):  # the chunk's view of a link (shared by repeats)
            if id(ln) not in views:
                views[id(ln)] = Link(ln.kind, ln.matrix[sl], ln.n_in, ln.name)
            return views[id(ln)]

        cuts: list = [None] * (m + 1)

        def tail(j, sl=sl, cuts=cuts, local=local):  # segment j's links, and its end: the
            # chain's, or the next cut's relation as a series element and a velocity
            seg = [local(ln) for ln in links[bounds[j]:bounds[j + 1]]]
            if j + 1 == m:
                return seg, [], end_kind, end[sl]
            Me, u = cuts[j + 1]
            rb = sizes[bounds[j + 1]]
            return seg + [Link("series", Me, rb, "(cut)")], [rb], "velocity", u

        for j in range(m - 1, 0, -1):
            seg, more, ek, ev = tail(j)
            seg_sizes = sizes[bounds[j]:bounds[j + 1] + 1] + more
            cuts[j] = call(seg, seg_sizes, "force", np.zeros((nfc, sizes[bounds[j]]), complex),
                           ek, ev, back=True)
        P = np.empty((nfc, n + 1)) if power_out is None else power_out[sl]
        rc = np.ones(nfc) if rcond else None
        Fs = np.empty((nfc, offs[-1] if fv else 0), complex)  # the audit's F and V
        Vs = np.empty((nfc, offs[-1] if fv else 0), complex)
        if own:
            Sz, Dq = np.empty((n, nfc)), np.empty((n, nfc))
            Ip = np.empty((n + 1, nfc))
            # with the norms, the sums of squares are read per segment only (the audit's
            # pass on given norms does not read them): not held for the chunk
            If2, Iv2 = (None, None) if norms else (np.empty((n + 1, nfc)) for _ in range(2))
        if norms:
            fN, vN = np.empty((n + 1, nfc)), np.empty((n + 1, nfc))
            norms_ok = True
        Fprev = None
        for j in range(m):
            lo = bounds[j] - 1 if j else 0  # one step before the cut (see above)
            seg, more, ek, ev = tail(j)
            if j:
                seg = [local(links[lo])] + seg
            seg_sizes = sizes[lo:bounds[j + 1] + 1] + more
            sk, sv = (start_kind, start[sl]) if j == 0 else ("force", Fprev)
            F, V, extra = call(seg, seg_sizes, sk, sv, ek, ev)
            a = bounds[j]  # interfaces a..b and steps a..b-1 (global) are this call's
            b = bounds[j + 1] if j + 1 == m else bounds[j + 1] - 1
            base = F[0].base  # the call's stacked outputs, interface 1 first
            width = sum(seg_sizes[:b - lo + 1])
            c0, c1 = offs[a] - offs[lo], offs[b + 1] - offs[lo]
            fr, fi = base.real[:, :width], base.imag[:, :width]
            vbase = V[0].base
            prod = fr * vbase.real[:, :width]
            prod += fi * vbase.imag[:, :width]
            starts = (offs[lo:b + 1] - offs[lo])
            P[:, a:b + 1] = 0.5 * segment_sums(prod, starts, np.asarray(seg_sizes[:b - lo + 1])
                                            ).T[:, a - lo:]
            if fv:
                Fs[:, offs[a]:offs[b + 1]] = base[:, c0:c1]
                Vs[:, offs[a]:offs[b + 1]] = vbase[:, c0:c1]
            if rc is not None:
                np.minimum(rc, extra["rcond"], out=rc)
            if own:
                s_, d_, f2, v2, p_ = extra["own"]
                hi = min(b, n - 1) if j + 1 == m else b  # the cut's series step: not ours
                Sz[a:hi + 1] = s_[a - lo:hi - lo + 1]
                Dq[a:hi + 1] = d_[a - lo:hi - lo + 1]
                for dst, src in ((If2, f2), (Iv2, v2), (Ip, p_)):
                    if dst is not None:
                        dst[a:b + 1] = src[a - lo:b - lo + 1]
            if norms and norms_ok:  # from this call's values, before they are dropped
                rows = slice(a - lo, b - lo + 1)  # interfaces a..b, their columns here
                cols = np.ascontiguousarray(offs[a:b + 2] - offs[lo], dtype=np.int64)
                assert _numba_audit is not None  # norms: the passes were ready
                got = _numba_audit.interface_norms(f2[rows], v2[rows], (base, vbase, cols),
                                                   workers)
                if got is None:  # a sum not finite: the audit takes the values
                    norms_ok = False
                else:
                    fN[a:b + 1], vN[a:b + 1] = got
            if j + 1 < m:  # the force one step before the next cut
                k = bounds[j + 1] - 1 - lo
                Fprev = np.ascontiguousarray(F[k])
            del F, V, extra, base, vbase, prod
        out: dict = {"rcond": rc, "power": P}
        if own:
            out["own"] = KernelTerms(Sz, Dq, If2, Iv2, Ip)
        if counted:  # this chunk's audit work is counted already (audit_ready)
            out["counted"] = True
        if fv:  # the audit reads them as stacks: not rediscovered from 10^4 views
            out["stacks"] = (Fs, Vs, np.asarray(offs, np.int64))
        if norms:
            if norms_ok:
                out["norms"] = (fN, vN)

            def values(sl=sl):  # the chunk again, its F and V kept
                return next(segment_chunks(jit, links, sizes, start_kind, start, end_kind,
                                           end, [sl], rcond, opt, terms, workers, own, "fv"))

            out["values"] = values
        Fl = [Fs[:, offs[k]:offs[k + 1]] for k in range(n + 1)] if fv else None
        Vl = [Vs[:, offs[k]:offs[k + 1]] for k in range(n + 1)] if fv else None
        yield sl, Fl, Vl, out


def _workers(opt: Settings, sizes: list[int] | None, lanes: int) -> int:
    """``opt.workers``, fewer if their kernel scratch would exceed the memory budget
    (``sizes`` None: a ``keep="power"`` solve's, whose scratch is a segment's).

    Each worker holds ``[G_k | h_k]`` of the whole chain and its lane forces and
    velocities for ``lanes`` frequencies (108 + 31 MB at n = 10^4, r = 6): on a long
    chain a second worker would add as much as the budget allows a chunk's outputs.
    """
    if sizes is None:
        return max(1, min(opt.workers, int(opt.memory_budget // SEGMENT_BYTES)))
    per = sum(sizes[k + 1] * (sizes[k] + 1) for k in range(len(sizes) - 1))
    scratch = 16.0 * lanes * (per + 2 * sum(sizes))
    return max(1, min(opt.workers, int(opt.memory_budget // max(scratch, 1.0))))


def _velocity(b: StepBlocks, prev: StepBlocks | None, down: list, up: list, k: int,
              robust: bool) -> np.ndarray:
    """``V_k`` of a mobility ``S_k``, recovered from whichever side cancels less.

    ``V_k = m11 F_k - m12 F_(k+1)`` (``S_k``'s inputs) or ``m21' F_(k-1) - m22' F_k``
    (``S_(k-1)``'s outputs) are equal in exact arithmetic.  Next to an isolator with a
    small mid mass both terms of the first are ~``1/(j w M)`` and cancel, amplifying the
    forces' round-off; where that is detected (cheap norms) the other side is computed
    too and, per frequency, the one with less cancellation kept.  ``down[k]`` is the
    force on ``S_k``'s inputs, ``up[k]`` the one ``S_(k-1)``'s outputs carry (they differ
    by an interface force only).
    """
    if not robust:
        assert b.top is not None  # a mobility step's blocks
        return matvec(b.top, np.concatenate([down[k], -up[k + 1]], axis=1))
    assert b.m11 is not None and b.m12 is not None
    t1, t2 = matvec(b.m11, down[k]), matvec(b.m12, up[k + 1])
    if prev is None or prev.kind != "mobility" or t1.shape[1] == 0:
        return t1 - t2

    def other():
        s1, s2 = matvec(prev.m21, down[k - 1]), matvec(prev.m22, up[k])
        return s1, s2, s1 - s2

    return least_cancelling((t1, t2, t1 - t2), other, fro)


def emm_chunk(
    blocks: Sequence[StepBlocks],
    start_kind: str,
    start: np.ndarray,
    end_kind: str,
    end: np.ndarray,
    keep: bool = False,
    rcond: bool = True,
    *,
    settings: Settings | None = None,
    interface_forces: dict[int, np.ndarray] | None = None,
    terms: tuple[str, str] = MOBILITY_TERMS,
) -> tuple[list, list, dict]:
    """The EMM recursion on one chunk of :class:`~.step.StepBlocks`.

    ``interface_forces`` maps a 0-based inner interface to its external force on this
    chunk.  An exactly singular step raises :class:`numpy.linalg.LinAlgError` naming its
    substructure (``terms`` word it for the chain read: primal or dual).
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    Q = interface_forces or {}
    n = len(blocks)
    nf, re = end.shape
    matrix_tail = keep  # carry N_k (keep) or only the vector u_k = N_k w
    track = keep or bool(Q) or bool(np.any(end != 0))
    steps: list[StepResult | None] = [None] * n
    Me_list: list = [None] * (n + 1)
    N_list: list = [None] * (n + 1)
    rc = np.ones(nf) if rcond else None
    w = end

    # -- start: the downstream relation at the last interface the recursion condenses
    last = n - 1
    if end_kind == "velocity":
        Me = np.zeros((nf, re, re), dtype=complex)
        tail = np.array(eye(nf, re)) if matrix_tail else w[:, :, None].copy()
        first = last
        Me_list[n], N_list[n] = Me, tail
    else:
        b = blocks[last]
        assert b.m11 is not None and b.m12 is not None  # a force end: a mobility step
        Me = b.m11
        tail = -b.m12 if matrix_tail else -matvec(b.m12, w)[:, :, None]
        first = last - 1
        Me_list[last], N_list[last] = Me, tail
    if not track:
        tail = tail[:, :, :0]

    # -- backward sweep: one step per substructure
    for k in range(first, -1, -1):
        try:
            st = condense(blocks[k], Me, tail, rcond, Q.get(k + 1), opt.small_r)
        except np.linalg.LinAlgError:
            raise np.linalg.LinAlgError(
                f"substructure {blocks[k].name!r}: {terms[0]} is exactly singular at some "
                "frequency") from None
        steps[k] = st
        Me, tail = st.equivalent_mobility, st.tail
        if rc is not None and st.rcond is not None:
            np.minimum(rc, st.rcond, out=rc)
        if keep:  # otherwise only the step matrices are stored
            Me_list[k], N_list[k] = Me, tail

    # -- F_1
    if start_kind == "force":
        F1 = start
    else:
        u1 = (matvec(tail, w) if matrix_tail else tail[:, :, 0]) if track else 0.0
        try:
            F1, rc1 = solve_rcond(Me, (start - u1)[..., None])
            if np.any(rc1 < np.finfo(float).eps):
                # no digit left: singular in exact arithmetic (LAPACK's pivot is round-off,
                # where the compiled LU finds an exact zero); say so, as both paths did
                raise np.linalg.LinAlgError("singular")
        except np.linalg.LinAlgError:
            raise np.linalg.LinAlgError(
                f"substructure {blocks[0].name!r}: {terms[1]} at its input (interface 1) "
                "is exactly singular at some frequency") from None
        F1 = F1[..., 0]
        if rc is not None:
            np.minimum(rc, rc1, out=rc)

    minus = (-w if matrix_tail else -np.ones((nf, 1), complex)) if track else None
    down, velocities = forward_and_recover(blocks, steps, F1, w, end_kind, minus, Q,
                                           opt.robust_velocity)
    extra: dict = {"rcond": rc}
    if keep:
        extra["Me"], extra["N"] = Me_list, N_list
    return down, velocities, extra


def forward_and_recover(
    blocks: Sequence[StepBlocks],
    steps: Sequence[StepResult | None],
    F1: np.ndarray,
    w: np.ndarray,
    end_kind: str,
    minus: np.ndarray | None,
    Q: dict[int, np.ndarray],
    robust: bool,
) -> tuple[list, list]:
    """Every ``F_k`` and ``V_k`` from the stored steps and ``F_1``.

    The forward sweep ``F_(k+1) = [G_k | h_k] @ [F_k; minus]`` (``minus``: ``-1`` or ``-w``
    columns, None if nothing is carried; ``steps[k]`` None where the end force is
    prescribed), then the velocities from the last interface back.  Shared by the chain
    solve and :meth:`vibropower.solvers.incremental.ChainState.solve`.
    """
    n = len(blocks)
    down, up = [F1], [F1]  # forces on S_k's inputs, and carried by S_(k-1)'s outputs
    for k in range(n):
        st = steps[k]
        f = w if st is None else st.forward(down[k], minus)
        up.append(f)
        down.append(f + Q[k + 1] if k + 1 in Q else f)
    velocities: list = [None] * (n + 1)
    if end_kind == "velocity":
        velocities[n] = w
    else:
        b = blocks[n - 1]
        assert b.m21 is not None and b.m22 is not None
        velocities[n] = matvec(b.m21, down[n - 1]) - matvec(b.m22, w)
    for k in range(n - 1, -1, -1):
        b = blocks[k]
        if b.kind == "series":
            assert b.compliance is not None
            velocities[k] = velocities[k + 1] + matvec(b.compliance, down[k])
        elif b.kind == "shunt":  # V_(k+1) = -V_k
            velocities[k] = -velocities[k + 1]
        else:
            velocities[k] = _velocity(b, blocks[k - 1] if k else None, down, up, k, robust)
    return down, velocities
