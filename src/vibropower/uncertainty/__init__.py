"""Uncertainty carried to the answer: measured-FRF noise and part tolerances to powers.

Inputs: a part's matrix variance (``Substructure.from_mobility(..., variance=V)``, ``V =
E|dY_ij|^2`` of a circular complex error per entry and frequency, from
:func:`variance_from_coherence` or :func:`variance_from_sets`; or the covariance across its
entries, ``covariance=C``, from :func:`covariance_from_sets`) and absolute standard
deviations of model parameters.  Outputs, to first order through the adjoint
(:func:`power_std`, :func:`power_into_std`, :func:`input_power_std`,
:func:`objective_std`; band values with the FRF noise independent across lines, the same
error at every line or the bound over every correlation: ``lines=``, :data:`LINES`), to
second order in the tolerances and the FRF noise's mean shift
(:func:`second_order`, :func:`frf_mean_shift`) or by
:func:`monte_carlo`.  See docs/uncertainty.md.

The standard deviations are functions of a result, not methods of it: the result types
live in a lower layer (``systems``) than the adjoint (``design``) they need.
"""

from ..core.frf_noise import covariance_from_sets, variance_from_coherence, variance_from_sets
from .first_order import (
    LINES,
    Nominal,
    band_power_std,
    frf_band_variance,
    input_power_std,
    nominal,
    objective_std,
    power_into_std,
    power_std,
)
from .monte_carlo import MonteCarlo, monte_carlo
from .second_order import SecondOrder, frf_mean_shift, second_order

__all__ = [
    "variance_from_coherence",
    "variance_from_sets",
    "covariance_from_sets",
    "power_std",
    "power_into_std",
    "input_power_std",
    "band_power_std",
    "frf_band_variance",
    "LINES",
    "objective_std",
    "nominal",
    "Nominal",
    "monte_carlo",
    "MonteCarlo",
    "second_order",
    "SecondOrder",
    "frf_mean_shift",
]
