"""Thin rectangular Kirchhoff plates, simply supported on all four edges, from their modes.

The modes of a simply supported rectangle are known in closed form, so the plate is a
modal substructure without any numerics beyond the sums: transverse velocity / force
terminals at points ``(x, y)``, the modal sum of the lowest modes, and the residual
flexibility of every mode left out, in closed form.  See :class:`Plate`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError, ModelFileError, NumericalWarning
from ..core.frequency import as_omega
from ..core.substructure import Substructure, is_count, unique_labels
from ._checks import loss_factor, positive_scalar, scalar
from ._derivatives import choose
from .modal import modal_mobility

__all__ = ["Plate", "PLATE_KEYS", "plate_from_table", "MAX_MODES", "AUTO_MODE_FACTOR"]

#: Most modes a plate may keep (explicitly, or by the ``n_modes=None`` rule).
MAX_MODES = 10_000

#: ``n_modes=None`` keeps every mode with ``omega_mn <= AUTO_MODE_FACTOR * max(omega)``.
AUTO_MODE_FACTOR = 3.0

#: A warning when the bending wavelength on the sweep is under this many thicknesses.
THIN = 6.0

#: Complex entries of one block of the modal sum, ``nf * modes * (n + 3)`` (8 MiB): the
#: sum runs over blocks of modes, so its working memory stays bounded whatever ``n_modes``.
_BLOCK = 2**19

#: Terms of the single series for the static flexibility: this many times the largest
#: kept mode index along the Fourier direction (its truncation error is then ~1e-5 of
#: the residual, far less with the tail correction at coincident points).
_SERIES_FACTOR = 200

#: Keys of the model-file type ``plate``, besides ``name`` and ``type``.
PLATE_KEYS = (
    "lx",
    "ly",
    "thickness",
    "youngs_modulus",
    "density",
    "poisson",
    "loss_factor",
    "inputs",
    "outputs",
    "n_modes",
    "residual",
)


def _points(items, where: str, what: str, lx: float, ly: float) -> list[tuple[float, float]]:
    """``inputs`` or ``outputs``: a sequence of points ``(x, y)`` on the plate, m."""
    if isinstance(items, str | bytes) or not isinstance(items, Sequence | np.ndarray):
        raise InputError(f"{where}: {what} must be a sequence of points (x, y) in m "
                         f"(e.g. [(0.5, 0.3)]), got {items!r}")
    out = []
    for j, p in enumerate(items):
        try:
            if isinstance(p, str | bytes) or len(p) != 2 or any(
                isinstance(c, bool | str | bytes) for c in p
            ):
                raise TypeError
            x, y = float(p[0]), float(p[1])
        except (TypeError, ValueError):
            raise InputError(f"{where}: {what}[{j}] must be a point (x, y) in m, "
                             f"got {p!r}") from None
        on = (np.isfinite(x) and np.isfinite(y) and -1e-12 * lx <= x <= lx * (1 + 1e-12)
              and -1e-12 * ly <= y <= ly * (1 + 1e-12))
        if not on:
            raise InputError(f"{where}: {what}[{j}] at (x, y) = ({x:g}, {y:g}) m is off "
                             f"the plate (0..{lx:g} m, 0..{ly:g} m)")
        out.append((min(max(x, 0.0), lx), min(max(y, 0.0), ly)))
    return out


def _on_edge(xy: np.ndarray, lx: float, ly: float) -> np.ndarray:
    """Terminals on a supported edge, ``(n_t,)`` booleans: they do not move."""
    return (xy[:, 0] == 0) | (xy[:, 0] == lx) | (xy[:, 1] == 0) | (xy[:, 1] == ly)


def _line_green(k: np.ndarray, vi: np.ndarray, vj: np.ndarray, b: float,
                images: int) -> tuple[np.ndarray, np.ndarray]:
    """``(2/b) sum_n sin(q_n v_i) sin(q_n v_j) / (k^2 + q_n^2)^p``, ``q_n = n pi / b``,
    for ``p = 2`` and ``p = 4``, by images: shapes ``(len(k), len(vi))``.

    The sum is the Green's function of ``(k^2 - d^2/dv^2)^p`` on ``0 <= v <= b`` with
    ``g = g'' = 0`` at both ends: the odd, ``2 b``-periodic image sum of the
    infinite-line one, ``h_2(s) = (1 + k s) e^(-k s) / (4 k^3)`` and ``h_4(s) = (15 + 15
    k s + 6 (k s)^2 + (k s)^3) e^(-k s) / (96 k^7)``.
    """
    k = k[:, None]
    g2 = np.zeros((k.shape[0], vi.size))
    g4 = np.zeros_like(g2)
    for j in range(-images, images + 1):
        for sign, s in ((1.0, np.abs(vi - vj + 2 * j * b)), (-1.0, np.abs(vi + vj + 2 * j * b))):
            ks = k * s[None, :]
            e = np.exp(-ks)
            g2 += sign * (1 + ks) * e
            g4 += sign * (15 + ks * (15 + ks * (6 + ks))) * e
    return g2 / (4 * k**3), g4 / (96 * k**7)


@dataclass(frozen=True)
class Plate:
    """Thin rectangular Kirchhoff plate, simply supported on all edges, from its modes.

    Transverse velocity / force terminals at points of the plate, the modal sum of the
    lowest modes with structural damping, and (``residual=True``) the flexibility of
    every truncated mode at the terminals.

    Parameters
    ----------
    lx, ly : float
        Side lengths, m, > 0; the plate is ``0 <= x <= lx``, ``0 <= y <= ly``.
    thickness : float
        ``h``, m, > 0.
    youngs_modulus : float
        ``E``, Pa, > 0.
    density : float
        ``rho``, kg m^-3, > 0.
    poisson : float
        Poisson's ratio ``nu``, ``-1 < nu < 0.5``.
    loss_factor : float
        Structural loss factor ``eta`` in ``omega_mn^2 (1 + j eta)``, as :class:`Beam`
        (the paper's eq. 43e), in [0, 10).
    inputs, outputs : sequence of (float, float)
        Terminal points ``(x, y)``, m, on the plate (edges included, where the mobility is
        zero); inputs first.  Each is a transverse velocity (m/s) and force (N),
        labelled ``"w@(x y)"`` with ``%g`` coordinates, e.g. ``"w@(0.5 0.3)"`` (no comma,
        as :class:`RigidBody` labels, so that labels stay whole in CSV headers).
    n_modes : int, optional
        Modes in the sum, the lowest first, in 1..``MAX_MODES`` (10 000).  ``None``
        (default): every mode with ``omega_mn <= 3 max(omega)`` (``AUTO_MODE_FACTOR``)
        on the sweep it is evaluated on, at least one, at most ``MAX_MODES``.
    residual : bool or "static"
        Add the truncated modes' residual flexibility and its first frequency correction
        (``True``), the static flexibility alone (``"static"``), or nothing (``False``),
        as :class:`FEModel` does.
    name : str
        Name for messages and plots.

    Notes
    -----
    Bending stiffness ``D = E h^3 / (12 (1 - nu^2))`` (N m), mass per area ``m'' = rho h``.
    Modes, mass-normalised (unit modal mass), ``m, n = 1, 2, ...``::

        phi_mn(x, y) = 2 / sqrt(rho h lx ly) sin(m pi x / lx) sin(n pi y / ly)
        omega_mn = sqrt(D / (rho h)) ((m pi / lx)^2 + (n pi / ly)^2)

    The mobility (m s^-1 N^-1) of the ``p`` kept modes, ``e^{+j omega t}``::

        Y_ij(omega) = j omega sum_mn phi_mn(i) phi_mn(j) / (omega_mn^2 (1 + j eta) - omega^2)

    vectorised over frequency (:func:`~vibropower.models.modal.modal_mobility`, in blocks
    of modes so that its working memory stays about 8 MiB beyond the ``(nf, n, n)``
    result: the estimate of :mod:`vibropower.core.limits`, from ``inputs``, ``outputs`` and
    ``n_modes``, then holds; it counts an explicit ``n_modes`` as if summed at once).

    **Residual.**  The truncated modes respond as ``sum_t phi phi^T / (omega_t^2 (1 + j
    eta) - omega^2) = R0 / (1 + j eta) + omega^2 R1 / (1 + j eta)^2 + O(omega^4)`` with
    ``R0 = sum_t phi phi^T / omega_t^2`` (m/N) and ``R1 = sum_t phi phi^T / omega_t^4``,
    which are added as ``j omega`` times them (``"static"``: ``R0`` alone).  The double
    series of ``R0`` converges slowly (its tail beyond ``N`` modes falls like ``1/N``:
    summing 1000 times the kept modes would leave 0.1 % of the residual), so it is not
    summed mode by mode: ``R = G - sum_(kept)``, where the flexibility of *all* modes
    ``G0 = sum_mn phi phi^T / omega_mn^2`` (the static Green's function of the plate,
    ``D nabla^4 w = F delta``) is the Levy-type single series

        G0_ij = (1 / D) (2 / a) sum_m sin(k_m u_i) sin(k_m u_j) g_m(v_i, v_j),

    ``k_m = m pi / a``, ``u`` along the shorter side ``a``, ``v`` along the other side
    ``b``, the inner sum over ``n`` done in closed form: ``g_m`` is the Green's function of
    ``(k_m^2 - d^2/dv^2)^2`` on ``[0, b]`` with simply supported ends, an image sum of
    ``(1 + k s) e^(-k s) / (4 k^3)`` whose images decay at least like ``e^(-2 pi)``
    each.  Its terms fall like ``1 / m^3`` at a driving point, exponentially between
    points at different ``v``; ``200`` times the largest kept ``m`` are summed, and the
    ``1/m^3`` tail is added in closed form at coincident points.  ``G1 = sum phi phi^T /
    omega^4`` is the same series with ``(k_m^2 - d^2/dv^2)^4`` (terms ``1 / m^7``), times
    ``rho h / D``.  ``G1 - sum_(kept)`` would cancel up to ``6 log10`` (kept ``n``)
    digits (a 1e-3 error at 10 000 modes), so ``R1`` is taken order by order in ``m``:
    from the series above the largest kept ``m`` and where few of an order's modes are
    kept, and by summing the truncated ``n`` directly (terms ``1 / n^8``) where many are.
    ``R1`` agrees with a direct sum over a million truncated modes to 1e-9; ``R0`` with
    one over five million to that sum's own ``1/N`` tail (``tests/test_plate.py``).

    Kirchhoff theory holds while the bending wavelength ``2 pi (D / (rho h
    omega^2))^(1/4)`` is well above the thickness: a
    :class:`~vibropower.core.errors.NumericalWarning` says when the sweep takes it under 6 h
    (``THIN``), and another when the sweep runs past the highest kept mode.

    Examples
    --------
    A 2 x 1.5 m steel plate 10 mm thick, driven at one point and connected at another:

    >>> import numpy as np, vibropower as vp
    >>> plate = vp.Plate(2.0, 1.5, 0.01, 2.1e11, 7850.0, loss_factor=0.05,
    ...                  inputs=[(0.5, 0.3)], outputs=[(1.2, 0.9)], name="deck")
    >>> w = vp.hz_to_rad(np.array([50.0, 100.0]))
    >>> sub = plate.substructure(w)
    >>> sub.dofs, sub.matrix.shape
    (('w@(0.5 0.3)', 'w@(1.2 0.9)'), (2, 2, 2))
    >>> round(float(vp.rad_to_hz(plate.natural_frequencies(w[-1])[0])), 2)  # (1, 1)
    17.07
    """

    lx: float
    ly: float
    thickness: float
    youngs_modulus: float
    density: float
    poisson: float = 0.3
    loss_factor: float = 0.0
    inputs: Sequence = field(default_factory=tuple)
    outputs: Sequence = field(default_factory=tuple)
    n_modes: int | None = None
    residual: bool | str = True
    name: str = "plate"

    # -- parameters ---------------------------------------------------------------------
    def _where(self) -> str:
        return f"plate {self.name!r}"

    def _sizes(self) -> tuple[float, float, float]:
        where = self._where()
        return tuple(positive_scalar(v, where, k) for k, v in  # type: ignore[return-value]
                     (("lx", self.lx), ("ly", self.ly), ("thickness", self.thickness)))

    @property
    def bending_stiffness(self) -> float:
        """``D = E h^3 / (12 (1 - nu^2))``, N m."""
        where = self._where()
        _, _, h = self._sizes()
        E = positive_scalar(self.youngs_modulus, where, "youngs_modulus")
        try:
            if isinstance(self.poisson, bool | str | bytes):
                raise TypeError
            nu = float(self.poisson)
        except (TypeError, ValueError):
            raise InputError(f"{where}: poisson must be a number, got {self.poisson!r}") from None
        if not -1.0 < nu < 0.5:
            raise InputError(f"{where}: poisson must be in (-1, 0.5), got {self.poisson!r}")
        with np.errstate(all="ignore"):
            D = np.float64(E) * np.float64(h) ** 3 / (12 * (1 - nu**2))
        if not (np.isfinite(D) and D > 0):
            raise InputError(f"{where}: youngs_modulus and thickness give a bending "
                             f"stiffness {D:g} N m: values out of range")
        return float(D)

    @property
    def surface_density(self) -> float:
        """Mass per area ``m'' = rho h``, kg m^-2."""
        where = self._where()
        _, _, h = self._sizes()
        rho = positive_scalar(self.density, where, "density")
        return float(np.float64(rho) * h)

    @property
    def mass(self) -> float:
        """Plate mass ``rho h lx ly``, kg."""
        lx, ly, _ = self._sizes()
        return self.surface_density * lx * ly

    @property
    def infinite_plate_mobility(self) -> float:
        """Driving-point mobility of the infinite plate, ``1 / (8 sqrt(D m''))``, m s^-1 N^-1.

        Real and frequency-independent: the mean of ``Re(Y)`` over a band holding many
        modes (of overlap above about 1) tends to it at a point away from the edges.
        """
        return 1.0 / (8.0 * np.sqrt(self.bending_stiffness * self.surface_density))

    def terminals(self) -> tuple[np.ndarray, tuple[str, ...]]:
        """Terminal points ``(n_t, 2)`` (m, inputs first) and their DOF labels."""
        where = self._where()
        lx, ly, _ = self._sizes()
        pts = (_points(self.inputs, where, "inputs", lx, ly)
               + _points(self.outputs, where, "outputs", lx, ly))
        if not pts:
            raise InputError(f"{where}: needs at least one terminal (inputs/outputs)")
        labels = unique_labels(f"w@({x:g} {y:g})" for x, y in pts)
        return np.array(pts, dtype=float).reshape(-1, 2), labels

    # -- modes --------------------------------------------------------------------------
    def _wave_speed(self) -> float:
        """``sqrt(D / (rho h))``, m^2/s: ``omega_mn`` is this times ``k_mn^2``."""
        return float(np.sqrt(self.bending_stiffness / self.surface_density))

    def _count(self, k2: float) -> int:
        """Modes with ``k_m^2 + k_n^2 <= k2`` (a count; the caller bounds ``k2``)."""
        lx, ly, _ = self._sizes()
        m = np.arange(1, int(np.sqrt(k2) * lx / np.pi) + 1)
        rest = k2 - (m * np.pi / lx) ** 2
        return int(np.floor(np.sqrt(np.maximum(rest, 0.0)) * ly / np.pi).sum())

    def _lowest(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        """Indices ``(m, n)`` of the ``p`` lowest modes, by frequency (ties by m)."""
        lx, ly, _ = self._sizes()
        # Weyl: about lx ly k^2 / (4 pi) - (lx + ly) k / (2 pi) modes below k
        k = ((lx + ly) + np.sqrt((lx + ly) ** 2 + 4 * np.pi * lx * ly * p)) / (lx * ly)
        k2 = (1.1 * k) ** 2 + (np.pi / lx) ** 2 + (np.pi / ly) ** 2
        while self._count(k2) < p:
            k2 *= 1.5
        m = np.arange(1, int(np.sqrt(k2) * lx / np.pi) + 1)
        nmax = np.floor(np.sqrt(np.maximum(k2 - (m * np.pi / lx) ** 2, 0.0)) * ly / np.pi)
        nmax = nmax.astype(int)
        mm = np.repeat(m, nmax)
        nn = np.arange(mm.size) - np.repeat(np.cumsum(nmax) - nmax, nmax) + 1  # 1..nmax
        kk = (mm * np.pi / lx) ** 2 + (nn * np.pi / ly) ** 2
        order = np.lexsort((nn, mm, kk))[:p]
        return mm[order], nn[order]

    def _n_modes(self, omega_max: float | None) -> int:
        where = self._where()
        if self.n_modes is not None:
            p = self.n_modes
            if not is_count(p) or not 1 <= p <= MAX_MODES:
                raise InputError(
                    f"{where}: n_modes must be an integer in 1..{MAX_MODES} or None, got {p!r}"
                )
            return int(p)
        if omega_max is None:
            raise InputError(f"{where}: n_modes=None picks the modes from the sweep: give "
                             "omega_max (rad/s)")
        w = float(as_omega(np.array([omega_max]), f"{where}: omega_max")[0])
        lx, ly, _ = self._sizes()
        k2 = AUTO_MODE_FACTOR * w / self._wave_speed()
        if lx * ly * k2 / (4 * np.pi) > 2 * MAX_MODES:  # Weyl: far beyond the bound
            return MAX_MODES
        return min(max(self._count(k2), 1), MAX_MODES)

    def mode_indices(self, omega_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Orders ``(m, n)`` of the kept modes, by increasing frequency.

        Parameters
        ----------
        omega_max : float, optional
            Top of the sweep, rad/s: needed (only) when ``n_modes`` is None.

        Returns
        -------
        m, n : numpy.ndarray
            Integers >= 1, shape ``(p,)``: half-waves along x and along y.
        """
        return self._lowest(self._n_modes(omega_max))

    def natural_frequencies(self, omega_max: float | None = None) -> np.ndarray:
        """Natural frequencies ``omega_mn`` of the kept modes, rad/s, shape ``(p,)``, increasing.

        Parameters
        ----------
        omega_max : float, optional
            Top of the sweep, rad/s: needed (only) when ``n_modes`` is None.
        """
        lx, ly, _ = self._sizes()
        m, n = self.mode_indices(omega_max)
        return self._wave_speed() * ((m * np.pi / lx) ** 2 + (n * np.pi / ly) ** 2)

    def modes(self, omega_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Mass-normalised mode shapes at the terminals and natural frequencies.

        Parameters
        ----------
        omega_max : float, optional
            Top of the sweep, rad/s: needed (only) when ``n_modes`` is None.

        Returns
        -------
        shapes : numpy.ndarray
            ``phi_mn`` at the terminals, shape ``(n_t, p)``, kg^-1/2 (unit modal masses).
        natural_frequencies : numpy.ndarray
            Shape ``(p,)``, rad/s, increasing.
        """
        lx, ly, _ = self._sizes()
        xy, _ = self.terminals()
        m, n = self.mode_indices(omega_max)
        amp = 2.0 / np.sqrt(self.mass)
        shapes = amp * (np.sin(np.pi * np.outer(xy[:, 0], m) / lx)
                        * np.sin(np.pi * np.outer(xy[:, 1], n) / ly))
        shapes[_on_edge(xy, lx, ly)] = 0.0  # sin(m pi) is 1e-16 m, not 0
        om = self._wave_speed() * ((m * np.pi / lx) ** 2 + (n * np.pi / ly) ** 2)
        return shapes, om

    # -- flexibility --------------------------------------------------------------------
    def _series(self, m_kept: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The single series of the class Notes at the terminals.

        Returns ``G0 = sum phi phi^T / omega^2`` over all modes ``(n_t, n_t)``; ``G1 = sum
        phi phi^T / omega^4`` over the modes of order ``> m_kept`` along the shorter side
        (all orders along the other), ``(n_t, n_t)``; and the terms of ``G1`` of orders
        ``1 .. m_kept``, ``(m_kept, n_t, n_t)``.
        """
        lx, ly, _ = self._sizes()
        xy, _ = self.terminals()
        if lx <= ly:
            a, b, u, v = lx, ly, xy[:, 0], xy[:, 1]
        else:
            a, b, u, v = ly, lx, xy[:, 1], xy[:, 0]
        nt = u.size
        iu, ju = np.triu_indices(nt)
        ui, uj, vi, vj = u[iu], u[ju], v[iu], v[ju]
        M = max(256, _SERIES_FACTOR * int(m_kept))
        s0 = np.zeros(iu.size)
        s1 = np.zeros(iu.size)
        low = np.zeros((int(m_kept), iu.size))
        # far images (|j| >= 2) matter only for the first m: e^(-2 k_m b) <= e^(-2 pi m)
        near = 16
        chunk = max(1, min(4096, 2**18 // max(iu.size, 1)))  # ~2 MiB arrays
        starts = [(1, near + 1, 8)] + [(s, min(s + chunk, M + 1), 1)
                                       for s in range(near + 1, M + 1, chunk)]
        for lo, hi, images in starts:
            order = np.arange(lo, hi)
            k = order * np.pi / a
            g2, g4 = _line_green(k, vi, vj, b, images)
            w = np.sin(np.outer(k, ui)) * np.sin(np.outer(k, uj)) * (2 / a)
            s0 += (w * g2).sum(axis=0)
            above = order > m_kept
            s1 += (w[above] * g4[above]).sum(axis=0)
            low[order[~above] - 1] = w[~above] * g4[~above]
        # the 1/m^3 tail at coincident interior points: sin^2 averages 1/2, and
        # sum_(m > M) m^-3 = 1 / (2 (M + 1/2)^2) + O(M^-5)
        same = (ui == uj) & (vi == vj) & (ui > 0) & (ui < a) & (vi > 0) & (vi < b)
        s0[same] += (2 / a) * (a / np.pi) ** 3 / 8 / (2 * (M + 0.5) ** 2)
        D = self.bending_stiffness
        edge = _on_edge(xy, lx, ly)
        scale1 = self.surface_density / D**2
        out = np.zeros((2 + int(m_kept), nt, nt))
        for i, vals in enumerate([s0 / D, s1 * scale1, *(low * scale1)]):
            out[i, iu, ju] = vals
            out[i, ju, iu] = vals
        out[:, edge, :] = 0.0
        out[:, :, edge] = 0.0
        return out[0], out[1], out[2:]

    def static_flexibility(self) -> np.ndarray:
        """Static flexibility of the plate at the terminals (all modes), m/N, ``(n_t, n_t)``.

        The deflection at terminal ``i`` under a unit static force at terminal ``j``:
        ``sum_mn phi_mn(i) phi_mn(j) / omega_mn^2``, by the single series of the Notes
        (e.g. ``0.0116 a^2 / D`` at the centre of a square plate of side ``a``).
        """
        return self._series(0)[0]

    def residual_flexibility(self, omega_max: float | None = None
                             ) -> tuple[np.ndarray, np.ndarray]:
        """``R0`` (m/N) and ``R1`` (m N^-1 s^2) of the truncated modes, ``(n_t, n_t)`` each.

        ``R0 = sum_t phi phi^T / omega_t^2`` and ``R1 = sum_t phi phi^T / omega_t^4`` over
        every mode not kept: see the class Notes.

        Parameters
        ----------
        omega_max : float, optional
            Top of the sweep, rad/s: needed (only) when ``n_modes`` is None.
        """
        lx, ly, _ = self._sizes()
        xy, _ = self.terminals()
        shapes, om = self.modes(omega_max)
        m, n = self.mode_indices(omega_max)
        ia = m if lx <= ly else n  # orders along the shorter side
        a, b = min(lx, ly), max(lx, ly)
        m_kept = int(ia.max())
        G0, G1, G1_low = self._series(m_kept)
        R0 = G0 - (shapes / om**2) @ shapes.T
        # R1 order by order along the shorter side (its kept modes have orders 1..N along
        # the other).  Above m_kept: the series.  Where q_N = N pi / b >= k = ia pi / a the
        # truncated terms fall like 1 / n^8 from the start: summed directly to n = 20 N +
        # 20, they leave ~1e-8 of them, whereas the series minus the kept modes would
        # cancel up to ~6 log10(N) digits.  Elsewhere few of that order's terms are kept
        # and the series minus them loses little.
        kept = np.bincount(ia, minlength=m_kept + 1)[1:]
        direct = kept / b >= np.arange(1, m_kept + 1) / a
        count = np.where(direct, 19 * kept + 20, 0)
        ta = np.repeat(np.arange(1, m_kept + 1), count)
        tb = np.repeat(kept, count) + 1 + (np.arange(count.sum()) - np.repeat(
            np.cumsum(count) - count, count))
        tm, tn = (ta, tb) if lx <= ly else (tb, ta)
        phi = 2.0 / np.sqrt(self.mass) * (np.sin(np.pi * np.outer(xy[:, 0], tm) / lx)
                                          * np.sin(np.pi * np.outer(xy[:, 1], tn) / ly))
        phi[_on_edge(xy, lx, ly)] = 0.0
        omt = self._wave_speed() * ((tm * np.pi / lx) ** 2 + (tn * np.pi / ly) ** 2)
        by_series = ~direct[ia - 1]  # kept modes of the orders done by the series
        R1 = (G1 + G1_low[~direct].sum(axis=0) + (phi / omt**4) @ phi.T
              - (shapes * (by_series / om**4)) @ shapes.T)
        return 0.5 * (R0 + R0.T), 0.5 * (R1 + R1.T)

    # -- evaluation ---------------------------------------------------------------------
    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Mobility form on ``omega`` (rad/s, shape ``(nf,)``), labelled ``w@(x y)``."""
        where = self._where()
        w = as_omega(omega, f"{where}: omega")
        eta = float(scalar(loss_factor(self.loss_factor, where), where, "loss_factor"))
        if not (isinstance(self.residual, bool | np.bool_) or self.residual == "static"):
            raise InputError(
                f"{where}: residual must be True, False or 'static', got {self.residual!r}"
            )
        _, labels = self.terminals()
        shapes, om = self.modes(float(w[-1]))
        nt, p = shapes.shape
        if w[-1] > om[-1]:
            warnings.warn(
                f"{where}: the sweep runs past the highest kept mode ({om[-1]:.4g} rad/s) at "
                f"{int((w > om[-1]).sum())} of {w.size} frequencies; the truncation error "
                "is not small there (raise n_modes)",
                NumericalWarning,
                stacklevel=2,
            )
        wavelength = 2 * np.pi * np.sqrt(self._wave_speed() / w[-1])
        if wavelength < THIN * self._sizes()[2]:
            warnings.warn(
                f"{where}: at {w[-1]:.4g} rad/s the bending wavelength ({wavelength:.3g} m) "
                f"is under {THIN:g} thicknesses: thin-plate (Kirchhoff) theory overestimates "
                "the stiffness there (shear and rotary inertia are left out)",
                NumericalWarning,
                stacklevel=2,
            )
        y = np.zeros((w.size, nt, nt), dtype=complex)
        block = max(1, min(p, _BLOCK // (w.size * (nt + 3))))
        for s in range(0, p, block):
            y += modal_mobility(w, shapes[:, s:s + block], om[s:s + block], 1.0, 0.0, eta)
        if self.residual:
            R0, R1 = self.residual_flexibility(float(w[-1]))
            h = (R0 / (1 + 1j * eta))[None]
            if self.residual != "static":
                h = h + (w**2)[:, None, None] * (R1 / (1 + 1j * eta) ** 2)[None]
            y += 1j * w[:, None, None] * h
        y = 0.5 * (y + np.swapaxes(y, 1, 2))  # reciprocal to the last bit
        return Substructure.from_mobility(w, y, len(self.inputs), name=self.name, dofs=labels)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``youngs_modulus``, ``density``,
        ``thickness``, ``poisson`` and ``loss_factor`` (not ``lx``, ``ly`` or the
        terminal positions: they move the residual series, left to a difference)."""
        return ("youngs_modulus", "density", "thickness", "poisson", "loss_factor")

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the mobility, the kept modes held (as for a fixed ``n_modes``).

        Each parameter scales the pieces by a power: with ``c = 1 + j eta``, a mode's
        term ``j w phi phi^T / (Omega^2 c - w^2)`` and the residual ``j w (R0 / c + w^2
        R1 / c^2)``, ``phi phi^T ~ 1 / (rho h)``, ``Omega^2 ~ D / (rho h)``, ``R0 ~ 1 /
        D`` and ``R1 ~ rho h / D^2`` with ``D = E h^3 / (12 (1 - nu^2))``; so
        ``d ln(phi phi^T, Omega^2, R0, R1)`` is ``(0, 1, -1, -2) / E`` for ``E``,
        ``(-1, -1, 0, 1) / rho``, ``(-1, 2, -3, -5) / h`` and ``(0, 1, -1, -2) q`` for
        ``nu`` (``q = 2 nu / (1 - nu^2)``).  ``eta`` enters through ``c`` alone."""
        where = self._where()
        names = choose(params, self.parameter_names(), where)
        sub = self.substructure(omega)  # validates every field (and warns as it does)
        w = sub.omega
        eta = float(self.loss_factor)
        c = 1 + 1j * eta
        shapes, om = self.modes(float(w[-1]))
        nt, p = shapes.shape
        if self.residual:
            R0, R1 = self.residual_flexibility(float(w[-1]))
            if self.residual == "static":
                R1 = np.zeros_like(R1)
        else:
            R0 = R1 = np.zeros((nt, nt))
        nu, h = float(self.poisson), float(self.thickness)
        q = 2 * nu / (1 - nu**2)
        logs = {"youngs_modulus": np.array([0.0, 1.0, -1.0, -2.0]) / float(self.youngs_modulus),
                "density": np.array([-1.0, -1.0, 0.0, 1.0]) / float(self.density),
                "thickness": np.array([-1.0, 2.0, -3.0, -5.0]) / h,
                "poisson": np.array([0.0, 1.0, -1.0, -2.0]) * q}
        jw = 1j * w[:, None]
        w2 = (w**2)[:, None, None]
        block = max(1, min(p, _BLOCK // (w.size * (nt + 3))))
        out = {}
        for name in names:
            y = np.zeros((w.size, nt, nt), dtype=complex)
            for s0 in range(0, p, block):
                o2 = om[s0:s0 + block][None, :] ** 2
                D = o2 * c - w[:, None] ** 2
                if name == "loss_factor":
                    g = jw * (-1j * o2) / D**2
                else:
                    a, b, _, _ = logs[name]
                    g = jw * (a - b * o2 * c / D) / D
                phi = shapes[:, s0:s0 + block]
                y += np.einsum("ip,fp,jp->fij", phi, g, phi, optimize=True)
            if name == "loss_factor":
                res = -1j * R0[None] / c**2 - 2j * w2 * R1[None] / c**3
            else:
                _, _, r0, r1 = logs[name]
                res = r0 * R0[None] / c + w2 * r1 * R1[None] / c**2
            y += 1j * w[:, None, None] * res
            out[name] = 0.5 * (y + np.swapaxes(y, 1, 2))
        return out


# -- model files --------------------------------------------------------------------------
def _table_points(t, key: str, required: bool) -> list:
    v = t.raw(key) if required else t.raw(key, [])
    if not isinstance(v, list):
        raise ModelFileError(f"{t.where}: {key} must be an array of points [x, y] (m), "
                             f"got {v!r}")
    out = []
    for j, p in enumerate(v):
        ok = (isinstance(p, list) and len(p) == 2
              and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p))
        if not ok:
            raise ModelFileError(f"{t.where}: {key}[{j}] must be a point [x, y] in m, got {p!r}")
        out.append((float(p[0]), float(p[1])))
    return out


def plate_from_table(t, name: str, base=None, kind: str = "plate") -> Plate:
    """The model-file type ``plate``: a :class:`Plate` from its table.

    Parameters
    ----------
    t : vibropower.io._fields.Table
        The substructure's table (keys :data:`PLATE_KEYS`, ``name`` and ``type``).
    name : str
        The substructure's name.
    base : path-like, optional
        The model file's directory (unused: a plate needs no data file).
    kind : str
        The type, ``"plate"``.

    Returns
    -------
    Plate
    """
    residual = t.raw("residual", True)
    if not (isinstance(residual, bool) or residual == "static"):
        raise ModelFileError(f"{t.where}: residual must be true, false or \"static\", "
                             f"got {residual!r}")
    return Plate(
        lx=t.number("lx"),
        ly=t.number("ly"),
        thickness=t.number("thickness"),
        youngs_modulus=t.number("youngs_modulus"),
        density=t.number("density"),
        poisson=t.number("poisson", 0.3),
        loss_factor=t.number("loss_factor", 0.0),
        inputs=_table_points(t, "inputs", True),
        outputs=_table_points(t, "outputs", False),
        n_modes=t.integer("n_modes", None),
        residual=residual,
        name=name,
    )
