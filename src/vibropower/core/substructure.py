"""A substructure: a named block with input and output terminals on a frequency grid.

A substructure is held in one of three forms (see :mod:`vibropower.core.conventions`):

``"mobility"``
    ``[v_in; v_out] = Y [f_in; f_out]``, ``Y`` of shape ``(nf, n, n)``.
``"impedance"``
    ``[f_in; f_out] = Z [v_in; v_out]``, ``Z`` of shape ``(nf, n, n)``.
``"series"``
    A massless two-terminal element per DOF (spring, damper) that has no mobility:
    ``F_(k+1) = F_k`` and ``V_k - V_(k+1) = C F_k``, ``C`` of shape ``(nf, r, r)``.

The other forms are derived on request with square solves; a conversion that would
invert a singular matrix raises :class:`~vibropower.core.errors.NotApplicableError`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from . import providers
from ._docs import SUBSTRUCTURE, documented
from .dofs import check_printable
from .errors import InputError, NotApplicableError, UncertaintyError, VibropowerError
from .frequency import as_omega
from .limits import check_model_memory

__all__ = ["Substructure", "Model", "LoadedModel", "Form", "default_dofs", "check_dofs",
           "unique_labels"]

Form = Literal["mobility", "impedance", "series"]

#: Condition number above which a form conversion is refused as singular.
COND_LIMIT = 1e13


@runtime_checkable
class Model(Protocol):
    """Anything that can produce a :class:`Substructure` on a frequency grid."""

    name: str

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Evaluate the model on ``omega`` (rad/s, shape ``(nf,)``)."""
        ...


@runtime_checkable
class LoadedModel(Model, Protocol):
    """A model that brings its own loads into an assembly (a source and its forces).

    :meth:`vibropower.Assembly.add` applies what :meth:`assembly_loads` returns as
    external forces at the part's own DOFs, as ``Assembly.force("name.dof", value)``
    would (:class:`vibropower.sources.Source`: its blocked forces at its interface).
    """

    def assembly_loads(self) -> list[tuple[str, np.ndarray]]:
        """The forces this part applies at its own DOFs when added to an assembly.

        Returns
        -------
        list of (str, numpy.ndarray)
            ``(dof, force)`` pairs: a DOF label of the part and a complex force, N, on
            the part's grid, ``(nf,)``; empty for none.
        """
        ...


def _as_matrix_stack(
    matrix: np.ndarray, nf: int, name: str, what: str, omega: np.ndarray | None = None
) -> np.ndarray:
    try:
        m = np.asarray(matrix)
        if m.dtype.kind not in "biufc":
            # strings, objects, None: numbers only (a string of digits is no matrix)
            raise TypeError
    except (TypeError, ValueError):
        kind = type(matrix).__name__
        if isinstance(matrix, np.ndarray):
            kind = f"an array of {matrix.dtype}"
        raise InputError(
            f"substructure {name!r}: {what} matrix must be an array of numbers, got {kind}"
        ) from None
    if m.ndim == 2:
        m = np.broadcast_to(m, (nf, *m.shape))
    if m.ndim != 3 or m.shape[0] != nf:
        raise InputError(
            f"substructure {name!r}: {what} matrix must have shape (nf, n, n) with nf={nf}, "
            f"got {m.shape}"
        )
    if m.shape[1] != m.shape[2]:
        raise InputError(f"substructure {name!r}: {what} matrix is not square: {m.shape[1:]}")
    if not np.all(np.isfinite(m)):
        bad = np.unique(np.nonzero(~np.isfinite(m))[0])
        at = f"index {bad[0]}" if omega is None else f"omega = {omega[bad[0]]:.6g} rad/s"
        hint = (
            ": an undamped resonance exactly on the grid? add damping or move the grid"
            if omega is not None
            else ""
        )
        raise InputError(
            f"substructure {name!r}: {what} matrix has non-finite values at "
            f"{bad.size} frequencies (first at {at}){hint}"
        )
    return _owned(np.ascontiguousarray(m, dtype=complex), matrix)


