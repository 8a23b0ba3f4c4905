"""Finite-element models as substructures: modal reduction with residual flexibility.

An FE model is given by its (sparse or dense) mass ``M``, stiffness ``K`` and optionally
viscous damping ``C``, a uniform structural loss factor ``eta`` (``K* = K (1 + j eta)``)
or a viscous modal damping ratio ``zeta`` per mode, with a label per DOF.  Its terminal
DOFs (inputs, then outputs) become the substructure's terminals.  Two ways to the
terminal mobility:

``method="modal"`` (default)
    The lowest ``n_modes`` modes by :func:`scipy.sparse.linalg.eigsh` in shift-invert
    mode about a small negative shift (so a singular ``K``, a free-free body, factorises;
    scaled to the model, see ``shift``), mass-normalised.  Modes whose eigenvalue is below
    ``RIGID_TOL`` times the largest kept one are rigid-body modes (eigenvalue set to 0).
    With ``residual=True`` the static flexibility of the truncated modes is added at the
    terminals:

        R = B^T X_t,  X_t = sum_(truncated) phi_n phi_n^T B / lambda_n.

    The elastic (inertia-relief) flexibility ``x = G_e B`` comes from the bordered system

        [[K, M Phi_r], [Phi_r^T M, 0]] [x; c] = [B; 0],

    whose solution satisfies ``K x = (I - M Phi_r Phi_r^T) B`` and ``Phi_r^T M x = 0``:
    the rigid-body load is removed exactly and ``x`` carries no rigid motion (a residual
    from a shifted solve ``(K - sigma M)^-1`` instead subtracts the rigid terms
    ``phi phi^T / |sigma|``, far larger than the elastic ones, and loses the residual to
    round-off).  Then ``X_t = x - Phi Phi^T M x`` (twice): the kept modes' components
    as computed are taken out, with the solve's round-off, which lies mostly along the
    lowest modes (subtracting the analytic ``b b^T / lambda_n`` instead left that
    round-off in ``R``: 65 % off on a 2000-element beam, whose ``K`` has a condition of
    1e13).  The truncated modes respond as
    ``sum b b^T / (lambda - w^2) = R + w^2 R1 + O(w^4 / lambda^3)``; ``R1 = sum b b^T /
    lambda^2 = X_t^T M X_t`` is added too unless ``residual="static"``: for a free-free
    beam with 30 modes it cuts the error at the 20th elastic mode from ~7 % to under 1 %
    (tests/test_fe.py).  The
    residual is damped by ``eta`` like the stiffness; viscous damping enters it to first
    order in frequency, ``- j w D`` with ``D = X_t^T C X_t`` (``sum b b^T 2 zeta / omega^3``
    for proportional damping; with ``damping_ratio`` a Rayleigh-Ritz estimate of it on
    the span of ``X_t``): docs/theory.md, "FE models: the damped residual".
``method="exact"``
    ``(K (1 + j eta) + j omega C - omega^2 M) x = B f`` solved per frequency with a sparse
    LU (with ``damping_ratio``, ``C = M Phi diag(2 zeta omega_n) Phi^T M`` from all modes):
    the reference for small models (a Python loop over frequency, one factorisation
    each).  Far below the first elastic mode of a free body this matrix is nearly
    singular (condition ~ lambda_max / omega^2) and the solve loses digits there (1e-6
    relative at 0.05 omega_1 for the 200-element beam of the tests); the modal path,
    which treats rigid-body modes exactly, does not.

Mobility is ``Y = j omega B^T x`` (m s^-1 N^-1 for translations, rad s^-1 (N m)^-1 for
rotations: the FE model's units).
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError, NumericalWarning
from ..core.substructure import Substructure
from ._checks import loss_factor as _loss_factor
from ._checks import positive as _positive
from ._checks import scalar as _scalar

__all__ = ["FEModel", "RIGID_TOL", "RESIDUAL_RATIO", "SHIFT_SCALE", "euler_bernoulli_beam",
           "start_vector"]

#: A mode whose eigenvalue is below this times the largest kept eigenvalue is rigid; a
#: negative eigenvalue beyond it (of ``K``, or of ``M`` relative to its largest) is an error.
RIGID_TOL = 1e-10

# An eigenvalue within this times max K_ii / M_ii of 0 is round-off (about 5 eps: the
# error of a Rayleigh quotient phi^T K phi / phi^T M phi).
_ROUNDOFF = 1e-15

#: The default shift is ``-max(1, SHIFT_SCALE * max K_ii / M_ii)`` (rad/s)^2: -1 for most
#: models, larger where a fine mesh's eigenvalue scale would swallow -1 in round-off.
SHIFT_SCALE = 1e-12
# A given shift smaller than this times max K_ii / M_ii (about 1000 eps) is refused.
_SHIFT_ROUNDOFF = 2e-13

# The bordered system's residual, relative to its right-hand side, above which it is
# singular (a rigid-body mode not among the kept ones).  A regular one comes to about
# eps times its condition, which grows as the fourth power of a beam mesh's element
# count (1e-5 at 3000 elements); a singular one comes to 10 or more.
_SINGULAR_RESIDUAL = 1e-2

#: The damped residual warns when the sweep reaches this fraction of the lowest truncated
#: natural frequency: the truncated modes' dissipation is then low by up to 2 * 0.2^2 = 8 %.
RESIDUAL_RATIO = 0.2


def start_vector(n: int) -> np.ndarray:
    """The eigensolver's fixed start vector, shape ``(n,)``: ``0.5 + frac(i g)``, ``i = 1..n``.

    ``g`` is the golden ratio's fractional part: entries in [0.5, 1.5) with no symmetry a
    mode shape could be orthogonal to (a vector of ones is orthogonal to every
    antisymmetric mode of a symmetric structure, which Lanczos would then miss).

    Parameters
    ----------
    n : int
        Number of DOFs.
    """
    return 0.5 + np.modf(np.arange(1, n + 1) * 0.6180339887498949)[0]


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


def _indefinite(where: str, what: str, value: float, scale: str) -> InputError:
    return InputError(
        f"{where}: {what} is not positive {'semi-' if what == 'stiffness' else ''}definite: "
        f"it has the eigenvalue {value:.4g} ({scale})"
    )


def _symmetric_factor(A):
    """``A = L D L^T`` by SuperLU with diagonal pivots only: (the factor, the number of
    negative pivots = of negative eigenvalues, Sylvester), or (None, 0) where that
    factorisation does not exist (a zero pivot) or pivoted off the diagonal."""
    from scipy.sparse.linalg import splu

    try:
        lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
    except RuntimeError:
        return None, 0
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None, 0
    return lu, int(np.count_nonzero(lu.U.diagonal() < 0))


def _shift(given: float | None, big: float, where: str) -> float:
    """The shift-invert eigensolve's shift, (rad/s)^2: ``given``, or by default
    ``-max(1, SHIFT_SCALE big)``; refused if ``K - shift M`` would not see it.

    ``K - shift M`` of a free body is singular but for ``-shift M``; in floating point
    that term must stand above the round-off of ``K``'s entries, about ``eps`` times
    ``big = max K_ii / M_ii`` in eigenvalue terms.  A fine mesh makes ``big`` grow as the
    fourth power of the element count (1e17 for 3000 beam elements of 2 mm), and a shift
    of -1 is then lost: the factor is exactly singular.
    """
    floor = _SHIFT_ROUNDOFF * big
    if given is None:
        return -max(1.0, SHIFT_SCALE * big)
    if -given < floor:
        raise InputError(
            f"{where}: shift {given:.4g} (rad/s)^2 is lost to round-off in K - shift M: "
            f"the model's eigenvalue scale max K_ii / M_ii is {big:.4g}, so give shift "
            f"<= {-floor:.2g} (or leave it out: {-max(1.0, SHIFT_SCALE * big):.2g})"
        )
    return float(given)


def _dense_ok(n: int) -> bool:
    return n <= 2000  # a dense eigensolve of this size takes about a second


def _check_mass(M, where: str) -> None:
    """Refuse a mass matrix with a negative eigenvalue beyond RIGID_TOL of its largest."""
    import scipy.sparse as sp

    n = M.shape[0]
    scale = float(np.max(np.abs(M.diagonal()), initial=0.0))
    if scale == 0:
        raise InputError(f"{where}: mass is zero on its diagonal")
    off = M - sp.diags(M.diagonal())
    if off.count_nonzero() == 0:  # lumped: the eigenvalues are the diagonal
        lo = float(M.diagonal().min())
    else:
        # M + tol I has a negative pivot iff M has an eigenvalue below -tol: one
        # factorisation; the eigenvalue itself is found only to name it.
        tol = RIGID_TOL * scale
        _, neg = _symmetric_factor((M + tol * sp.eye(n)).tocsc())
        if not neg:
            return
        if _dense_ok(n):
            import scipy.linalg

            lo = float(scipy.linalg.eigvalsh(M.toarray(), subset_by_index=[0, 0])[0])
        else:
            from scipy.sparse.linalg import eigsh

            try:
                lo = float(eigsh(M, k=1, which="SA", v0=start_vector(n))[0][0])
            except RuntimeError:  # not found: the count alone says it is there
                raise InputError(f"{where}: mass is not positive definite: {neg} "
                                 f"eigenvalue(s) below {-tol:.4g} (an L D L^T inertia "
                                 "count)") from None
    if lo < -RIGID_TOL * scale:
        raise _indefinite(where, "mass", lo, f"its largest diagonal entry is {scale:.4g}")


def _lowest_eigenvalue(K, M, shift: float, op) -> float:
    """The eigenvalue of ``K phi = lambda M phi`` below ``shift`` nearest it (the
    lowest one for a small model), ``(rad/s)^2``: to name it in a message."""
    n = K.shape[0]
    if _dense_ok(n):
        import scipy.linalg

        return float(scipy.linalg.eigh(K.toarray(), M.toarray(), eigvals_only=True,
                                       subset_by_index=[0, 0])[0])
    from scipy.sparse.linalg import LinearOperator, eigsh

    opinv = None if op is None else LinearOperator((n, n), matvec=op.solve, dtype=float)
    # which="SA" of 1 / (lambda - shift): the most negative, lambda just below the shift
    return float(eigsh(K, k=1, M=M, sigma=shift, which="SA", OPinv=opinv,
                       v0=start_vector(n))[0][0])


def _highest_eigenvalue(K, M) -> float:
    """The largest eigenvalue, (rad/s)^2, when ``n_modes = N - 1`` leaves one mode out."""
    import scipy.linalg

    try:
        return float(scipy.linalg.eigh(K.toarray(), M.toarray(), eigvals_only=True,
                                       subset_by_index=[K.shape[0] - 1] * 2)[0])
    except np.linalg.LinAlgError:  # a singular M: the truncated mode is at infinity
        return float("inf")


def _ritz_sqrt(R: np.ndarray, R1: np.ndarray) -> np.ndarray:
    """``sum_trunc b b^T / omega^3`` at the terminals, by Rayleigh-Ritz on span(X_t).

    ``R = X_t^T K X_t`` and ``R1 = X_t^T M X_t`` (``n_t x n_t``) are the truncated
    modes' static flexibility and inertia term.  On an M-orthonormal basis ``Q`` of
    span(X_t) (from ``R1``'s eigenvectors, the near-null ones dropped) the projected
    stiffness is ``Q^T K Q = W mu W^T``, and ``X_t^T M Q W mu^(1/2) W^T Q^T M X_t``
    estimates ``X_t^T M (M^-1 K)^(1/2) X_t = sum b b^T / omega^3``: exact when span(X_t)
    holds the truncated modes that reach the terminals, an upper bound otherwise
    (Jensen's operator inequality: the square root is operator concave).
    """
    s, U = np.linalg.eigh(R1)
    keep = s > 1e-12 * max(float(s.max(initial=0.0)), 0.0)
    if not np.any(keep):
        return np.zeros_like(R)
    U, s = U[:, keep], s[keep]
    T = U / np.sqrt(s)  # Q = X_t T is M-orthonormal
    mu, W = np.linalg.eigh(_sym(T.T @ R @ T))
    Z = (U * np.sqrt(s)) @ W  # X_t^T M Q W = R1 T W
    return _sym((Z * np.sqrt(np.clip(mu, 0.0, None))) @ Z.T)


def _square_sparse(a, n: int | None, where: str, what: str) -> sp.csc_matrix:
    import scipy.sparse as sp  # lazily: the package imports without scipy.sparse

    if a is None:
        return None
    kind = a.dtype.kind if sp.issparse(a) else getattr(np.asarray(a), "dtype", np.dtype(float)).kind
    if kind == "c":  # a cast to float would drop it, with only numpy's ComplexWarning
        raise InputError(f"{where}: {what} must be real; give hysteretic damping as "
                         "loss_factor= (the stiffness times 1 + j loss_factor) or viscous "
                         "damping as damping=")
    try:
        m = sp.csc_matrix(a, dtype=float) if not sp.issparse(a) else a.tocsc().astype(float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {what} must be a real square matrix") from None
    if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] == 0:
        raise InputError(f"{where}: {what} must be a real square matrix, got shape {m.shape}")
    if n is not None and m.shape[0] != n:
        raise InputError(f"{where}: {what} is {m.shape[0]}x{m.shape[0]} but the model has {n} DOFs")
    if not np.all(np.isfinite(m.data)):
        raise InputError(f"{where}: {what} has non-finite entries")
    asym = abs(m - m.T)
    scale = abs(m).max()
    if asym.nnz and asym.max() > 1e-10 * scale:
        raise InputError(f"{where}: {what} is not symmetric (max |A - A^T| = {asym.max():.3g})")
    return m


@dataclass(frozen=True)
class _Reduction:
    """Modal data at the terminals: what :meth:`FEModel.reduce` returns."""

    shapes: np.ndarray  # (n_t, p) mass-normalised modes at the terminals
    eigenvalues: np.ndarray  # (p,) (rad/s)^2, 0 for rigid-body modes
    n_rigid: int
    residual: np.ndarray  # (n_t, n_t) static residual flexibility, m/N
    residual_inertia: np.ndarray  # (n_t, n_t) sum over truncated modes of b b^T / lambda^2
    modal_damping: np.ndarray | None  # (p, p) Phi^T C Phi or diag(2 zeta omega_n), or None
    residual_damping: np.ndarray | None  # (n_t, n_t) sum_trunc b b^T c / lambda^2, m s/N
    lowest_truncated: float  # the lowest truncated eigenvalue, (rad/s)^2


@dataclass(frozen=True, eq=False)
class FEModel:
    """A finite-element model reduced to its terminal DOFs.

    Parameters
    ----------
    mass, stiffness : array_like or scipy.sparse matrix
        ``M`` (kg, kg m^2) and ``K`` (N/m, ...), symmetric, shape ``(N, N)``; ``M``
        positive definite, ``K`` positive semi-definite (free bodies allowed).
    damping : array_like or scipy.sparse matrix, optional
        Viscous damping ``C`` (N s/m), shape ``(N, N)``.
    loss_factor : float, optional
        Uniform structural loss factor: ``K* = K (1 + j eta)``, in [0, 10).
    damping_ratio : float or array_like, optional
        Viscous modal damping ratio ``zeta`` (-), >= 0: one number for every mode, or
        ``n_modes`` numbers, one per kept mode (the truncated modes then take the last).
        Each kept mode gets the modal damping ``2 zeta omega_n`` (rigid-body modes none),
        the truncated ones theirs through the residual (see Notes).  Not with
        ``damping`` or ``loss_factor``; with ``method="exact"`` one number only (the
        exact path builds ``C = M Phi diag(2 zeta omega_n) Phi^T M`` from all modes).
    dofs : sequence of str, optional
        One label per DOF, length ``N``; default ``"0" .. "N-1"``.
    inputs, outputs : sequence of str or int
        Terminal DOFs by label (str) or index (int); inputs first.
    n_modes : int, optional
        Modes kept (``method="modal"``), rigid-body modes included; default
        ``min(N - 1, 30)``.
    residual : bool or "static"
        Add the residual flexibility of the truncated modes at the terminals, with its
        first frequency correction (``True``), alone (``"static"``), or not (``False``).
    method : {"modal", "exact"}
        Modal reduction, or a sparse solve per frequency (small models, a reference).
    shift : float, optional
        Shift ``sigma`` of the shift-invert eigensolve, (rad/s)^2, < 0 so that a singular
        ``K`` factorises; modes nearest it (the lowest) are found.  Default
        ``-max(1, SHIFT_SCALE max K_ii / M_ii)``: -1 unless a fine mesh's eigenvalue
        scale would lose -1 to round-off; a given shift that small is refused.
    name : str
        Name for messages and plots.

    Notes
    -----
    The eigensolver (ARPACK through :func:`scipy.sparse.linalg.eigsh`) starts from a
    fixed vector (:func:`start_vector`), not ARPACK's random one, so two builds of one
    model give the same modes bit for bit.  ``M`` must be positive definite and ``K``
    positive semi-definite: a negative eigenvalue of either (beyond ``RIGID_TOL`` of
    the largest) is an :class:`~vibropower.core.errors.InputError` naming it.

    With viscous damping (``damping`` or ``damping_ratio``) and ``residual=True`` the
    truncated modes' damping is carried in the residual to first order in frequency
    (docs/theory.md, "FE models: the damped residual").  A
    :class:`~vibropower.core.errors.NumericalWarning` says when the sweep passes the highest
    kept natural frequency (the truncation error is no longer small from there), and
    when it reaches ``RESIDUAL_RATIO`` of the lowest truncated one (the residual's
    damping then underestimates the truncated modes' dissipation by up to
    ``2 (omega / omega_(p+1))^2``).

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> k = 1e4                              # three 1 kg masses joined by two springs
    >>> K = [[k, -k, 0], [-k, 2 * k, -k], [0, -k, k]]
    >>> fe = vp.FEModel(np.eye(3), K, dofs=["a", "b", "c"], inputs=["a"], outputs=["c"],
    ...                 n_modes=2, name="trio")  # rigid mode and 100 rad/s; 173 truncated
    >>> fe.natural_frequencies.round(6)
    array([  0., 100.])
    >>> fe.substructure(np.array([10.0])).dofs
    ('a', 'c')
    """

    mass: object
    stiffness: object
    damping: object = None
    loss_factor: float | None = None
    dofs: Sequence[str] | None = None
    inputs: Sequence = field(default_factory=tuple)
    outputs: Sequence = field(default_factory=tuple)
    n_modes: int | None = None
    residual: bool | str = True
    method: str = "modal"
    shift: float | None = None
    name: str = "fe model"
    damping_ratio: object = None
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # -- validation -------------------------------------------------------------------------
    def _where(self) -> str:
        return f"FE model {self.name!r}"

    def _matrices(self):
        if "mats" not in self._memo:
            where = self._where()
            for what in ("mass", "stiffness"):
                if getattr(self, what) is None:
                    raise InputError(f"{where}: {what} is required (a square matrix), got None")
            K = _square_sparse(self.stiffness, None, where, "stiffness")
            n = K.shape[0]
            M = _square_sparse(self.mass, n, where, "mass")
            C = _square_sparse(self.damping, n, where, "damping")
            eta = 0.0 if self.loss_factor is None else _scalar(
                _loss_factor(self.loss_factor, where), where, "loss_factor")
            self._memo["mats"] = (M, K, C, eta)
        return self._memo["mats"]

    def _check_options(self) -> None:
        """Refuse a ``method`` or ``residual`` that is none of its choices (strings and
        booleans checked by type first: an array's ``in`` raises ValueError)."""
        where = self._where()
        if not isinstance(self.method, str) or self.method not in ("modal", "exact"):
            raise InputError(f"{where}: method must be 'modal' or 'exact', got {self.method!r}")
        r = self.residual
        if not (isinstance(r, bool | np.bool_) or (isinstance(r, str) and r == "static")):
            raise InputError(f"{where}: residual must be true, false or 'static', got {r!r}")

    def labels(self) -> tuple[str, ...]:
        """All DOF labels, length ``N``."""
        n = self._matrices()[1].shape[0]
        if self.dofs is None:
            return tuple(str(i) for i in range(n))
        if isinstance(self.dofs, str | bytes) or not hasattr(self.dofs, "__iter__"):
            raise InputError(f"{self._where()}: dofs must be a sequence of {n} labels "
                             f"(strings), got {self.dofs!r}")
        labels = tuple(self.dofs)
        if not all(isinstance(lab, str) for lab in labels):
            bad = next(lab for lab in labels if not isinstance(lab, str))
            raise InputError(f"{self._where()}: dofs must be labels (strings), got {bad!r}")
        if len(labels) != n:
            raise InputError(f"{self._where()}: dofs has {len(labels)} labels for {n} DOFs")
        if len(set(labels)) != n:
            raise InputError(f"{self._where()}: dofs has repeated labels")
        return labels

    def terminals(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """Indices ``(n_t,)`` of the terminal DOFs (inputs first) and their labels."""
        labels = self.labels()
        index = {lab: i for i, lab in enumerate(labels)}
        out: list[int] = []
        for key, items in (("inputs", self.inputs), ("outputs", self.outputs)):
            if isinstance(items, str | bytes) or not hasattr(items, "__iter__"):
                # a string is no sequence of labels here: "ab" is not ["a", "b"]
                raise InputError(f"{self._where()}: {key} must be a sequence of DOF "
                                 f"indices or labels (e.g. [0] or ['tip']), got {items!r}")
            for t in items:
                if isinstance(t, (int, np.integer)) and not isinstance(t, bool):
                    if not 0 <= t < len(labels):
                        raise InputError(
                            f"{self._where()}: {key}: DOF index {t} is not in 0..{len(labels) - 1}"
                        )
                    out.append(int(t))
                elif isinstance(t, str) and t in index:
                    out.append(index[t])
                else:
                    raise InputError(f"{self._where()}: {key}: no DOF labelled {t!r}")
        if not out:
            raise InputError(f"{self._where()}: needs at least one terminal (inputs/outputs)")
        if len(set(out)) != len(out):
            raise InputError(f"{self._where()}: a DOF is used twice as a terminal")
        idx = np.array(out, dtype=int)
        return idx, tuple(labels[i] for i in idx)

    def _zeta(self) -> np.ndarray | None:
        """The damping ratios as given, ``()`` or ``(n_modes,)``, checked; None if none."""
        if self.damping_ratio is None:
            return None
        where = self._where()
        if self.damping is not None or self.loss_factor is not None:
            raise InputError(f"{where}: damping_ratio cannot be combined with damping or "
                             "loss_factor: give one damping model")
        z = _positive(self.damping_ratio, where, "damping_ratio", allow_zero=True)
        if z.ndim > 1:
            raise InputError(f"{where}: damping_ratio must be one number or one per kept "
                             f"mode, got shape {z.shape}")
        return z

    def _definite(self):
        """Refuse an indefinite ``M`` or ``K`` (cached): (the LDL^T of ``K - shift M`` or
        None, the model's eigenvalue scale ``max K_ii / M_ii``)."""
        if "definite" not in self._memo:
            M, K, _, _ = self._matrices()
            where = self._where()
            given = self.shift
            if given is not None and (
                isinstance(given, bool) or not isinstance(given, int | float | np.number)
                or not np.isfinite(given) or given >= 0
            ):
                raise InputError(f"{where}: shift must be a negative number, got {given!r}")
            # Scale of the model's eigenvalues (the largest of the full model is about
            # max K_ii / M_ii): every kept mode below RIGID_TOL of it is rigid, so there
            # is no elastic mode to tell the rigid ones by.
            dk, dm = np.abs(K.diagonal()), np.abs(M.diagonal())
            big = float(np.max(dk[dm > 0] / dm[dm > 0], initial=0.0))
            _check_mass(M, where)
            shift = _shift(given, big, where)
            self._memo["shift"] = shift
            # One LDL^T of K - shift M serves the eigensolver and, by Sylvester's law of
            # inertia, counts the eigenvalues below the shift: any is a negative one of K,
            # which the modes nearest the shift need not include.
            op, below = _symmetric_factor((K - shift * M).tocsc())
            # An eigenvalue is negative beyond round-off below -_ROUNDOFF big (what the
            # modal path refuses too; RIGID_TOL big would let -1e5 pass in a model whose
            # rotations make max K_ii / M_ii 1e17).
            floor = _ROUNDOFF * big
            if not below and self.method == "exact" and big > 0:
                # no eigensolve to show an eigenvalue between the shift and 0: count
                # those below -floor as well
                shift = -floor
                _, below = _symmetric_factor((K - shift * M).tocsc())
                op = None
            if below:
                try:
                    lo = _lowest_eigenvalue(K, M, shift, op)
                except (RuntimeError, ArithmeticError, np.linalg.LinAlgError):
                    lo = None  # it could not be found: the count alone says it is there
                if lo is None and shift < -floor:
                    raise InputError(f"{where}: stiffness is not positive semi-definite: "
                                     f"{below} eigenvalue(s) below {shift:.4g} (rad/s)^2 "
                                     "(an L D L^T inertia count)")
                if lo is not None and lo < -floor:
                    raise _indefinite(where, "stiffness", lo,
                                      f"(rad/s)^2; max K_ii / M_ii is {big:.4g}")
            # the factor is kept for the eigensolve only (reduce drops it after)
            self._memo["definite"] = (op if self.method == "modal" else None, big)
        return self._memo["definite"]

    # -- modal reduction --------------------------------------------------------------------
    def reduce(self) -> _Reduction:
        """Modes at the terminals and the residual flexibility (cached)."""
        if "red" in self._memo:
            return self._memo["red"]
        import scipy.sparse as sp
        from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh, splu

        where = self._where()
        self._check_options()
        M, K, C, _ = self._matrices()
        zeta = self._zeta()
        n = K.shape[0]
        if n < 2:  # eigsh takes fewer modes than DOFs: one DOF has no modal reduction
            raise InputError(f"{where}: a model of one DOF has no modal reduction: use "
                             "method='exact'")
        p = min(n - 1, 30) if self.n_modes is None else self.n_modes
        if isinstance(p, bool) or not isinstance(p, int | np.integer | float) \
                or not np.isfinite(p) or int(p) != p or not 1 <= p < n:
            raise InputError(f"{where}: n_modes must be an integer in 1..{n - 1}, got {p!r}")
        p = int(p)
        if zeta is not None and zeta.ndim == 1 and zeta.size != p:
            raise InputError(f"{where}: damping_ratio must be one number or {p} (one per "
                             f"kept mode), got {zeta.size}")
        idx, _ = self.terminals()
        op, big = self._definite()
        # One mode more than kept: the lowest truncated eigenvalue bounds the residual's
        # error (_modal's warning).  A fixed start vector: ARPACK's is random.
        k = p + 1 if p + 1 < n else p
        try:
            opinv = None if op is None else LinearOperator((n, n), matvec=op.solve, dtype=float)
            lam, phi = eigsh(K, k=k, M=M, sigma=self._memo["shift"], which="LM", OPinv=opinv,
                             v0=start_vector(n))
        except ArpackNoConvergence:
            raise InputError(f"{where}: the eigensolver did not converge for {p} modes") from None
        except RuntimeError as exc:  # a singular K - shift M
            raise InputError(f"{where}: cannot factorise K - shift M (shift "
                             f"{self._memo['shift']:.4g} (rad/s)^2, max K_ii / M_ii "
                             f"{big:.4g}): {exc}") from None
        self._memo["definite"] = (None, big)  # the factor's memory is not needed again
        order = np.argsort(lam)
        lam, phi = lam[order], phi[:, order]
        if k > p:
            lam_next = float(lam[p])
            lam, phi = lam[:p], phi[:, :p]
        else:  # all but one mode kept: the last eigenvalue from a dense solve
            lam_next = _highest_eigenvalue(K, M)
        if lam[-1] < RIGID_TOL * big and lam[0] > -RIGID_TOL * big:
            raise InputError(
                f"{where}: all {p} kept modes are rigid-body modes: n_modes must exceed "
                "the number of rigid-body modes"
            )
        # A rigid-body mode is 0 to round-off, which is about eps max K_ii / M_ii whatever
        # the kept modes: below RIGID_TOL of the largest kept one, or that round-off.
        tol = max(RIGID_TOL * max(lam[-1], 0.0), _ROUNDOFF * big)
        if lam[0] < -tol:
            # not a rigid-body mode but a negative eigenvalue
            raise _indefinite(where, "stiffness", float(lam[0]),
                              f"(rad/s)^2; the largest kept is {lam[-1]:.4g}")
        rigid = lam < tol
        lam = np.where(rigid, 0.0, lam)
        n_r = int(rigid.sum())
        b = phi[idx, :]
        # Damping of the kept modes, Phi^T C Phi (p, p), or 2 zeta omega_n (diagonal).
        if C is not None:
            Cm = phi.T @ (C @ phi)
        elif zeta is not None:
            Cm = np.diag(2 * np.broadcast_to(zeta, (p,)) * np.sqrt(lam))
        else:
            Cm = None
        D = None
        if self.residual:
            B = sp.csc_matrix(
                (np.ones(idx.size), (idx, np.arange(idx.size))), shape=(n, idx.size)
            )
            if n_r:
                # Bordered by the rigid-body modes: removes their load and motion exactly
                # (a few dense columns; bordering by every kept mode as well would remove
                # the elastic ones too, but SuperLU fills in: 35x slower on a 22500-DOF
                # membrane, so they are projected out after the solve instead).
                mr = M @ phi[:, :n_r]
                A = sp.bmat([[K, sp.csc_matrix(mr)], [sp.csc_matrix(mr.T), None]], format="csc")
                rhs = sp.vstack([B, sp.csc_matrix((n_r, idx.size))]).toarray()
            else:
                A, rhs = K.tocsc(), B.toarray()
            low = float(lam[~rigid][0])
            singular = (
                f"{where}: the elastic flexibility is singular: K has a rigid-body mode "
                f"or mechanism that was not recognised as one ({n_r} kept modes taken as "
                f"rigid, below {tol:.3g} (rad/s)^2; the lowest taken as elastic is "
                f"{low:.4g}): check the constraints, or compute without the residual "
                "(residual=False)"
            )
            try:
                sol = splu(A).solve(rhs)
            except RuntimeError:
                raise InputError(singular) from None
            # A rigid mode left out makes A singular without an exact zero pivot: the
            # solution is then huge and does not satisfy the equations; check them.
            resid = np.linalg.norm(A @ sol - rhs) / np.linalg.norm(rhs)
            self._memo["residual_check"] = resid
            if not np.all(np.isfinite(sol)) or resid > _SINGULAR_RESIDUAL:
                raise InputError(f"{singular} (relative residual {resid:.2g} of the "
                                 "bordered solve)")
            # The truncated modes' static response: x = G_e B less its components along
            # the kept modes, as computed (x - Phi Phi^T M x, twice), not the analytic
            # b b^T / lambda: the solve's round-off lies mostly along the lowest modes,
            # and subtracting 1 / lambda_1 terms from it left the residual of a
            # 2000-element beam 65 % off; the projection takes that round-off out too.
            xt = sol[:n]
            for _ in range(2):
                xt = xt - phi @ (phi.T @ (M @ xt))
            R = _sym(xt[idx, :])
            # Their first frequency correction, sum_trunc b b^T / lambda^2 = xt^T M xt:
            # no second solve, and positive semi-definite by construction.
            R1 = _sym(xt.T @ (M @ xt))
            # Their damping to first order, sum_trunc b_r b_s^T c_rs / (lambda_r lambda_s)
            # = xt^T C xt: exact for the truncated block of Phi^T C Phi (its coupling to
            # the kept modes is dropped).  With damping ratios, c_rr = 2 zeta omega_r
            # needs omega_r^-3, no solve gives it: a Rayleigh-Ritz estimate on the span
            # of xt, which bounds it from above (docs/theory.md).
            if C is not None:
                D = _sym(xt.T @ (C @ xt))
            elif zeta is not None:
                D = 2 * float(np.reshape(zeta, -1)[-1]) * _ritz_sqrt(R, R1)
        else:
            R = R1 = np.zeros((idx.size, idx.size))
        red = _Reduction(b, lam, n_r, R, R1, Cm, D, lam_next)
        self._memo["red"] = red
        return red

    @property
    def natural_frequencies(self) -> np.ndarray:
        """Kept natural frequencies, rad/s, shape ``(p,)`` (0 for rigid-body modes)."""
        return np.sqrt(self.reduce().eigenvalues)

    # -- evaluation ---------------------------------------------------------------------------
    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Terminal mobility on ``omega`` (rad/s, shape ``(nf,)``), labelled by the DOFs."""
        from ..core.frequency import as_omega

        where = self._where()
        w = as_omega(omega, f"{where}: omega")
        self._check_options()
        idx, labels = self.terminals()
        n_in = len(self.inputs)
        y = self._exact(w, idx) if self.method == "exact" else self._modal(w)
        return Substructure.from_mobility(w, y, n_in, name=self.name, dofs=labels)

    def _modal(self, w: np.ndarray) -> np.ndarray:
        red = self.reduce()
        _, _, _, eta = self._matrices()
        lam_max = red.eigenvalues[-1]
        above = w**2 > lam_max
        if np.any(above):
            warnings.warn(
                f"{self._where()}: the sweep runs past the highest kept mode "
                f"({np.sqrt(lam_max):.4g} rad/s) at {int(above.sum())} of {w.size} "
                "frequencies; the truncation error is not small there (raise n_modes)",
                NumericalWarning,
                stacklevel=3,
            )
        lam = red.eigenvalues * (1 + 1j * eta)
        b = red.shapes
        jw = 1j * w
        if red.modal_damping is None or _is_diagonal(red.modal_damping):
            c = 0.0 if red.modal_damping is None else np.diag(red.modal_damping)
            # an undamped mode exactly on the grid is infinite there: the solve names the
            # frequency (SingularSystemError), numpy's divide warnings would only repeat it
            with np.errstate(divide="ignore", invalid="ignore"):
                g = jw[:, None] / (lam - w[:, None] ** 2 + jw[:, None] * c)  # (nf, p)
                y = np.einsum("ip,fp,jp->fij", b, g, b, optimize=True)
        else:
            # Non-proportional damping couples the modes: one (p, p) solve per frequency,
            # batched over the sweep.
            D = np.diag(lam)[None] - (w**2)[:, None, None] * np.eye(lam.size)
            D = D + jw[:, None, None] * red.modal_damping[None]
            rhs = np.broadcast_to(b.T.astype(complex), (w.size, *b.T.shape))
            try:
                q = np.linalg.solve(D, rhs)
            except np.linalg.LinAlgError:  # singular at some frequency: an undamped
                q = np.full(rhs.shape, np.nan, dtype=complex)  # resonance on the grid
                for f in range(w.size):
                    with contextlib.suppress(np.linalg.LinAlgError):
                        q[f] = np.linalg.solve(D[f], rhs[f])  # NaN left: named below
            y = jw[:, None, None] * np.einsum("ip,fpj->fij", b, q)
        if self.residual:
            # sum_trunc b b^T / (lambda* - w^2 + j w c) ~ R0 / (1 + j eta) + (w^2 R1 -
            # j w D) / (1 + j eta)^2: the static term, then the first corrections for the
            # truncated modes' inertia and (viscous) damping.  D enters the mobility
            # j w h as + w^2 D: positive real, dissipative under exp(+j w t).
            h = red.residual / (1 + 1j * eta)
            if self.residual != "static":
                r1 = red.residual_inertia / (1 + 1j * eta) ** 2
                h = h[None] + (w**2)[:, None, None] * r1
                if red.residual_damping is not None:
                    d = red.residual_damping / (1 + 1j * eta) ** 2
                    h = h - jw[:, None, None] * d
                    self._warn_residual_damping(w, red)
            y = y + jw[:, None, None] * h
        return y

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``("loss_factor",)`` for the modal
        method with proportional (or no) damping, where it is cheap; nothing otherwise
        (the matrices' entries are left to a difference of the model)."""
        if self.method != "modal":
            return ()
        red = self.reduce()
        if red.modal_damping is not None and not _is_diagonal(red.modal_damping):
            return ()
        return ("loss_factor",)

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivative of the modal mobility with respect to the structural loss factor.

        With ``c = 1 + j eta``, each kept mode's ``g = j w / (lambda c - w^2 + j w c_p)``
        gives ``dg/deta = -g j lambda / (lambda c - w^2 + j w c_p)``, and the residual
        ``j w (R0 / c + (w^2 R1 - j w D) / c^2)`` gives ``j w (-j R0 / c^2 - 2 j (w^2 R1 -
        j w D) / c^3)``; the reduction (modes, residuals) does not depend on ``eta``."""
        from ._derivatives import choose

        names = choose(params, self.parameter_names(), self._where())
        sub = self.substructure(omega)  # validates every field (and warns as it does)
        w = sub.omega
        red = self.reduce()
        _, _, _, eta = self._matrices()
        c = 1 + 1j * eta
        lam = red.eigenvalues
        b = red.shapes
        jw = 1j * w
        cp = 0.0 if red.modal_damping is None else np.diag(red.modal_damping)
        den = lam * c - w[:, None] ** 2 + jw[:, None] * cp
        dg = -(jw[:, None] / den) * 1j * lam / den
        dy = np.einsum("ip,fp,jp->fij", b, dg, b, optimize=True)
        if self.residual:
            dh = -1j * red.residual / c**2
            if self.residual != "static":
                r1 = (w**2)[:, None, None] * red.residual_inertia
                if red.residual_damping is not None:
                    r1 = r1 - jw[:, None, None] * red.residual_damping
                dh = dh[None] - 2j * r1 / c**3
            dy = dy + jw[:, None, None] * dh
        return {name: dy for name in names}

    def _warn_residual_damping(self, w: np.ndarray, red: _Reduction) -> None:
        """Warn where the damped residual's dropped higher-order terms are not small."""
        if not np.any(red.residual_damping):
            return
        wt = float(np.sqrt(red.lowest_truncated))
        ratio = float(w.max()) / wt
        if ratio > RESIDUAL_RATIO:
            # per truncated mode the first-order term's dissipation is low by the factor
            # (1 - r^2)^2 + (2 zeta r)^2, r = omega / omega_n: by up to 2 r^2
            warnings.warn(
                f"{self._where()}: the sweep reaches {ratio:.2g} of the lowest truncated "
                f"mode ({wt:.4g} rad/s): the residual's damping, first order in "
                f"frequency, is low by up to {min(2 * ratio**2, 1.0):.0%} there "
                "(raise n_modes)",
                NumericalWarning,
                stacklevel=4,
            )

    def _exact(self, w: np.ndarray, idx: np.ndarray) -> np.ndarray:
        from scipy.sparse.linalg import splu

        M, K, C, eta = self._matrices()
        zeta = self._zeta()
        self._definite()
        n = K.shape[0]
        if zeta is not None:
            C = self._modal_damping_matrix(M, K, zeta)
        rhs = np.zeros((n, idx.size), dtype=complex)
        rhs[idx, np.arange(idx.size)] = 1.0
        Kc = (K * (1 + 1j * eta)).tocsc()
        y = np.empty((w.size, idx.size, idx.size), dtype=complex)
        # A dense C (a modal damping matrix) fills the LU: LAPACK on the dense matrix is
        # then some 100 times faster than SuperLU.
        dense = C is not None and C.nnz > 0.1 * n * n and n <= 4000
        if dense:
            Kc, M, C = Kc.toarray(), M.toarray(), C.toarray()
        # Reference path: one LU per frequency (small models only).
        for i, wi in enumerate(w):
            D = Kc - wi**2 * M
            if C is not None:
                D = D + 1j * wi * C
            try:
                x = np.linalg.solve(D, rhs) if dense else splu(D.tocsc()).solve(rhs)
            except (RuntimeError, np.linalg.LinAlgError):
                raise self._singular_dynamic(wi, C is not None or eta > 0) from None
            y[i] = 1j * wi * x[idx, :]
        return y

    def _singular_dynamic(self, wi: float, damped: bool) -> InputError:
        """Why ``K (1 + j eta) + j w C - w^2 M`` is exactly singular at ``wi``."""
        where = self._where()
        if not damped:
            return InputError(f"{where}: the dynamic stiffness is singular at {wi:g} rad/s "
                              "(an undamped resonance): add damping")
        # Damped, it is singular only in floating point: a free body's - w^2 M is all
        # that holds its rigid-body modes, and far below the first elastic mode it falls
        # under the round-off of K's entries (max K_ii / M_ii 1e17 on a fine mesh).
        _, big = self._definite()
        return InputError(
            f"{where}: the dynamic stiffness is singular to working precision at {wi:g} "
            f"rad/s although damped: w^2 M there ({wi**2:.3g} (rad/s)^2) is lost to "
            f"round-off against K (max K_ii / M_ii = {big:.3g}), which holds a free "
            "body's rigid-body modes: use method='modal', which treats them exactly"
        )

    def _modal_damping_matrix(self, M, K, zeta: np.ndarray):
        """``C = M Phi diag(2 zeta omega_n) Phi^T M`` from all modes (dense: small models)."""
        import scipy.linalg
        import scipy.sparse as sp

        if zeta.ndim:
            raise InputError(f"{self._where()}: damping_ratio must be one number with "
                             "method='exact' (it damps all modes)")
        lam, phi = scipy.linalg.eigh(K.toarray(), M.toarray())
        mp = M @ phi
        c = 2 * float(zeta) * np.sqrt(np.clip(lam, 0.0, None))
        return sp.csc_matrix(_sym((mp * c) @ mp.T))


def _is_diagonal(a: np.ndarray) -> bool:
    off = a - np.diag(np.diag(a))
    return bool(np.max(np.abs(off), initial=0.0) <= 1e-12 * np.max(np.abs(a), initial=0.0))


def euler_bernoulli_beam(
    n_elements: int,
    length: float,
    youngs_modulus: float,
    second_moment: float,
    density: float,
    area: float,
) -> tuple[sp.csr_matrix, sp.csr_matrix, tuple[str, ...]]:
    """Sparse ``M``, ``K`` of a uniform beam in bending from cubic Hermite elements.

    Consistent mass, no supports (a free-free beam: add constraints by removing rows).

    Parameters
    ----------
    n_elements : int
        Number of equal elements, >= 1.
    length : float
        Beam length, m.
    youngs_modulus, second_moment, density, area : float
        Pa, m^4, kg m^-3, m^2.

    Returns
    -------
    M, K : scipy.sparse.csr_matrix
        Shape ``(2 (n_elements + 1),) * 2``; DOFs node by node, ``w`` (m) then the slope
        ``dw/dx`` (rad).
    dofs : tuple of str
        ``"w@x"`` and ``"slope@x"`` with ``x`` in m (``%g``), as :class:`~vibropower.Beam`
        labels its terminals.
    """
    import scipy.sparse as sp

    ne = int(n_elements)
    if ne != n_elements or ne < 1:
        raise InputError(
            f"euler_bernoulli_beam: n_elements must be a positive integer, got {n_elements!r}"
        )
    L = float(length)
    le = L / ne
    EI, rhoA = float(youngs_modulus) * float(second_moment), float(density) * float(area)
    ke = EI / le**3 * np.array(
        [
            [12, 6 * le, -12, 6 * le],
            [6 * le, 4 * le**2, -6 * le, 2 * le**2],
            [-12, -6 * le, 12, -6 * le],
            [6 * le, 2 * le**2, -6 * le, 4 * le**2],
        ]
    )
    me = rhoA * le / 420 * np.array(
        [
            [156, 22 * le, 54, -13 * le],
            [22 * le, 4 * le**2, 13 * le, -3 * le**2],
            [54, 13 * le, 156, -22 * le],
            [-13 * le, -3 * le**2, -22 * le, 4 * le**2],
        ]
    )
    dof = 2 * np.arange(ne)[:, None] + np.arange(4)[None, :]  # (ne, 4) global DOFs
    rows = np.repeat(dof, 4, axis=1).ravel()
    cols = np.tile(dof, (1, 4)).ravel()
    n = 2 * (ne + 1)
    K = sp.coo_matrix((np.tile(ke.ravel(), ne), (rows, cols)), shape=(n, n)).tocsr()
    M = sp.coo_matrix((np.tile(me.ravel(), ne), (rows, cols)), shape=(n, n)).tocsr()
    x = np.linspace(0.0, L, ne + 1)
    labels = tuple(lab for xi in x for lab in (f"w@{xi:g}", f"slope@{xi:g}"))
    return M, K, labels
