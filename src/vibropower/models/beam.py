"""Euler-Bernoulli beams in bending, as modal substructures (the paper's eqs. 43-45).

Mode shapes are normalised so that ``integral_0^1 phi_n(xi)^2 d xi = 1``: every modal mass
equals the beam mass ``rho A L``.  The textbook ``cosh - sigma sinh`` form cancels
catastrophically beyond about mode 10 in double precision, so the growing exponential is
evaluated as ``(1 - sigma)/2 e^{b xi}`` with ``1 - sigma`` written in closed form
(see ``docs/theory.md``).  The shapes stay accurate to beyond mode 100.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError
from ..core.substructure import Substructure, is_count, unique_labels
from ._checks import loss_factor, positive
from ._checks import scalar as _one
from ._derivatives import choose, index_of
from .modal import modal_mobility, modal_sum, modal_term_derivatives

__all__ = ["Beam", "beam_frequency_parameters", "beam_mode_shapes", "BOUNDARY_CONDITIONS"]

#: Most modes a beam may have: far beyond Euler-Bernoulli's validity, and bounded memory.
MAX_MODES = 10_000

BOUNDARY_CONDITIONS = ("free-free", "clamped-clamped", "pinned-pinned", "clamped-free")
_ALIASES = {
    "ff": "free-free",
    "free": "free-free",
    "cc": "clamped-clamped",
    "clamped": "clamped-clamped",
    "pp": "pinned-pinned",
    "pinned": "pinned-pinned",
    "simply-supported": "pinned-pinned",
    "cf": "clamped-free",
    "cantilever": "clamped-free",
}


def _canonical_bc(bc: str) -> str:
    key = str(bc).lower().replace("_", "-").replace(" ", "-")
    key = _ALIASES.get(key, key)
    if key not in BOUNDARY_CONDITIONS:
        raise InputError(
            f"beam boundary condition must be one of {', '.join(BOUNDARY_CONDITIONS)}, got {bc!r}"
        )
    return key


def _sech(b: float) -> float:
    e = np.exp(-b)
    return 2 * e / (1 + e * e)


@lru_cache(maxsize=64)
def _roots(bc: str, n: int) -> tuple[float, ...]:
    if bc == "pinned-pinned":
        return tuple(np.pi * np.arange(1, n + 1))
    from scipy.optimize import brentq  # scipy.optimize is slow to import; needed rarely
    if bc == "clamped-free":
        f = lambda b: np.cos(b) + _sech(b)  # noqa: E731  cos b cosh b = -1
        centres = (np.arange(1, n + 1) - 0.5) * np.pi
    else:
        f = lambda b: np.cos(b) - _sech(b)  # noqa: E731  cos b cosh b = 1
        centres = (np.arange(1, n + 1) + 0.5) * np.pi
    q = np.pi / 4
    # Beyond b ~ 40 the root is its asymptote (n +- 1/2) pi to within sech(b) < 1e-17.
    exact = centres > 40.0
    roots = [brentq(f, c - q, c + q, xtol=1e-14, rtol=1e-15, maxiter=200)
             for c in centres[~exact]]
    return tuple(roots) + tuple(centres[exact])


def beam_frequency_parameters(bc: str, n: int) -> np.ndarray:
    """Roots ``b_n = beta_n L`` of the frequency equation for the first ``n`` elastic modes.

    ``Omega_n = b_n^2 sqrt(E I / (rho A L^4))``.

    Parameters
    ----------
    bc : str
        Boundary conditions, as :class:`Beam` takes them (``"free-free"``, ...).
    n : int
        Number of elastic modes.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``.
    """
    return np.array(_roots(_canonical_bc(bc), int(n)))


def beam_mode_shapes(bc: str, n: int, xi: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Elastic mode shapes (or their slopes) at normalised positions ``xi = x / L``.

    Parameters
    ----------
    bc : str
        ``"free-free"``, ``"clamped-clamped"``, ``"pinned-pinned"`` or ``"clamped-free"``
        (clamped at ``xi = 0``).
    n : int
        Number of elastic modes.
    xi : array_like
        Positions in ``[0, 1]``, shape ``(m,)``.
    derivative : {0, 1, 2}
        0 for ``phi``, 1 for ``d phi / d xi`` (divide by ``L`` for the slope per metre),
        2 for ``d^2 phi / d xi^2``.

    Returns
    -------
    numpy.ndarray
        Shape ``(m, n)``, unit mean square over the beam.
    """
    bc = _canonical_bc(bc)
    x = np.asarray(xi, dtype=float)[:, None]
    b = beam_frequency_parameters(bc, n)[None, :]
    if bc == "pinned-pinned":
        if derivative == 2:
            return -np.sqrt(2) * b**2 * np.sin(b * x)
        if derivative:
            return np.sqrt(2) * b * np.cos(b * x)
        return np.sqrt(2) * np.sin(b * x)
    e = np.exp(-b)
    s, c = np.sin(b), np.cos(b)
    if bc == "clamped-free":
        den = 1 + e * e + 2 * c * e
        sigma = (1 - e * e - 2 * s * e) / den
        grow = (e + c + s) * np.exp(b * (x - 1)) / den  # (1 - sigma)/2 e^{b xi}
    else:
        den = 1 - e * e - 2 * s * e
        sigma = (1 + e * e - 2 * c * e) / den
        grow = (c - s - e) * np.exp(b * (x - 1)) / den
    decay = (1 + sigma) / 2 * np.exp(-b * x)
    sign = 1.0 if bc == "free-free" else -1.0  # cos and sin terms flip for clamped ends
    if derivative == 2:
        return b**2 * (grow + decay - sign * (np.cos(b * x) - sigma * np.sin(b * x)))
    if derivative:
        return b * (grow - decay - sign * (np.sin(b * x) + sigma * np.cos(b * x)))
    return grow + decay + sign * (np.cos(b * x) - sigma * np.sin(b * x))


