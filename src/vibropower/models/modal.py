"""Elastic substructure from modal data (the paper's section 3.2, eqs. 15-23, 43e)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError
from ..core.frequency import as_omega
from ..core.substructure import Substructure
from ._checks import loss_factor, positive
from ._derivatives import choose, element_names, index_of

__all__ = ["ModalSubstructure", "modal_mobility"]


def modal_mobility(
    omega: np.ndarray,
    shapes: np.ndarray,
    natural_frequencies: np.ndarray,
    modal_masses: np.ndarray | float,
    damping_ratios: np.ndarray | float = 0.0,
    loss_factors: np.ndarray | float = 0.0,
) -> np.ndarray:
    """Modal-sum mobility ``Y_ij = j w sum_p phi_ip phi_jp / (mu_p D_p(w))``.

    ``D_p = Omega_p^2 (1 + j eta_p) - w^2 + 2 j zeta_p Omega_p w``: viscous modal damping
    (the paper's eq. 19) and structural loss factor (the paper's eq. 43e) may be combined.

    Parameters
    ----------
    omega : numpy.ndarray
        Shape ``(nf,)``, rad/s, > 0.
    shapes : numpy.ndarray
        Mode shapes at the terminals, shape ``(n, p)``.
    natural_frequencies, modal_masses, damping_ratios, loss_factors : array_like
        Shape ``(p,)`` or scalar; rad/s, kg, -, -.

    Returns
    -------
    numpy.ndarray
        Mobility, shape ``(nf, n, n)``, m s^-1 N^-1.
    """
    w = np.asarray(omega, dtype=float)[:, None]
    Om = np.asarray(natural_frequencies, dtype=float)
    zeta = np.asarray(damping_ratios, dtype=float)
    d = Om**2 * (1 + 1j * np.asarray(loss_factors, dtype=float)) - w**2 + 2j * zeta * Om * w
    # an undamped mode exactly on the grid divides by zero: the non-finite entries are
    # reported by Substructure (naming the frequency), numpy's notes would only repeat it
    with np.errstate(divide="ignore", invalid="ignore"):
        g = 1j * w / (np.asarray(modal_masses, dtype=float) * d)  # (nf, p)
        phi = np.asarray(shapes, dtype=float)
        return np.einsum("ip,fp,jp->fij", phi, g, phi, optimize=True)


def modal_term_derivatives(
    omega: np.ndarray,
    natural_frequencies: np.ndarray,
    modal_masses: np.ndarray,
    damping_ratios: np.ndarray,
    loss_factors: np.ndarray,
) -> dict[str, np.ndarray]:
    """Derivatives of each mode's factor ``g_p = j w / (mu_p D_p)`` of :func:`modal_mobility`.

    ``Y = sum_p phi_p phi_p^T g_p``, so a modal parameter of mode ``p`` changes ``Y`` by
    ``phi_p phi_p^T dg_p``.  With ``D = Omega^2 (1 + j eta) - w^2 + 2 j zeta Omega w``:
    ``dg/dmu = -g / mu``, ``dg/dOmega = -g (2 Omega (1 + j eta) + 2 j zeta w) / D``,
    ``dg/deta = -g j Omega^2 / D``, ``dg/dzeta = -g 2 j Omega w / D``.

    Parameters
    ----------
    omega : numpy.ndarray
        ``(nf,)``, rad/s.
    natural_frequencies, modal_masses, damping_ratios, loss_factors : numpy.ndarray
        ``(p,)`` each; rad/s, kg, -, -.

    Returns
    -------
    dict of str to numpy.ndarray
        ``"g"`` and its derivatives ``"modal_masses"``, ``"natural_frequencies"``,
        ``"loss_factor"``, ``"damping_ratios"``, each ``(nf, p)`` complex.
    """
    w = np.asarray(omega, dtype=float)[:, None]
    Om = np.asarray(natural_frequencies, dtype=float)[None, :]
    mu = np.asarray(modal_masses, dtype=float)[None, :]
    zeta = np.asarray(damping_ratios, dtype=float)[None, :]
    eta = np.asarray(loss_factors, dtype=float)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        d = Om**2 * (1 + 1j * eta) - w**2 + 2j * zeta * Om * w
        g = 1j * w / (mu * d)
        return {"g": g, "modal_masses": -g / mu,
                "natural_frequencies": -g * (2 * Om * (1 + 1j * eta) + 2j * zeta * w) / d,
                "loss_factor": -g * 1j * Om**2 / d,
                "damping_ratios": -g * 2j * Om * w / d}


def modal_sum(phi: np.ndarray, g: np.ndarray, dphi: np.ndarray | None = None) -> np.ndarray:
    """``sum_p phi_ip phi_jp g_fp`` ``(nf, n, n)``; with ``dphi``, the derivative of that
    sum for shapes moving as ``dphi`` (``dphi phi^T + phi dphi^T`` weighted by ``g``).

    Parameters
    ----------
    phi : numpy.ndarray
        ``(n, p)``.
    g : numpy.ndarray
        ``(nf, p)``.
    dphi : numpy.ndarray, optional
        ``(n, p)``.
    """
    if dphi is None:
        return np.einsum("ip,fp,jp->fij", phi, g, phi, optimize=True)
    half = np.einsum("ip,fp,jp->fij", dphi, g, phi, optimize=True)
    return half + np.swapaxes(half, 1, 2)


@dataclass(frozen=True)
class ModalSubstructure:
    """Elastic substructure from mode shapes at its terminals.

    Parameters
    ----------
    shapes : array_like
        Mode shapes at the terminals, shape ``(n_terminals, p)``, inputs first.
    natural_frequencies : array_like
        Shape ``(p,)``, rad/s, >= 0 (zero for rigid-body modes).
    modal_masses : array_like
        Shape ``(p,)`` or scalar, kg, > 0.
    n_in : int
        Number of input terminals (the first rows of ``shapes``).
    damping_ratios : array_like, optional
        Viscous modal damping ratios ``zeta_p`` (the paper's eq. 19), shape ``(p,)`` or scalar.
    loss_factor : array_like, optional
        Structural loss factor ``eta`` (the paper's eq. 43e), shape ``(p,)`` or scalar.
    name : str
        Name for messages and plots.
    dofs : sequence of str, optional
        One label per terminal (row of ``shapes``), inputs first, e.g. the FE or test
        DOFs the shapes were taken at; default ``in1..``, ``out1..``.

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> body = vp.ModalSubstructure([[1.0, 0.8], [1.0, -1.2]], [0.0, 120.0], [40.0, 20.0],
    ...                             n_in=1, damping_ratios=0.02, dofs=["hub.z", "rim.z"])
    >>> body.substructure(np.array([50.0])).dofs
    ('hub.z', 'rim.z')
    """

    shapes: np.ndarray
    natural_frequencies: np.ndarray
    modal_masses: np.ndarray | float
    n_in: int
    damping_ratios: np.ndarray | float = 0.0
    loss_factor: np.ndarray | float = 0.0
    name: str = "modal substructure"
    dofs: Sequence[str] | None = None

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Mobility form on ``omega`` (rad/s, shape ``(nf,)``)."""
        where = f"modal substructure {self.name!r}"
        omega = as_omega(omega, f"{where}: omega")
        try:
            raw = np.asarray(self.shapes)
            if raw.dtype.kind == "c":  # the cast would keep the real parts, silently
                raise TypeError
            phi = raw.astype(float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: shapes must be a real (n_terminals, p) array of "
                             "numbers (real, mass-normalisable mode shapes)") from None
        if phi.ndim != 2 or not np.all(np.isfinite(phi)):
            raise InputError(f"{where}: shapes must be a finite (n_terminals, p) array")
        p = phi.shape[1]
        Om = positive(self.natural_frequencies, where, "natural_frequencies", allow_zero=True)
        if Om.shape != (p,):
            raise InputError(f"{where}: natural_frequencies must have {p} entries, got {Om.shape}")
        mu = _per_mode(positive(self.modal_masses, where, "modal_masses"), p, where,
                       "modal_masses")
        zeta = _per_mode(positive(self.damping_ratios, where, "damping_ratios",
                                  allow_zero=True), p, where, "damping_ratios")
        eta = _per_mode(loss_factor(self.loss_factor, where), p, where, "loss_factor")
        if self.dofs is not None:
            if isinstance(self.dofs, str | bytes) or not hasattr(self.dofs, "__len__"):
                raise InputError(f"{where}: dofs must be a sequence of labels (e.g. "
                                 f"['hub.z', 'rim.z']), got {self.dofs!r}")
            if len(self.dofs) != phi.shape[0]:
                raise InputError(f"{where}: dofs has {len(self.dofs)} labels for "
                                 f"{phi.shape[0]} terminals (rows of shapes)")
        y = modal_mobility(omega, phi, Om, mu, zeta, eta)
        return Substructure.from_mobility(omega, y, self.n_in, name=self.name, dofs=self.dofs)


    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates, as stored: ``natural_frequencies[p]``,
        ``modal_masses`` (or ``modal_masses[p]``), ``damping_ratios`` (or ``[p]``),
        ``loss_factor`` (or ``[p]``).  Not the shapes."""
        p = np.size(self.natural_frequencies)
        return tuple([f"natural_frequencies[{i}]" for i in range(p)]
                     + element_names("modal_masses", self.modal_masses)
                     + element_names("damping_ratios", self.damping_ratios)
                     + element_names("loss_factor", self.loss_factor))

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the mobility with respect to the modal parameters.

        A parameter of mode ``p`` gives ``phi_p phi_p^T dg_p`` (see
        :func:`modal_term_derivatives`); a scalar shared by all modes the sum over them."""
        where = f"modal substructure {self.name!r}"
        names = choose(params, self.parameter_names(), where)
        sub = self.substructure(omega)  # validates every field
        phi = np.asarray(self.shapes, dtype=float)
        p = phi.shape[1]
        per = lambda v: np.broadcast_to(np.asarray(v, float).reshape(-1), (p,))  # noqa: E731
        terms = modal_term_derivatives(sub.omega, per(self.natural_frequencies),
                                       per(self.modal_masses), per(self.damping_ratios),
                                       per(self.loss_factor))
        out = {}
        for name in names:
            field = name.split("[")[0]
            i = index_of(name)
            dg = terms[field]
            if i is None:
                out[name] = modal_sum(phi, dg)
            else:
                out[name] = np.outer(phi[:, i], phi[:, i])[None] * dg[:, i, None, None]
        return out


def _per_mode(value: np.ndarray, p: int, where: str, what: str) -> np.ndarray:
    """One number for every mode, or one per mode (``p``)."""
    v = np.asarray(value)
    if v.size != 1 and v.shape != (p,):
        raise InputError(f"{where}: {what} must be one number or {p} (one per mode), got "
                         f"shape {v.shape}")
    return np.broadcast_to(v.reshape(-1) if v.size == 1 else v, (p,))
