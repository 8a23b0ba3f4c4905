"""Conventions used throughout vibropower, stated once.

Units and time dependence
-------------------------
* SI units throughout: N, m, s, kg, W.  Angular frequency ``omega`` is in rad/s;
  helpers in :mod:`vibropower.core.frequency` convert from and to Hz at the edges.
* Harmonic time dependence ``exp(+j omega t)``; all amplitudes are peak (not RMS).
* Mobility ``Y = V / F``, impedance ``Z = F / V``.

Array shapes
------------
* Arrays are frequency-first.  A matrix over a sweep of ``nf`` frequencies has shape
  ``(nf, n, n)``; a vector has shape ``(nf, n)``; a scalar spectrum ``(nf,)``.

Substructures and signs
-----------------------
* A substructure's own mobility (impedance) matrix relates the forces applied **to it**
  at its terminals, inputs first then outputs, to the terminal velocities (the paper's eqs. 12,
  14, 22)::

      [v_in; v_out] = [[m11, m12], [m21, m22]] @ [f_in; f_out]

* Interfaces of a chain of ``n`` substructures are numbered ``1 .. n+1`` as in the paper.
  ``F_k`` is the force that ``S_(k-1)`` exerts on ``S_k`` (``F_1``: the external force on
  ``S_1``; ``F_(n+1)``: the force that ``S_n`` exerts on whatever lies beyond it).  So
  ``S_k`` receives ``f_in = F_k`` and ``f_out = -F_(k+1)`` (Newton's third law).
  ``V_k`` is the velocity at interface ``k``.
* ``P_k = 1/2 Re(F_k^H V_k)`` is the time-averaged power flowing into ``S_k`` through
  interface ``k``; ``P_k - P_(k+1)`` is the power dissipated in ``S_k``.
* A *series* element (a massless spring, a damper between two terminals) has no mobility
  matrix; it is described by its compliance ``C`` (mobility of the element alone, ``jw/K*``
  for a spring) with ``F_(k+1) = F_k`` and ``V_k - V_(k+1) = C F_k``.

Power levels
------------
Power levels are ``10 log10(P / P_REF)`` dB with ``P_REF = 1e-12`` W.

Floating point
--------------
IEEE double precision; NaN and inf propagate.  One exception: the compiled chain kernel
(:mod:`vibropower.solvers._numba`, x86-64) flushes subnormal numbers, below
``2.2e-308`` in modulus, to zero, because the processor handles them ~60x slower; the
numpy path keeps them.  Values that small are zero to every physical purpose.
"""

from __future__ import annotations

import numpy as np

#: Reference power for levels in dB, in watts.
P_REF: float = 1e-12

__all__ = ["P_REF", "power", "power_db"]


def power(force: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Time-averaged power ``P = 1/2 Re(F^H V)`` through an interface, per frequency.

    Parameters
    ----------
    force, velocity : numpy.ndarray
        Peak complex amplitudes, N and m/s, shape ``(nf, r)`` (views with any strides).

    Returns
    -------
    numpy.ndarray
        W, shape ``(nf,)``.
    """
    # einsum: one pass, no (nf, r) temporary; ~2x np.sum(conj(F) * V, axis=1) on views
    return 0.5 * np.einsum("ij,ij->i", np.conj(force), velocity).real


def power_db(power: np.ndarray | float, floor: float = 1e-300) -> np.ndarray:
    """Power level in dB re :data:`P_REF`.

    Parameters
    ----------
    power : array_like
        Power in W, any shape.
    floor : float
        Values below this (including zero or negative round-off) are clipped to it, so
        the level is always finite.

    Returns
    -------
    numpy.ndarray
        ``10 log10(max(P, floor) / 1e-12)``, same shape as ``power``.
    """
    p = np.maximum(np.asarray(power, dtype=float), floor)
    return 10.0 * np.log10(p / P_REF)
