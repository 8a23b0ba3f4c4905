"""The audited solve of a chain: method, backend, audit, fallback.

:func:`solve_chain` is what :meth:`vibropower.Chain.solve` runs
(:data:`vibropower.core.providers.solve_chain`): it reads the settings once, picks the
method (``auto``: the progressive order of :func:`progressive_order`, then the direct
solve if the audit doubts a result), runs the solvers of :mod:`vibropower.solvers`
(numpy or compiled, :mod:`vibropower.solvers.backends`), audits the result
(:mod:`vibropower.audit.checks`) and warns of what the audit found.  It sits above
both: the solvers know nothing of the audit.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..audit import checks
from ..audit.checks import POWER_TOL, finite_rows
from ..core import providers
from ..core.errors import InputError, NotApplicableError, NumericalWarning, SingularSystemError
from ..core.limits import check_memory, count_argument, matrix_stack_bytes
from ..solvers import METHODS
from ..solvers.assembly_direct import solve_direct
from ..solvers.direct import DENSE_LIMIT
from ..solvers.eim import eim_chunks, solve_eim
from ..solvers.emm import emm_chunks, solve_emm
from ..solvers.settings import OPTIONS, check_backend
from ..systems.results import Result, SolveTerms
from ..systems.system import restricted
from .power import gather_power

__all__ = ["solve_chain", "progressive_order", "KEEP"]


def solve_chain(
    chain, start_kind, start, end_kind, end, method="auto", keep=False, check=True,
    chunk_size=None, backend="auto", workers=None, outputs="all",
):
    """Solve ``chain`` with the given boundary values; see :meth:`vibropower.Chain.solve`.

    With ``check``, the result's power balance, passivity and conditioning are checked
    and any doubt is raised as a :class:`~vibropower.core.errors.NumericalWarning`.  The
    settings are read from :data:`OPTIONS` once, here, and passed to the solvers.
    ``outputs="power"`` (``Chain.solve(keep="power")``) streams the progressive solve
    frequency chunk by chunk and keeps only the interface powers (and the audit, made
    per chunk: every finding is per frequency, so it is the whole sweep's).

    Parameters
    ----------
    chain : vibropower.Chain
        The chain to solve.
    start_kind, end_kind : {"force", "velocity"}
        What is prescribed at interface 1 and at interface n+1.
    start, end : numpy.ndarray
        The prescribed ``F_1`` or ``V_1`` and ``V_(n+1)`` or ``F_(n+1)``, complex,
        ``(nf, r_1)`` and ``(nf, r_(n+1))``, as :meth:`~vibropower.Chain.boundary_values`
        returns them (not validated again).
    method : {"auto", "progressive", "emm", "eim", "direct"}
        As :meth:`~vibropower.Chain.solve`.
    keep : bool
        Keep the equivalent matrices and transmissibilities: ``Chain.solve``'s
        ``keep_matrices`` (not its ``keep``, which is ``outputs`` here).
    check : bool
        Audit the result and warn (:class:`~vibropower.core.errors.NumericalWarning`);
        under ``"auto"`` a doubtful progressive result also moves on to the next solver.
    chunk_size : int, optional
        Frequencies per chunk of the progressive solvers; default from :data:`OPTIONS`.
    backend : {"auto", "numpy", "numba"}
        As :meth:`~vibropower.Chain.solve`.
    workers : int, optional
        Threads of the compiled kernel for this solve; default ``OPTIONS["workers"]``.
    outputs : {"all", "power"}
        ``Chain.solve``'s ``keep``: every ``F_k`` and ``V_k``, or the powers only.

    Returns
    -------
    vibropower.systems.results.Result

    Raises
    ------
    InputError
        A bad ``method``, ``outputs``, ``backend``, ``workers`` or ``chunk_size``, or
        ``outputs="power"`` with ``keep``.
    SingularSystemError
        The last solver tried is singular (the frequencies are named).
    NotApplicableError
        No solver tried applies to this chain.
    """

    if not isinstance(method, str) or method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not isinstance(outputs, str) or outputs not in KEEP:
        raise InputError(f"keep must be one of {', '.join(map(repr, KEEP))}, got "
                         f"{outputs!r}")
    if outputs == "power" and keep:
        raise InputError("keep='power' keeps no equivalent matrices: drop keep_matrices")
    chunk_size = count_argument(chunk_size, "chunk_size")
    check_backend(backend)
    settings = OPTIONS.snapshot(workers=workers)
    subs = chain.substructures
    case = {("force", "velocity"): 1, ("velocity", "velocity"): 2,
            ("force", "force"): 3, ("velocity", "force"): 4}[(start_kind, end_kind)]
    if method in ("auto", "progressive"):
        order = progressive_order(subs, case)
        if method == "auto":
            order.append("direct")
    else:
        order = [method]
    reasons = []
    for m in order:
        try:
            if outputs == "power":
                result, report, finite = _solve_power(
                    chain, m, case, start_kind, start, end_kind, end, chunk_size, backend,
                    settings, check, reasons)
                raise _Solved
            with np.errstate(all="ignore"):
                if m in ("emm", "eim"):
                    run = solve_emm if m == "emm" else solve_eim
                    F, V, mats = run(subs, start_kind, start, end_kind, end, keep,
                                     chunk_size=chunk_size, backend=backend,
                                     settings=settings, own=check)
                else:
                    _check_direct_memory(subs, chain.omega.size)
                    F, V, mats = solve_direct(subs, start_kind, start, end_kind, end)
        except _Solved:
            if check:
                doubt = _doubt(result, report) if np.all(finite) else (
                    f"{m}: non-finite results (a matrix to invert is singular)")
                if method == "auto" and m != "direct" and doubt:
                    reasons.append(doubt)
                    continue
                _warn_power(result, report, finite)
            return result
        except NotApplicableError as exc:
            reasons.append(f"{m}: {exc}")
            continue
        except np.linalg.LinAlgError as exc:
            detail = str(exc)
            if not detail or detail == "Singular matrix":
                detail = "a matrix to invert is exactly singular at some frequency"
            msg = f"{m}: {detail} (case {case}: {_SINGULAR_HINT[case]})"
            if m == order[-1]:
                msg += _where_singular(m, subs, chain.omega, start_kind, start, end_kind, end)
            if m == order[-1]:
                raise SingularSystemError("; ".join([*reasons, msg])) from None
            # a recursion step can be singular where the whole system is not (an
            # all-zero data block, say): try the next solver, and say so in the notes
            reasons.append(msg)
            continue
        ran = mats.pop("backend", "numpy")  # the direct solve: numpy and LAPACK
        result = Result(
            omega=chain.omega,
            forces=tuple(F),
            velocities=tuple(V),
            names=chain.names,
            case=case,
            method=m,
            notes=tuple(reasons),
            substructures=subs,
            backend=ran,
            terms=SolveTerms.take(mats),
            matrices=mats,
        )
        if check:
            report = None if _nonfinite(result) else result.check()
            doubt = _doubt(result, report)
            if method == "auto" and m != "direct" and doubt:
                # a doubtful recursion result is not an answer: try the next solver
                reasons.append(doubt)
                continue
            _warn(result, report)
        return result
    raise NotApplicableError("; ".join(reasons))


#: Values of ``Chain.solve``'s ``keep``: every F_k and V_k, or the interface powers only.
KEEP = ("all", "power")


class _Solved(Exception):  # noqa: N818 - control flow of solve_chain, never escapes
    """A ``keep="power"`` solve finished (leaves the solver's error handling)."""


def _solve_power(chain, m, case, start_kind, start, end_kind, end, chunk_size, backend,
                 settings, check, reasons):
    """Solver ``m`` streamed for the powers only: ``(result, report, finite)``."""

    subs = chain.substructures
    want_rc = settings.rcond
    P = np.empty((chain.omega.size, len(subs) + 1))  # the kernel writes its rows in place
    with np.errstate(all="ignore"):
        if m in ("emm", "eim"):
            run = emm_chunks if m == "emm" else eim_chunks
            # on the kernel: the chain in segments (lane scratch O(segment), not O(n)),
            # the forces and velocities gathered per chunk only for the audit
            chunks = run(subs, start_kind, start, end_kind, end, False, chunk_size,
                         want_rc, backend=backend,
                         settings=settings, own=check, power="fv" if check else "only",
                         power_out=P)
        else:  # the direct solve is for small systems: whole, then reduced
            _check_direct_memory(subs, chain.omega.size)
            F, V, mats = solve_direct(subs, start_kind, start, end_kind, end)
            want_rc = "rcond" in mats
            chunks = iter([(slice(0, chain.omega.size), F, V, mats)])
        P, rc, found, ran = gather_power(chunks, chain.omega, subs, chain.names, case, m,
                                         want_rc, check, out=P)
    matrices = {"rcond": rc} if want_rc else {}
    report = finite = None
    if check:
        finite = found.finite
        report = checks.report(chain.omega, subs, m, found, rc)
    if m == "direct":
        ran = "numpy"
    result = Result(omega=chain.omega, forces=(), velocities=(), names=chain.names,
                    case=case, method=m, matrices=matrices, notes=tuple(reasons),
                    substructures=subs, kept="power", power_values=P, audit=report,
                    backend=ran)
    return result, report, finite


def _warn_power(result, report, finite) -> None:
    """:func:`_warn` for a ``keep="power"`` result (its audit was made while solving)."""
    _say(result, ~finite, report)


def _check_direct_memory(subs, nf: int) -> None:
    """Refuse a dense direct solve whose (nf, N, N) system would exceed the memory limit."""

    N = sum(s.n_terminals for s in subs)  # the reduced system's unknowns
    if N <= DENSE_LIMIT:
        check_memory(
            matrix_stack_bytes(nf, N, copies=4.0),
            f"the direct solve ({N} unknowns on {nf} frequencies)",
        )


def _where_singular(m, subs, omega, start_kind, start, end_kind, end) -> str:
    """Which frequencies make solver ``m`` singular, found one at a time (error path only)."""

    solver = {"emm": solve_emm, "eim": solve_eim}.get(m)
    bad = []
    for i in range(omega.size):
        one = np.array([i])
        try:
            with np.errstate(all="ignore"):
                part = tuple(restricted(s, one) for s in subs)
                if solver is None:
                    solve_direct(part, start_kind, start[one], end_kind, end[one])
                else:
                    solver(part, start_kind, start[one], end_kind, end[one], False)
        except (np.linalg.LinAlgError, NotApplicableError):
            bad.append(i)
    if not bad:
        return ""
    shown = ", ".join(f"{omega[i]:.6g}" for i in bad[:5])
    more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
    return (
        f"; singular at {len(bad)} of {omega.size} frequencies ({shown}{more} rad/s): an "
        "undamped resonance exactly on the grid? add damping or leave that frequency out"
    )


def _nonfinite(result) -> bool:

    # one pass over the kernel's stacked outputs, not one per interface (~10 % of a solve)
    return not np.all(finite_rows(result))


def _doubt(result, report) -> str | None:
    """Why a result is no answer (non-finite, or powers that lost digits), or None."""
    if report is None:
        return f"{result.method}: non-finite results (a matrix to invert is singular)"
    if report.power_error is not None and np.any(report.power_error > POWER_TOL):
        return next(m for m in report.messages if "lost digits" in m)
    return None


def progressive_order(subs, case: int) -> list[str]:
    """Which recursion to try first: the one that inverts fewest substructure matrices.

    The paper uses EMM for cases 1-2 and EIM for 3-4; both recursions here handle all four
    cases.  Converting a mobility-native model (a beam, a rigid body) to an impedance, or
    the reverse, inverts a matrix that may be ill-conditioned and loses digits silently,
    so the recursion that takes the substructures in their own forms goes first; on a tie
    the paper's choice stands.

    Parameters
    ----------
    subs : sequence of Substructure
        The chain's substructures.
    case : {1, 2, 3, 4}
        The boundary case (the paper's numbering).

    Returns
    -------
    list of str
        ``["emm", "eim"]`` or ``["eim", "emm"]``.
    """
    need_emm = sum(s.form == "impedance" for s in subs)  # EMM inverts impedances
    need_eim = sum(s.form == "mobility" for s in subs)  # EIM inverts mobilities
    paper = ["emm", "eim"] if case in (1, 2) else ["eim", "emm"]
    if need_emm == need_eim:
        return paper
    return ["emm", "eim"] if need_emm < need_eim else ["eim", "emm"]


_SINGULAR_HINT = {
    1: "is a substructure's loaded output matrix singular?",
    2: "with V_1 prescribed the equivalent mobility at interface 1 must be invertible",
    3: "with F_1 prescribed the equivalent impedance at interface 1 must be invertible",
    4: "is a substructure's loaded output matrix singular?",
}


def _warn(result, report=None) -> None:
    """Warn of what the audit ``report`` found (made here when None), or of non-finite
    results (a report is only made of finite ones, so with one there is no scan)."""
    _say(result, ~finite_rows(result) if report is None else np.zeros(0, bool), report)


def _say(result, bad, report) -> None:
    """Warn of the non-finite rows ``bad`` if any, else of ``report``'s messages (the
    result's own audit when None), at the caller of ``Chain.solve``."""
    if np.any(bad):
        idx = np.nonzero(bad)[0]
        warnings.warn(
            f"{result.method}: non-finite results at {idx.size} frequencies (first "
            f"{result.omega[idx[0]]:.6g} rad/s): a matrix to invert is singular there",
            NumericalWarning,
            stacklevel=6,
        )
        return
    report = result.check() if report is None else report
    for msg in report.messages:
        warnings.warn(msg, NumericalWarning, stacklevel=6)


providers.solve_chain.provide(solve_chain)
