"""Progressive solver with equivalent impedance matrices (EIM), seed section 5.

EIM is the EMM recursion run on the *dual chain* (derived in ``docs/theory.md``): with
``s_k = (-1)^k`` per interface (``k = 0 .. n``, interface k+1), the dual variables

    F'_k = s_k V_k,    V'_k = s_k F_k

turn ``S_k``'s impedance relations ``F_k = z11 V_k + z12 V_(k+1)``,
``-F_(k+1) = z21 V_k + z22 V_(k+1)`` into the mobility relations
``V'_k = z11 F'_k - z12 F'_(k+1)``, ``V'_(k+1) = z21 F'_k - z22 F'_(k+1)``: the impedance
*is* the dual's mobility, unchanged.  A series element (``F_(k+1) = F_k``,
``V_k - V_(k+1) = C F_k``) becomes a shunt (``V'_(k+1) = -V'_k``,
``F'_k + F'_(k+1) = C V'_k``; :mod:`.step`), except at a prescribed-velocity end, where
it enters by its impedance ``[[C^-1, -C^-1], [-C^-1, C^-1]]``.  A prescribed force is a
prescribed dual velocity and vice versa.  The dual's equivalent mobility at interface k
is the equivalent impedance ``Z_ke`` and its VTM ``N'_k`` gives the force
transmissibility ``T_k = s_k s_n N'_k``; powers are unchanged
(``1/2 Re(F'^H V') = 1/2 Re(V^H F)``).  ``tests/test_dual.py`` checks this identity
against the direct solve and against the separate EIM recursion this replaced.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from ..core.substructure import Substructure
from ._gather import gather
from .emm import link_chunks, own_terms
from .settings import OPTIONS, Settings
from .step import Link
from .terms import KernelTerms

__all__ = ["solve_eim", "eim_chunks", "dual_links"]

#: Wording of the singular-step errors on the dual chain.
IMPEDANCE_TERMS = ("its loaded output matrix z22 + Z_e", "the equivalent impedance")

_SWAP = {"force": "velocity", "velocity": "force"}


def dual_links(subs: Sequence[Substructure], end_kind: str) -> list[Link]:
    """The dual chain: impedances read as mobilities, series elements as shunts.

    Raises :class:`~vibropower.core.errors.NotApplicableError` before any work if an
    impedance is missing.

    Parameters
    ----------
    subs : sequence of Substructure
        The chain ``S_1 .. S_n`` in order.
    end_kind : {"force", "velocity"}
        What is prescribed at interface n+1 (of the primal chain): with ``"velocity"`` a
        series ``S_n`` enters by its impedance, not as a shunt.

    Returns
    -------
    list of Link
        One per substructure: ``"mobility"`` links hold the impedance ``(nf, n, n)``
        read as the dual's mobility, ``"shunt"`` links the compliance ``(nf, r, r)``.
    """
    cache: dict = {}
    links = []
    for sub in subs:
        if id(sub) not in cache:
            if sub.form == "series":
                cache[id(sub)] = Link("shunt", sub.compliance(), sub.n_in, sub.name)
            else:
                cache[id(sub)] = Link("mobility", sub.impedance(), sub.n_in, sub.name)
        links.append(cache[id(sub)])
    if end_kind == "velocity" and subs[-1].form == "series":
        # A prescribed velocity is a prescribed dual force, and a shunt there has no
        # equivalent mobility: the last series element enters by its impedance.
        last = subs[-1]
        links[-1] = Link("mobility", last.impedance(), last.n_in, last.name)
    return links


def _signs(n_if: int) -> np.ndarray:
    return np.where(np.arange(n_if) % 2 == 0, 1.0, -1.0)


def solve_eim(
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
    settings: Settings | None = None,
    own: bool = False,
):
    """Solve a chain by the EIM recursion; arguments and returns as :func:`.emm.solve_emm`.

    ``matrices`` holds ``"equivalent_impedance"`` and ``"force_transmissibility"`` when
    ``keep``, and ``"rcond"`` (see :func:`~vibropower.solvers.emm.solve_emm`).

    Parameters
    ----------
    subs : tuple of Substructure
        The chain, each in impedance or series form (mobilities are inverted).
    start_kind, start, end_kind, end : optional
        The primal chain's boundary values, as :func:`.emm.solve_emm`: ``"force"`` or
        ``"velocity"``, ``(nf, r_1)`` and ``(nf, r_(n+1))``.
    keep : bool
        Return the EIMs ``Z_ke`` and FTMs ``T_k`` too.
    chunk_size, rcond, backend, settings : optional
        As :func:`.emm.solve_emm` (``rcond`` None: ``settings.rcond``).
    own : bool
        Where the compiled kernel runs, return the impedances' audit terms as
        ``matrices["own_terms"]``.

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        ``F_k`` and ``V_k`` for k = 1..n+1, each ``(nf, r_k)``, in the primal signs.
    matrices : dict
        As above.
    """
    opt = OPTIONS.snapshot() if settings is None else settings
    want_rc = opt.rcond if rcond is None else rcond
    links = dual_links(subs, end_kind)
    chunks = eim_chunks(subs, start_kind, start, end_kind, end, keep, chunk_size, want_rc,
                        backend=backend, settings=opt, own=own, _links=links)
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    F, V, mats = gather(
        chunks, end.shape[0], sizes, keep, want_rc, ("Ze", "T"),
        ("equivalent_impedance", "force_transmissibility"),
    )
    own_terms(mats, subs, links)
    return F, V, mats


def eim_chunks(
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
    _links: list[Link] | None = None,
) -> Iterator[tuple[slice, list, list, dict]]:
    """As :func:`~vibropower.solvers.emm.emm_chunks`, for EIM: EMM on the dual chain
    (the kernel's audit terms are the dual's, which are the impedances' own: the dual's
    ``x^H Z x`` is the primal's ``v^H Z v``, the sign ``s_k`` cancelling).

    Parameters
    ----------
    subs, start_kind, start, end_kind, end, keep : optional
        As :func:`solve_eim`.
    chunk_size, rcond, backend, settings, own, power, power_out : optional
        As :func:`~vibropower.solvers.emm.emm_chunks` (``rcond`` default True; the
        dual's powers are the primal's).

    Yields
    ------
    slice, forces, velocities, extra
        The chunk's frequency indices, its primal ``F_k`` and ``V_k`` (each
        ``(nf_chunk, r_k)``) and ``extra``: ``"rcond"``; with ``keep``, per interface
        ``"Ze"`` and ``"T"``; with ``own``, where the kernel ran, ``"own_terms"``.
    """
    links = dual_links(subs, end_kind) if _links is None else _links
    n = len(subs)
    s = _signs(n + 1)
    # the dual boundary values: force <-> velocity, times s_k (s_0 = 1)
    dual_end = end if s[n] > 0 else -end
    for sl, Fd, Vd, extra in link_chunks(
            links, _SWAP[start_kind], start, _SWAP[end_kind], dual_end, keep, chunk_size,
            rcond, backend=backend, settings=settings, terms=IMPEDANCE_TERMS, own=own,
            power=power, power_out=power_out):
        forces = None if Vd is None else [v if s[k] > 0 else -v for k, v in enumerate(Vd)]
        velocities = None if Fd is None else [f if s[k] > 0 else -f
                                              for k, f in enumerate(Fd)]
        out: dict = {"rcond": extra["rcond"]}
        if "power" in extra:  # 1/2 Re(V'^H F'), the same products: bit for bit the same
            out["power"] = extra["power"]
        if "own" in extra:  # the dual's |F'|, |V'| are the primal's |V|, |F|; P the same
            Sz, Dq, f2, v2, p = extra["own"]
            out["own"] = KernelTerms(Sz, Dq, v2, f2, p)
            if _links is None:  # streamed: each chunk says which terms are the audit's
                own_terms(out, subs, links)
        if keep:
            out["Ze"] = extra["Me"]
            out["T"] = [None if N is None else (N if s[k] * s[n] > 0 else -N)
                        for k, N in enumerate(extra["N"])]
        yield sl, forces, velocities, out
