"""Layer sources (between design and studies): forces from measured responses.

* :func:`blocked_forces` inverts a measured FRF matrix per frequency (one batched SVD),
  regularised by Tikhonov or truncated SVD with the parameter chosen per frequency (GCV,
  L-curve, k-fold cross-validation, or given), and validates the forces on held-out
  indicator DOFs (ISO 20270 on-board validation); the same call is classical
  matrix-inverse TPA.
* The measured data types it takes, :class:`~vibropower.core.measured.FRF`,
  :class:`~vibropower.core.measured.Spectrum` and
  :class:`~vibropower.core.measured.CrossSpectrum`, live in ``core`` so that every layer
  can read them.
"""

from .inverse import CONDITION_LIMIT, BlockedForces, Validation, blocked_forces

__all__ = ["blocked_forces", "BlockedForces", "Validation", "CONDITION_LIMIT"]
