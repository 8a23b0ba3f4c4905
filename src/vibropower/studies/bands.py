"""Octave and one-third-octave bands (IEC 61260-1:2014, base 10) and band-averaged power.

The base-10 octave ratio is ``G = 10^(3/10)`` and the reference frequency ``f_r =
1000 Hz``.  For a band fraction ``1/b`` (``b = 1``: octaves, ``b = 3``: thirds, both odd)
the exact mid-band frequencies are ``f_m = f_r G^(x/b)`` for integer ``x`` and the band
edges ``f_1, f_2 = f_m G^(-+1/(2b))`` (IEC 61260-1 eqs. 2-5).  For thirds this is
``f_m = 10^(3 + x/10)`` Hz exactly.  Nominal labels (31.5, 63, 125, ...) are the
standard's rounded mid-band values.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, NonFiniteResultError, NumericalWarning
from ..core.frequency import as_omega, rad_to_hz

__all__ = [
    "BANDS",
    "G",
    "F_REF",
    "band_edges",
    "band_power",
    "BandPower",
    "nominal_label",
    "plot_bands",
    "bands_csv_writer",
]

#: IEC 61260-1 base-10 octave frequency ratio.
G = 10.0 ** (3.0 / 10.0)
#: IEC 61260-1 reference frequency, Hz.
F_REF = 1000.0
#: Band names and their fraction denominator ``b``.
BANDS = {"octave": 1, "third-octave": 3}

# The standard's nominal mid-band frequencies of one decade of thirds (IEC 61260-1 annex E,
# as ISO 266); octaves are every third one.
_NOMINAL_DECADE = (10.0, 12.5, 16.0, 20.0, 25.0, 31.5, 40.0, 50.0, 63.0, 80.0)


def _fraction(bands: str) -> int:
    if bands not in BANDS:
        raise InputError(f"bands must be one of {', '.join(map(repr, BANDS))}, got {bands!r}")
    return BANDS[bands]


def nominal_label(f_m: float) -> str:
    """The nominal mid-band frequency of an exact base-10 third/octave centre, e.g. ``"31.5"``.

    Parameters
    ----------
    f_m : float
        An exact base-10 mid-band frequency, Hz (10^(n/10) for a third-octave band n).

    Examples
    --------
    >>> from vibropower.studies.bands import nominal_label
    >>> nominal_label(10 ** 1.5), nominal_label(1000.0)
    ('31.5', '1000')
    """
    n = round(10.0 * np.log10(f_m))  # thirds are 10^(n/10) Hz
    value = _NOMINAL_DECADE[n % 10] * 10.0 ** (n // 10 - 1)
    return f"{value:g}"


def band_edges(bands: str, f_min: float, f_max: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact centres and edges of every band that overlaps ``[f_min, f_max]`` Hz.

    Parameters
    ----------
    bands : {"octave", "third-octave"}
    f_min, f_max : float
        Hz, ``0 < f_min <= f_max``.

    Returns
    -------
    centres, lower, upper : numpy.ndarray
        Hz, each shape ``(nb,)``, increasing.
    """
    b = _fraction(bands)
    if not (np.isfinite(f_min) and np.isfinite(f_max) and 0 < f_min <= f_max):
        raise InputError(f"band range must satisfy 0 < f_min <= f_max, got {f_min!r}, {f_max!r}")
    half = 1.0 / (2 * b)
    # x such that the band [f_m G^-half, f_m G^half] overlaps [f_min, f_max]
    x_lo = int(np.floor(b * np.log(f_min / F_REF) / np.log(G) - b * half)) - 1
    x_hi = int(np.ceil(b * np.log(f_max / F_REF) / np.log(G) + b * half)) + 1
    x = np.arange(x_lo, x_hi + 1)
    centres = F_REF * G ** (x / b)
    lower, upper = centres * G**-half, centres * G**half
    keep = (upper > f_min) & (lower < f_max)
    return centres[keep], lower[keep], upper[keep]


