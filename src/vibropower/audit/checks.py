"""Numerical honesty: is a solved chain's power balance closed, its data passive?

For each substructure the power it absorbs is computed twice: from the interface values,
``P_k - P_(k+1)``, and from its own matrix and the solved forces (or velocities),
``1/2 Re(f^H Y f)`` (``1/2 Re(v^H Z v)``, ``1/2 Re(F^H C F)`` for a series element).
They agree to round-off when the solve is accurate; their difference, relative to
``1/2 |f| |v|``, is the balance residual.  A substructure that absorbs negative power is
non-passive (measured FRFs can be); that is reported, not hidden.

The balance closes for any result that satisfies each substructure's equations to
round-off, so it cannot see digits lost to cancellation (a stiff spring under a light
mass, a huge mobility beside a small one).  Where a cheap cancellation indicator says
digits may be lost, the powers' error is estimated by one step of iterative refinement
on the monolithic system of :mod:`vibropower.solvers.direct`, its residual taken in
extended precision (:func:`power_error`); that estimate decides, not the indicator.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core import providers
from ..core.tolerances import BALANCE_TOL, POWER_FLOOR, POWER_TOL, RCOND_TOL
from ..solvers._gather import segment_sums, stacked_blocks
from ..solvers._linalg import matvec
from ..systems.system import chain_path, dof_fields, interface_fields
from .refinement import refine

__all__ = [
    "CheckReport",
    "near_singular",
    "own_power",
    "check_result",
    "power_error",
    "doubtful_frequencies",
    "BALANCE_TOL",
    "RCOND_TOL",
    "POWER_TOL",
    "POWER_FLOOR",
    "Findings",
    "AuditSummary",
    "audit_arrays",
    "report",
    "summarise",
]

_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_result` found.

    Attributes
    ----------
    ok : bool
        True when nothing was flagged.
    messages : tuple of str
        One line per problem, naming the substructure and the frequencies concerned.
    balance_residual : numpy.ndarray
        Shape ``(nf, n)``: per frequency and substructure, the power balance residual.
    absorbed : numpy.ndarray
        Shape ``(nf, n)``: power absorbed by each substructure from its own matrix, W.
    rcond : numpy.ndarray or None
        Shape ``(nf,)``: worst reciprocal condition number the solver met, if it
        reported one.
    power_error : numpy.ndarray or None
        Shape ``(nf, n+1)``: estimated relative error of each interface power, where
        it was estimated (zero elsewhere: no sign of lost digits there); see
        :func:`power_error`.

    Notes
    -----
    The audit of a ``keep="power"`` solve keeps per-frequency summaries instead
    (:func:`summarise`): ``balance_residual`` ``(nf, 1)`` the largest over the
    substructures, ``absorbed`` ``(nf, 1)`` their sum, ``power_error`` ``(nf, 1)`` the
    largest over the interfaces; its messages are those of the full audit.
    """

    ok: bool
    messages: tuple[str, ...]
    balance_residual: np.ndarray
    absorbed: np.ndarray
    rcond: np.ndarray | None = field(default=None)
    power_error: np.ndarray | None = field(default=None, repr=False)

    def __str__(self) -> str:
        return "ok" if self.ok else "\n".join(self.messages)

    def __repr__(self) -> str:
        return f"CheckReport(ok={self.ok}, messages={len(self.messages)})"


def freq_list(omega: np.ndarray, mask: np.ndarray, total: int | None = None) -> str:
    """``"N frequencies (w1, ... rad/s)"`` of a boolean ``mask`` or an index array (of
    which only the first five are shown: with ``total``, the first five of ``total``)."""
    idx = np.nonzero(mask)[0] if mask.dtype == bool else mask
    n = idx.size if total is None else total
    shown = ", ".join(f"{omega[i]:.6g}" for i in idx[:5])
    more = f" and {n - 5} more" if n > 5 else ""
    return f"{n} frequencies ({shown}{more} rad/s)"


def near_singular(omega: np.ndarray, rcond: np.ndarray | None, rcond_tol: float) -> str | None:
    """The audit's finding on conditioning, the same words for a chain and an assembly.

    Parameters
    ----------
    omega : numpy.ndarray
        Angular frequencies, rad/s, ``(nf,)``.
    rcond : numpy.ndarray or None
        The solve's reciprocal condition estimate per frequency (None: not estimated).
    rcond_tol : float
        Below this a frequency's solve is near-singular.

    Returns
    -------
    str or None
        The message naming the frequencies, or None if there are none.
    """
    if rcond is None:
        return None
    low = rcond < rcond_tol
    if not np.any(low):
        return None
    return (f"near-singular solve (reciprocal condition down to {rcond.min():.2g}) at "
            f"{freq_list(omega, low)}: results there may have lost most of their digits")


def _norm(x: np.ndarray) -> np.ndarray:
    """Row 2-norms, scaled so that huge (but finite) values do not overflow."""
    # moduli first: a complex division by a subnormal maximum overflows, a real one
    # does not
    a = np.abs(x)
    m = np.max(a, axis=1, initial=0.0)
    safe = np.where(m > 0, m, 1.0)
    return m * np.linalg.norm(a / safe[:, None], axis=1)


