"""Power-flow plots: levels in dB re 1e-12 W against angular frequency on a log axis.

matplotlib is an optional dependency (the ``[plot]`` extra) and is imported only inside
the functions, so the numerical library works without it.  Every function takes an
optional ``ax`` (to draw into a notebook figure) and returns the matplotlib objects it
made, ``(fig, ax, lines)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ..core import providers
from ..core.conventions import power_db
from ..core.errors import InputError
from ..io.output import has_variance

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from ..systems.results import Result

__all__ = ["plot_power", "plot_parts", "plot_spectra", "raft_figure", "RAFT_FIGURES"]

#: The paper's figures 5-7: (title, [(raft Omega1, interface, line style), ...]).
#: Omega1 = 70 rad/s, the reference raft, is solid in every figure.
RAFT_FIGURES: dict[int, tuple[str, list[tuple[float, int, str]]]] = {
    5: (
        "Figure 5: power into the foundation, Omega1 = 70 vs 169 rad/s",
        [(70.0, 5, "-"), (169.0, 5, "--")],
    ),
    6: (
        "Figure 6: power into the foundation, Omega1 = 70 vs 1200 rad/s",
        [(70.0, 5, "-"), (1200.0, 5, "--")],
    ),
    7: ("Figure 7: input power and transmitted power", [(70.0, 1, "--"), (70.0, 5, "-")]),
}

#: Explains Omega1 on each raft figure.
OMEGA1_NOTE = r"$\Omega_1$: first elastic natural frequency of the raft"


_STYLES = ("-", "--", "-.", ":")


def _axes(ax):
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(7.0, 4.5), layout="constrained")
    else:
        fig = ax.figure
    return fig, ax


def plain_text(text: str) -> str:
    """``text`` with ``$`` escaped, so matplotlib draws it as typed, not as mathtext.

    Titles and names come from users and model files: ``"bad $x^$ math"`` is text, not
    an expression to parse (which fails at draw time, deep inside ``savefig``).
    """
    return str(text).replace("$", r"\$")


def _label_axes(ax, title: str | None) -> None:
    ax.set_xscale("log")
    ax.set_xlabel(r"angular frequency $\omega$ (rad/s)")
    ax.set_ylabel("power level (dB re 1e-12 W)")
    ax.grid(True, which="both", alpha=0.3)
    if title:
        ax.set_title(plain_text(title))
    if ax.get_legend_handles_labels()[0]:
        ax.legend()


def _floor(powers) -> float:
    """20 dB below the smallest positive power drawn (1e-12 W if none): where zeros go.

    A zero, negative or underflowed power has no level; drawing it at the 1e-300 W floor
    of :func:`~vibropower.core.conventions.power_db` stretches the axis to -3000 dB.
    """
    pos = [np.min(p[p > 0]) for p in map(np.asarray, powers) if np.any(p > 0)]
    return 0.01 * min(pos) if pos else 1e-12


def _levels(p, floor: float, label: str) -> np.ndarray:
    from ..core.errors import warn_at_caller

    p = np.asarray(p, dtype=float)
    bad = ~(p > 0)
    if np.any(bad):
        what = "carries no power" if np.all(bad) else (
            f"has zero or negative power at {int(bad.sum())} of {p.size} frequencies"
        )
        # res.plot_power() comes through a provider's slot, vp.plot_power(res) not
        warn_at_caller(f"plot: {label} {what}; drawn at {power_db(floor):.0f} dB (20 dB "
                       "below the lowest level plotted)")
    return power_db(p, floor=floor)


def plot_power(
    result: Result,
    interfaces: Sequence[int] | None = None,
    ax: Axes | None = None,
    *,
    title: str | None = None,
    labels: Sequence[str] | None = None,
    unit: Literal["rad/s", "hz"] = "rad/s",
    std: bool | None = None,
    **kwargs: Any,
) -> tuple[Figure, Axes, list[Line2D]]:
    """Plot interface power levels of a solved chain.

    Parameters
    ----------
    result : vibropower.Result
        A solved chain.
    interfaces : sequence of int, optional
        Interfaces ``k`` (1-based) whose ``P_k`` to draw; default every interface with
        DOFs except a blocked end (where ``P`` is identically zero).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure is made when omitted.
    title : str, optional
        Axes title, drawn as typed (``$`` is not mathtext).
    labels : sequence of str, optional
        One legend entry per interface drawn; default ``"P_k into <name>"``.
    unit : {"rad/s", "hz"}
        Unit of the x axis: angular frequency (default) or frequency in Hz.
    std : bool, optional
        Shade ``P -+ 2 sigma`` (first order, ``result.power_std(k)``, the measured parts'
        FRF noise) about each line, in dB (the lower edge clipped at the axis floor).
        Default: when a substructure carries a variance.
    **kwargs
        Passed on to ``ax.plot`` for every line (e.g. ``color``, ``linestyle``).

    Returns
    -------
    fig : matplotlib.figure.Figure
    ax : matplotlib.axes.Axes
    lines : list of matplotlib.lines.Line2D
        One per interface, in order (a shaded band is in ``ax.collections``).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np, vibropower as vp
    >>> chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4, 0.1, ports=1)],
    ...                  omega=vp.log_sweep(1.0, 1000.0, 50))
    >>> fig, ax, lines = chain.solve(force_in=1.0, velocity_out=[]).plot_power(title="m-k")
    >>> [line.get_label() for line in lines]
    ['$P_{1}$ into mass', '$P_{2}$ into spring']
    >>> ax.get_title()
    'm-k'
    """
    if not isinstance(unit, str) or unit not in ("rad/s", "hz"):
        raise InputError(f"plot_power: unit must be 'rad/s' or 'hz', got {unit!r}")
    hz = unit == "hz"  # x axis in Hz (the sweep's unit at the edge)
    if interfaces is None:
        sizes = result.interface_sizes()  # a keep="power" result's too: no forces read
        interfaces = [
            k
            for k in range(1, result.n + 2)
            if sizes[k - 1] and np.any(result.power(k) != 0)
        ]
    interfaces = list(interfaces)
    if labels is not None and len(labels) != len(interfaces):
        raise InputError(f"plot_power: {len(labels)} labels for {len(interfaces)} interfaces")
    shade = has_variance(result) if std is None else bool(std)
    fig, ax = _axes(ax)
    lines = []
    floor = _floor([result.power(k) for k in interfaces])
    for i, k in enumerate(interfaces):
        if labels is not None:
            label = labels[i]
        elif k <= result.n:
            label = f"$P_{{{k}}}$ into {plain_text(result.names[k - 1])}"
        else:
            label = f"$P_{{{k}}}$ out of {plain_text(result.names[-1])}"
        # Cycle line styles too: equal powers (an undamped S_k) would hide each other.
        style: dict[str, Any] = (
            {} if "linestyle" in kwargs or "ls" in kwargs else {"linestyle": _STYLES[i % 4]}
        )
        x = result.omega / (2 * np.pi) if hz else result.omega
        (line,) = ax.plot(
            x, _levels(result.power(k), floor, f"P_{k}"), label=label, **style, **kwargs
        )
        lines.append(line)
        if shade and np.any(result.power(k) != 0):  # a blocked end has no spread
            _shade(ax, x, result.power(k), result.power_std(k), floor, line)
    _label_axes(ax, title)
    if hz:
        ax.set_xlabel("frequency $f$ (Hz)")
    return fig, ax, lines


def plot_spectra(
    omega: np.ndarray,
    powers: Mapping[str, np.ndarray],
    ax: Axes | None = None,
    styles: Sequence[str] | None = None,
    title: str | None = None,
    unit: Literal["rad/s", "hz"] = "rad/s",
    stds: Mapping[str, np.ndarray] | None = None,
    **kwargs: Any,
) -> tuple[Figure, Axes, list[Line2D]]:
    """Plot named power spectra (W) as levels in dB re 1e-12 W.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, shape ``(nf,)``.
    powers : mapping of str to array_like
        Legend label -> power in W, each shape ``(nf,)``.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into.
    styles : sequence of str, optional
        Line style per spectrum (e.g. ``"-"``, ``"--"``).
    title : str, optional
        Axes title.
    unit : {"rad/s", "hz"}
        Frequency axis: angular frequency (default) or Hz.
    stds : mapping of str to array_like, optional
        Standard deviations (W, ``(nf,)``) of some of ``powers``, by the same labels: each
        is shaded as ``P -+ 2 sigma`` in dB, in its line's colour.
    **kwargs
        Passed to ``ax.plot``.

    Returns
    -------
    fig, ax, lines
        As :func:`plot_power`.
    """
    if not isinstance(unit, str) or unit not in ("rad/s", "hz"):
        raise InputError(f"plot_spectra: unit must be 'rad/s' or 'hz', got {unit!r}")
    stds = dict(stds or {})
    unknown = set(stds) - set(powers)
    if unknown:
        raise InputError(f"plot_spectra: stds for spectra not drawn: "
                         f"{', '.join(map(repr, sorted(unknown)))}")
    fig, ax = _axes(ax)
    lines = []
    floor = _floor(powers.values())
    x = np.asarray(omega, dtype=float) / (2 * np.pi) if unit == "hz" else omega
    for i, (label, p) in enumerate(powers.items()):
        style = styles[i] if styles is not None else "-"
        (line,) = ax.plot(x, _levels(p, floor, repr(label)), style, label=label, **kwargs)
        lines.append(line)
        if label in stds:
            _shade(ax, x, p, stds[label], floor, line)
    _label_axes(ax, title)
    if unit == "hz":
        ax.set_xlabel("frequency $f$ (Hz)")
    return fig, ax, lines


def raft_figure(
    number: int, results: Mapping[float, Result], ax: Axes | None = None, **kwargs: Any
) -> tuple[Figure, Axes, list[Line2D]]:
    """One of the paper's figures 5-7 from raft results keyed by raft ``Omega1`` (rad/s).

    Parameters
    ----------
    number : {5, 6, 7}
        Figure 5: ``P_5`` for ``Omega1`` = 70 and 169; figure 6: ``P_5`` for 70 and 1200;
        figure 7: ``P_1`` and ``P_5`` for 70 rad/s.
    results : mapping of float to vibropower.Result
        Raft solves (see :func:`vibropower.studies.raft.solve_raft`), which must include the
        ``Omega1`` values the figure needs.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into.
    **kwargs
        Passed to ``ax.plot``.

    Returns
    -------
    fig, ax, lines
        As :func:`plot_power`.
    """
    if number not in RAFT_FIGURES:
        raise InputError(f"raft figure must be one of 5, 6, 7, got {number!r}")
    title, curves = RAFT_FIGURES[number]
    spectra: dict[str, np.ndarray] = {}
    styles: list[str] = []
    omega = np.empty(0)
    for w1, k, style in curves:
        if w1 not in results:
            raise InputError(f"raft figure {number} needs the solve for Omega1 = {w1:g} rad/s")
        res = results[w1]
        omega = res.omega
        what = "input power" if k == 1 else "into the foundation"
        spectra[rf"$P_{k}$ {what}, $\Omega_1$ = {w1:g} rad/s"] = res.power(k)
        styles.append(style)
    fig, ax, lines = plot_spectra(omega, spectra, ax=ax, styles=styles, title=title, **kwargs)
    if number in (5, 6):
        ax.text(0.01, 0.01, OMEGA1_NOTE, transform=ax.transAxes, fontsize="small",
                ha="left", va="bottom")
    return fig, ax, lines


def absorbing_parts(result, rel: float = 1e-9) -> list[str]:
    """The parts of an assembly result that absorb more than ``rel`` of the sources' peak
    power somewhere in the sweep: what a reader can use in a plot (a lossless part absorbs
    only round-off, a comb down to -3000 dB).

    Parameters
    ----------
    result : vibropower.AssemblyResult
        A solved assembly.
    rel : float
        The floor, relative to the peak of :meth:`~vibropower.AssemblyResult.input_power`.
    """
    floor = rel * float(np.max(np.abs(result.input_power()), initial=0.0))
    absorbed = result.part_powers()
    return [n for j, n in enumerate(result.names) if np.any(absorbed[:, j] > floor)]


def plot_parts(result, names=None, ax=None, **kwargs):
    """Plot the net power into parts of a solved assembly, dB re 1e-12 W.

    Parameters
    ----------
    result : vibropower.AssemblyResult
        A solved assembly.
    names : sequence of str, optional
        Parts to draw; default every part that absorbs more than 1e-9 of the sources'
        peak power somewhere in the sweep (a lossless part absorbs only round-off, which
        would plot as a comb down to -3000 dB).  The sources' power is drawn first.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into.
    **kwargs
        ``title`` (str, shown as plain text), ``unit`` (``"rad/s"`` or ``"hz"``, as
        :func:`plot_spectra`), ``std`` (bool: shade ``P -+ 2 sigma`` of every spectrum,
        first order, ``input_power_std()`` and ``power_into_std(name)``; default when a
        part carries a variance) and keywords for ``ax.plot``.

    Returns
    -------
    fig, ax, lines
        As :func:`plot_power`.
    """
    title = kwargs.pop("title", None)
    std = kwargs.pop("std", None)
    p_in = result.input_power()
    if names is None:
        names = absorbing_parts(result)
    spectra = {"input (all sources)": p_in}
    spectra.update({f"into {n}": result.power_into(n) for n in names})
    stds = None
    if (has_variance(result) if std is None else bool(std)):
        stds = {"input (all sources)": result.input_power_std()}
        stds.update({f"into {n}": result.power_into_std(n) for n in names})
    styles = [_STYLES[i % len(_STYLES)] for i in range(len(spectra))]
    return plot_spectra(result.omega, spectra, ax=ax, styles=styles, title=title,
                        stds=stds, **kwargs)


def _shade(ax, x, p, s, floor: float, line) -> None:
    """Fill between the levels of ``p - 2 s`` and ``p + 2 s`` in ``line``'s colour."""
    p = np.asarray(p, dtype=float)
    s = np.asarray(s, dtype=float)
    lo = power_db(np.maximum(p - 2 * s, floor), floor=floor)
    hi = power_db(np.maximum(p + 2 * s, floor), floor=floor)
    ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0,
                    label="_nolegend_")


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.plot_power.provide(plot_power)
providers.plot_parts.provide(plot_parts)