@dataclass(frozen=True)
class BandPower:
    """Band values of a spectrum; see :func:`band_power`.

    Attributes
    ----------
    centres_hz, lower_hz, upper_hz : numpy.ndarray
        Exact mid-band frequency and edges, Hz, shape ``(nb,)``.
    values : numpy.ndarray
        Shape ``(nb, ...)``: the band mean (W) or integral (W Hz, or W for a PSD in W/Hz).
    coverage : numpy.ndarray
        Fraction of each band's width inside the sweep, shape ``(nb,)``, in (0, 1].
    how : str
        ``"mean"`` or ``"integral"``.
    labels : tuple of str
        Nominal mid-band frequencies, e.g. ``"31.5"``.
    std : numpy.ndarray or None
        Standard deviations of ``values``, same shape and unit, when the spectrum's were
        given (:func:`band_power`'s ``std``,
        :func:`vibropower.uncertainty.band_power_std`); else None.
    lines : str
        How ``std`` takes the errors across a band's lines: ``"independent"`` (the
        default), ``"correlated"`` or ``"bound"`` (:data:`vibropower.uncertainty.LINES`).
    """

    centres_hz: np.ndarray
    lower_hz: np.ndarray
    upper_hz: np.ndarray
    values: np.ndarray
    coverage: np.ndarray
    how: str
    labels: tuple[str, ...]
    std: np.ndarray | None = None
    lines: str = "independent"

    def interval(self, z: float = 1.96) -> tuple[np.ndarray, np.ndarray]:
        """The normal confidence interval ``values -+ z std`` (1.96: 95 %).

        Parameters
        ----------
        z : float
            Standard deviations either side, > 0.

        Returns
        -------
        lower, upper : numpy.ndarray
            Shape of ``values``; the lower end is not clipped at zero.
        """
        if self.std is None:
            raise InputError("BandPower.interval: these band values carry no std (give "
                             "band_power std= or use uncertainty.band_power_std)")
        if not (np.isfinite(z) and z > 0):
            raise InputError(f"BandPower.interval: z must be a number > 0, got {z!r}")
        return self.values - z * self.std, self.values + z * self.std


def _cumulative(f: np.ndarray, p: np.ndarray) -> np.ndarray:
    # The integral of the piecewise-linear interpolant of p from f[0] to each f[k].
    steps = 0.5 * (p[1:] + p[:-1]) * np.diff(f).reshape((-1,) + (1,) * (p.ndim - 1))
    return np.concatenate([np.zeros((1, *p.shape[1:])), np.cumsum(steps, axis=0)])


