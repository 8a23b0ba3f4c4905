"""A model parameter's tolerance: normal or uniform, absolute or relative to its value.

:class:`Tolerance` is data only (the spread, how it is read, the distribution), so every
layer can hold one: the model-file reader (:mod:`vibropower.io`) makes them from a
``[substructure.tolerance]`` table, :mod:`vibropower.uncertainty` propagates them and
:mod:`vibropower.design` (``Robust``, ``WorstCase``) designs against them; there they are
``vp.design.Tolerance`` and ``vp.design.tolerance``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import UncertaintyError

__all__ = ["Tolerance", "tolerance", "DISTRIBUTIONS", "KINDS"]

#: The distributions a tolerance may have.
DISTRIBUTIONS = ("normal", "uniform")


@dataclass(frozen=True)
class Tolerance:
    """A parameter's spread: normal or uniform, absolute or relative to its nominal value.

    Parameters
    ----------
    spread : float
        For ``"normal"`` the standard deviation, for ``"uniform"`` the half-width ``a`` of
        the interval ``x +- a`` (standard deviation ``a / sqrt(3)``); in the parameter's
        unit, or a fraction of ``|x|`` when ``relative``.
    relative : bool
        ``spread`` is a fraction of the nominal value's magnitude.
    distribution : {"normal", "uniform"}

    Examples
    --------
    >>> t = Tolerance(0.2, relative=True, distribution="uniform")  # +-20 %
    >>> print(f"{t.std(1e6):.1f}")  # 0.2e6 / sqrt(3)
    115470.1
    """

    spread: float
    relative: bool = False
    distribution: str = "normal"

    def __post_init__(self) -> None:
        try:
            f = float(self.spread)
        except (TypeError, ValueError):
            f = float("nan")
        if isinstance(self.spread, bool) or not (np.isfinite(f) and f >= 0):
            raise UncertaintyError(f"Tolerance.spread must be a number >= 0, got "
                                   f"{self.spread!r}")
        if self.distribution not in DISTRIBUTIONS:
            raise UncertaintyError(f"Tolerance.distribution must be 'normal' or 'uniform', "
                                   f"got {self.distribution!r}")
        object.__setattr__(self, "spread", f)

    def _scale(self, nominal: float) -> float:
        return self.spread * abs(float(nominal)) if self.relative else self.spread

    def std(self, nominal: float) -> float:
        """The standard deviation at ``nominal``, in the parameter's unit.

        Parameters
        ----------
        nominal : float
            The parameter's nominal value.
        """
        s = self._scale(nominal)
        return s / np.sqrt(3.0) if self.distribution == "uniform" else s

    def dstd(self, nominal: float) -> float:
        """``d std / d nominal``: ``sign(nominal) spread`` (/ sqrt 3) when relative, else 0.

        Parameters
        ----------
        nominal : float
            The parameter's nominal value.
        """
        if not self.relative:
            return 0.0
        d = self.spread * float(np.sign(nominal))
        return d / np.sqrt(3.0) if self.distribution == "uniform" else d

    def half_width(self, nominal: float) -> float:
        """The half-width of the tolerance box: ``a`` (uniform) or 2 standard deviations.

        Parameters
        ----------
        nominal : float
            The parameter's nominal value.
        """
        s = self._scale(nominal)
        return s if self.distribution == "uniform" else 2.0 * s

    def draw(self, nominal: float, rng: np.random.Generator, size=None):
        """Draws about ``nominal``.

        Parameters
        ----------
        nominal : float
            The parameter's nominal value.
        rng : numpy.random.Generator
            The random generator drawn from.
        size : int or tuple of int, optional
            Shape of the draws; one float when omitted.
        """
        s = self._scale(nominal)
        if self.distribution == "uniform":
            return nominal + s * rng.uniform(-1.0, 1.0, size)
        return nominal + s * rng.standard_normal(size)


#: The short forms' kinds: ``(relative, distribution)`` of each.
KINDS = {"absolute": (False, "normal"), "relative": (True, "normal"),
         "uniform": (False, "uniform"), "uniform relative": (True, "uniform")}


def tolerance(value, what: str = "tolerance") -> Tolerance:
    """A :class:`Tolerance` from its short forms.

    Parameters
    ----------
    value : float, tuple or Tolerance
        A number (an absolute normal standard deviation), ``("relative", r)`` (a normal
        one of ``r |x|``), ``("uniform", a)`` (uniform on ``x +- a``), ``("uniform
        relative", r)`` (uniform on ``x (1 +- r)``) or a :class:`Tolerance`.
    what : str
        How to name the value in messages.
    """
    if isinstance(value, Tolerance):
        return value
    kinds = KINDS
    if isinstance(value, tuple):
        if len(value) != 2 or value[0] not in kinds:
            raise UncertaintyError(f"{what} must be a number or (kind, spread) with kind one "
                                   f"of {', '.join(map(repr, kinds))}, got {value!r}")
        rel, dist = kinds[value[0]]
        try:
            return Tolerance(value[1], rel, dist)
        except UncertaintyError:
            raise UncertaintyError(f"{what} {value!r}: the spread must be a number >= 0"
                                   ) from None
    try:
        return Tolerance(value)
    except UncertaintyError:
        raise UncertaintyError(f"{what} must be a standard deviation >= 0 (an absolute one, "
                               f"in the parameter's unit) or (kind, spread), got {value!r}"
                               ) from None
