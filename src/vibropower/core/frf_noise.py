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
  (the FRF one would use); and with the entries of a part correlated (one excitation,
  one set of transducers), the sample covariance across its entries at each line,
  ``sum_k d_k d_k^H / (K - 1)`` of the flattened deviations ``d_k = vec(H_k - mean)``.
"""

from __future__ import annotations

import numpy as np

from .errors import UncertaintyError

__all__ = ["variance_from_coherence", "variance_from_sets", "covariance_from_sets"]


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


def covariance_from_sets(sets, of_mean: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The mean of repeated measurement sets and the sample covariance across its entries.

    Per line, over the row-major flattened entries ``a = i n + j`` of the ``n x n``
    matrix: ``C_ab = sum_k d_k,a conj(d_k,b) / (K - 1)`` with ``d_k = H_k - mean``
    (:func:`numpy.cov` of the flattened sets), the lines independent.  Its diagonal is
    :func:`variance_from_sets`'s variance.  It estimates ``E[dH dH^H]`` only: the error is
    taken as circular (``E[dH dH^T] = 0``).  Of rank at most ``K - 1``: with fewer sets
    than ``n^2 + 1`` it is singular, which the Monte Carlo draws allow.

    Parameters
    ----------
    sets : array_like
        ``K >= 2`` estimates of the same part's FRFs, complex, shape ``(K, nf, n, n)``.
    of_mean : bool
        True: the covariance of the mean, ``C / K`` (the mean is the FRF to use); False:
        of one set, ``C``.

    Returns
    -------
    mean : numpy.ndarray
        Complex, ``(nf, n, n)``.
    covariance : numpy.ndarray
        Complex Hermitian positive semi-definite, ``(nf, n*n, n*n)``, for
        ``Substructure.from_mobility(..., covariance=...)``; ``16 nf n^4`` bytes.

    Examples
    --------
    >>> import numpy as np
    >>> from vibropower.core.frf_noise import covariance_from_sets
    >>> e = np.array([1.0, -1.0, 1j, -1j])[:, None, None, None]  # 4 sets, 1 line
    >>> mean, c = covariance_from_sets(np.ones((4, 1, 2, 2)) + e * np.ones((1, 1, 2, 2)))
    >>> c.shape, complex(c[0, 0, 3])  # the same error on every entry: fully correlated
    ((1, 4, 4), (0.3333333333333333+0j))
    """
    h = np.asarray(sets)
    if h.ndim != 4 or h.shape[2] != h.shape[3]:
        raise UncertaintyError(f"sets must be K measurement sets of a part's (nf, n, n) "
                               f"matrix, shape (K, nf, n, n), got shape {h.shape}")
    if h.shape[0] < 2:
        raise UncertaintyError(f"sets must hold at least 2 measurement sets along axis 0, "
                               f"got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise UncertaintyError("sets must be finite")
    k, nf, n = h.shape[0], h.shape[1], h.shape[2]
    mean = h.mean(axis=0)
    d = (h - mean).reshape(k, nf, n * n)
    c = np.einsum("kfa,kfb->fab", d, np.conj(d)) / (k - 1)
    return mean, c / k if of_mean else c