def _owned(a: np.ndarray, source) -> np.ndarray:
    """``a`` as a substructure keeps it: read-only (its cached inverses, and every chain
    holding it, assume it never changes), and copied if it shares memory with the
    caller's ``source`` (an array, or any array-like numpy reads in place) unless that
    memory cannot change: refilling one buffer in a loop must not change the parts built
    from it, while one read-only matrix may be shared by many parts."""
    try:
        src = np.asarray(source)
    except Exception:  # noqa: BLE001 - converted already to a; nothing shared then
        src = None
    if src is not None and np.may_share_memory(a, src) and not _frozen(src):
        a = a.copy()
    elif a.base is not None and not _frozen(a):  # a view of memory that is not ours
        a = a.copy()
    elif _frozen(a) and src is not None and np.may_share_memory(a, src):
        # shared: our own read-only view (its flag is ours, not the caller's array's)
        a = a.view()
    a.flags.writeable = False
    return a


def _frozen(a: np.ndarray) -> bool:
    """Whether nothing can write into ``a``'s memory: read-only down to its owner.  (An
    owner array can be made writeable again by whoever holds it: a caller who does so
    and writes has changed the matrix of every part built on it, as documented.)"""
    x: object = a
    while isinstance(x, np.ndarray):
        if x.flags.writeable:
            return False
        x = x.base
    return x is None or isinstance(x, bytes)


def is_count(value) -> bool:
    """Whether ``value`` is an integer (Python or numpy, or an integral float), not a
    bool, None or NaN: what a model's count parameters (ports, modes) accept.

    Parameters
    ----------
    value : object
        Anything.
    """
    if isinstance(value, (bool, np.bool_)) or value is None:
        return False
    try:
        return bool(np.isfinite(value)) and int(value) == value
    except (TypeError, ValueError, OverflowError):
        return False


def _inverse_or_raise(mat: np.ndarray, name: str, what: str) -> np.ndarray:
    n = mat.shape[-1]
    if n == 0:
        return mat.copy()
    cond = np.linalg.cond(mat)
    bad = ~np.isfinite(cond) | (cond > COND_LIMIT)
    if np.any(bad):
        raise NotApplicableError(
            f"substructure {name!r} has no {what}: its matrix is singular "
            f"(condition {np.nanmax(np.where(np.isfinite(cond), cond, np.inf)):.3g}) "
            f"at {int(bad.sum())} frequencies"
        )
    eye = np.broadcast_to(np.eye(n, dtype=complex), mat.shape)
    return np.linalg.solve(mat, eye)


def check_variance(variance, matrix: np.ndarray, name: str) -> np.ndarray:
    """``variance`` as a read-only real array of ``matrix``'s shape, or a one-line
    :class:`~vibropower.core.errors.UncertaintyError` (complex, negative, non-finite or
    of another shape)."""
    try:
        v = np.asarray(variance)
        if v.dtype.kind not in "biuf":
            raise TypeError
        v = np.broadcast_to(v.astype(float), matrix.shape)
    except (TypeError, ValueError):
        shown = f"shape {np.shape(variance)}" if hasattr(variance, "shape") else \
            type(variance).__name__
        raise UncertaintyError(f"substructure {name!r}: variance must be real numbers of "
                               f"the matrix's shape {matrix.shape} (or broadcast to it), "
                               f"got {shown}") from None
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        bad = ~(np.isfinite(v) & (v >= 0))
        f = int(np.argwhere(bad)[0][0])
        raise UncertaintyError(f"substructure {name!r}: variance must be finite and >= 0 "
                               f"(E|dM|^2), got {v[bad].flat[0]!r} at frequency index {f}")
    if isinstance(variance, np.ndarray) and variance.dtype == float and \
            variance.shape == matrix.shape and _frozen(variance):
        return variance  # nothing can change it (a renamed part's): shared, not copied
    v = np.array(v)
    v.flags.writeable = False
    return v


#: How far a covariance may be from Hermitian, or below positive semi-definite, relative
#: to its largest entry (eigenvalue) at that line: rounding, not a model of the error.
COVARIANCE_TOL = 1e-10


