"""Layer sources (between design and studies): forces from measured responses.

* :func:`blocked_forces` inverts a measured FRF matrix per frequency (one batched SVD),
  regularised by Tikhonov or truncated SVD with the parameter chosen per frequency (GCV,
  L-curve, k-fold cross-validation, or given), and validates the forces on held-out
  indicator DOFs (ISO 20270 on-board validation); the same call is classical
  matrix-inverse TPA.
* :class:`Source` is a source as a part of an :class:`~vibropower.Assembly`: its free
  mobility with its blocked forces applied at its interface (the Norton equivalent), so
  that a source characterised once is predicted on any receiver; with
  :func:`characteristic_power`, :func:`coupling_term` and :func:`installed_power`
  (EN 15657, EN 12354-5), :meth:`Source.free_velocity` (ISO 9611) and
  :func:`receiver_mobility` (a receiver assembly at its mounting points).
* The measured data types it takes, :class:`~vibropower.core.measured.FRF`,
  :class:`~vibropower.core.measured.Spectrum` and
  :class:`~vibropower.core.measured.CrossSpectrum`, live in ``core`` so that every layer
  can read them.
"""

from .inverse import CONDITION_LIMIT, BlockedForces, Validation, blocked_forces
from .source import (
    Source,
    characteristic_power,
    coupling_term,
    installed_power,
    noise_power,
    receiver_mobility,
)

__all__ = ["blocked_forces", "BlockedForces", "Validation", "CONDITION_LIMIT", "Source",
           "characteristic_power", "coupling_term", "installed_power", "noise_power",
           "receiver_mobility"]
