"""Frequency grids: angular frequency in rad/s internally, Hz helpers at the edges."""

from __future__ import annotations

import numpy as np

from .errors import InputError

#: Most frequencies one sweep may have (memory: a 6x6 matrix per point is 576 bytes).
MAX_POINTS = 10_000_000

__all__ = ["log_sweep", "linear_sweep", "hz_to_rad", "rad_to_hz", "as_omega"]


def hz_to_rad(f_hz: np.ndarray | float) -> np.ndarray:
    """Convert frequency in Hz to angular frequency in rad/s.

    Parameters
    ----------
    f_hz : float or array_like
        Frequency, Hz.

    Returns
    -------
    numpy.ndarray
        ``2 pi f``, rad/s, same shape.

    Examples
    --------
    >>> import vibropower as vp
    >>> float(vp.hz_to_rad(50.0))
    314.1592653589793
    """
    return 2.0 * np.pi * np.asarray(f_hz, dtype=float)


def rad_to_hz(omega: np.ndarray | float) -> np.ndarray:
    """Convert angular frequency in rad/s to Hz.

    Parameters
    ----------
    omega : float or array_like
        Angular frequency, rad/s.

    Returns
    -------
    numpy.ndarray
        ``omega / (2 pi)``, Hz, same shape.
    """
    return np.asarray(omega, dtype=float) / (2.0 * np.pi)


def log_sweep(omega_min: float, omega_max: float, points: int) -> np.ndarray:
    """Logarithmically spaced angular frequencies.

    Parameters
    ----------
    omega_min, omega_max : float
        First and last angular frequency, rad/s, ``0 < omega_min <= omega_max``.
    points : int
        Number of frequencies, >= 1 (1 only if ``omega_min == omega_max``).

    Returns
    -------
    numpy.ndarray
        Shape ``(points,)``, rad/s.

    Examples
    --------
    >>> import vibropower as vp
    >>> vp.log_sweep(1.0, 100.0, 3)
    array([  1.,  10., 100.])
    """
    _check_range(omega_min, omega_max, points)
    return np.geomspace(omega_min, omega_max, int(points))


def linear_sweep(omega_min: float, omega_max: float, points: int) -> np.ndarray:
    """Linearly spaced angular frequencies, rad/s, shape ``(points,)``.

    Parameters
    ----------
    omega_min, omega_max : float
        First and last angular frequency, rad/s, ``0 < omega_min <= omega_max``.
    points : int
        Number of frequencies, >= 1 (1 only if ``omega_min == omega_max``).

    Returns
    -------
    numpy.ndarray
        Shape ``(points,)``, rad/s.

    Examples
    --------
    >>> import vibropower as vp
    >>> vp.linear_sweep(10.0, 30.0, 3)
    array([10., 20., 30.])
    """
    _check_range(omega_min, omega_max, points)
    return np.linspace(omega_min, omega_max, int(points))


def _check_range(omega_min: float, omega_max: float, points: int) -> None:
    if not (np.isfinite(omega_min) and omega_min > 0):
        raise InputError(f"omega_min must be a positive finite number (rad/s), got {omega_min!r}")
    if not (np.isfinite(omega_max) and omega_max >= omega_min):
        raise InputError(f"omega_max must be finite and >= omega_min, got {omega_max!r}")
    if int(points) != points or not 1 <= points <= MAX_POINTS:
        raise InputError(f"points must be an integer in 1..{MAX_POINTS}, got {points!r}")
    if points > 1 and omega_max == omega_min:
        raise InputError(
            f"omega_max equals omega_min ({omega_min:g} rad/s) but points = {points}: the grid "
            "would repeat one frequency; give points = 1 or a wider range"
        )
    if points == 1 and omega_max != omega_min:
        raise InputError(
            f"points = 1 but omega_max ({omega_max:g}) differs from omega_min "
            f"({omega_min:g} rad/s): one point is a sweep of one frequency; give "
            "omega_max = omega_min or more points"
        )


def as_omega(omega: np.ndarray | float, name: str = "omega") -> np.ndarray:
    """Validate an angular-frequency grid and return it as a 1-D float array.

    Parameters
    ----------
    omega : float or array_like
        Angular frequencies, rad/s: positive, finite, strictly increasing.
    name : str
        The argument's name in error messages.

    Returns
    -------
    numpy.ndarray
        Shape ``(nf,)``, float.

    Raises
    ------
    InputError
        If the grid is empty, not 1-D, not finite, or has a non-positive value.
    """
    w = _float_array(omega, name)
    if w.ndim != 1 or w.size == 0:
        raise InputError(f"{name} must be a non-empty 1-D array of rad/s, got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise InputError(f"{name} has non-finite values")
    if np.any(w <= 0):
        raise InputError(f"{name} must be > 0 rad/s everywhere (min is {w.min():g})")
    steps = np.diff(w)
    if np.any(steps <= 0):
        # one rule for the API and for data files: a grid is strictly increasing
        i = int(np.argmax(steps <= 0))
        what = "repeats" if steps[i] == 0 else "decreases"
        raise InputError(
            f"{name} must be strictly increasing: it {what} at index {i + 1} "
            f"({w[i]:g} then {w[i + 1]:g} rad/s)"
        )
    return w


def _float_array(value, name: str) -> np.ndarray:
    """``value`` as a float array of at least one dimension, or an InputError naming it."""
    if isinstance(value, (str, bytes)):
        raise InputError(f"{name} must be numbers (rad/s), got the string {value!r}")
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "biuf":
            raise TypeError
        return np.atleast_1d(arr.astype(float))
    except (TypeError, ValueError):
        shown = repr(value)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise InputError(f"{name} must be real numbers (rad/s), got {shown}") from None