def check_covariance(covariance, matrix: np.ndarray, name: str) -> np.ndarray:
    """``covariance`` as a read-only complex Hermitian ``(nf, n*n, n*n)`` array over the
    row-major flattened entries of ``matrix`` ``(nf, n, n)``, or a one-line
    :class:`~vibropower.core.errors.UncertaintyError` (another shape, non-finite, not
    Hermitian or not positive semi-definite within :data:`COVARIANCE_TOL` at a line).

    The Hermitian part ``(C + C^H) / 2`` is stored, so that its quadratic forms are real.
    """
    nf, r, c = matrix.shape
    m = r * c
    try:
        cv = np.asarray(covariance)
        if cv.dtype.kind not in "biufc":
            raise TypeError
        cv = np.broadcast_to(cv.astype(complex), (nf, m, m))
    except (TypeError, ValueError):
        shown = f"shape {np.shape(covariance)}" if hasattr(covariance, "shape") else \
            type(covariance).__name__
        raise UncertaintyError(f"substructure {name!r}: covariance must be numbers of shape "
                               f"{(nf, m, m)} (nf, n*n, n*n: the row-major flattened "
                               f"entries), got {shown}") from None
    if not np.all(np.isfinite(cv)):
        f = int(np.argwhere(~np.isfinite(cv))[0][0])
        raise UncertaintyError(f"substructure {name!r}: covariance must be finite, got a "
                               f"non-finite entry at frequency index {f}")
    scale = np.abs(cv).max(axis=(1, 2))
    skew = np.abs(cv - np.conj(np.swapaxes(cv, 1, 2))).max(axis=(1, 2))
    bad = skew > COVARIANCE_TOL * scale
    if np.any(bad):
        f = int(np.argmax(bad))
        raise UncertaintyError(f"substructure {name!r}: covariance must be Hermitian "
                               f"(E[dM_a conj(dM_b)]), off by {skew[f]:.3g} of {scale[f]:.3g} "
                               f"at frequency index {f}")
    h = 0.5 * (cv + np.conj(np.swapaxes(cv, 1, 2)))
    if m:
        lam = np.linalg.eigvalsh(h)
        low = lam[:, 0] < -COVARIANCE_TOL * np.maximum(lam[:, -1], 0.0)
        if np.any(low):
            f = int(np.argmax(low))
            raise UncertaintyError(f"substructure {name!r}: covariance must be positive "
                                   f"semi-definite, its smallest eigenvalue is "
                                   f"{lam[f, 0]:.3g} (largest {lam[f, -1]:.3g}) at "
                                   f"frequency index {f}")
    if isinstance(covariance, np.ndarray) and covariance.dtype == complex and \
            covariance.shape == h.shape and _frozen(covariance) and np.array_equal(h, cv):
        return covariance  # nothing can change it (a renamed part's): shared, not copied
    h.flags.writeable = False
    return h


