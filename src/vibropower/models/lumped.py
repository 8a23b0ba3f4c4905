"""Lumped elements: mass, spring, damper, as one-ports (grounded) or two-terminal elements."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError
from ..core.frequency import as_omega
from ..core.substructure import Substructure
from ._checks import loss_factor, positive_scalar, scalar
from ._derivatives import choose

__all__ = ["Mass", "Spring", "Damper"]


def _ports(ports: int, where: str) -> int:
    # `1.0 in (1, 2)` and `True in (1, 2)` are both True: test the type too
    if not isinstance(ports, (int, np.integer)) or isinstance(ports, bool) or ports not in (1, 2):
        raise InputError(f"{where}: ports must be 1 (grounded / end element) or 2, got {ports!r}")
    return ports


@dataclass(frozen=True)
class Mass:
    """A point mass.

    ``ports=1``: one terminal (an end of the chain), mobility ``1 / (j w m)``.
    ``ports=2``: a rigid mass between two terminals that move together, mobility
    ``[[1, 1], [1, 1]] / (j w m)``.

    Parameters
    ----------
    mass : float
        kg, > 0.
    ports : {1, 2}
        Number of terminals.
    name : str
        Name for messages and plots.

    Examples
    --------
    A 2 kg mass on a grounded spring, driven by 1 N: the power flows into the spring's
    loss, ``P = 1/2 Re(V^* F)`` in W (see :mod:`vibropower.core.conventions`).

    >>> import numpy as np, vibropower as vp
    >>> w = np.array([10.0, 100.0])  # rad/s
    >>> chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4, 0.1, ports=1)], omega=w)
    >>> res = chain.solve(force_in=1.0, velocity_out=[])
    >>> bool(np.allclose(res.power(1), res.power(2)))  # a mass dissipates nothing
    True
    >>> vp.Mass(2.0).substructure(w).mobility()[:, 0, 0]  # 1 / (j w m)
    array([0.-0.05j , 0.-0.005j])
    """

    mass: float
    ports: int = 1
    name: str = "mass"

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Mobility form on ``omega`` (rad/s, shape ``(nf,)``)."""
        where = f"mass {self.name!r}"
        m = positive_scalar(self.mass, where, "mass")
        p = _ports(self.ports, where)
        w = as_omega(omega, f"{where}: omega")
        y = np.ones((w.size, p, p)) / (1j * w * m)[:, None, None]
        return Substructure.from_mobility(w, y, 1, name=self.name)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``("mass",)``."""
        return ("mass",)

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivative of the mobility with respect to ``mass``: ``dY/dm = -Y / m``."""
        sub = self.substructure(omega)
        choose(params, self.parameter_names(), f"mass {self.name!r}")
        return {"mass": -sub.matrix / float(self.mass)}


@dataclass(frozen=True)
class Spring:
    """A spring with hysteretic (``K (1 + j eta)``) and/or viscous (``c``) damping.

    ``ports=1``: grounded, mobility ``j w / (K* + j w c)``.
    ``ports=2``: between two terminals, a series element with that compliance.

    Parameters
    ----------
    stiffness : float
        ``K``, N/m, >= 0 (0 with ``damping > 0`` is a pure damper).
    loss_factor : float
        Hysteretic loss factor ``eta``.
    damping : float
        Viscous damping ``c``, N s/m, in parallel (Kelvin-Voigt).
    ports : {1, 2}
        Number of terminals.
    name : str
        Name for messages and plots.

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> s = vp.Spring(1e4, loss_factor=0.1, ports=1)
    >>> s.compliance(np.array([100.0]))  # j w / (K (1 + j eta)), m s^-1 N^-1
    array([0.0009901+0.00990099j])
    """

    stiffness: float
    loss_factor: float = 0.0
    damping: float = 0.0
    ports: int = 2
    name: str = "spring"

    def compliance(self, omega: np.ndarray) -> np.ndarray:
        """``C = j w / (K* + j w c)``, shape ``(nf,)``, m s^-1 N^-1.

        Parameters
        ----------
        omega : array_like
            Angular frequencies, rad/s, shape ``(nf,)``.

        Returns
        -------
        numpy.ndarray
            Complex, shape ``(nf,)``.
        """
        where = f"spring {self.name!r}"
        K = positive_scalar(self.stiffness, where, "stiffness", allow_zero=True)
        eta = scalar(loss_factor(self.loss_factor, where), where, "loss_factor")
        c = positive_scalar(self.damping, where, "damping", allow_zero=True)
        if K == 0 and c == 0:
            raise InputError(f"{where}: stiffness and damping cannot both be zero")
        w = as_omega(omega, f"{where}: omega")
        return 1j * w / (K * (1 + 1j * eta) + 1j * w * c)

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Series (``ports=2``) or mobility (``ports=1``) form on ``omega``."""
        p = _ports(self.ports, f"spring {self.name!r}")
        c = self.compliance(omega)[:, None, None]
        if p == 2:
            return Substructure.series(omega, c, name=self.name)
        return Substructure.from_mobility(omega, c, 1, name=self.name)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates."""
        return ("stiffness", "loss_factor", "damping")

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the compliance (or grounded mobility) ``C = j w / (K* + j w c)``.

        ``dC/dK = -C^2 (1 + j eta) / (j w)``, ``dC/deta = -C^2 j K / (j w)``,
        ``dC/dc = -C^2``."""
        where = f"spring {self.name!r}"
        names = choose(params, self.parameter_names(), where)
        c = self.substructure(omega).matrix  # (nf, 1, 1) or (nf, 1, 1) series
        jw = 1j * np.asarray(omega, dtype=float)[:, None, None]
        K, eta = float(self.stiffness), float(self.loss_factor)
        d = {"stiffness": -c * c * (1 + 1j * eta) / jw, "loss_factor": -c * c * 1j * K / jw,
             "damping": -c * c}
        return {k: d[k] for k in names}


@dataclass(frozen=True)
class Damper:
    """A viscous damper ``c`` (N s/m): grounded (``ports=1``) or between two terminals.

    Parameters
    ----------
    damping : float
        ``c``, N s/m, > 0.
    ports : {1, 2}
        Number of terminals: 1 grounded (mobility ``1 / c``), 2 a series element.
    name : str
        Name for messages and plots.

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Damper(10.0, ports=1)],
    ...                  omega=np.array([1.0, 10.0]))
    >>> res = chain.solve(velocity_in=1.0, velocity_out=[])
    >>> res.power(1)  # 1/2 c |V|^2: all of it dissipated in the damper
    array([5., 5.])
    """

    damping: float
    ports: int = 2
    name: str = "damper"

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Series (``ports=2``) or mobility (``ports=1``) form on ``omega``."""
        where = f"damper {self.name!r}"
        c = positive_scalar(self.damping, where, "damping")
        as_omega(omega, f"{where}: omega")  # named as the damper, not as the spring below
        return Spring(0.0, damping=c, ports=self.ports, name=self.name).substructure(omega)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``("damping",)``."""
        return ("damping",)

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivative of the compliance ``1 / c`` (or grounded mobility): ``-1 / c^2``."""
        c = self.substructure(omega).matrix
        choose(params, self.parameter_names(), f"damper {self.name!r}")
        return {"damping": -c * c}
