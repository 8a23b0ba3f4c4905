"""How uncertain a measured FRF is: the variance per entry and frequency.

The variance ``V = E|dH|^2`` of an FRF estimate ``H`` is that of a *circular* complex
error: its real and imaginary parts (equally, its magnitude and ``|H|`` times its phase)
each carry half of it.  Two estimates:

* from the coherence ``gamma^2`` and the number of averages ``n_d`` of the measurement:
  Bendat & Piersol (Random Data, 4th ed., 2010, eq. 9.90 and Table 9.6) give the
  normalised random error of the magnitude, ``eps = sqrt(1 - gamma^2) / (|gamma|
  sqrt(2 n_d))``, and the standard deviation of the phase, the same ``eps`` in radians;
  so ``var|H| = (eps |H|)^2`` and ``V = 2 (eps |H|)^2 = (1 - gamma^2) |H|^2 / (gamma^2
  n_d)``.  Valid for ``n_d`` large enough that ``eps`` is small (say ``eps < 0.2``);
* from repeated measurement sets ``H_1 .. H_K`` of the same entries: the sample
  variance ``sum_k |H_k - mean|^2 / (K - 1)``, divided by ``K`` for the mean of the sets
  (the FRF one would use).
"""

from __future__ import annotations

import numpy as np

from .errors import UncertaintyError

__all__ = ["variance_from_coherence", "variance_from_sets"]


def variance_from_coherence(frf, coherence, averages) -> np.ndarray:
    """``E|dH|^2 = (1 - gamma^2) |H|^2 / (gamma^2 n_d)`` (Bendat & Piersol's random error).

    Parameters
    ----------
    frf : array_like
        The FRF estimate ``H``, complex, any shape (``(nf, n, n)`` for a part).
    coherence : array_like
        The ordinary coherence ``gamma^2`` of each entry, in ``(0, 1]``, broadcast to
        ``frf``'s shape.
    averages : int or array_like
        ``n_d``, the number of (independent) averages, >= 1.

    Returns
    -------
    numpy.ndarray
        Real, ``frf``'s shape, in the FRF's unit squared: the variance of a circular
        complex error, ``2 (eps |H|)^2``.

    Examples
    --------
    >>> import numpy as np
    >>> from vibropower.core.frf_noise import variance_from_coherence
    >>> float(variance_from_coherence(1.0 + 0j, 0.99, 50))  # (1 - 0.99) / (0.99 * 50)
    0.00020202020202020205
    """
    h = np.asarray(frf)
    g2 = np.asarray(coherence, dtype=float)
    if not np.all(np.isfinite(g2)) or np.any(g2 < 0) or np.any(g2 > 1):
        bad = g2[~(np.isfinite(g2) & (g2 >= 0) & (g2 <= 1))].flat[0]
        raise UncertaintyError(f"coherence must be in [0, 1] (the ordinary coherence "
                               f"gamma^2), got {bad!r}")
    if np.any(g2 == 0):
        raise UncertaintyError("coherence is 0 somewhere: no part of the output is due to "
                               "the input, the FRF there has no finite error estimate")
    nd = np.asarray(averages)
    if nd.dtype.kind not in "iuf" or np.any(nd < 1) or not np.all(np.isfinite(nd)):
        raise UncertaintyError(f"averages must be a number of averages >= 1, got {averages!r}")
    return np.broadcast_to((1.0 - g2) * np.abs(h) ** 2 / (g2 * nd), h.shape).copy()


def variance_from_sets(sets, of_mean: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The mean of repeated measurement sets and its variance (sample variance).

    Parameters
    ----------
    sets : array_like
        ``K >= 2`` estimates of the same FRFs, complex, shape ``(K, ...)`` (``(K, nf, n,
        n)`` for a part).
    of_mean : bool
        True: the variance of the mean, ``s^2 / K`` (the mean is the FRF to use);
        False: of one set, ``s^2``.

    Returns
    -------
    mean : numpy.ndarray
        Complex, shape ``sets.shape[1:]``.
    variance : numpy.ndarray
        Real, the same shape: ``s^2 = sum_k |H_k - mean|^2 / (K - 1)`` (over ``K`` with
        ``of_mean``).
    """
    h = np.asarray(sets)
    if h.ndim < 1 or h.shape[0] < 2:
        raise UncertaintyError(f"sets must hold at least 2 measurement sets along axis 0, "
                               f"got shape {h.shape}")
    k = h.shape[0]
    mean = h.mean(axis=0)
    s2 = (np.abs(h - mean) ** 2).sum(axis=0) / (k - 1)
    return mean, s2 / k if of_mean else s2