def covariance_diagonal(covariance: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The variance ``E|dM_ij|^2`` ``shape`` ``(nf, n, n)`` on a covariance's diagonal."""
    d = np.maximum(np.einsum("faa->fa", covariance).real, 0.0).reshape(shape)
    d.flags.writeable = False
    return d


def default_dofs(n_in: int, n_out: int) -> tuple[str, ...]:
    """The default DOF labels ``in1..in{n_in}, out1..out{n_out}``.

    Parameters
    ----------
    n_in : int
        Number of inputs.
    n_out : int
        Number of outputs.
    """
    return (*(f"in{i + 1}" for i in range(n_in)), *(f"out{i + 1}" for i in range(n_out)))


def unique_labels(labels) -> tuple[str, ...]:
    """Labels made unique by suffixing repeats ``#2``, ``#3``, ... (model-made labels).

    Parameters
    ----------
    labels : sequence of str
        The labels.
    """
    out: list[str] = []
    seen: dict[str, int] = {}
    for lab in labels:
        count = seen.get(lab, 0) + 1
        seen[lab] = count
        out.append(lab if count == 1 else f"{lab}#{count}")
    return tuple(out)


def check_dofs(dofs, n: int, name: str) -> tuple[str, ...]:
    """Validate ``n`` DOF labels: non-empty strings without surrounding blanks, unique.

    A label may contain ``"."``: a reference ``"name.dof"`` splits at the first dot, so it
    is the substructure *name* that may not contain one (see :mod:`vibropower.core.dofs`).

    Parameters
    ----------
    dofs : sequence of str
        The labels.
    n : int
        How many there must be.
    name : str
        The substructure, for messages.
    """
    if isinstance(dofs, str):
        raise InputError(f"substructure {name!r}: dofs must be a sequence of labels, not a string")
    try:
        labels = tuple(dofs)
    except TypeError:
        raise InputError(
            f"substructure {name!r}: dofs must be a sequence of {n} labels, got {dofs!r}"
        ) from None
    if len(labels) != n:
        raise InputError(
            f"substructure {name!r}: {len(labels)} DOF labels given for {n} terminal DOFs"
        )
    for lab in labels:
        if not isinstance(lab, str) or not lab or lab != lab.strip():
            raise InputError(
                f"substructure {name!r}: DOF label {lab!r} must be a non-empty string "
                "without leading or trailing blanks"
            )
        check_printable(lab, f"substructure {name!r}: DOF label")
    seen: set[str] = set()
    for lab in labels:
        if lab in seen:
            raise InputError(f"substructure {name!r}: DOF label {lab!r} is used twice")
        seen.add(lab)
    return labels


@dataclass(frozen=True, eq=False)
class Substructure:
    """A substructure on a frequency grid, with ``n_in`` input and ``n_out`` output terminals.

    Build one with :meth:`from_mobility`, :meth:`from_impedance`, :meth:`series`, or from a
    model in :mod:`vibropower.models`.

    Attributes
    ----------
    omega : numpy.ndarray
        Angular frequencies, rad/s, shape ``(nf,)``.
    form : {"mobility", "impedance", "series"}
        Which matrix is stored.
    matrix : numpy.ndarray
        Mobility or impedance, shape ``(nf, n_in + n_out, n_in + n_out)``; for a series
        element the compliance, shape ``(nf, r, r)`` with ``r = n_in = n_out``.
    n_in, n_out : int
        Number of input and output terminal DOFs.
    name : str
        Used in messages, plots and result files.
    dofs : tuple of str
        One label per terminal DOF, inputs first (``n_in + n_out`` labels; for a series
        element ``in1..inr`` label its first side and ``out1..outr`` its second).  By
        default ``in1..in{n_in}, out1..out{n_out}``; models give meaningful ones.  A DOF
        is referred to as ``"name.label"`` in an :class:`~vibropower.Assembly`.
    variance : numpy.ndarray or None
        The uncertainty of ``matrix`` (measured FRFs): real, ``matrix``'s shape, the
        variance ``E|dM_ij|^2`` of a circular complex error of each entry at each
        frequency, independent across entries and frequencies; None when exact.  It
        belongs to the stored form: :meth:`renamed` and a frequency slice keep it, the
        derived forms (:meth:`mobility` of an impedance, ...) do not carry it.  See
        :mod:`vibropower.uncertainty`.  With a :attr:`covariance`, its diagonal.
    covariance : numpy.ndarray or None
        The covariance of the error across the entries of ``matrix`` at each frequency,
        ``C_ab = E[dM_a conj(dM_b)]`` over the row-major flattened entries (``a = i n +
        j``), complex Hermitian positive semi-definite, ``(nf, n*n, n*n)``; the
        frequencies stay independent, and the error circular (``E[dM dM^T] = 0``).
        None: the entries are independent (:attr:`variance` alone).  It costs ``16
        nf n^4`` bytes: 12 MB for ``n = 6`` on 600 lines, 200 MB for ``n = 12``.
    """

    omega: np.ndarray
    form: Form
    matrix: np.ndarray
    n_in: int
    n_out: int
    name: str = "substructure"
    _cache: dict = field(default_factory=dict, repr=False, compare=False)
    if TYPE_CHECKING:
        # What readers see: __post_init__ replaces the default None by the default labels.
        dofs: tuple[str, ...] = None  # type: ignore[assignment]
    else:
        dofs: tuple[str, ...] | None = None
    variance: np.ndarray | None = None
    covariance: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):  # it heads messages, file names, UFF id lines
            raise InputError(f"substructure name must be a string, got {self.name!r}")
        check_printable(self.name, "substructure name")
        n = self.n_in + self.n_out
        labels = (
            default_dofs(self.n_in, self.n_out)
            if self.dofs is None
            else check_dofs(self.dofs, n, self.name)
        )
        object.__setattr__(self, "dofs", labels)
        if self.covariance is not None:
            cov = check_covariance(self.covariance, self.matrix, self.name)
            diag = covariance_diagonal(cov, self.matrix.shape)
            if self.variance is not None:
                v = check_variance(self.variance, self.matrix, self.name)
                off = float(np.abs(v - diag).max(initial=0.0))
                if off > 1e-12 * float(diag.max(initial=0.0)):
                    raise UncertaintyError(
                        f"substructure {self.name!r}: variance and covariance given, and "
                        f"the variance is not the covariance's diagonal (off by {off:.3g}):"
                        " give one of them")
            object.__setattr__(self, "covariance", cov)
            object.__setattr__(self, "variance", diag)
        elif self.variance is not None:
            object.__setattr__(self, "variance", check_variance(self.variance, self.matrix,
                                                                self.name))

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_mobility(
        cls,
        omega: np.ndarray,
        matrix: np.ndarray,
        n_in: int,
        name: str = "substructure",
        dofs=None,
        variance=None,
        covariance=None,
    ) -> Substructure:
        """Substructure from its mobility matrix.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s, shape ``(nf,)``.
        matrix : array_like
            Mobility, m s^-1 N^-1, shape ``(nf, n, n)`` (or ``(n, n)``, constant over
            frequency); forces applied to the substructure, inputs first.  Kept as a
            read-only copy; a read-only array is shared instead (many parts can hold
            one matrix), so do not make it writeable again.
        n_in : int
            The first ``n_in`` terminals are inputs, the rest outputs.
        name : str, optional
            Name for messages and plots.
        dofs : sequence of str, optional
            One label per row of ``matrix``; default ``in1..``, ``out1..``.
        variance : array_like, optional
            ``E|dY_ij|^2`` of each entry, (m s^-1 N^-1)^2, real >= 0, shape ``(nf, n, n)``
            (or ``(n, n)``, or a scalar): a circular complex error, independent across
            entries and frequencies (see :mod:`vibropower.uncertainty` for estimates
            from coherence or repeated measurements).
        covariance : array_like, optional
            ``E[dY_a conj(dY_b)]`` across the row-major flattened entries (``a = i n +
            j``), complex Hermitian positive semi-definite, shape ``(nf, n*n, n*n)`` (or
            ``(n*n, n*n)``, the same at every line;
            :func:`vibropower.uncertainty.covariance_from_sets` estimates it from
            repeated measurements): a circular complex error, correlated across the
            entries of a line, independent across lines.  Its diagonal is the
            :attr:`variance`; given both, the variance must be that diagonal.  It costs
            ``16 nf n^4`` bytes (12 MB for ``n = 6`` on 600 lines).

        Examples
        --------
        >>> import numpy as np, vibropower as vp
        >>> w = np.array([10.0, 100.0])
        >>> y = 1 / (1j * w * 2.0)[:, None, None] * np.ones((2, 2, 2))  # a 2 kg mass
        >>> s = vp.Substructure.from_mobility(w, y, 1, name="m", dofs=["top", "bottom"])
        >>> s.dofs
        ('top', 'bottom')
        """
        return cls._from_matrix(omega, matrix, n_in, name, "mobility", dofs, variance,
                                covariance)

    @classmethod
    def from_impedance(
        cls,
        omega: np.ndarray,
        matrix: np.ndarray,
        n_in: int,
        name: str = "substructure",
        dofs=None,
        variance=None,
        covariance=None,
    ) -> Substructure:
        """Substructure from its impedance matrix (N s m^-1), as :meth:`from_mobility`.

        Parameters
        ----------
        omega : numpy.ndarray
            Angular frequencies, rad/s, shape ``(nf,)``.
        matrix : array_like
            Impedance, N s/m, ``(nf, n, n)``, ``n = n_in + n_out``.
        n_in : int
            Number of input DOFs (the first ``n_in`` rows and columns).
        name : str
            Name for messages and plots.
        dofs : sequence of str, optional
            DOF labels, as :meth:`from_mobility`.
        variance : array_like, optional
            ``E|dZ_ij|^2``, (N s m^-1)^2, as :meth:`from_mobility`.
        covariance : array_like, optional
            ``E[dZ_a conj(dZ_b)]``, ``(nf, n*n, n*n)``, as :meth:`from_mobility`.
        """
        return cls._from_matrix(omega, matrix, n_in, name, "impedance", dofs, variance,
                                covariance)

    @classmethod
    def series(
        cls,
        omega: np.ndarray,
        compliance: np.ndarray,
        name: str = "series",
        dofs=None,
        variance=None,
        covariance=None,
    ) -> Substructure:
        """Series element: ``F_(k+1) = F_k``, ``V_k - V_(k+1) = C F_k``.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s, shape ``(nf,)``.
        compliance : array_like
            ``C`` in m s^-1 N^-1, shape ``(nf, r, r)``, ``(nf, r)`` (diagonal) or ``(r, r)``.
            For a spring of complex stiffness ``K*``, ``C = j omega / K*``.
        name : str, optional
            Name for messages and plots.
        dofs : sequence of str, optional
            ``2 r`` labels, the first side's then the second's; default ``in1..``,
            ``out1..``.
        variance : array_like, optional
            ``E|dC_ij|^2`` of the ``(nf, r, r)`` compliance, as :meth:`from_mobility`.
        covariance : array_like, optional
            ``E[dC_a conj(dC_b)]``, ``(nf, r*r, r*r)``, as :meth:`from_mobility`.
        """
        w = _owned(as_omega(omega, f"substructure {name!r}: omega"), omega)
        c = np.asarray(compliance)
        if c.ndim == 2 and c.shape[0] == w.size and c.shape[0] != c.shape[1]:
            c = c[:, :, None] * np.eye(c.shape[1])
        elif c.ndim == 2 and c.shape[0] == w.size and c.shape[0] == c.shape[1] and w.size > 1:
            raise InputError(
                f"substructure {name!r}: compliance of shape {c.shape} is ambiguous; "
                "give (nf, r, r) or (nf, r)"
            )
        c = _as_matrix_stack(c, w.size, name, "compliance", w)
        r = c.shape[1]
        return cls(w, "series", c, r, r, name, dofs=dofs, variance=variance,
                   covariance=covariance)

    @classmethod
    def from_uff(
        cls,
        path,
        inputs,
        outputs=(),
        name: str | None = None,
        omega=None,
        reciprocity: bool = False,
        interpolation: str = "polar",
        variance=None,
        covariance=None,
    ) -> Substructure:
        """Mobility from measured FRFs in a universal file (dataset 58, via pyuff).

        Response and reference DOFs are labelled ``"<node>:<dir>"`` (``dir`` in ``x, y,
        z, rx, ry, rz``; a negative direction flips the entry's sign); displacement,
        velocity and acceleration FRFs are converted to mobility, Hz to rad/s.  See
        :func:`vibropower.io.uff.uff_substructure` for every parameter: ``inputs`` and
        ``outputs`` are labels, ``reciprocity=True`` fills a missing ``Y[i, j]`` from
        ``Y[j, i]``, ``omega`` (rad/s) resamples the data (magnitude and unwrapped phase
        by default, ``interpolation="cartesian"`` for real and imaginary parts) and warns
        where it extrapolates.

        Parameters
        ----------
        path : path-like
            The universal file.
        inputs : sequence of str
            Input DOF labels ``"<node>:<dir>"``.
        outputs : sequence of str
            Output DOF labels.
        name : str, optional
            Default the file's stem.
        omega : array_like, optional
            Resample onto these angular frequencies, rad/s.
        reciprocity : bool
            Fill a missing ``Y[i, j]`` from ``Y[j, i]``.
        interpolation : {"polar", "cartesian"}
            Resampling of magnitude and phase, or of real and imaginary parts.
        variance : array_like, optional
            ``E|dY_ij|^2`` on the substructure's grid (after any resampling), in its
            DOF order, as :meth:`from_mobility`.
        covariance : array_like, optional
            ``E[dY_a conj(dY_b)]`` ``(nf, n*n, n*n)`` on the same grid and in the same
            order, as :meth:`from_mobility`.
        """
        sub = providers.uff_substructure(  # vibropower.io.uff.uff_substructure
            path, inputs, outputs, name, omega, reciprocity, interpolation)
        if variance is None and covariance is None:
            return sub
        return Substructure(sub.omega, sub.form, sub.matrix, sub.n_in, sub.n_out, sub.name,
                            dofs=sub.dofs, variance=variance, covariance=covariance)

    @classmethod
    def _from_matrix(cls, omega, matrix, n_in, name, form, dofs=None,
                     variance=None, covariance=None) -> Substructure:
        w = _owned(as_omega(omega, f"substructure {name!r}: omega"), omega)
        m = _as_matrix_stack(matrix, w.size, name, form, w)
        n = m.shape[1]
        if not is_count(n_in) or not 0 <= n_in <= n:
            raise InputError(
                f"substructure {name!r}: n_in must be an integer in 0..{n}, got {n_in!r}"
            )
        return cls(w, form, m, int(n_in), n - int(n_in), name, dofs=dofs, variance=variance,
                   covariance=covariance)

    # -- properties ---------------------------------------------------------------------
    @property
    def nf(self) -> int:
        """Number of frequencies."""
        return self.omega.size

    @property
    def n_terminals(self) -> int:
        """Number of terminal DOFs (inputs plus outputs)."""
        return self.n_in + self.n_out

    def renamed(self, name: str, dofs=None) -> Substructure:
        """The same substructure under another name (and, if given, other DOF labels).

        Parameters
        ----------
        name : str
            The new name.
        dofs : sequence of str, optional
            New DOF labels.
        """
        if dofs is not None:
            return Substructure(self.omega, self.form, self.matrix, self.n_in, self.n_out,
                                name, dofs=dofs, variance=self.variance,
                                covariance=self.covariance)
        # the same validated arrays and labels: only the name is new (an assembly renames
        # every part on every solve: 11 ms of an 80-part tree's 70 ms revalidated labels)
        check_printable(name, "substructure name")
        return replace_name(self, name)

    def with_variance(self, variance) -> Substructure:
        """The same substructure with the variance of its stored matrix set (None: exact).

        Any :attr:`covariance` is dropped: the entries are then independent.

        Parameters
        ----------
        variance : array_like or None
            ``E|dM_ij|^2`` of each stored entry, as :meth:`from_mobility` takes it.
        """
        return Substructure(self.omega, self.form, self.matrix, self.n_in, self.n_out,
                            self.name, dofs=self.dofs, variance=variance)

    def with_covariance(self, covariance) -> Substructure:
        """The same substructure with the covariance across its stored entries set.

        Its diagonal becomes the :attr:`variance` (None: exact, no variance either).

        Parameters
        ----------
        covariance : array_like or None
            ``E[dM_a conj(dM_b)]`` ``(nf, n*n, n*n)``, as :meth:`from_mobility` takes it.

        Examples
        --------
        >>> import numpy as np, vibropower as vp
        >>> w = np.array([10.0, 100.0])
        >>> s = vp.Substructure.from_mobility(w, np.eye(2) * (0.1 - 0.2j), 1)
        >>> e = np.ones(4) * 1e-3                       # the same error on every entry
        >>> c = s.with_covariance(np.outer(e, e)[None].repeat(2, axis=0))
        >>> c.variance[0]
        array([[1.e-06, 1.e-06],
               [1.e-06, 1.e-06]])
        """
        return Substructure(self.omega, self.form, self.matrix, self.n_in, self.n_out,
                            self.name, dofs=self.dofs, covariance=covariance)

    # -- forms ----------------------------------------------------------------------
    def mobility(self) -> np.ndarray:
        """Mobility matrix, shape ``(nf, n, n)``.

        Raises
        ------
        NotApplicableError
            For a series element, or an impedance that is singular.
        """
        if self.form == "mobility":
            return self.matrix
        if self.form == "series":
            raise NotApplicableError(
                f"substructure {self.name!r} is a series element (massless): it has no mobility"
            )
        if "mobility" not in self._cache:
            self._cache["mobility"] = _inverse_or_raise(self.matrix, self.name, "mobility")
        return self._cache["mobility"]

    def cached(self, key: str, make: Callable[[], Any]) -> Any:
        """``make()``, computed once per substructure and kept under ``key``.

        For what is derived from the (frozen) matrix or its covariance and read many
        times: a covariance's factor for Monte Carlo, its square root for first order.

        Parameters
        ----------
        key : str
            What it is (one name per derived quantity).
        make : callable
            Computes it, without arguments.
        """
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def impedance(self) -> np.ndarray:
        """Impedance matrix, shape ``(nf, n, n)``.

        For a series element this is ``[[C^-1, -C^-1], [-C^-1, C^-1]]``.

        Raises
        ------
        NotApplicableError
            If the mobility (or compliance) is singular, e.g. a free rigid body with
            more terminals than rigid-body DOFs.
        """
        if self.form == "impedance":
            return self.matrix
        if "impedance" not in self._cache:
            if self.form == "series":
                k = _inverse_or_raise(self.matrix, self.name, "impedance")
                self._cache["impedance"] = np.block([[k, -k], [-k, k]])
            else:
                self._cache["impedance"] = _inverse_or_raise(self.matrix, self.name, "impedance")
        return self._cache["impedance"]

    def absorbed_power(self, forces: np.ndarray) -> np.ndarray | None:
        """Power absorbed, W, ``(nf,)``, from this substructure's own matrix.

        ``1/2 Re(f^H Y f)`` for the forces ``f`` applied to it at all its terminals
        (mobility form), ``1/2 Re(f^H C f)`` for the force ``f`` through a series element
        (its input forces).  Accurate where the difference of the powers in and out is
        not: a nearly rigid part (a 1e14 N/m spring) absorbs a small difference of two
        large transmitted powers, of which round-off leaves only a few digits.  None for
        the impedance form, whose quadratic form ``1/2 Re(v^H Z v)`` takes the same
        difference (of velocities).

        Parameters
        ----------
        forces : numpy.ndarray
            ``(nf, n)`` complex: the forces applied *to* the substructure at its terminals,
            inputs then outputs (for a series element the first ``n_in`` columns are used).
        """
        if self.form == "impedance":
            return None
        f = np.asarray(forces, dtype=complex)
        if self.form == "series":
            f = f[:, : self.n_in]
        Yf = np.einsum("fij,fj->fi", self.matrix, f)
        return 0.5 * np.einsum("fi,fi->f", np.conj(f), Yf).real

    def compliance(self) -> np.ndarray:
        """Series compliance ``C``, shape ``(nf, r, r)`` (series elements only)."""
        if self.form != "series":
            raise NotApplicableError(f"substructure {self.name!r} is not a series element")
        return self.matrix

    def blocks(self, form: Literal["mobility", "impedance"]) -> tuple[np.ndarray, ...]:
        """The four partitions ``(x11, x12, x21, x22)`` of the mobility or impedance.

        Parameters
        ----------
        form : {"mobility", "impedance"}
            Which matrix to partition.
        """
        mat = self.mobility() if form == "mobility" else self.impedance()
        i = self.n_in
        return mat[:, :i, :i], mat[:, :i, i:], mat[:, i:, :i], mat[:, i:, i:]

    def has_form(self, form: Form) -> bool:
        """Whether this substructure can be represented in ``form`` without error.

        Parameters
        ----------
        form : {"mobility", "impedance", "series"}
            The form asked for.
        """
        if form == self.form:
            return True
        try:
            if form == "mobility":
                self.mobility()
            elif form == "impedance":
                self.impedance()
            else:
                return False
        except NotApplicableError:
            return False
        return True

    def __repr__(self) -> str:
        return (
            f"Substructure(name={self.name!r}, form={self.form!r}, n_in={self.n_in}, "
            f"n_out={self.n_out}, nf={self.nf})"
        )