def _integral_to(f: np.ndarray, p: np.ndarray, cum: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Integral of the linear interpolant from ``f[0]`` to each ``x`` (inside ``[f0, f-1]``)."""
    k = np.clip(np.searchsorted(f, x, side="right") - 1, 0, f.size - 2)
    t = (x - f[k]) / (f[k + 1] - f[k])
    shape = (-1,) + (1,) * (p.ndim - 1)
    t = t.reshape(shape)
    px = p[k] + t * (p[k + 1] - p[k])
    return cum[k] + 0.5 * (p[k] + px) * (x - f[k]).reshape(shape)


def band_power(
    omega: np.ndarray,
    power: np.ndarray,
    bands: str = "third-octave",
    how: str = "mean",
    partial: str = "drop",
    std: np.ndarray | None = None,
    lines: str = "independent",
) -> BandPower:
    """Octave or third-octave band values of a power spectrum on a sweep.

    The spectrum is taken as piecewise linear in frequency (Hz) between the sweep's
    points, and integrated exactly over each band: ``how="integral"`` gives
    ``int_{f_1}^{f_2} P df`` (W Hz; W for a power spectral density in W/Hz), ``"mean"``
    that integral over the band's width ``f_2 - f_1`` (W: the band-averaged power of a
    swept or broadband excitation of constant amplitude).

    Partial bands at the sweep's ends: with ``partial="drop"`` (default) only bands lying
    wholly inside the sweep (to a relative 1e-9 at the edges) are returned, so every band
    value is what a full band measurement would give.  With ``partial="keep"`` the
    bands that overlap the sweep only in part are returned too: their integral is over the
    covered part only and their mean divides it by the covered width (no extrapolation);
    ``BandPower.coverage`` tells which.  A band holding fewer than two sweep points is
    interpolated between its neighbours: a :class:`~vibropower.core.errors.NumericalWarning`
    says the sweep is too coarse for it.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, shape ``(nf,)``, increasing, ``nf >= 2``.
    power : array_like
        Shape ``(nf,)`` or ``(nf, ...)`` (e.g. ``Result.interface_powers()``, ``(nf, n+1)``), W.
    bands : {"third-octave", "octave"}
    how : {"mean", "integral"}
    partial : {"drop", "keep"}
    std : array_like, optional
        Standard deviations of ``power``, same shape, W, independent across lines: the
        band values' are then ``sqrt(sum_f L_bf^2 std_f^2)`` (``P_b = sum_f L_bf P_f``,
        this integral's weights), in :attr:`BandPower.std`.
    lines : {"independent", "bound"}
        How ``std`` is taken across a band's lines: independent (the default), or
        ``"bound"``: ``sum_f L_bf std_f``, the errors fully correlated across the lines,
        the largest any correlation can give.  (The same FRF error at every line,
        ``"correlated"``, needs the kernels' phases:
        :func:`vibropower.uncertainty.band_power_std`.)

    Returns
    -------
    BandPower
        ``centres_hz`` (Hz) and ``values`` of shape ``(nb, ...)``.

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> w = vp.hz_to_rad(np.linspace(800.0, 1300.0, 501))
    >>> bp = vp.band_power(w, np.ones(501), "third-octave", how="integral")
    >>> bp.labels, np.round(bp.values, 1)         # the 1 kHz band: 1122.0 - 891.3 Hz
    (('1000',), array([230.8]))
    """
    w = as_omega(omega, "band_power: omega")
    if w.size < 2 or np.any(np.diff(w) <= 0):
        raise InputError("band_power: omega must be increasing with at least 2 points")
    p = np.asarray(power, dtype=float)
    if p.shape[:1] != (w.size,):
        raise InputError(
            f"band_power: power must have shape (nf, ...) with nf = {w.size}, got {p.shape}"
        )
    bad = ~np.all(np.isfinite(p.reshape(w.size, -1)), axis=1)
    if np.any(bad):
        raise InputError(f"band_power: power is not finite (inf or NaN) at {int(bad.sum())} "
                         f"frequencies (first {w[np.argmax(bad)]:.6g} rad/s): its bands would "
                         "be too")
    if not isinstance(how, str) or how not in ("mean", "integral"):
        raise InputError(f"band_power: how must be 'mean' or 'integral', got {how!r}")
    if not isinstance(partial, str) or partial not in ("drop", "keep"):
        raise InputError(f"band_power: partial must be 'drop' or 'keep', got {partial!r}")
    if not isinstance(lines, str) or lines not in ("independent", "bound"):
        hint = (" (the same FRF error at every line needs the kernels: "
                "uncertainty.band_power_std(..., lines='correlated'))"
                if lines == "correlated" else "")
        raise InputError(f"band_power: lines must be 'independent' or 'bound', got "
                         f"{lines!r}{hint}")
    f = rad_to_hz(w)
    centres, lower, upper = band_edges(bands, f[0], f[-1])
    lo = np.maximum(lower, f[0])
    hi = np.minimum(upper, f[-1])
    coverage = (hi - lo) / (upper - lower)
    if partial == "drop":
        full = coverage >= 1 - 1e-9
        centres, lower, upper, lo, hi = (a[full] for a in (centres, lower, upper, lo, hi))
        coverage = np.ones(centres.size)
    def integrate(q: np.ndarray) -> np.ndarray:
        cum = _cumulative(f, q)
        out = _integral_to(f, q, cum, hi) - _integral_to(f, q, cum, lo)
        if how == "mean":
            out = out / (hi - lo).reshape((-1,) + (1,) * (q.ndim - 1))
        return out

    values = integrate(p)
    band_std = None
    if std is not None:
        s = np.asarray(std, dtype=float)
        if s.shape != p.shape or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise InputError(f"band_power: std must be finite, >= 0 and of power's shape "
                             f"{p.shape}, got shape {s.shape}")
        L = integrate(np.eye(w.size))  # (nb, nf): P_b = L @ P
        flat = s.reshape(w.size, -1)
        band_std = (np.sqrt((L**2) @ flat**2) if lines == "independent" else L @ flat
                    ).reshape(values.shape)
    counts = np.searchsorted(f, hi, side="right") - np.searchsorted(f, lo, side="left")
    sparse = counts < 2
    if np.any(sparse):
        warnings.warn(
            f"band_power: {int(sparse.sum())} of {centres.size} bands hold fewer than 2 sweep "
            f"points (first at {centres[sparse][0]:.4g} Hz): their values are interpolated; "
            "use a finer sweep",
            NumericalWarning,
            stacklevel=2,
        )
    return BandPower(
        centres, lower, upper, values, coverage, how, tuple(nominal_label(c) for c in centres),
        band_std, lines,
    )


def plot_bands(bp: BandPower, names=None, ax=None, title: str | None = None):
    """Bar chart of band levels, dB re 1e-12 W, one group of bars per band.

    When ``bp.std`` is set, each bar carries an error bar from ``P - 2 sigma`` to
    ``P + 2 sigma`` in dB (the lower end at the bars' floor where ``P - 2 sigma`` is below
    it).

    Parameters
    ----------
    bp : BandPower
        From :func:`band_power`; ``values`` of shape ``(nb,)`` or ``(nb, m)``.
    names : sequence of str, optional
        Legend entry per column of ``values``.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure is made when omitted.
    title : str, optional

    Returns
    -------
    fig, ax, containers
        The figure, the axes and one bar container per column.
    """
    import matplotlib.pyplot as plt

    from ..core.conventions import power_db

    if ax is None:
        fig, ax = plt.subplots(figsize=(8.0, 4.5), layout="constrained")
    else:
        fig = ax.figure
    vals = bp.values.reshape(bp.values.shape[0], -1)
    m = vals.shape[1]
    names = [f"column {j + 1}" for j in range(m)] if names is None else list(names)
    width = 0.8 / m
    x = np.arange(vals.shape[0])
    # Bars rise from a floor below the lowest level, so that all of them show.
    levels = power_db(vals)
    floor = 10.0 * np.floor(np.min(levels) / 10.0) - 10.0
    yerr: list[np.ndarray | None] = [None] * m
    if bp.std is not None:  # P -+ 2 sigma in dB, the lower end clipped at the floor
        sd = np.asarray(bp.std).reshape(vals.shape)
        tiny = 10.0 ** (floor / 10.0) * 1e-12
        lo = power_db(np.maximum(vals - 2 * sd, tiny))
        hi = power_db(vals + 2 * sd)
        yerr = [np.vstack([np.maximum(levels[:, j] - np.maximum(lo[:, j], floor), 0.0),
                           hi[:, j] - levels[:, j]]) for j in range(m)]
    bars = [
        ax.bar(x + (j - (m - 1) / 2) * width, levels[:, j] - floor, width, bottom=floor,
               label=names[j], yerr=yerr[j], capsize=2 if yerr[j] is not None else 0)
        for j in range(m)
    ]
    ax.set_xticks(x, bp.labels, rotation=90 if x.size > 12 else 0)
    kind = "band mean" if bp.how == "mean" else "band integral"
    ax.set_xlabel("band centre frequency (Hz)")
    ax.set_ylabel(f"{kind}, dB re 1e-12 W")
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    if m > 1 or names:
        ax.legend()
    return fig, ax, bars


def bands_csv_writer(bp: BandPower, names):
    """A writer of ``bands.csv``: ``band_Hz,lower_Hz,upper_Hz,coverage,<names...>,nominal_Hz``.

    ``names`` label the columns of ``bp.values`` (e.g. ``P1_W``); values at ``%.17g``.
    The last column is the band's nominal mid-band frequency as the standard writes it
    (``"31.5"``, ``"500"``): last, so that the numbered columns before it keep their
    places.  When ``bp.std`` is set, ``<name>_std`` columns (the standard deviations,
    same unit) follow it, after every column above.

    Parameters
    ----------
    bp : BandPower
        Band powers, e.g. from :func:`band_power`.
    names : sequence of str
        Column labels of ``bp.values`` flattened per band.
    """
    import csv
    import io

    vals = bp.values.reshape(bp.values.shape[0], -1)
    table = np.column_stack([bp.centres_hz, bp.lower_hz, bp.upper_hz, bp.coverage, vals])
    columns = ["band_Hz", "lower_Hz", "upper_Hz", "coverage", *names, "nominal_Hz"]
    if table.shape[1] != len(columns) - 1 or len(bp.labels) != table.shape[0]:
        raise ValueError(f"band table of shape {table.shape} does not fit {len(columns)} "
                         f"columns and {len(bp.labels)} labels")
    stds = (np.zeros((table.shape[0], 0)) if bp.std is None
            else np.asarray(bp.std, dtype=float).reshape(table.shape[0], -1))
    if not np.all(np.isfinite(stds)):  # as the line tables: never a non-finite number
        j = int(np.argmax(~np.all(np.isfinite(stds), axis=0)))
        raise NonFiniteResultError(f"bands: {names[j]}_std, the first-order standard "
                                   "deviation, is not finite: nothing written; a tolerance "
                                   "or FRF variance so large that the spread overflows?")
    columns += [f"{n}_std" for n in names] if bp.std is not None else []

    def write(fh) -> None:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")  # quotes a name only if it needs it
        w.writerow(columns)
        for row, label, sd in zip(table, bp.labels, stds, strict=True):
            w.writerow([*(f"{v:.17g}" for v in row), label, *(f"{v:.17g}" for v in sd)])
        fh.write(buf.getvalue().encode("utf-8"))

    return write
