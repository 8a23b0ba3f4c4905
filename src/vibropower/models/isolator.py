"""Sets of parallel isolators (the paper's eqs. 41, 42 and the massless limit of section 6)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError
from ..core.frequency import as_omega
from ..core.substructure import Substructure
from ._checks import loss_factor, positive
from ._derivatives import choose, element_names, index_of

__all__ = ["IsolatorSet"]


@dataclass(frozen=True)
class IsolatorSet:
    """``N`` parallel isolators, each two half-springs ``2K*`` around a middle mass ``M``.

    Parameters
    ----------
    stiffness : float or array_like
        ``K`` of each isolator, N/m, scalar or shape ``(N,)``.
    loss_factor : float or array_like
        ``eta`` in ``K* = K (1 + j eta)``.
    mass : float or array_like
        Middle mass ``M`` of each isolator, kg; 0 for a massless spring.
    count : int, optional
        ``N`` when all the other parameters are scalars.
    name : str
        Name for messages and plots.

    Notes
    -----
    With ``M > 0`` the mobility (the paper's eq. 41) is
    ``m11 = m22 = j w / (2 K*) + 1 / (j w M)``, ``m12 = m21 = 1 / (j w M)``.
    With ``M = 0`` the isolators have no mobility matrix (the paper's section 6.1); they are a
    series element, ``V_k - V_(k+1) = diag(j w / K*) F_k`` and ``F_(k+1) = F_k``.
    A set mixing massless and massive isolators is held as an impedance, which the
    direct solver takes.
    """

    stiffness: float | np.ndarray
    loss_factor: float | np.ndarray = 0.0
    mass: float | np.ndarray = 0.0
    count: int | None = None
    name: str = "isolators"

    @property
    def n_terminals(self) -> int:
        """Terminal DOFs, two per isolator, from the parameters alone (no matrix built).

        What :func:`vibropower.core.limits.model_terminals` reads for the memory estimate.
        """
        sizes = [np.size(self.stiffness), np.size(self.loss_factor), np.size(self.mass)]
        c = self.count
        count = int(c) if isinstance(c, int | np.integer) and not isinstance(c, bool) else 1
        return 2 * max(*sizes, count)

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """Complex stiffness ``K*`` and middle mass ``M``, each shape ``(N,)``."""
        where = f"isolator set {self.name!r}"
        K = np.atleast_1d(positive(self.stiffness, where, "stiffness"))
        eta = np.atleast_1d(loss_factor(self.loss_factor, where))
        M = np.atleast_1d(positive(self.mass, where, "mass", allow_zero=True))
        for field, a in (("stiffness", K), ("loss_factor", eta), ("mass", M)):
            if a.ndim != 1:
                raise InputError(
                    f"{where}: {field} must be a number or a 1-D array (one per isolator), "
                    f"got shape {a.shape}"
                )
        if any(a.size == 0 for a in (K, eta, M)):
            raise InputError(f"{where}: stiffness, loss_factor and mass must not be empty")
        sizes = {a.size for a in (K, eta, M) if a.size > 1}
        if self.count is not None:
            c = self.count
            if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 1:
                raise InputError(f"{where}: count must be a positive integer, got {self.count!r}")
            sizes.add(int(self.count))
        if len(sizes) > 1:
            raise InputError(f"{where}: stiffness, loss_factor, mass and count disagree on N")
        n = sizes.pop() if sizes else 1
        kstar = np.broadcast_to(K * (1 + 1j * eta), (n,)).copy()
        return kstar, np.broadcast_to(M, (n,)).astype(float)

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Series, mobility or impedance form on ``omega`` (rad/s, shape ``(nf,)``)."""
        w = as_omega(omega, f"isolator set {self.name!r}: omega")[:, None]
        kstar, M = self.parameters()
        n = kstar.size
        eye = np.eye(n)
        dofs = (*(f"top{i + 1}" for i in range(n)), *(f"bottom{i + 1}" for i in range(n)))
        if np.all(M == 0):
            c = 1j * w / kstar[None, :]
            return Substructure.series(omega, c[:, :, None] * eye, name=self.name, dofs=dofs)
        if np.all(M > 0):
            m12 = 1 / (1j * w * M[None, :])
            m11 = 1j * w / (2 * kstar[None, :]) + m12
            diag = lambda v: v[:, :, None] * eye  # noqa: E731
            y = np.block([[diag(m11), diag(m12)], [diag(m12), diag(m11)]])
            return Substructure.from_mobility(omega, y, n, name=self.name, dofs=dofs)
        # Dynamic stiffness of 2K* - M - 2K*, mid mass condensed, forces on the ends.
        k2 = 2 * kstar[None, :]
        cross = k2**2 / (2 * k2 - M[None, :] * w**2)
        d11 = k2 - cross
        d12 = -cross
        diag = lambda v: v[:, :, None] * eye  # noqa: E731
        z = np.block([[diag(d11), diag(d12)], [diag(d12), diag(d11)]]) / (1j * w[:, :, None])
        return Substructure.from_impedance(omega, z, n, name=self.name, dofs=dofs)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``stiffness``, ``loss_factor``,
        ``mass``, each as stored (``"stiffness"`` for one shared value, ``"stiffness[i]"``
        per isolator for an array); ``mass`` not for a massless set (a series element: a
        mass leaving 0 changes the form)."""
        kstar, M = self.parameters()
        names = element_names("stiffness", self.stiffness)
        names += element_names("loss_factor", self.loss_factor)
        if not np.all(M == 0):  # a massless isolator's mass: the form would change
            if np.size(self.mass) == 1:  # one mass shared by every isolator of the set
                names += element_names("mass", self.mass)  # "mass", or "mass[0]" of [m]
            else:
                names += [n for n, m in zip(element_names("mass", self.mass), M,
                                            strict=True) if m > 0]
        return tuple(names)

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the stored matrix with respect to the set's own parameters.

        Per isolator ``i`` the stored entries depend on ``K*_i = K_i (1 + j eta_i)`` and
        ``M_i`` only, so each derivative is that of isolator ``i``'s entries (a sum over
        the isolators for a shared scalar): massless, ``dC/dK* = -C / K*``; with masses,
        ``d m11 / dK* = -j w / (2 K*^2)`` and ``d m12 / dM = -m12 / M``; mixed, the
        condensed impedance's ``d cross / dk2 = 2 k2 (k2 - M w^2) / (2 k2 - M w^2)^2``
        (``k2 = 2 K*``) and ``d cross / dM = k2^2 w^2 / (2 k2 - M w^2)^2``."""
        names = choose(params, self.parameter_names(), f"isolator set {self.name!r}")
        sub = self.substructure(omega)
        w = np.asarray(sub.omega, dtype=float)[:, None]
        kstar, M = self.parameters()
        n = kstar.size
        K = np.broadcast_to(np.atleast_1d(np.asarray(self.stiffness, float)), (n,))
        eta = np.broadcast_to(np.atleast_1d(np.asarray(self.loss_factor, float)), (n,))
        # per isolator: d(entries)/dK*_i and d/dM_i, as (nf, n) diagonals of the blocks
        if sub.form == "series":
            dk = [-(1j * w / kstar[None, :]) / kstar[None, :]]  # the one block C
            dm = None
        elif sub.form == "mobility":
            dk = [-1j * w / (2 * kstar[None, :] ** 2), np.zeros((w.size, n))]  # m11, m12
            m12 = 1 / (1j * w * M[None, :])
            dm = [-m12 / M[None, :], -m12 / M[None, :]]
        else:
            k2 = 2 * kstar[None, :]
            den = (2 * k2 - M[None, :] * w**2) ** 2
            dcross_k2 = 2 * k2 * (k2 - M[None, :] * w**2) / den
            dcross_m = k2**2 * w**2 / den
            jw = 1j * w
            # d11 = k2 - cross, d12 = -cross, over j w; dk2/dK* = 2
            dk = [2 * (1 - dcross_k2) / jw, -2 * dcross_k2 / jw]
            dm = [-dcross_m / jw, -dcross_m / jw]
        dkstar = {"stiffness": (1 + 1j * eta), "loss_factor": 1j * K}
        out = {}
        for name in names:
            field = name.split("[")[0]
            i = index_of(name)
            mask = np.zeros(n)
            # a whole field, or the one element of a field of one value that every
            # isolator of the set shares (stiffness=[k] with count=4)
            if i is None or np.size(getattr(self, field)) == 1:
                mask[:] = 1.0
            else:
                mask[i] = 1.0
            if field == "mass":
                assert dm is not None
                diags = [d * mask[None, :] for d in dm]
            else:
                diags = [d * (dkstar[field] * mask)[None, :] for d in dk]
            out[name] = _blocks(diags, sub.form)
        return out


def _blocks(diags: list[np.ndarray], form: str) -> np.ndarray:
    """The stored matrix's layout from per-isolator diagonals: one block (series) or
    ``[[d11, d12], [d12, d11]]``."""
    eye = np.eye(diags[0].shape[1])
    diag = lambda v: v[:, :, None] * eye  # noqa: E731
    if form == "series":
        return diag(diags[0])
    return np.block([[diag(diags[0]), diag(diags[1])], [diag(diags[1]), diag(diags[0])]])