def replace_name(sub: Substructure, name: str) -> Substructure:
    """``sub`` under ``name``, sharing its validated grid, matrix, labels and converted
    forms (the cache of its other form: they do not depend on the name), without
    validating them again."""
    # shallow, as copy.copy (the cache dict is shared on purpose), without its
    # __reduce_ex__ round trip: a tree renames every part on every solve
    new = object.__new__(type(sub))
    new.__dict__.update(sub.__dict__)
    object.__setattr__(new, "name", name)
    return new


def evaluate_model(model: Model, omega: np.ndarray, what: str) -> Substructure:
    """``model.substructure(omega)`` within the memory limit; a raw error from a value the
    model's own checks let through is an :class:`InputError` naming ``what``.

    The one evaluation of a part for every front end (a chain's substructures, an
    assembly's parts).

    Parameters
    ----------
    model : Model
        Anything with ``substructure(omega)``.
    omega : numpy.ndarray
        The grid, rad/s, ``(nf,)``.
    what : str
        The part as the messages name it (``"substructure 2 ('mount')"``, ``"part 'raft'"``).

    Returns
    -------
    Substructure
    """
    check_model_memory(model, omega.size, what)
    try:
        sub = model.substructure(omega)
    except VibropowerError:
        raise
    except (TypeError, ValueError, AttributeError, IndexError, KeyError, ArithmeticError) as exc:
        raise InputError(f"{what}: invalid value: {type(exc).__name__}: {exc}") from None
    if not isinstance(sub, Substructure):
        raise InputError(f"{what}: its model returned a {type(sub).__name__}, not a "
                         "Substructure")
    return sub