def _sumsq(xs) -> np.ndarray:
    """``sum |x|^2`` over each row of each array of ``xs``: shape ``(len(xs), nf)``."""
    blocks = stacked_blocks(xs)
    if blocks is not None:
        # one pass over the whole stack instead of a few per interface
        base, starts, widths = blocks
        sq = base.real * base.real
        sq += base.imag * base.imag
        return segment_sums(sq, starts, widths)
    return np.array([np.einsum("fi,fi->f", x.real, x.real)
                     + np.einsum("fi,fi->f", x.imag, x.imag) for x in xs])


def _norms(xs, s: np.ndarray | None = None) -> np.ndarray:
    """:func:`_norm` of each array of ``xs``, shape ``(len(xs), nf)``, in one pass (or
    from their sums of squares ``s``, as the compiled kernel returns them)."""
    s = _sumsq(xs) if s is None else s
    out = np.sqrt(s)
    # The plain sum of squares is accurate unless it overflows or its largest term is
    # subnormal; there (and where a value is NaN or inf) the scaled norm decides.
    redo = ~(np.isfinite(s) & (s >= 1e-280))
    for k in np.nonzero(np.any(redo, axis=1))[0]:
        rows = redo[k]
        out[k, rows] = _norm(xs[k][rows])
    return out


def _finite(xs) -> np.ndarray:
    """Rows finite in every array of ``xs``."""
    blocks = stacked_blocks(xs)
    if blocks is not None:
        return np.all(np.isfinite(blocks[0]), axis=1)
    ok = np.ones(xs[0].shape[0], dtype=bool)
    for x in xs:
        ok &= np.all(np.isfinite(x), axis=1)
    return ok


class _Norms:
    """Each interface's force and velocity norms and power, computed once per check.

    The audit needs them per substructure several times over (balance scale, round-off
    noise, cancellation indicator, power floor); recomputing them there cost ~8x the
    solve on an 80-step chain.  Rows are interfaces: ``f[k]`` is ``|F_(k+1)|``, shape
    ``(n+1, nf)``.
    """

    @classmethod
    def of(cls, result, nrm) -> _Norms:
        """From the compiled pass's ``(f, v, fj, vj, fmax, vmax)``
        (the first item of :func:`.solvers._numba_audit.audit`) and the kernel's terms."""
        self = cls.__new__(cls)
        self.f, self.v, self.fj, self.vj, self.fmax, self.vmax = nrm
        self.own = _terms(result)
        self.p = self.own[5]
        self._size = {}
        return self

    def __init__(self, result):
        F, V = result.interface_forces, result.interface_velocities
        terms = _terms(result)
        if terms is not None:  # the kernel's sums, taken while it solved
            self.f = _norms(F, terms[3])
            self.v = _norms(V, terms[4])
            self.p = terms[5]
        else:
            self.f = _norms(F)
            self.v = _norms(V)
        bf, bv = (None, None) if terms is not None else (stacked_blocks(F), stacked_blocks(V))
        if terms is not None:
            pass
        elif bf is not None and bv is not None and np.array_equal(bf[2], bv[2]):
            # 1/2 Re(F^H V) of every interface from one product of the stacks
            prod = bf[0].real * bv[0].real
            prod += bf[0].imag * bv[0].imag
            self.p = 0.5 * segment_sums(prod, bf[1], bf[2])
        else:
            from ..core.conventions import power

            self.p = np.array([power(f, v) for f, v in zip(F, V, strict=True)])
        # the chain's largest force and velocity norm per frequency (see _scales)
        self.fmax = np.max(self.f, axis=0)
        self.vmax = np.max(self.v, axis=0)
        # |[F_k, F_(k+1)]|, |[V_k, V_(k+1)]| of each substructure, (n, nf)
        self.fj = _joint(self.f[:-1], self.f[1:])
        self.vj = _joint(self.v[:-1], self.v[1:])
        self._size: dict[int, np.ndarray] = {}
        # the compiled kernel's reads of the matrices, made while it solved (solvers.emm:
        # own_terms): per substructure |Y| and 1/2 Re(x^H Y x), (n, nf), where valid
        self.own = terms

    def absorbed(self, k: int):
        """The kernel's own-matrix power of substructure ``k``, or None (not computed)."""
        if self.own is not None and self.own[2][k]:
            return self.own[1][k]
        return None

    def size(self, k: int, sub) -> np.ndarray:
        """Frobenius norm of substructure ``k``'s own matrix per frequency (cached per
        matrix: the repeated parts of a periodic chain share one array, read once)."""
        if self.own is not None and self.own[2][k]:
            return self.own[0][k]
        m = sub.matrix
        key = id(m)  # the substructures hold their matrices for the audit's lifetime
        if key not in self._size:
            if not m.shape[1]:
                self._size[key] = np.zeros(sub.omega.size)
            elif m.dtype == complex and m.flags.c_contiguous:
                # one real dot over the matrix's float view: no |X| temporary
                mf = m.reshape(m.shape[0], -1).view(float)
                self._size[key] = np.sqrt(np.einsum("fk,fk->f", mf, mf))
            else:
                self._size[key] = np.linalg.norm(m, axis=(1, 2))
        return self._size[key]


