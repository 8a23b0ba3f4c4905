"""Second order in the parameter tolerances: the mean shift and the variance a curved power adds.

First order takes a power as linear in the toleranced parameters, ``P(x0 + d) ~ P0 + g^T d``:
its mean is the nominal ``P0`` and its variance ``g^T S g`` (``S = diag(sigma_i^2)``,
independent parameters).  Where a resonance moves through a line or a band the power is
curved in the parameters, and to second order, ``P ~ P0 + g^T d + 1/2 d^T H d``,

    E P   = P0 + 1/2 tr(H S),
    Var P = g^T S g + 1/2 tr((H S)^2) + 1/4 sum_i kappa_i H_ii^2 sigma_i^4,

for independent symmetric spreads (no third moments), ``kappa_i`` the excess kurtosis of
parameter ``i`` (0 normal, -6/5 uniform), plus any FRF noise to first order.  The slope
``g`` and the Hessian ``H`` per line come from central differences of the power over the
``p`` toleranced parameters: ``2 p`` solves for the slope and the Hessian's diagonal and
``4`` per pair for the rest, ``1 + 2 p^2`` in all (9 for two parameters), and the
first-order part's own solve (with its adjoints; one more with FRF noise): the quadratic
through those points.  The difference steps are by default the nodes of each parameter's
three-point Gauss quadrature (``+-sqrt(3) sigma`` for a normal one, ``+-a sqrt(3/5)`` for
a uniform one on ``x0 +- a``), so that the mean and, in each parameter alone, the
variance are that quadrature's (the mean exact for a power polynomial of degree 5 in
each parameter, the variance for a quadratic); where the power is a quadratic in the
parameters any step gives the same, and a small one gives the local Taylor series (``g``
the adjoint's slope).  First order's own standard deviation (the adjoint's ``g``,
:mod:`vibropower.uncertainty.first_order`) is returned beside, unchanged.  A band value
is linear in the lines, so its slope and Hessian are the band values of theirs.  See
docs/uncertainty.md, "Second order".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, UncertaintyError
from ..models.parameters import with_parameter
from .first_order import (
    band_power_std,
    check_sigma,
    input_power_std,
    kind_of,
    power_into_std,
    power_std,
    resolve_tolerances,
)
from .monte_carlo import _read

__all__ = ["SecondOrder", "second_order"]

#: Excess kurtosis of each distribution a tolerance may have.
_KURTOSIS = {"normal": 0.0, "uniform": -1.2}
#: The outer nodes of each distribution's three-point Gauss quadrature, in standard
#: deviations: Gauss-Hermite (normal) +-sqrt(3), Gauss-Legendre (uniform) +-a sqrt(3/5).
_NODES = {"normal": np.sqrt(3.0), "uniform": 3.0 / np.sqrt(5.0)}


@dataclass(frozen=True)
class SecondOrder:
    """Mean and standard deviation of a power (per line or per band) to second order.

    Attributes
    ----------
    nominal : numpy.ndarray
        ``(n,)``: the power at the nominal parameters (lines, W; or band values).
    mean : numpy.ndarray
        ``(n,)``: ``nominal + 1/2 tr(H S)``.
    std : numpy.ndarray
        ``(n,)``: the second-order standard deviation.
    std1 : numpy.ndarray
        ``(n,)``: the first-order one (as :func:`power_std` or :func:`band_power_std`).
    hessian : numpy.ndarray
        ``(n, p, p)``: ``d^2 P / dx_i dx_j`` over the toleranced parameters.
    parameters : tuple of str
        Their names, ``"part.parameter"``, in the Hessian's order.
    bands : vibropower.studies.bands.BandPower or None
        The nominal band values (with ``std`` the second-order one), for ``bands=``.
    """

    nominal: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    std1: np.ndarray
    hessian: np.ndarray
    parameters: tuple
    bands: object = None

    def interval(self, z: float = 1.96) -> tuple[np.ndarray, np.ndarray]:
        """``mean -+ z std``: the second-order interval (95 % for normal powers).

        Parameters
        ----------
        z : float
            Standard deviations either side.
        """
        return self.mean - z * self.std, self.mean + z * self.std


def _resolve(system, tol) -> list:
    """``[(part index, parameter, nominal value, Tolerance)]`` of ``"part.parameter"`` keys."""
    from ..systems.assembly import Assembly

    names = system.names if isinstance(system, Assembly) else \
        tuple(s.name for s in system.substructures)
    return resolve_tolerances(names, system.models, tol)


def _has_variance(system) -> bool:
    """Whether a part of the Assembly or Chain is measured (carries a matrix variance)."""
    return any(getattr(m, "variance", None) is not None for m in system.models)


def _moved(system, params: list, moves: Mapping[int, float]):
    """The system with parameter ``i`` of ``params`` moved by ``moves[i]``."""
    from ..systems.assembly import Assembly
    from ..systems.chain import Chain

    models = list(system.models)
    for i, d in moves.items():
        k, name, v0, _ = params[i]
        models[k] = with_parameter(models[k], name, v0 + d)
    if isinstance(system, Assembly):
        return system.replaced(dict(zip(system.names, models, strict=True)))
    return Chain(models, omega=system.omega)


def second_order(system, ref, *, tolerances, bands: str | None = None, how: str = "mean",
                 step: float | None = None, frf: bool = True, adjoint: str = "auto",
                 **solve_kw) -> SecondOrder:
    """Mean and standard deviation of a power under parameter tolerances, to second order.

    Parameters
    ----------
    system : Assembly or Chain
        The system (its models carry the toleranced parameters), solved with ``solve_kw``.
    ref : str or int
        ``"name.dof"``, a part name, ``"input"`` (as :func:`monte_carlo` reads it); for a
        chain also an interface number.
    tolerances : mapping of str to tolerance
        ``{"part.parameter": tolerance}`` as :func:`power_std` takes them (a few: the
        Hessian costs ``2 p^2`` solves).
    bands : {"third-octave", "octave"}, optional
        Band values (``vibropower.band_power``) instead of lines.
    how : {"mean", "integral"}
        With ``bands``.
    step : float, optional
        The difference step as a fraction of each parameter's standard deviation, in
        ``(0, 3]``; by default the outer node of the parameter's three-point Gauss
        quadrature (``sqrt(3)`` normal, ``3 / sqrt(5)`` uniform).  A small step (0.01)
        gives the local slope and Hessian, the Taylor series, which a resonance moving
        across more than its half-power bandwidth within the spread defeats sooner.
    frf : bool
        Include the parts' matrix variances in the first-order part.
    adjoint : str
        For the first-order part, as :func:`power_std`.
    **solve_kw
        For ``solve`` (a chain's boundary values, ``method``, ...).

    Returns
    -------
    SecondOrder

    Examples
    --------
    >>> import vibropower as vp
    >>> from vibropower import uncertainty as vu
    >>> a = vp.Assembly(omega=vp.log_sweep(10.0, 400.0, 40))
    >>> _ = a.add(vp.Mass(2.0, name="m")), a.add(vp.Spring(2e4, 0.05, ports=1, name="s"))
    >>> a.join("m.in1", "s.in1"); a.force("m.in1", 5.0)
    >>> so = vu.second_order(a, "s", tolerances={"s.stiffness": ("relative", 0.1)})
    >>> bool((so.std > 0).all()) and so.hessian.shape
    (40, 1, 1)
    """
    from ..systems.assembly import Assembly
    from ..systems.chain import Chain

    if not isinstance(system, (Assembly, Chain)):
        raise InputError("second_order needs the Assembly or the Chain (its models carry "
                         f"the toleranced parameters), got {type(system).__name__}")
    if step is not None:
        try:
            h_rel = float(step)
        except (TypeError, ValueError):
            h_rel = float("nan")
        if isinstance(step, bool) or not (0 < h_rel <= 3):
            raise UncertaintyError(f"second_order step must be a number in (0, 3] (a "
                                   f"fraction of each standard deviation), got {step!r}")
    tol = check_sigma(tolerances, what="tolerances")
    if not tol:
        raise UncertaintyError("second_order needs tolerances: at least one parameter")
    params = _resolve(system, tol)
    sig = np.array([t.std(v0) for _, _, v0, t in params])
    kurt = np.array([_KURTOSIS[t.distribution] for *_, t in params])
    ref_s = ref if isinstance(ref, str) else str(ref)

    def values(moves: Mapping[int, float]) -> np.ndarray:
        try:
            sysm = _moved(system, params, moves) if moves else system
            res = sysm.solve(**solve_kw)
        except InputError as exc:
            if not moves:
                raise
            # a node outside the parameter's range (a loss factor of 0.05 less
            # sqrt(3) x 0.03): say which tolerance stepped there, not only the model
            names = ", ".join(repr(list(tol)[i]) for i in moves)
            raise UncertaintyError(f"second_order: the step of {names} leaves the model's "
                                   f"range ({exc}); give a smaller step= (a fraction of "
                                   "the standard deviation)") from None
        p = _read(res, ref) if isinstance(ref, str) else res.power(ref)
        if bands is None:
            return np.asarray(p, dtype=float)
        from ..studies.bands import band_power

        return band_power(res.omega, p, bands, how).values

    n_p = len(params)
    rel = np.array([_NODES[t.distribution] for *_, t in params]) if step is None else \
        np.full(n_p, h_rel)
    if np.any(sig == 0):
        zero = [name for name, s in zip(tol, sig, strict=True) if s == 0]
        raise UncertaintyError(f"second_order: tolerance {zero[0]!r} has a standard "
                               "deviation of 0 here (a relative one of a zero value?): "
                               "leave it out")
    h = rel * sig
    p0 = values({})
    H = np.zeros((p0.size, n_p, n_p))
    plus = [values({i: h[i]}) for i in range(n_p)]
    minus = [values({i: -h[i]}) for i in range(n_p)]
    for i in range(n_p):
        H[:, i, i] = (plus[i] - 2.0 * p0 + minus[i]) / h[i] ** 2
        for j in range(i):
            pp = values({i: h[i], j: h[j]})
            pm = values({i: h[i], j: -h[j]})
            mp = values({i: -h[i], j: h[j]})
            mm = values({i: -h[i], j: -h[j]})
            H[:, i, j] = H[:, j, i] = (pp - pm - mp + mm) / (4.0 * h[i] * h[j])
    # the slope of the quadratic through the same nodes as the curvature, so that the
    # variance, like the mean, is the three-point rule's in each parameter: the local
    # (adjoint) slope beside a curvature taken over +-sqrt(3) sigma mixes two models and
    # where the power bends over within the spread overstates the variance (the raft's
    # 12.5 and 16 Hz bands: 1.11 and 1.15 times Monte Carlo's spread with the local
    # slope, 1.03 and 1.04 with this one)
    g = np.stack([(plus[i] - minus[i]) / (2.0 * h[i]) for i in range(n_p)], axis=-1)

    def first(tol_i, frf_i):
        kw = {"tolerances": tol_i, "frf": frf_i, "adjoint": adjoint, **solve_kw}
        if bands is not None:
            return band_power_std(system, ref, bands, how, **kw)
        if ref == "input":
            return None, input_power_std(system, **kw)
        if isinstance(ref, str) and kind_of(ref_s) == "into":
            return None, power_into_std(system, ref, **kw)
        return None, power_std(system, ref, **kw)

    # first order as the library gives it (adjoint gradient, FRF noise): unchanged
    bp, std1 = first(tolerances, frf)
    # the FRF noise enters to first order only, beside the quadratic in the tolerances
    var_frf = first(None, True)[1] ** 2 if frf and _has_variance(system) else 0.0
    S = sig**2
    HS = H * S[None, None, :]                       # H S, S diagonal
    shift = 0.5 * np.einsum("nii->n", HS)
    var = (var_frf + np.einsum("ni,i->n", g**2, S) + 0.5 * np.einsum("nij,nji->n", HS, HS)
           + 0.25 * np.einsum("i,ni->n", kurt * S**2, np.einsum("nii->ni", H) ** 2))
    std = np.sqrt(np.maximum(var, 0.0))
    if bp is not None:
        import dataclasses

        bp = dataclasses.replace(bp, std=std)
    return SecondOrder(p0, p0 + shift, std, np.asarray(std1), H,
                       tuple(tol), bp)