def _terminal(t, where: str, length: float) -> tuple[float, int]:
    if isinstance(t, (int, float, np.floating, np.integer)) and not isinstance(t, bool):
        x, kind = float(t), "w"
    else:
        try:
            x, kind = t
            x = float(x)
        except (TypeError, ValueError):
            raise InputError(f"{where}: a terminal must be a position x (m) or (x, "
                             f"'slope'), got {t!r}") from None
    if not isinstance(kind, str) or kind not in ("w", "slope"):
        raise InputError(f"{where}: terminal kind must be 'w' or 'slope', got {kind!r}")
    if not (np.isfinite(x) and -1e-12 * length <= x <= length * (1 + 1e-12)):
        raise InputError(f"{where}: terminal at x = {x:g} m is off the beam (0..{length:g} m)")
    return min(max(x, 0.0), length), int(kind == "slope")


def _sequence(items, where: str, what: str) -> list:
    """``inputs`` or ``outputs`` as a list: a sequence of terminals, not one terminal, a
    string or a number."""
    if isinstance(items, str | bytes) or not isinstance(items, Sequence | np.ndarray):
        raise InputError(f"{where}: {what} must be a sequence of terminals (e.g. [0.5]), "
                         f"got {items!r}")
    return list(items)


@dataclass(frozen=True)
class Beam:
    """Uniform Euler-Bernoulli beam in bending, from its modes.

    Give either ``mass`` and ``omega1`` (first elastic natural frequency), or the
    section: ``youngs_modulus``, ``density``, ``area`` and ``second_moment``.

    Parameters
    ----------
    bc : str
        ``"free-free"`` (with heave and pitch rigid-body modes), ``"clamped-clamped"``,
        ``"pinned-pinned"`` or ``"clamped-free"`` (clamped at x = 0).
    length : float
        m.
    inputs, outputs : sequence
        Terminal positions along the beam, m; each a float (transverse velocity, force)
        or ``(x, "slope")`` (rotation, moment).
    n_modes : int
        Modes in the sum.  For a free-free beam with ``rigid_modes`` this counts the two
        rigid-body modes too (``n_modes = 30``: heave, pitch and 28 elastic modes).
    mass : float, optional
        Beam mass ``rho A L``, kg.
    omega1 : float, optional
        First elastic natural frequency, rad/s.
    youngs_modulus, density, area, second_moment : float, optional
        Pa, kg m^-3, m^2, m^4.
    loss_factor : float
        Structural loss factor ``delta`` in ``Omega_n^2 (1 + j delta)`` (the paper's eq. 43e).
    damping_ratio : float
        Viscous modal damping ratio (the paper's eq. 19), may be combined with ``loss_factor``.
    rigid_modes : bool
        Include the rigid-body modes of a free-free beam.
    name : str
        Name for messages and plots.

    Examples
    --------
    A free-free steel beam 2 m long, 5 kg, first elastic mode at 50 rad/s, driven at
    0.5 m and connected at 1.5 m; its first elastic frequency parameter is 4.73:

    >>> import numpy as np, vibropower as vp
    >>> beam = vp.Beam("free-free", 2.0, inputs=[0.5], outputs=[1.5], n_modes=10,
    ...                mass=5.0, omega1=50.0, loss_factor=0.01)
    >>> sub = beam.substructure(vp.log_sweep(1.0, 1000.0, 4))
    >>> sub.n_in, sub.n_out, sub.matrix.shape
    (1, 1, (4, 2, 2))
    >>> round(float(vp.models.beam.beam_frequency_parameters("free-free", 1)[0]), 4)
    4.73
    """

    bc: str
    length: float
    inputs: Sequence = field(default_factory=tuple)
    outputs: Sequence = field(default_factory=tuple)
    n_modes: int = 30
    mass: float | None = None
    omega1: float | None = None
    youngs_modulus: float | None = None
    density: float | None = None
    area: float | None = None
    second_moment: float | None = None
    loss_factor: float = 0.0
    damping_ratio: float = 0.0
    rigid_modes: bool = True
    name: str = "beam"

    def _where(self) -> str:
        return f"beam {self.name!r}"

    def mass_and_omega1(self) -> tuple[float, float]:
        """Beam mass (kg) and first elastic natural frequency (rad/s)."""
        where = self._where()
        bc = _canonical_bc(self.bc)
        L = _one(positive(self.length, where, "length"), where, "length")
        section = (self.youngs_modulus, self.density, self.area, self.second_moment)
        if self.mass is not None and self.omega1 is not None:
            if any(v is not None for v in section):
                raise InputError(f"{where}: give mass and omega1, or the section, not both")
            return (_one(positive(self.mass, where, "mass"), where, "mass"),
                    _one(positive(self.omega1, where, "omega1"), where, "omega1"))
        if any(v is None for v in section):
            raise InputError(
                f"{where}: give mass and omega1, or youngs_modulus, density, area and "
                "second_moment"
            )
        E = _one(positive(self.youngs_modulus, where, "youngs_modulus"), where, "youngs_modulus")
        rho = _one(positive(self.density, where, "density"), where, "density")
        A = _one(positive(self.area, where, "area"), where, "area")
        I2 = _one(positive(self.second_moment, where, "second_moment"), where, "second_moment")
        b1 = beam_frequency_parameters(bc, 1)[0]
        # in numpy floats: L**4 may underflow (a Python float would raise ZeroDivisionError)
        with np.errstate(all="ignore"):
            mass = np.float64(rho) * A * L
            om1 = b1**2 * np.sqrt(np.float64(E) * I2 / (np.float64(rho) * A)) / np.float64(L) ** 2
        if not (np.isfinite(mass) and mass > 0 and np.isfinite(om1) and om1 > 0):
            raise InputError(
                f"{where}: the section gives mass {mass:g} kg and first natural frequency "
                f"{om1:g} rad/s: values out of range"
            )
        return float(mass), float(om1)

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Mode shapes at the terminals ``(n_terminals, p)`` and natural frequencies ``(p,)``."""
        where = self._where()
        bc = _canonical_bc(self.bc)
        L = _one(positive(self.length, where, "length"), where, "length")
        n_modes = self.n_modes
        if not is_count(n_modes) or not 1 <= n_modes <= MAX_MODES:
            raise InputError(
                f"{where}: n_modes must be an integer in 1..{MAX_MODES}, got {n_modes!r}"
            )
        _, om1 = self.mass_and_omega1()
        terms = [_terminal(t, where, L) for t in _sequence(self.inputs, where, "inputs")
                 + _sequence(self.outputs, where, "outputs")]
        if not terms:
            raise InputError(f"{where}: needs at least one terminal")
        xs = np.array([t[0] for t in terms]) / L
        slope = np.array([t[1] for t in terms], dtype=bool)
        n_rigid = 2 if (bc == "free-free" and self.rigid_modes) else 0
        n_el = int(n_modes) - n_rigid
        if n_el < 0:
            raise InputError(f"{where}: n_modes must be >= 2 with rigid modes")
        b = beam_frequency_parameters(bc, max(n_el, 1))[:n_el]
        freqs = om1 * (b / beam_frequency_parameters(bc, 1)[0]) ** 2
        phi = beam_mode_shapes(bc, n_el, xs)
        dphi = beam_mode_shapes(bc, n_el, xs, derivative=1) / L
        shapes = np.where(slope[:, None], dphi, phi)
        if n_rigid:
            heave = np.where(slope, 0.0, 1.0)
            pitch = np.where(slope, np.sqrt(12) / L, np.sqrt(12) * (xs - 0.5))
            shapes = np.column_stack([heave, pitch, shapes])
            freqs = np.concatenate([[0.0, 0.0], freqs])
        return shapes, freqs

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Mobility form on ``omega`` (rad/s, shape ``(nf,)``), the paper's eq. (43e)/(45).
        """
        where = self._where()
        m, _ = self.mass_and_omega1()
        eta = _one(loss_factor(self.loss_factor, where), where, "loss_factor")
        zeta = _one(positive(self.damping_ratio, where, "damping_ratio", allow_zero=True),
                    where, "damping_ratio")
        shapes, freqs = self.modes()
        y = modal_mobility(omega, shapes, freqs, m, zeta, eta)
        L = float(self.length)  # validated by modes()
        terms = [_terminal(t, where, L) for t in _sequence(self.inputs, where, "inputs")
                 + _sequence(self.outputs, where, "outputs")]
        dofs = unique_labels(f"{'slope' if k else 'w'}@{x:g}" for x, k in terms)
        return Substructure.from_mobility(omega, y, len(self.inputs), name=self.name, dofs=dofs)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``mass`` and ``omega1`` (or the
        section's ``youngs_modulus``, ``density``, ``area``, ``second_moment``, as
        given), ``length``, ``loss_factor``, ``damping_ratio`` and every terminal's
        position, ``inputs[k]`` and ``outputs[k]`` (m)."""
        where = self._where()
        if self.mass is not None and self.omega1 is not None:
            names = ["mass", "omega1"]
        else:
            names = ["youngs_modulus", "density", "area", "second_moment"]
        names += ["length", "loss_factor", "damping_ratio"]
        names += [f"inputs[{k}]" for k in range(len(_sequence(self.inputs, where, "inputs")))]
        names += [f"outputs[{k}]"
                  for k in range(len(_sequence(self.outputs, where, "outputs")))]
        return tuple(names)

    def _shape_derivative(self, row: int | None) -> np.ndarray:
        """``d shapes`` ``(n_terminals, p)``: for the position of terminal ``row``, or for
        the length (``row`` None, the terminals' positions held)."""
        where = self._where()
        bc = _canonical_bc(self.bc)
        L = float(self.length)
        terms = [_terminal(t, where, L) for t in _sequence(self.inputs, where, "inputs")
                 + _sequence(self.outputs, where, "outputs")]
        xs = np.array([t[0] for t in terms]) / L
        slope = np.array([t[1] for t in terms], dtype=bool)
        n_rigid = 2 if (bc == "free-free" and self.rigid_modes) else 0
        n_el = int(self.n_modes) - n_rigid
        d1 = beam_mode_shapes(bc, n_el, xs, derivative=1)
        d2 = beam_mode_shapes(bc, n_el, xs, derivative=2)
        if row is None:  # d/dL at fixed x: dxi/dL = -xi / L
            el = np.where(slope[:, None], -d2 * xs[:, None] / L**2 - d1 / L**2,
                          -d1 * xs[:, None] / L)
            pitch = np.where(slope, -np.sqrt(12) / L**2, -np.sqrt(12) * xs / L)
        else:  # d/dx of terminal row only
            el = np.zeros_like(d1)
            el[row] = d2[row] / L**2 if slope[row] else d1[row] / L
            pitch = np.zeros(xs.size)
            pitch[row] = 0.0 if slope[row] else np.sqrt(12) / L
        if n_rigid:
            el = np.column_stack([np.zeros(xs.size), pitch, el])
        return el

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the mobility with respect to the beam's own parameters.

        ``Y = sum_p phi_p phi_p^T g_p`` with ``g_p = j w / (m D_p)`` and ``Omega_p =
        omega1 (b_p / b_1)^2``: ``dY/dm = -Y / m``; ``omega1`` scales every
        ``Omega_p``; the section enters through ``m = rho A L`` and ``omega1 = b_1^2
        sqrt(E I / (rho A)) / L^2``; a terminal position moves its row of shapes by
        ``phi'(xi) / L`` (``phi''(xi) / L^2`` for a slope); the length moves every
        ``xi = x / L``.  The mode count is held (``n_modes`` is an integer)."""
        where = self._where()
        names = choose(params, self.parameter_names(), where)
        sub = self.substructure(omega)  # validates every field
        Y = sub.matrix
        m, om1 = self.mass_and_omega1()
        eta = float(self.loss_factor)
        zeta = float(self.damping_ratio)
        shapes, freqs = self.modes()
        p = freqs.size
        t = modal_term_derivatives(sub.omega, freqs, np.full(p, m), np.full(p, zeta),
                                   np.full(p, eta))
        cache: dict = {}

        def d_om1() -> np.ndarray:  # dY / d omega1
            if "om1" not in cache:
                cache["om1"] = modal_sum(shapes, t["natural_frequencies"] * (freqs / om1))
            return cache["om1"]

        n_in = len(_sequence(self.inputs, where, "inputs"))
        section = {"youngs_modulus": (0.0, 0.5), "second_moment": (0.0, 0.5),
                   "density": (1.0, -0.5), "area": (1.0, -0.5)}  # (dln m, dln omega1)
        out = {}
        for name in names:
            if name == "mass":
                d = -Y / m
            elif name == "omega1":
                d = d_om1()
            elif name in section:
                a, b = section[name]
                v = float(getattr(self, name))
                d = (-Y * a + d_om1() * om1 * b) / v
            elif name == "loss_factor":
                d = modal_sum(shapes, t["loss_factor"])
            elif name == "damping_ratio":
                d = modal_sum(shapes, t["damping_ratios"])
            elif name == "length":
                d = modal_sum(shapes, t["g"], self._shape_derivative(None))
                if self.mass is None or self.omega1 is None:  # m ~ L, omega1 ~ L^-2
                    L = float(self.length)
                    d = d + (-Y + d_om1() * om1 * -2.0) / L
            else:
                k = index_of(name)
                assert k is not None
                row = k + (n_in if name.startswith("outputs") else 0)
                d = modal_sum(shapes, t["g"], self._shape_derivative(row))
            out[name] = np.asarray(d, dtype=complex)
        return out