def _joint(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The norm of ``[x, y]`` from the norms ``a = |x|``, ``b = |y|``: no concatenation."""
    s = a * a + b * b
    out = np.sqrt(s)
    # hypot scales as _norm does (huge finite norms do not overflow) but costs ~8x:
    # only where the plain sum over- or underflows
    redo = ~(np.isfinite(s) & (s >= 1e-280))
    if np.any(redo):
        out[redo] = np.hypot(a[redo], b[redo])
    return out


def _own_size(sub, F1, F2, V1, V2, norms: _Norms | None = None, k: int = 0) -> np.ndarray:
    """``|X| |x|^2``: the size of the terms of ``x^H X x`` in the substructure's own form."""
    if sub.matrix.shape[1] == 0:
        return np.zeros(sub.omega.size)
    if norms is None:
        size = np.linalg.norm(sub.matrix, axis=(1, 2))
        nF1, fj, vj = _norm(F1), _joint(_norm(F1), _norm(F2)), _joint(_norm(V1), _norm(V2))
    else:
        size = norms.size(k, sub)
        nF1, fj, vj = norms.f[k], norms.fj[k], norms.vj[k]
    if sub.form == "series":
        return size * nF1**2
    if sub.form == "mobility":
        return size * fj**2
    return size * vj**2


def own_power(sub, f: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The power ``sub`` absorbs by its own matrix, W, ``(nf,)``: the audit's second
    value of it, for chains and assemblies alike.

    ``1/2 Re(f^H Y f)`` (mobility), ``1/2 Re(v^H Z v)`` (impedance: ``f = Z v``, so
    ``1/2 Re(f^H v) = 1/2 Re(v^H Z^H v) = 1/2 Re(v^H Z v)``), ``1/2 Re(f_in^H C f_in)``
    (a series element, from its input forces).

    Parameters
    ----------
    sub : Substructure
        The part.
    f, v : numpy.ndarray
        ``(nf, n)``: the forces applied to it at every terminal, inputs then outputs,
        and the velocities there.
    """
    if sub.form == "series":
        x = f[:, : sub.n_in]
    else:
        x = f if sub.form == "mobility" else v
    # X x by matvec: einsum for small blocks, batched BLAS above (einsum's complex loop
    # read a 100 x 100 block at 4 GB/s, 2/3 of the audit at r = 50); the three-operand
    # einsum loops over (f, i, j) without vectorising (~1.7x this)
    return 0.5 * np.einsum("fi,fi->f", np.conj(x), matvec(sub.matrix, x)).real


def _absorbed(sub, f_in, f_out_applied, v_in, v_out, norms: _Norms | None = None,
              k: int = 0):
    """Power absorbed by ``sub`` from its own matrix, and the scale 1/2 |f||v|."""
    if norms is None:
        nf_in = _norm(f_in)
        fj = _joint(nf_in, _norm(f_out_applied))
        vj = _joint(_norm(v_in), _norm(v_out))
    else:
        # |-F_(k+1)| = |F_(k+1)|
        nf_in, fj, vj = norms.f[k], norms.fj[k], norms.vj[k]
    if sub.form == "series":
        return own_power(sub, f_in, v_in), 0.5 * nf_in * _norm(v_in - v_out)
    # x = [x_in, x_out] in one buffer (the blocks are strided views of the solver's
    # stack); the form's other quantity is not read
    if sub.form == "mobility":
        d = own_power(sub, np.concatenate([f_in, f_out_applied], axis=1), v_in)
    else:
        d = own_power(sub, f_in, np.concatenate([v_in, v_out], axis=1))
    return d, 0.5 * fj * vj


def check_result(result, balance_tol: float = BALANCE_TOL, rcond_tol: float = RCOND_TOL):
    """Check a :class:`~vibropower.systems.results.Result` for imbalance and non-passivity.

    Parameters
    ----------
    result : Result
        A solved chain (it carries its substructures).
    balance_tol : float
        Flag balance residuals above this, relative to ``1/2 |f| |v|``.
    rcond_tol : float
        Flag frequencies where the solver's reciprocal condition estimate is below this.

    Returns
    -------
    CheckReport
    """
    rcond = result.rcond
    found = report(result.omega, result.substructures, result.method,
                   audit_arrays(result, balance_tol), rcond, balance_tol, rcond_tol)
    terms = _terms(result)
    # the kernel formed every interface power with its terms: no second pass over F, V
    powers = result.interface_powers().T if terms is None else terms[5]
    with np.errstate(invalid="ignore"):
        if np.isfinite(np.sum(powers)):  # one add: no inf, no NaN anywhere
            return found
    return with_power_overflow(found, result.omega, np.asarray(powers).T,
                               finite_rows(result))


def with_power_overflow(found: CheckReport, omega: np.ndarray, powers: np.ndarray,
                        finite: np.ndarray) -> CheckReport:
    """``found``, failed where the powers overflow although F and V are finite.

    ``1/2 Re(F^H V)`` of finite values can be inf (a 1e160 N drive): no balance then
    means anything, and ``inf - inf`` is NaN, which no tolerance test catches.

    Parameters
    ----------
    found : CheckReport
        The audit so far.
    omega : numpy.ndarray
        ``(nf,)`` rad/s.
    powers : numpy.ndarray
        ``(nf, m)`` W: the result's powers (interfaces, or parts).
    finite : numpy.ndarray
        ``(nf,)``: where the forces and velocities are finite (already reported).
    """
    over = finite & ~np.all(np.isfinite(powers), axis=1)
    if not np.any(over):
        return found
    return replace(found, ok=False, messages=(overflow_message(omega, over), *found.messages))


# The audit's lines, worded once for chains and assemblies alike.
def non_finite_message(omega: np.ndarray, mask: np.ndarray) -> str:
    """The line for forces or velocities that are NaN or inf at ``mask``."""
    return (f"non-finite forces or velocities at {freq_list(omega, mask)}: a matrix to "
            "invert is singular there, or the values overflow")


def overflow_message(omega: np.ndarray, mask: np.ndarray) -> str:
    """The line for powers that overflow where the forces and velocities are finite."""
    return (f"the powers overflow (the forces and velocities are finite, their products "
            f"are not) at {freq_list(omega, mask)}: scale the sources down")


def balance_message(name: str, worst: float, where: str) -> str:
    """The line for a part whose power balance does not close (``where``: its
    :func:`freq_list`)."""
    return (f"substructure {name!r}: power balance does not close (worst residual "
            f"{worst:.2g}) at {where}")


def passivity_message(name: str, least: float, where: str) -> str:
    """The line for a part that generates power, down to ``least`` W."""
    return (f"substructure {name!r} is non-passive: it generates power "
            f"(down to {least:.3g} W) at {where}")


@dataclass(frozen=True)
class Findings:
    """The audit's per-frequency findings (:func:`audit_arrays`), before they are worded.

    Attributes
    ----------
    finite : numpy.ndarray
        ``(nf,)``: rows whose forces and velocities are finite.
    resid, absorbed : numpy.ndarray
        ``(n, nf)``: each substructure's balance residual and its own absorbed power, W.
    bad, gen : numpy.ndarray
        ``(n, nf)`` bool: the balance does not close; the substructure generates power.
    err : numpy.ndarray
        ``(nf, n+1)``: estimated relative error of each interface power where doubtful.
    """

    finite: np.ndarray
    resid: np.ndarray
    absorbed: np.ndarray
    bad: np.ndarray
    gen: np.ndarray
    err: np.ndarray


def audit_arrays(result, balance_tol: float = BALANCE_TOL) -> Findings:
    """The audit's per-frequency findings: ``finite`` ``(nf,)``, and per substructure
    ``resid``, ``absorbed``, ``bad`` (balance), ``gen`` (non-passive), ``(n, nf)``, and
    ``err`` ``(nf, n+1)`` (:func:`power_error` where doubtful).

    Every one is a function of its frequency alone, so the findings of frequency chunks,
    concatenated, are those of the whole sweep: a result that keeps only the powers is
    audited chunk by chunk as it is solved (:func:`report` words them).

    Parameters
    ----------
    result : vibropower.systems.results.Result
        A solved chain.
    balance_tol : float
        Balance residual above which a substructure is flagged.

    Returns
    -------
    Findings
    """
    subs = result.substructures
    nf, n = result.omega.size, len(subs)
    fast = _compiled_audit(result, balance_tol)
    if fast is not None:
        return fast
    finite = finite_rows(result)
    with np.errstate(all="ignore"):
        # every interface norm once, shared by the balance, the indicator and the estimate
        norms = _Norms(result)
        res, d, bad, gen = _balance(result, subs, balance_tol, finite, norms)
    err = np.zeros((nf, n + 1))
    # The recursions eliminate without pivoting across substructures, so cancellation
    # can cost them every digit while the balance closes.  The direct solver pivots, so
    # its error is small in norm; but a small value (a velocity of terms that cancel)
    # can still have lost its digits: the indicator screens every solver alike, and
    # the refinement of power_error measures what each really lost.
    if subs and np.any(finite):
        with np.errstate(all="ignore"):
            idx = np.nonzero(doubtful_frequencies(result, _norms=norms) & finite)[0]
            if idx.size:
                err[idx] = power_error(result, idx, _norms=norms)
    return Findings(finite, res, d, bad, gen, err)


def audit_from_norms(result, balance_tol: float = BALANCE_TOL) -> Findings | None:
    """:func:`audit_arrays` of a ``keep="power"`` chunk that holds, instead of its forces
    and velocities, the kernel's terms and the norms of its values
    (``result.terms.norms``, ``solvers.emm.segment_chunks``), bit for bit; or None
    where the audit needs the values themselves (a doubtful frequency, whose error
    estimate re-solves from them; a step whose terms are not the kernel's)."""
    return _compiled_audit(result, balance_tol)


_FORM = {"mobility": 0, "impedance": 1, "series": 2}


def _compiled_audit(result, balance_tol: float) -> Findings | None:
    """:func:`audit_arrays` by the compiled passes of :mod:`.solvers._numba_audit`, or
    None where they do not apply: no kernel terms (numba not loaded, or the numpy path
    solved), the passes not built yet (:meth:`.solvers.backends.NumbaBackend.audit_ready`),
    outputs not the kernel's stacks, or a sum of squares that is not finite."""
    terms = _terms(result)
    subs = result.substructures
    if terms is None or not subs or result.method == "direct":
        return None
    from ..solvers import OPTIONS, backends

    numba = backends.get("numba")
    _numba_audit = numba.audit()
    Sz, Dq, valid, If2, Iv2, Ip = terms
    valid = np.ascontiguousarray(valid)
    nf, n = result.omega.size, len(subs)
    if _numba_audit is None or not numba.audit_ready(
            _numba_audit.work(n, nf), OPTIONS["cost_model"],
            count=not (result.terms is not None and result.terms.counted)):
        return None
    form = np.array([_FORM[s.form] for s in subs], np.int64)
    rcond = result.rcond
    rest = np.nonzero(~valid)[0]
    d_in = scale_in = noised_in = np.empty((n, 0))
    workers = OPTIONS["workers"]

    terms_ = result.terms
    stacks = None if terms_ is None else terms_.stacks  # a keep="power" chunk's, given
    given = None if terms_ is None else terms_.norms  # or, instead of its values, norms
    nrm = None
    if given is not None:
        if rest.size:  # their rows are read from the values
            return None
        f, v = given
        # the norms' pass is not run: the stacks and the sums of squares (not kept with
        # the norms, emm.segment_chunks) are not read; the norms stand in for the latter
        If2, Iv2 = f, v
        stacks = (np.empty((0, 0), complex), np.empty((0, 0), complex), np.zeros(1, np.int64))
        nrm = (f, v, np.empty((n, nf)), np.empty((n, nf)), np.max(f, axis=0),
               np.max(v, axis=0))
    elif stacks is None:
        bf = stacked_blocks(result.interface_forces)
        bv = stacked_blocks(result.interface_velocities)
        if bf is None or bv is None:  # not the kernel's stacked outputs
            return None
        off = np.concatenate([bf[1], [bf[0].shape[1]]]).astype(np.int64)
        stacks = (bf[0], bv[0], off)

    with np.errstate(all="ignore"):
        if rest.size:  # series elements and impedances: their matrices are read here
            got = _numba_audit.audit(If2, Iv2, stacks, Dq, Sz, valid, form, d_in, d_in,
                                     d_in, Ip, rcond, balance_tol, POWER_TOL, workers,
                                     norms_only=True)
            if got is None:
                return None
            nrm = got[0]
            norms = _Norms.of(result, nrm)
            d_in, scale_in, noised_in = (np.empty((n, nf)) for _ in range(3))
            Sz = Sz.copy()
            for k in map(int, rest):
                s = subs[k]
                F1, F2 = result.interface_forces[k], result.interface_forces[k + 1]
                V1, V2 = result.interface_velocities[k], result.interface_velocities[k + 1]
                d_in[k], scale_in[k] = _absorbed(s, F1, -F2, V1, V2, norms, k)
                noised_in[k] = 0.5 * _own_size(s, F1, F2, V1, V2, norms, k)
                Sz[k] = norms.size(k, s)
        out = _numba_audit.audit(If2, Iv2, stacks, Dq, Sz, valid, form, d_in, scale_in,
                                 noised_in, Ip, rcond, balance_tol, POWER_TOL, workers, nrm)
        if out is None:
            return None
        nrm, found = out
        assert found is not None  # not norms_only
        res, d, bad, gen, doubt = found
        idx = np.nonzero(doubt)[0]
        if idx.size and given is not None:  # the estimate re-solves from the values
            return None
        # a keep="power" chunk (its norms given) has no doubtful frequency: its summary
        # needs no (nf, n+1) array of zeros (AuditSummary.add reads an empty one as such)
        err = np.zeros((nf, 0) if given is not None else (nf, n + 1))
        if idx.size:
            err[idx] = power_error(result, idx, _norms=_Norms.of(result, nrm))
    return Findings(np.ones(nf, bool), res, d, bad, gen, err)


class AuditSummary:
    """The audit of a ``keep="power"`` solve, summarised chunk by chunk: the findings of
    :func:`audit_arrays` without its ``(n, nf)`` arrays (at n = 10^4, nf = 10^3 the
    residuals and absorbed powers alone are 160 MB), so that :func:`report` gives the
    same messages and per-frequency summaries (:func:`summarise`).

    Parameters
    ----------
    nf, n : int
        Frequencies of the sweep, substructures of the chain.

    Attributes
    ----------
    finite : numpy.ndarray
        ``(nf,)``: rows whose forces and velocities are finite.
    res_max, d_min : numpy.ndarray
        ``(n,)``: each substructure's largest balance residual and smallest absorbed
        power over the sweep (NaN propagates, as in :func:`report`).
    bad, gen : dict
        ``{k: (count, first five frequency indices)}`` of each flagged substructure
        (balance, passivity): what the messages say, in memory bounded by ``n``.
    worst_resid, total_absorbed, worst_error : numpy.ndarray
        ``(nf,)``: per frequency the largest residual, the absorbed power summed over the
        substructures, and the largest estimated interface power error.
    """

    def __init__(self, nf: int, n: int) -> None:
        self.finite = np.ones(nf, bool)
        self.res_max = np.full(n, -np.inf)
        self.d_min = np.full(n, np.inf)
        self.bad: dict[int, tuple[int, np.ndarray]] = {}
        self.gen: dict[int, tuple[int, np.ndarray]] = {}
        self.worst_resid = np.zeros(nf)
        self.total_absorbed = np.zeros(nf)
        self.worst_error = np.zeros(nf)

    def add(self, part: Findings, sl: slice) -> None:
        """Take one chunk's :func:`audit_arrays` ``part`` (its frequencies ``sl``).

        Parameters
        ----------
        part : Findings
            :func:`audit_arrays` of the chunk.
        sl : slice
            The chunk's frequencies in the sweep.
        """
        res, d = part.resid, part.absorbed
        self.finite[sl] = part.finite
        if res.shape[1]:
            with np.errstate(invalid="ignore"):
                self.res_max = np.maximum(self.res_max, np.max(res, axis=1))
                self.d_min = np.minimum(self.d_min, np.min(d, axis=1))
            if res.shape[0]:
                self.worst_resid[sl] = np.max(res, axis=0)
                self.total_absorbed[sl] = np.sum(d, axis=0)
        for flags, into in ((part.bad, self.bad), (part.gen, self.gen)):
            for k in np.nonzero(np.any(flags, axis=1))[0]:
                at = np.nonzero(flags[k])[0] + sl.start
                count, first = into.get(int(k), (0, np.zeros(0, np.int64)))
                into[int(k)] = (count + at.size, np.concatenate([first, at[:5]])[:5])
        err = part.err
        if err.size:
            self.worst_error[sl] = np.max(err, axis=1)


def _messages(omega, subs, method, finite, flagged, rcond, rcond_tol, worst_error):
    """The audit's lines: ``flagged`` is ``[(k, res_max, bad, d_min, gen)]``, ``bad`` and
    ``gen`` each ``(count, first five frequency indices)``."""
    msgs: list[str] = []
    if not np.all(finite):
        # nothing else is meaningful where a value is NaN or inf: say so first
        msgs.append(non_finite_message(omega, ~finite))
    for k, res_max, (nbad, bad), d_min, (ngen, gen) in flagged:
        name = subs[k].name
        if nbad:
            msgs.append(balance_message(name, res_max, freq_list(omega, bad, nbad)))
        if ngen:
            msgs.append(passivity_message(name, d_min, freq_list(omega, gen, ngen)))
    msg = near_singular(omega, rcond, rcond_tol)
    if msg is not None:
        msgs.append(msg)
    if subs and np.any(finite):
        off = worst_error > POWER_TOL
        if np.any(off):
            worst = float(np.max(worst_error))
            at = omega[int(np.argmax(worst_error))]
            msgs.append(
                f"{method}: lost digits: interface powers off by up to "
                f"{percent(worst)} (estimated; worst at {at:.6g} rad/s) at {freq_list(omega, off)}"
            )
    return msgs


def report(omega, subs, method, a: Findings | AuditSummary, rcond,
           balance_tol: float = BALANCE_TOL, rcond_tol: float = RCOND_TOL) -> CheckReport:
    """The :class:`CheckReport` of :func:`audit_arrays`' findings ``a``, or of an
    :class:`AuditSummary` (its arrays then the per-frequency summaries of
    :func:`summarise`).

    Parameters
    ----------
    omega : numpy.ndarray
        The sweep, rad/s.
    subs : sequence of Substructure
        The chain's substructures (their names word the messages).
    method : str
        The solver that ran.
    a : Findings or AuditSummary
        What the audit found.
    rcond : numpy.ndarray or None
        ``(nf,)``: the solve's conditioning estimate.
    balance_tol, rcond_tol : float
        The tolerances (the messages' thresholds).

    Returns
    -------
    CheckReport
    """
    if isinstance(a, AuditSummary):
        none = (0, np.zeros(0, np.int64))
        flagged = [(k, a.res_max[k], a.bad.get(k, none), a.d_min[k], a.gen.get(k, none))
                   for k in sorted({*a.bad, *a.gen})]
        msgs = _messages(omega, subs, method, a.finite, flagged, rcond, rcond_tol,
                         a.worst_error)
        return CheckReport(not msgs, tuple(msgs), a.worst_resid[:, None],
                           a.total_absorbed[:, None], rcond, a.worst_error[:, None])
    res, d, bad, gen = a.resid, a.absorbed, a.bad, a.gen
    rows = np.nonzero(np.any(bad, axis=1) | np.any(gen, axis=1))[0]
    def seen(flags):  # (count, first five)
        at = np.nonzero(flags)[0]
        return at.size, at[:5]

    flagged = [(int(k), res[k].max(), seen(bad[k]), d[k].min(), seen(gen[k])) for k in rows]
    err = a.err
    worst = np.max(err, axis=1) if err.shape[1] else np.zeros(err.shape[0])
    msgs = _messages(omega, subs, method, a.finite, flagged, rcond, rcond_tol, worst)
    # views, not copies: at n = 10^4 parts and 10^3 frequencies each copy is 80 MB
    return CheckReport(not msgs, tuple(msgs), res.T, d.T, rcond, err)


def summarise(report: CheckReport) -> CheckReport:
    """``report`` with its arrays summarised per frequency, as a ``keep="power"``
    solve's audit gives them: ``balance_residual`` ``(nf, 1)`` the largest over the
    substructures, ``absorbed`` ``(nf, 1)`` their sum, ``power_error`` ``(nf, 1)`` the
    largest over the interfaces.

    Parameters
    ----------
    report : CheckReport
        A full audit (:meth:`vibropower.systems.results.Result.check`).

    Returns
    -------
    CheckReport
        The same ``ok``, messages and rcond.
    """
    def worst(x):
        if x is None:
            return None
        return (np.max(x, axis=1) if x.shape[1] else np.zeros(x.shape[0]))[:, None]

    return replace(report, balance_residual=worst(report.balance_residual),
                   absorbed=np.sum(report.absorbed, axis=1)[:, None],
                   power_error=worst(report.power_error))


def percent(x: float) -> str:
    """A relative error for a message: ``"1.2 %"``, or ``"a factor 30"`` from 10 up."""
    return f"{100 * x:.3g} %" if np.isfinite(x) and x < 10 else f"a factor {x:.3g}"


def _power_floor(F, V, fmax, vmax, nF=None, nV=None) -> np.ndarray:
    """Below this a power is round-off: POWER_FLOOR of the chain-scaled 1/2 |F||V|."""
    nF = _norm(F) if nF is None else nF
    nV = _norm(V) if nV is None else nV
    return POWER_FLOOR * 0.5 * (fmax * nV + nF * vmax)


def _scales(result, norms: _Norms | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The largest force and velocity norm over the interfaces, per frequency."""
    if norms is not None:
        return norms.fmax, norms.vmax
    fmax = np.max([_norm(x) for x in result.interface_forces], axis=0)
    vmax = np.max([_norm(x) for x in result.interface_velocities], axis=0)
    return fmax, vmax


def _terms(result):
    """The compiled kernel's audit terms of ``result`` (``solvers.emm.own_terms``), or
    None: per substructure ``(|Y|, 1/2 Re(x^H Y x), valid)``, per interface
    ``(|F|^2, |V|^2, P)``."""
    own = None if result.terms is None else result.terms.own
    if own is None or own[0].shape[1] != result.omega.size:
        return None
    return own


def finite_rows(result) -> np.ndarray:
    """``(nf,)`` True where every ``F_k`` and ``V_k`` of a chain result is finite (from
    the kernel's audit terms where it kept them)."""
    terms = _terms(result)
    if terms is None:
        return _finite(result.interface_forces) & _finite(result.interface_velocities)
    # finite sums of squares mean finite values; a row whose sum is not finite is
    # scanned (its values may be finite but so large that their squares overflow)
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.sum(terms[3]) + np.sum(terms[4])):  # no NaN, no inf: one add
            return np.ones(result.omega.size, bool)
    ok = np.all(np.isfinite(terms[3]), axis=0) & np.all(np.isfinite(terms[4]), axis=0)
    bad = np.nonzero(~ok)[0]
    if bad.size:
        ok[bad] = (_finite([x[bad] for x in result.interface_forces])
                   & _finite([x[bad] for x in result.interface_velocities]))
    return ok


def _balance(result, subs, balance_tol, finite, norms: _Norms | None = None):
    """Per substructure ``(n, nf)``: balance residual, own-matrix power, and the flags
    ``bad`` (residual above ``balance_tol``) and ``gen`` (generates power)."""
    omega = result.omega
    tiny = np.finfo(float).tiny
    norms = _Norms(result) if norms is None else norms
    n = len(subs)
    nf = omega.size
    # Round-off in F_k and V_k is relative to the chain's largest force and velocity,
    # not to F_k's own size: where a force is itself round-off (a massless element at a
    # free end), 1/2 |f||v| is ~1e-40 and a 1e-22 W imbalance is no imbalance.
    fmax, vmax = norms.fmax, norms.vmax
    d = np.empty((n, nf))
    scale = np.empty((n, nf))
    noise_d = np.empty((n, nf))
    # only the own-matrix power and its size depend on the substructure's form
    valid = np.zeros(n, bool) if norms.own is None else norms.own[2]
    if np.any(valid):  # computed by the kernel (mobility or impedance form): at once
        size, own = norms.own[0][valid], norms.own[1][valid]
        fj, vj = norms.fj[valid], norms.vj[valid]
        mob = np.array([s.form == "mobility" for s in subs])[valid][:, None]
        d[valid], scale[valid] = own, 0.5 * fj * vj
        noise_d[valid] = 0.5 * (size * np.where(mob, fj**2, vj**2))
    for k in map(int, np.nonzero(~valid)[0]):
        s = subs[k]
        F1, F2 = result.interface_forces[k], result.interface_forces[k + 1]
        V1, V2 = result.interface_velocities[k], result.interface_velocities[k + 1]
        d[k], scale[k] = _absorbed(s, F1, -F2, V1, V2, norms, k)
        # the own-matrix power 1/2 f^H Y f rounds at |Y||f|^2, more than |f||v| when the
        # terms of Y f cancel (a rigid mass between two stiff neighbours)
        noise_d[k] = 0.5 * _own_size(s, F1, F2, V1, V2, norms, k)
    nF, nV = norms.f, norms.v
    interface = norms.p[:-1] - norms.p[1:]  # P_k - P_(k+1), as Result.dissipated
    noise_p = 0.5 * (fmax * (nV[:-1] + nV[1:]) + vmax * (nF[:-1] + nF[1:]))
    noise = 16 * _EPS * (noise_p + noise_d)
    res = np.where(
        finite, np.abs(d - interface) / np.maximum(np.maximum(scale, noise / balance_tol),
                                                   tiny), 0.0
    )
    bad = res > balance_tol
    gen = finite & (d < -np.maximum(1e-9 * np.maximum(scale, tiny), noise))
    return res, d, bad, gen


def doubtful_frequencies(result, tol: float = POWER_TOL, *,
                         _norms: _Norms | None = None) -> np.ndarray:
    """Frequencies where digits may have been lost to cancellation: a cheap indicator.

    For each substructure the ratio of the terms of its equations to their sum,
    ``|Y||f| / |v|`` (mobility), ``|Z||v| / |f|`` (impedance) or
    ``(|C||F_k| + |V_(k+1)|) / |V_k|`` (series), times the machine epsilon, is the
    relative error that cancellation can leave in ``v`` (``f``); times
    ``1/2 |F_k||V_k| / |P_k|`` it is the power's.  The solver's reciprocal condition
    estimate enters as ``1 / rcond``.  True where that exceeds ``tol``.

    Parameters
    ----------
    result : Result
        A solved chain.
    tol : float
        Relative power error to screen for.

    Returns
    -------
    numpy.ndarray
        Shape ``(nf,)``, bool.
    """
    nf = result.omega.size
    tiny = np.finfo(float).tiny
    lost = np.zeros(nf)
    with np.errstate(all="ignore"):
        norms = _Norms(result) if _norms is None else _norms
        nF, nV = norms.f, norms.v
        subs = result.substructures
        if subs:
            # all substructures at once, (n, nf); |[F_k, -F_(k+1)]| = norms.fj[k]
            if norms.own is not None and np.all(norms.own[2]):  # the kernel's, as is
                size = norms.own[0]
            else:
                size = np.array([norms.size(k, s) for k, s in enumerate(subs)])
            form = np.array([s.form for s in subs])[:, None]
            series = form == "series"
            a = np.where(form == "mobility", norms.fj, norms.vj)
            b = np.where(form == "mobility", norms.vj, norms.fj)
            num = size * a
            c = np.where(num == 0, 1.0, num / np.maximum(b, tiny))
            num_s = size * nF[:-1] + nV[1:]
            c_s = num_s / np.maximum(nV[:-1], tiny)
            c_s = np.where((nV[:-1] == 0) & (num_s == 0), 1.0, c_s)
            lost += np.sum(np.where(series, c_s, c), axis=0)
        rcond = result.rcond
        if rcond is not None:
            lost += 1.0 / np.maximum(rcond, tiny)
        # all interfaces at once: (n+1, nf)
        reactive = 0.5 * nF * nV
        p = np.abs(norms.p)
        floor = POWER_FLOOR * 0.5 * (norms.fmax * nV + nF * norms.vmax)
        den = np.maximum(np.maximum(p, floor), tiny)
        ratio = np.where(reactive == 0, 1.0, reactive / den)
        amp = np.maximum(1.0, np.max(ratio, axis=0))
        est = _EPS * lost * amp
    return ~np.isfinite(est) | (est > tol)


def _refine(result, idx: np.ndarray):
    """One step of iterative refinement at frequencies ``idx``: ``(F, V, dF, dV)``, lists
    of ``(len(idx), r_k)`` per interface (:func:`.refinement.refine` of the chain's path
    system, its boundary values taken from the result itself)."""
    system = chain_path(result, idx)
    f, v = dof_fields(system, [F[idx] for F in result.interface_forces],
                      [V[idx] for V in result.interface_velocities])
    f1, v1 = refine(system, f, v)
    F, V = interface_fields(system, f, v)
    F1, V1 = interface_fields(system, f1, v1)
    with np.errstate(invalid="ignore"):
        return F, V, [a - b for a, b in zip(F1, F, strict=True)], \
            [a - b for a, b in zip(V1, V, strict=True)]


def power_error(result, idx, *, _norms: _Norms | None = None) -> np.ndarray:
    """Estimated relative error of every interface power at frequencies ``idx``.

    The error ``dx`` of the forces and velocities comes from one step of iterative
    refinement (residual in extended precision); the power's, to first order, is
    ``1/2 (|dF_k||V_k| + |F_k||dV_k|)``, relative to ``max(|P_k|, POWER_FLOOR 1/2
    |F_k||V_k|)``.  Too costly for every frequency of a long sweep (it builds the dense
    monolithic system): :func:`check_result` calls it where :func:`doubtful_frequencies`
    or a low reciprocal condition number says digits may be lost.

    Parameters
    ----------
    result : Result
        A solved chain.
    idx : array_like of int
        Frequency indices.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(idx), n+1)``; ``inf`` where the refinement fails.
    """
    idx = np.asarray(idx, dtype=int)
    n1 = len(result.interface_forces)
    if idx.size == 0:
        return np.zeros((0, n1))
    tiny = np.finfo(float).tiny
    with np.errstate(all="ignore"):
        Fs, Vs, dFs, dVs = _refine(result, idx)
        fmax, vmax = (s[idx] for s in _scales(result, _norms))
        out = np.zeros((idx.size, n1))
        for k, (F, V, dF, dV) in enumerate(zip(Fs, Vs, dFs, dVs, strict=True)):
            dp = 0.5 * (_norm(dF) * _norm(V) + _norm(F) * _norm(dV) + _norm(dF) * _norm(dV))
            p = np.abs(0.5 * np.einsum("fi,fi->f", np.conj(F), V).real)
            den = np.maximum(np.maximum(p, _power_floor(F, V, fmax, vmax)), tiny)
            out[:, k] = np.where(dp == 0, 0.0, dp / den)
    return np.where(np.isnan(out), np.inf, out)


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.check_chain.provide(check_result)
