"""Blocked (or interface) forces from operational responses: the regularised inverse.

At every frequency the ``m`` indicator responses ``u`` and the ``m x n`` FRF matrix ``H``
from the ``n`` force DOFs to the indicators give the forces ``f`` that explain them,
``H f = u``, in the least-squares sense, filtered through the SVD ``H = U diag(s) V^H``:

    f = V diag(phi_i / s_i) U^H u,      S_ff = T S_uu T^H with T = V diag(phi_i / s_i) U^H,

with filter factors ``phi_i = 1`` (no regularisation: the pseudo-inverse),
``s_i^2 / (s_i^2 + lambda^2)`` (Tikhonov) or ``1`` for the ``r`` largest singular values
and ``0`` for the rest (truncated SVD).  The parameter (``lambda`` or ``r``) is chosen per
frequency by generalised cross-validation, the L-curve's corner, k-fold
cross-validation over the indicators, or from the noise the least-squares residual
shows (an unbiased estimate of the force error, the discrepancy principle), all
evaluated from the one SVD on a grid of candidates, batched over frequency; the
formulas are in docs/theory.md ("Blocked forces: the regularised inverse").

The same engine is classical matrix-inverse TPA: with ``H`` the passive side's FRFs from
the interface DOFs to responses on it, ``f`` are the interface forces.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..core.errors import InputError, NumericalWarning, SingularSystemError
from ..core.frequency import rad_to_hz
from ..core.measured import FRF, CrossSpectrum, Spectrum, check_grids
from ..studies.bands import BANDS, band_edges, band_power

__all__ = ["blocked_forces", "BlockedForces", "Validation", "CONDITION_LIMIT", "N_CANDIDATES",
           "FOLDS", "RULES", "DEFAULT_RULE", "GCV_RULES", "RGCV_GAMMA",
           "EIV_LIMIT"]

#: Condition number of the indicator FRF matrix above which a NumericalWarning is given.
CONDITION_LIMIT = 100.0
#: Candidate Tikhonov parameters per frequency, log-spaced from below s_min to s_max.
N_CANDIDATES = 80
#: Numbers in the work arrays of one block of frequencies while a parameter is chosen.
BLOCK_ELEMENTS = 2**21
#: Folds of the k-fold cross-validation (fewer if there are fewer indicators).
FOLDS = 5
#: Parameter rules.
RULES = ("gcv", "rgcv", "lcurve", "kfold", "risk", "discrepancy")
#: The default rule: GCV's parameter, with no more regularisation than the L-curve's
#: corner (Tikhonov: the smaller lambda; TSVD: the larger count kept).
DEFAULT_RULE = "gcv-lcurve"
#: The rules that cross-validate on the residual: with no more indicators than forces
#: there is none, and they give least squares (all singular values kept).
GCV_RULES = ("gcv", "rgcv", "gcv-lcurve")
#: Robust GCV's gamma (Lukas 2006): 1 is plain GCV, smaller guards against too little
#: regularisation when the residual has few degrees of freedom.
RGCV_GAMMA = 0.1
_REGULARISATIONS = ("tikhonov", "tsvd", None)
_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class Validation:
    """On-board validation (ISO 20270): responses at held-out indicator DOFs, predicted
    from the forces, against their measured values.

    Attributes
    ----------
    dofs : tuple of str
        The held-out (validation) DOFs.
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    predicted, measured : numpy.ndarray
        Complex ``(nf, nv)`` velocities (m/s), or for cross-spectra the real auto-spectra
        ``(nf, nv)``.
    error : numpy.ndarray
        ``(nf, nv)``: ``|measured - predicted|^2`` (for cross-spectra the auto-spectrum of
        the difference, ``diag(B S B^H)`` with ``B = [I, -H_v T]`` over the validation and
        indicator DOFs; it needs their cross-terms in the measured cross-spectrum).
    bands : tuple of str
        Nominal third-octave mid-band frequencies, Hz (bands the sweep covers, in part
        at its ends).
    centres_hz : numpy.ndarray
        Exact mid-band frequencies, Hz, ``(nb,)``.
    error_db : numpy.ndarray
        ``(nb, nv)``: ``10 log10`` of the band mean error over the band mean measured
        auto-spectrum, dB (-20 dB: the error's energy is 1 % of the response's).
    level_db : numpy.ndarray
        ``(nb, nv)``: predicted minus measured band level, dB.
    """

    dofs: tuple[str, ...]
    omega: np.ndarray
    predicted: np.ndarray
    measured: np.ndarray
    error: np.ndarray
    bands: tuple[str, ...]
    centres_hz: np.ndarray
    error_db: np.ndarray
    level_db: np.ndarray

    @property
    def total_error_db(self) -> np.ndarray:
        """``(nv,)``: the error over the whole sweep, dB re the measured response."""
        meas = np.sum(_auto(self.measured), axis=0)
        return _db(np.sum(self.error, axis=0), meas)

    def table(self) -> str:
        """The validation per band: one row per band, error and level difference per DOF, dB."""
        head = ["band_Hz", *(f"{d} error_dB" for d in self.dofs),
                *(f"{d} level_dB" for d in self.dofs)]
        rows = [",".join(head)]
        for b, lab in enumerate(self.bands):
            vals = [*self.error_db[b], *self.level_db[b]]
            rows.append(",".join([lab, *(f"{v:.2f}" for v in vals)]))
        return "\n".join(rows)


@dataclass(frozen=True)
class BlockedForces:
    """Forces found from responses by :func:`blocked_forces`.

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    dofs : tuple of str
        The force DOFs (the FRF's references).
    values : numpy.ndarray
        Complex ``(nf, n)`` forces, N (peak amplitudes), or the ``(nf, n, n)`` force
        cross-spectrum ``S_ff`` when the responses were a cross-spectrum.
    regularisation : str or None
        ``"tikhonov"``, ``"tsvd"`` or None.
    rule : str or None
        How the parameter was chosen: ``"gcv-lcurve"`` (the default), ``"gcv"``,
        ``"rgcv"``, ``"lcurve"``, ``"kfold"``, ``"risk"``, ``"discrepancy"``, ``"given"``
        or None (no regularisation).
    parameter : numpy.ndarray
        ``(nf,)``: Tikhonov's ``lambda`` (in the FRF's unit, m s^-1 N^-1), the number of
        singular values kept for TSVD, 0 without regularisation.
    condition : numpy.ndarray
        ``(nf,)``: condition number ``s_max / s_min`` of the indicator FRF matrix
        (inf where it is rank-deficient).
    kept : numpy.ndarray
        ``(nf,)`` int: singular values kept (Tikhonov: those with ``s_i >= lambda``,
        whose filter factor is at least 1/2).
    singular_values : numpy.ndarray
        ``(nf, min(m, n))``, decreasing.
    indicators : tuple of str
        The response DOFs inverted (the FRF's responses less the validation DOFs).
    validation : Validation or None
        The on-board validation, if DOFs were held out.
    choose_per : str
        ``"frequency"``, or the band (``"third-octave"``, ``"octave"``) over which one
        parameter was chosen.
    noise_variance : numpy.ndarray or None
        ``(nf,)``: the noise variance per indicator that the least-squares fit leaves
        over, ``sigma^2 = rho_0 / (m - n)`` (m/s squared, or the noise auto-spectrum
        for a cross-spectrum); the ``"risk"`` and ``"discrepancy"`` rules' estimate.
        None with no more indicators than forces (no residual to see it in).
    transfer : numpy.ndarray or None
        ``(nf, n, m)``: the filtered inverse ``T`` that gave :attr:`values` from the
        indicator responses (``f = T u``), with the chosen parameter (and compensated
        for the FRF noise's attenuation if ``blocked_forces`` was given ``frf_noise``).
    """

    omega: np.ndarray
    dofs: tuple[str, ...]
    values: np.ndarray
    regularisation: str | None
    rule: str | None
    parameter: np.ndarray
    condition: np.ndarray
    kept: np.ndarray
    singular_values: np.ndarray
    indicators: tuple[str, ...]
    validation: Validation | None = None
    choose_per: str = "frequency"
    noise_variance: np.ndarray | None = None
    transfer: np.ndarray | None = None

    @property
    def cross(self) -> bool:
        """Whether :attr:`values` is a cross-spectrum ``(nf, n, n)``."""
        return self.values.ndim == 3

    def covariance(self, response_noise: ArrayLike | None = None,
                   frf_noise: ArrayLike | None = None) -> np.ndarray:
        """The forces' error covariance per frequency, ``E[df df^H]``, N^2, ``(nf, n, n)``.

        The noise on the data propagated through the same filtered inverse that gave
        the forces, ``C = T Sigma_e T^H``, ``Sigma_e`` the covariance of the equation
        error ``e = du - dH f`` at the indicators (``u = H f + e`` with the measured
        ``H``).  By default ``Sigma_e = sigma^2 I`` with ``sigma^2`` the residual's
        :attr:`noise_variance`: what it sees is all noise the indicators show
        independently and equally, the FRFs' to first order as well (``dH f`` is
        part of the residual: ``sigma^2`` estimates ``sigma_u^2 + sigma_H^2 |f|^2``
        for independent FRF entries of variance ``sigma_H^2``).  It cannot see
        noise or errors that the forces can explain (in the range of ``H``, such as a
        calibration factor common to the indicators), nor the regularisation's bias
        (``C`` is the spread about ``E f = T H f``, not about the true forces), nor the
        FRF noise's second-order bias (the attenuation of errors in variables, which
        ``blocked_forces(..., frf_noise=...)`` compensates); for a
        rule-chosen parameter, ``T`` is taken as fixed.  docs/theory.md ("The forces'
        error covariance") states the formulas.

        For forces found from a cross-spectrum, ``C`` is the noise's part of the force
        cross-spectrum, ``E[S_ff] = T H S_ff H^H T^H + C``.

        Parameters
        ----------
        response_noise : float or array_like, optional
            The responses' noise variance ``E|du_i|^2`` per indicator (in
            :attr:`indicators` order): a number, ``(nf,)`` or ``(nf, m)``; m/s squared
            (an auto-spectrum for cross-spectra).
        frf_noise : float or array_like, optional
            The indicator FRFs' variance ``E|dH_ij|^2`` (circular, independent
            entries): a number, ``(nf,)`` or ``(nf, m, n)``, e.g.
            ``vibropower.uncertainty.variance_from_coherence(H, coherence, averages)``
            for ``H = frf.select(responses=bf.indicators).H``.  Its term is
            ``sum_j E|dH_ij|^2 |f_j|^2`` with ``|f_j|^2`` estimated by ``q_j =
            |f_hat_j|^2 - C_jj`` (``S_ff,jj - C_jj`` for cross-spectra): the estimated
            forces' power less their own noise's, since ``E|f_hat_j|^2 = |f_j|^2 +
            C_jj`` for unbiased forces (``|f_hat_j|^2`` alone over-states it by
            ``C_jj``).  ``C_jj`` depends on ``q`` linearly, so ``q`` is solved for
            (one ``n x n`` system per frequency), and held at zero where the noise
            explains all of a force.

            Either given: ``Sigma_e = diag(response_noise + frf term)``, what is not
            given taken as zero (the residual is then not used).  Neither: the
            residual's estimate.

        Returns
        -------
        numpy.ndarray
            Hermitian, ``(nf, n, n)``, in :attr:`dofs` order.

        Raises
        ------
        InputError
            Neither given and no residual estimate (no more indicators than forces),
            or a variance of the wrong shape or negative.
        """
        T = self.transfer
        if T is None:
            raise InputError("covariance: these blocked forces carry no inverse (made "
                             "elsewhere than vibropower.blocked_forces)")
        nf, n, m = T.shape
        if response_noise is None and frf_noise is None:
            if self.noise_variance is None:
                raise InputError(f"covariance: {m} indicators for {n} forces leave no "
                                 "residual to estimate the noise from: give response_noise "
                                 "(and frf_noise)")
            diag = np.broadcast_to(self.noise_variance[:, None], (nf, m))
        else:
            diag = np.zeros((nf, m))
            if response_noise is not None:
                diag = diag + _variance(response_noise, (nf, m), "response_noise")
            if frf_noise is not None:
                vh = _variance(frf_noise, (nf, m, n), "frf_noise")
                p = (np.diagonal(self.values, axis1=1, axis2=2).real if self.cross
                     else np.abs(self.values) ** 2)
                diag = diag + np.einsum("fmn,fn->fm", vh, _own_noise_removed(T, diag, vh, p))
        C = np.einsum("fnm,fm,fkm->fnk", T, diag, T.conj())
        return 0.5 * (C + C.conj().transpose(0, 2, 1))  # Hermitian to round-off

    def spectrum(self) -> Spectrum | CrossSpectrum:
        """The forces as a force :class:`~vibropower.Spectrum` (or a cross-spectrum)."""
        kind = CrossSpectrum if self.cross else Spectrum
        return kind(self.omega, self.values, self.dofs, "force", "blocked forces")

    def predict(self, frf: FRF) -> Spectrum | CrossSpectrum:
        """The responses these forces give through ``frf`` (velocities at its responses).

        Parameters
        ----------
        frf : vibropower.FRF
            FRFs whose references include every one of :attr:`dofs`, on the same grid.
        """
        if not isinstance(frf, FRF):
            raise InputError(f"predict: frf must be a vibropower.FRF, got {type(frf).__name__}")
        check_grids(frf.omega, self.omega, f"FRF {frf.name!r}", "the blocked forces")
        h = frf.select(references=self.dofs).H
        if self.cross:
            return CrossSpectrum(self.omega, h @ self.values @ h.conj().transpose(0, 2, 1),
                                 frf.responses, name="predicted")
        return Spectrum(self.omega, np.einsum("fij,fj->fi", h, self.values), frf.responses,
                        name="predicted")


def _variance(value, shape: tuple[int, ...], what: str, who: str = "covariance") -> np.ndarray:
    """A variance broadcast to ``shape`` from a number, ``(nf,)`` or ``shape`` itself."""
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{who}: {what} must be real variances, got "
                         f"{type(value).__name__}") from None
    # only the documented shapes: broadcasting any other (a per-indicator (m,), say)
    # would read it per frequency where m happens to equal nf, and per indicator elsewhere
    if v.shape not in ((), (shape[0],), shape):
        raise InputError(f"{who}: {what} of shape {v.shape} does not fit {shape} (or "
                         f"({shape[0]},) per frequency, or a number)")
    if v.ndim == 1:
        v = v.reshape((-1,) + (1,) * (len(shape) - 1))
    v = np.broadcast_to(v, shape)
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{who}: {what} must be finite and >= 0")
    return v


def _own_noise_removed(T, r, vh, p) -> np.ndarray:
    """The forces' power ``(nf, n)`` less their own noise's, ``q = p - diag C``, for the
    FRF term of :meth:`BlockedForces.covariance`: ``C = T diag(r + vh q) T^H`` with ``p``
    the estimated forces' ``|f_hat_j|^2``, ``r`` ``(nf, m)`` the response noise and ``vh``
    ``(nf, m, n)`` the FRF noise.  ``C_jj = sum_i |T_ji|^2 (r_i + sum_k vh_ik q_k)`` is
    linear in ``q``, so ``(I + W vh) c = W (r + vh p)``, ``W = |T|^2``, gives ``c = diag
    C`` exactly; ``q`` is held at ``>= 0`` (a force's power is; below zero the noise
    explains all of it)."""
    W = np.abs(T) ** 2  # (nf, n, m)
    M = np.eye(T.shape[1]) + W @ vh
    rhs = np.einsum("fnm,fm->fn", W, r + np.einsum("fmn,fn->fm", vh, p))[..., None]
    try:
        c = np.linalg.solve(M, rhs)[..., 0]
    except np.linalg.LinAlgError:  # only where the FRF noise passes the forces' size
        c = (np.linalg.pinv(M) @ rhs)[..., 0]
    return np.maximum(p - c, 0.0)


#: Largest share the errors-in-variables compensation adds to a force, ``||G D|| <= it``.
EIV_LIMIT = 0.5


def _attenuation(T, U, s, V, phi, vh) -> np.ndarray:
    """What undoes, to second order, the attenuation that FRF noise of variance ``vh``
    ``(nf, m, n)`` (circular, independent entries) gives the forces ``f = T u``: the
    correction ``G D T`` to ``T`` ``(nf, n, m)``.

    With ``H + E`` for ``H``, ``E[T u] = (I - G D) f`` to second order, ``G = V
    diag(phi_i / s_i^2) V^H`` the filtered inverse of ``H^H H`` and ``D`` diagonal,
    ``D_jj = sum_i (1 - A_ii) E|E_ij|^2`` with ``A = U diag(phi) U^H`` the fit's hat
    matrix (least squares: ``(m - n) sigma^2`` for equal variances; ``m sigma^2``, the
    textbook's ``H^H H - m sigma^2 I``, over-corrects).  Where ``phi_i / s_i^2`` times
    ``D`` would pass :data:`EIV_LIMIT` (an ill-conditioned direction, where the
    expansion does not hold) it is held at that.
    """
    lev = np.einsum("fmk,fk->fm", np.abs(U) ** 2, phi)  # A_ii
    d = np.einsum("fm,fmn->fn", np.maximum(1.0 - lev, 0.0), vh)  # D_jj, (nf, n)
    dmax = np.max(d, axis=1, keepdims=True)
    g = np.divide(phi, s**2, out=np.zeros_like(s), where=phi > 0)
    g = np.minimum(g, np.divide(EIV_LIMIT, dmax, out=np.full_like(dmax, np.inf),
                                where=dmax > 0))
    G = np.einsum("fnk,fk,fjk->fnj", V, g, V.conj())
    return G @ (d[:, :, None] * T)


def _auto(x: np.ndarray) -> np.ndarray:
    return np.abs(x) ** 2 if np.iscomplexobj(x) else x


def _db(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return 10.0 * np.log10(num / den)


def _band(omega: np.ndarray, mask: np.ndarray) -> str:
    f = rad_to_hz(omega[mask])
    return f"{f[0]:.4g}..{f[-1]:.4g} Hz ({int(mask.sum())} of {omega.size} frequencies)"


def _labels(value, what: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str) or not all(isinstance(v, str) for v in value):
        raise InputError(f"blocked_forces: {what} must be a sequence of DOF labels, got "
                         f"{value!r}"[:200])
    out = tuple(value)
    if len(set(out)) != len(out):
        raise InputError(f"blocked_forces: {what} names a DOF twice: {list(out)}"[:200])
    return out


def _filters_tikhonov(s: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """``s^2 / (s^2 + lambda^2)``: ``s`` ``(nf, k)``, ``lam`` ``(nf, G)`` -> ``(nf, G, k)``."""
    s2 = s[:, None, :] ** 2
    return s2 / (s2 + lam[:, :, None] ** 2)


def _kfold_scores(phi, U, u, cross: bool, folds: int) -> np.ndarray:
    """Held-out squared residuals ``(nf, G)`` of the linear smoother ``A = U phi U^H``.

    For a fold ``I`` of indicator rows the residual the fit without them leaves there is
    ``(I - A_II)^-1 (u_I - (A u)_I)`` (exact for Tikhonov, where the refit is the same
    ridge problem; the usual approximation for TSVD).  With a cross-spectrum the score is
    the trace of that residual's cross-spectrum, ``L^-1 C L^-H`` with ``L = I - A_II`` and
    ``C = (I - A)_I S (I - A)_I^H``, formed from ``U^H S`` without any ``m x m`` product.
    """
    nf, G, k = phi.shape
    m = U.shape[1]
    score = np.zeros((nf, G))
    Uh = U.conj().transpose(0, 2, 1)  # (nf, k, m)
    if cross:
        UhS = Uh @ u  # (nf, k, m)
        B = UhS @ U  # U^H S U, (nf, k, k)
    else:
        beta = np.einsum("fkm,fm->fk", Uh, u)
    for j in range(folds):  # a few folds, each batched over frequency and candidates
        rows = np.arange(j, m, folds)
        q = rows.size
        UI = U[:, None, rows, :]  # (nf, 1, q, k)
        UIphi = UI * phi[:, :, None, :]  # U_I phi, (nf, G, q, k)
        L = np.eye(q) - UIphi @ UI.conj().transpose(0, 1, 3, 2)  # I - A_II, (nf, G, q, q)
        L = L + 1e-13 * np.eye(q)  # A_II = I exactly (phi = 1, m = n) stays finite
        if cross:
            P = UhS[:, None, :, rows]  # U^H S_{:,I}, (nf, 1, k, q)
            SII = u[:, None][:, :, rows][:, :, :, rows]  # (nf, 1, q, q)
            UphiP = UIphi @ P  # U_I phi U^H S_{:,I}, (nf, G, q, q)
            C = (SII - UphiP - UphiP.conj().transpose(0, 1, 3, 2)
                 + UIphi @ B[:, None] @ UIphi.conj().transpose(0, 1, 3, 2))
            Wm = np.linalg.solve(L, C)
            score += np.trace(np.linalg.solve(L, Wm.conj().transpose(0, 1, 3, 2)),
                              axis1=2, axis2=3).real
        else:
            e = u[:, None, rows] - np.einsum("fgqk,fk->fgq", UIphi, beta)
            r = np.linalg.solve(L, e[..., None])[..., 0]
            score += np.sum(np.abs(r) ** 2, axis=-1)
    return score


def _in_blocks(fn, arrays, per_frequency: int, bands: np.ndarray | None = None) -> np.ndarray:
    """``fn`` over blocks of frequencies (axis 0 of every array), joined: each block's
    work arrays hold about :data:`BLOCK_ELEMENTS` numbers; with ``bands`` (each
    frequency's band number, increasing) one block per band, ``fn(..., pooled=True)``."""
    nf = arrays[0].shape[0]
    if bands is not None:
        edges = [0, *(np.flatnonzero(np.diff(bands)) + 1), nf]
        return np.concatenate([fn(*(a[i:j] for a in arrays), pooled=True)
                               for i, j in zip(edges[:-1], edges[1:], strict=True)])
    step = max(1, BLOCK_ELEMENTS // max(per_frequency, 1))
    return np.concatenate([fn(*(a[i:i + step] for a in arrays)) for i in range(0, nf, step)])


def _band_numbers(omega: np.ndarray, per: str) -> np.ndarray | None:
    """Each frequency's band (0, 1, ...) of ``per`` (``"octave"``, ``"third-octave"``),
    or None for ``"frequency"``."""
    if per == "frequency":
        return None
    f = rad_to_hz(omega)
    _, lower, _ = band_edges(per, f[0], f[-1])
    return np.clip(np.searchsorted(lower, f, side="right") - 1, 0, lower.size - 1)


def _pool(a: np.ndarray, pooled: bool) -> np.ndarray:
    """``(nf, G)`` per frequency, or summed over the frequencies (one band) to ``(1, G)``."""
    return a.sum(axis=0, keepdims=True) if pooled else a


def _tikhonov_rule(rule, s, b2, rho0, U, u, m, cross, pooled=False):
    """The chosen ``lambda`` ``(nf,)`` by ``rule`` over a log grid from the singular values;
    ``pooled``: one ``lambda / s_1`` for all these frequencies (one band), from the
    rule's terms summed over them."""
    nf, k = s.shape
    smax = s[:, 0]
    lo = np.maximum(s[:, -1] * 1e-4, smax * 1e3 * _EPS) / smax  # relative to s_1
    if pooled:
        lo = np.full(nf, lo.min())
    if rule in GCV_RULES and m <= k:
        # no residual degree of freedom: GCV's function has no minimum but lambda -> 0
        # (flat there), so its choice would be arbitrary; least squares to about 1e-8,
        # the smallest candidate, 1e-4 s_min (as the under-determined warning says)
        return smax * lo
    if rule == "gcv-lcurve":  # GCV's lambda, never more than the L-curve corner's
        return np.minimum(_tikhonov_rule("gcv", s, b2, rho0, U, u, m, cross, pooled),
                          _tikhonov_rule("lcurve", s, b2, rho0, U, u, m, cross, pooled))
    t = np.linspace(0.0, 1.0, N_CANDIDATES)
    lam = smax[:, None] * lo[:, None] ** (1.0 - t[None, :])  # (nf, G), log-spaced to s_1
    phi = _filters_tikhonov(s, lam)
    rho = np.sum((1 - phi) ** 2 * b2[:, None, :], axis=-1) + rho0[:, None]
    if rule in ("gcv", "rgcv"):
        score = _pool(rho, pooled) / _pool(m - np.sum(phi, axis=-1), pooled) ** 2
        if rule == "rgcv":  # robust GCV: times gamma + (1 - gamma) tr(A^2) / m
            mu = _pool(np.sum(phi**2, axis=-1), pooled) / (m * (nf if pooled else 1))
            score = score * (RGCV_GAMMA + (1 - RGCV_GAMMA) * mu)
    elif rule == "lcurve":
        # the corner of the L-curve (log ||r||, log ||f||) traced along the candidates:
        # its curvature (x' y'' - x'' y') / (x'^2 + y'^2)^(3/2) by central differences
        # (a curvature does not depend on how the curve is parametrised), largest at the
        # corner; where the curve stands still (lambda far below s_min or above s_max)
        # the differences are round-off and are not taken
        eta = _pool(np.sum(phi**2 * b2[:, None, :] / s[:, None, :] ** 2, axis=-1), pooled)
        x = 0.5 * np.log(np.maximum(_pool(rho, pooled), 1e-300))
        y = 0.5 * np.log(np.maximum(eta, 1e-300))
        dx, dy = np.gradient(x, axis=1), np.gradient(y, axis=1)
        ddx, ddy = np.gradient(dx, axis=1), np.gradient(dy, axis=1)
        speed = np.hypot(dx, dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = (dx * ddy - ddx * dy) / speed**3
        still = speed < 1e-3 * np.max(speed, axis=1, keepdims=True)
        still[:, :2] = still[:, -2:] = True
        score = -np.where(still | ~np.isfinite(kappa), -np.inf, kappa)
    elif rule in ("risk", "discrepancy"):
        sigma2 = rho0 / (m - k)  # the noise variance per indicator the fit leaves over
        if rule == "risk":  # an unbiased estimate of |f - f_true|^2 (a zero s_i: no term)
            inv = np.divide(1.0, s**2, out=np.zeros_like(s), where=s > k * _EPS * smax[:, None])
            score = _pool(np.sum(((1 - phi) ** 2 * (b2[:, None, :] - sigma2[:, None, None])
                                  + phi**2 * sigma2[:, None, None]) * inv[:, None, :],
                                 axis=-1), pooled)
        else:
            # the largest lambda whose residual is the noise's, m sigma^2
            ok = _pool(rho, pooled) <= _pool(np.broadcast_to((m * sigma2)[:, None], rho.shape),
                                              pooled)
            score = np.where(ok, -np.arange(N_CANDIDATES)[None, :], np.inf)
            score[:, 0] = np.where(ok.any(axis=1), score[:, 0], -1.0)
    else:
        score = _pool(_kfold_scores(phi, U, u, cross, min(FOLDS, m)), pooled)
    score = np.where(np.isfinite(score), score, np.inf)
    best = np.argmin(score, axis=1)
    return lam[:, best[0]] if pooled else lam[np.arange(nf), best]


def _tsvd_rule(rule, s, b2, rho0, U, u, usable, m, cross, pooled=False):
    """The chosen number of singular values kept ``(nf,)``, 1..k, by ``rule``; ``pooled``:
    one number for all these frequencies (one band), from the rule's terms summed."""
    nf, k = s.shape
    if rule in GCV_RULES and m <= k:
        # no residual degree of freedom: every usable one, at each frequency even when
        # pooled (least squares needs no choice to share across a band)
        return np.maximum(np.sum(usable, axis=1), 1)
    if rule == "gcv-lcurve":  # GCV's count, never fewer than the L-curve corner's
        return np.maximum(_tsvd_rule("gcv", s, b2, rho0, U, u, usable, m, cross, pooled),
                          _tsvd_rule("lcurve", s, b2, rho0, U, u, usable, m, cross, pooled))
    r = np.arange(1, k + 1)
    phi = (np.arange(k)[None, :] < r[:, None]).astype(float)  # (G = k, k)
    phi = np.broadcast_to(phi, (nf, k, k))
    rho = np.sum((1 - phi) * b2[:, None, :], axis=-1) + rho0[:, None]  # (nf, k)
    rows = 1 if pooled else nf
    if pooled:
        usable = np.all(usable, axis=0, keepdims=True)
    if rule in ("gcv", "rgcv"):
        with np.errstate(divide="ignore", invalid="ignore"):
            score = _pool(rho, pooled) / (m - r[None, :]).astype(float) ** 2
        score[:, r >= m] = np.inf  # no residual degree of freedom left: undefined
        if rule == "rgcv":
            score = score * (RGCV_GAMMA + (1 - RGCV_GAMMA) * r[None, :] / m)
    elif rule == "lcurve":
        eta = _pool(np.cumsum(b2 / s**2, axis=1), pooled)
        x = 0.5 * np.log(np.maximum(_pool(rho, pooled), 1e-300))
        y = 0.5 * np.log(np.maximum(eta, 1e-300))
        score = np.full((rows, k), np.inf)
        if k >= 3:  # Menger curvature at the inner points, the corner the largest turn
            ax, ay = x[:, 1:-1] - x[:, :-2], y[:, 1:-1] - y[:, :-2]
            bx, by = x[:, 2:] - x[:, 1:-1], y[:, 2:] - y[:, 1:-1]
            cross_z = ax * by - ay * bx
            norm = (np.hypot(ax, ay) * np.hypot(bx, by) * np.hypot(ax + bx, ay + by))
            with np.errstate(divide="ignore", invalid="ignore"):
                # from large residual to large norm the corner turns clockwise: the
                # most negative turn is the largest curvature
                score[:, 1:-1] = 2 * cross_z / norm
        else:
            score[:, -1] = 0.0
    elif rule in ("risk", "discrepancy"):
        sigma2 = rho0 / (m - k)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(usable, 1.0 / s**2, 0.0)
        tail = (b2 - sigma2[:, None]) * inv  # (nf, k)
        if rule == "risk":
            bias = np.concatenate([np.cumsum(tail[:, ::-1], axis=1)[:, ::-1][:, 1:],
                                   np.zeros((nf, 1))], axis=1)  # sum over i > r
            score = _pool(bias + sigma2[:, None] * np.cumsum(inv, axis=1), pooled)
        else:
            ok = _pool(rho, pooled) <= _pool(np.broadcast_to((m * sigma2)[:, None], rho.shape),
                                              pooled)
            score = np.where(ok, r[None, :].astype(float), np.inf)
            score[:, -1] = np.where(ok.any(axis=1), score[:, -1], 0.0)
    else:
        score = _pool(_kfold_scores(phi, U, u, cross, min(FOLDS, m)), pooled)
    score = np.where(np.isfinite(score) & usable, score, np.inf)
    best = np.argmin(score, axis=1)
    none = ~np.isfinite(score[np.arange(rows), best])
    best[none] = np.maximum(np.sum(usable[none], axis=1) - 1, 0)  # every usable one
    return np.full(nf, r[best[0]]) if pooled else r[best]


def blocked_forces(frf: FRF, responses: Spectrum | CrossSpectrum,
                   regularisation: str | None = "tikhonov", parameter=None,
                   validate=None, condition_limit: float = CONDITION_LIMIT,
                   choose_per: str = "frequency",
                   frf_noise: ArrayLike | None = None) -> BlockedForces:
    """Forces at the FRF's references from responses at its responses, per frequency.

    One SVD of the indicator FRF matrix per frequency (batched over the sweep), its
    inverse filtered by ``regularisation`` with the parameter chosen per frequency:
    docs/theory.md ("Blocked forces: the regularised inverse") states the formulas.
    The FRFs of the in-situ (ISO 20270) method go from the source-receiver interface to
    indicator DOFs, measured with the source installed; the same call with the passive
    side's FRFs is classical matrix-inverse TPA (interface forces).

    Parameters
    ----------
    frf : vibropower.FRF
        FRFs from the force DOFs (its references) to the indicators and validation DOFs
        (its responses).
    responses : vibropower.Spectrum or vibropower.CrossSpectrum
        Operational velocities at (at least) the FRF's responses, on the same grid: a
        spectrum gives forces ``(nf, n)``, a cross-spectrum the force cross-spectrum
        ``S_ff = T S_uu T^H``.
    regularisation : {"tikhonov", "tsvd", None}
        Tikhonov (default), truncated SVD, or none (the pseudo-inverse; an FRF matrix of
        lower rank than ``min(m, n)`` is then a :class:`SingularSystemError`).
    parameter : str or number, optional
        How to choose the parameter per frequency (default :data:`DEFAULT_RULE`,
        ``"gcv-lcurve"``: GCV's, but never more regularisation than the L-curve corner's,
        so that where GCV's function is flat and it over-regularises the corner bounds
        it, and without noise, where the L-curve has no corner, GCV's near-exact
        solution stands); ``"gcv"``, ``"rgcv"``, ``"lcurve"``, ``"kfold"``, ``"risk"``,
        ``"discrepancy"``: generalised cross-validation, robust GCV
        (:data:`RGCV_GAMMA`), the L-curve's corner, k-fold cross-validation over the
        indicators (:data:`FOLDS` folds), the smallest unbiased estimate of the force
        error (``"risk"``) or the most regularisation whose residual is no more than the
        noise's (``"discrepancy"``), both with the noise variance per indicator
        estimated as the least-squares residual over ``m - n`` (they need more
        indicators than forces; GCV, robust GCV and the default give least squares
        where there are no more indicators than forces, as there is then no residual to
        cross-validate on); or a number:
        Tikhonov's ``lambda`` relative to the largest singular value at each frequency
        (> 0), TSVD's count of singular values kept (1..min(m, n)).  Must be None
        without regularisation.
    validate : sequence of str, optional
        Response DOFs of ``frf`` held out of the inverse and predicted from the forces
        (on-board validation, :class:`Validation`).
    condition_limit : float
        A :class:`NumericalWarning` names the band where the indicator FRF matrix's
        condition number passes it (default :data:`CONDITION_LIMIT`).
    choose_per : {"frequency", "third-octave", "octave"}
        Choose the parameter at each frequency (default), or one per band (Tikhonov's
        ``lambda / s_1``, TSVD's count) from the rule's terms summed over the band's
        frequencies: steadier where few indicators are left over per frequency.
        For the band power the forces put into a receiver, the default per frequency
        was never worse than least squares by more than 1 dB where the indicator FRF
        matrix is ill-conditioned (plain GCV: in 1-9 % of band-draws) on the benchmark
        of docs/benchmarks.md.
    frf_noise : float or array_like, optional
        The FRFs' noise variance ``E|dH_ij|^2`` (circular, independent entries; in
        ``frf.H``'s unit squared): a number, ``(nf,)`` or ``(nf, M, n)`` over all the
        FRF's responses (``M``, validation DOFs included), e.g. from the coherence
        (``vibropower.uncertainty.variance_from_coherence``).  Given, the inverse is
        compensated for the attenuation FRF noise gives the forces (errors in
        variables: ``E f = (I - G D) f_true`` to second order), ``T + G D T``
        (docs/theory.md, "FRF noise: the attenuation and its compensation"; at most
        :data:`EIV_LIMIT` more in any direction).  It
        takes the forces' mean bias from about ``(m - n) sigma_H^2 / s^2`` to the
        third order; it does not reduce their scatter, and on its own it raises the
        band power a receiver gets (the error's power is no longer partly cancelled):
        use it with the noise correction, ``installed_power(..., correct_noise=True)``,
        best with the known variances, ``Source(..., error_covariance=
        bf.covariance(response_noise, frf_noise))``.

    Returns
    -------
    BlockedForces

    Raises
    ------
    InputError
        Grids that differ, labels the FRF or the responses do not have, a parameter
        that does not fit the regularisation, an ``frf_noise`` of the wrong shape or
        negative, ``"risk"`` or ``"discrepancy"`` with no more indicators than forces.
    SingularSystemError
        Without regularisation, a rank-deficient FRF matrix (naming the band); with any,
        an FRF matrix of zeros at some frequency.
    """
    if not isinstance(frf, FRF):
        raise InputError(f"blocked_forces: frf must be a vibropower.FRF, got "
                         f"{type(frf).__name__}")
    if not isinstance(responses, (Spectrum, CrossSpectrum)):
        raise InputError("blocked_forces: responses must be a vibropower.Spectrum or "
                         f"CrossSpectrum, got {type(responses).__name__}")
    if responses.quantity != "velocity":
        raise InputError(f"blocked_forces: responses {responses.name!r} are {responses.quantity}"
                         "s: give the measured responses (velocity, acceleration or "
                         "displacement)")
    if regularisation not in _REGULARISATIONS:
        raise InputError("blocked_forces: regularisation must be 'tikhonov', 'tsvd' or None, "
                         f"got {regularisation!r}")
    if not (isinstance(condition_limit, (int, float)) and not isinstance(condition_limit, bool)
            and condition_limit >= 1):
        raise InputError(f"blocked_forces: condition_limit must be a number >= 1, got "
                         f"{condition_limit!r}")
    rule, given = _parameter(regularisation, parameter)
    if choose_per != "frequency" and choose_per not in BANDS:
        raise InputError("blocked_forces: choose_per must be 'frequency', 'third-octave' or "
                         f"'octave', got {choose_per!r}")
    if choose_per != "frequency" and rule in (None, "given"):
        raise InputError(f"blocked_forces: choose_per={choose_per!r} needs a rule for the "
                         "parameter (gcv-lcurve, gcv, rgcv, lcurve or kfold)")
    check_grids(frf.omega, responses.omega, f"FRF {frf.name!r}", f"responses {responses.name!r}")
    held = _labels(validate, "validate")
    unknown = [d for d in held if d not in frf.responses]
    if unknown:
        raise InputError(f"blocked_forces: validate names {', '.join(map(repr, unknown))}, not "
                         f"a response of FRF {frf.name!r} ({', '.join(frf.responses)})"[:300])
    missing = [d for d in frf.responses if d not in responses.dofs]
    if missing:
        raise InputError(f"blocked_forces: responses {responses.name!r} lack the FRF's "
                         f"response DOFs {', '.join(map(repr, missing))}"[:300])
    indicators = tuple(d for d in frf.responses if d not in held)
    if not indicators:
        raise InputError("blocked_forces: every response DOF is held out for validation: "
                         "keep some as indicators")
    cross = isinstance(responses, CrossSpectrum)
    w = frf.omega
    H = frf.select(responses=indicators).H  # (nf, m, n)
    nf, m, n = H.shape
    idx = responses.index(indicators)
    u = responses.values[:, idx][:, :, idx] if cross else responses.values[:, idx]
    rows = [frf.responses.index(d) for d in indicators]
    if frf_noise is not None:
        vh = _variance(frf_noise, (nf, len(frf.responses), n), "frf_noise", "blocked_forces")
    if rule == "kfold" and m < 2:
        raise InputError("blocked_forces: parameter='kfold' needs at least 2 indicators")
    if rule in ("risk", "discrepancy") and m <= n:
        raise InputError(f"blocked_forces: parameter={rule!r} estimates the noise from what "
                         f"the least-squares fit leaves over: it needs more indicators than the "
                         f"{n} forces, got {m}")
    if m < n:
        warnings.warn(f"blocked_forces: {m} indicators for {n} forces: under-determined, the "
                      "forces are the smallest-norm ones that fit and need not be the true "
                      "ones; measure at least as many indicators as forces (ISO 20270: more)",
                      NumericalWarning, stacklevel=2)

    bands = _band_numbers(w, choose_per)
    U, s, Vh = np.linalg.svd(H, full_matrices=False)  # one SVD per frequency, batched
    k = s.shape[1]
    smax = s[:, 0]
    zero = smax == 0
    if np.any(zero):
        raise SingularSystemError(f"blocked_forces: FRF {frf.name!r} is zero over "
                                  f"{_band(w, zero)}: nothing can be inverted there")
    usable = s > max(m, n) * _EPS * smax[:, None]
    with np.errstate(divide="ignore"):
        condition = np.where(usable[:, -1], smax / s[:, -1], np.inf)
    Uh = U.conj().transpose(0, 2, 1)
    if cross:
        beta = Uh @ u @ U  # (nf, k, k)
        b2 = np.diagonal(beta, axis1=1, axis2=2).real
        total = np.trace(u, axis1=1, axis2=2).real
    else:
        beta = np.einsum("fkm,fm->fk", Uh, u)
        b2 = np.abs(beta) ** 2
        total = np.sum(np.abs(u) ** 2, axis=1)
    rho0 = np.maximum(total - np.sum(b2, axis=1), 0.0)  # the part no force can explain

    if regularisation is None:
        deficient = ~usable[:, -1]
        if np.any(deficient):
            raise SingularSystemError(
                f"blocked_forces: FRF {frf.name!r} has rank < {k} over {_band(w, deficient)}:"
                " the forces are not determined there; regularise (tikhonov or tsvd)")
        phi = np.ones((nf, k))
        param = np.zeros(nf)
        kept = np.full(nf, k)
    elif regularisation == "tikhonov":
        per = N_CANDIDATES * (k + (m * max(k, m) if rule == "kfold" else 0))
        lam = (given * smax if rule == "given" else _in_blocks(
            lambda s_, b2_, rho0_, U_, u_, **kw: _tikhonov_rule(rule, s_, b2_, rho0_, U_, u_,
                                                                m, cross, **kw),
            (s, b2, rho0, U, u), per, bands))
        phi = s**2 / (s**2 + lam[:, None] ** 2)
        param = lam
        kept = np.sum(s >= lam[:, None], axis=1)
    else:
        if rule == "given":
            if given > k:
                raise InputError(f"blocked_forces: parameter {given} keeps more singular "
                                 f"values than the {k} there are (min(m, n))")
            r = np.full(nf, int(given))
        else:
            per = k * (k + (m * max(k, m) if rule == "kfold" else 0))
            r = _in_blocks(lambda s_, b2_, rho0_, U_, u_, ok_, **kw: _tsvd_rule(
                rule, s_, b2_, rho0_, U_, u_, ok_, m, cross, **kw),
                (s, b2, rho0, U, u, usable), per, bands)
        phi = (np.arange(k)[None, :] < r[:, None]).astype(float)
        param = r.astype(float)
        kept = r
    gain = np.divide(phi, s, out=np.zeros_like(s), where=phi > 0)  # phi_i / s_i
    V = Vh.conj().transpose(0, 2, 1)
    T = np.einsum("fnk,fk,fkm->fnm", V, gain, Uh)  # (nf, n, m)
    if frf_noise is not None:
        T = T + _attenuation(T, U, s, V, phi, vh[:, rows])
    values = (T @ u @ T.conj().transpose(0, 2, 1)) if cross else np.einsum("fnm,fm->fn", T, u)

    ill = condition > condition_limit
    if np.any(ill):
        how = ("no regularisation: noise is amplified up to that factor" if regularisation is None
               else f"{regularisation} regularisation applied")
        warnings.warn(f"blocked_forces: the indicator FRF matrix's condition number exceeds "
                      f"{condition_limit:g} (up to {np.max(condition):.3g}) over "
                      f"{_band(w, ill)}; {how}", NumericalWarning, stacklevel=2)

    validation = _validate(frf, responses, held, indicators, T, values, cross) if held else None
    # the residual's noise variance (as the risk rule estimates it), kept for covariance()
    noise = rho0 / (m - k) if m > n else None
    return BlockedForces(w, frf.references, values, regularisation, rule, param, condition,
                         np.asarray(kept, dtype=int), s, indicators, validation, choose_per,
                         noise, T)


def _parameter(regularisation, parameter):
    """``(rule, number)``; a one-line error for one that does not fit."""
    if regularisation is None:
        if parameter is not None:
            raise InputError(f"blocked_forces: parameter {parameter!r} given without "
                             "regularisation: choose regularisation='tikhonov' or 'tsvd'")
        return None, None
    if parameter is None:
        return DEFAULT_RULE, None
    if isinstance(parameter, str):
        if parameter not in (*RULES, DEFAULT_RULE):
            raise InputError(f"blocked_forces: parameter must be one of "
                             f"{', '.join((DEFAULT_RULE, *RULES))} or a number, "
                             f"got {parameter!r}")
        return parameter, None
    ok = isinstance(parameter, (int, float, np.integer, np.floating)) and not isinstance(
        parameter, (bool, np.bool_)) and np.isfinite(parameter) and parameter > 0
    if regularisation == "tsvd" and not (ok and float(parameter).is_integer()):
        raise InputError("blocked_forces: with tsvd, a number parameter is the count of "
                         f"singular values kept, an integer >= 1, got {parameter!r}")
    if not ok:
        raise InputError("blocked_forces: with tikhonov, a number parameter is lambda "
                         f"relative to the largest singular value, > 0, got {parameter!r}")
    return "given", float(parameter)


def _validate(frf, responses, held, indicators, T, values, cross) -> Validation:
    w = frf.omega
    Hv = frf.select(responses=held).H  # (nf, nv, n)
    nv = len(held)
    if cross:
        both = responses.index([*held, *indicators])
        S = responses.values[:, both][:, :, both]
        B = np.concatenate([np.broadcast_to(np.eye(nv), (w.size, nv, nv)), -(Hv @ T)], axis=2)
        error = np.diagonal(B @ S @ B.conj().transpose(0, 2, 1), axis1=1, axis2=2).real
        predicted = np.diagonal(Hv @ values @ Hv.conj().transpose(0, 2, 1), axis1=1,
                                axis2=2).real
        measured = np.diagonal(S[:, :nv, :nv], axis1=1, axis2=2).real
    else:
        measured = responses.values[:, responses.index(held)]
        predicted = np.einsum("fvn,fn->fv", Hv, values)
        error = np.abs(measured - predicted) ** 2
    if w.size >= 2:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumericalWarning)  # a band between two points
            e = band_power(w, error, "third-octave", partial="keep")
            mb = band_power(w, _auto(measured), "third-octave", partial="keep")
            pb = band_power(w, _auto(predicted), "third-octave", partial="keep")
        bands, centres = e.labels, e.centres_hz
        error_db, level_db = _db(e.values, mb.values), _db(pb.values, mb.values)
    else:
        bands, centres = (), np.empty(0)
        error_db = level_db = np.empty((0, nv))
    return Validation(held, w, predicted, measured, np.maximum(error, 0.0), bands, centres,
                      error_db, level_db)
