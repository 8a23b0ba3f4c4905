"""Robust design: an objective plus ``k`` of its standard deviations, or its worst case.

:class:`Robust` is ``J + k sigma_J`` with ``sigma_J`` the first-order standard deviation of
``J`` under parameter tolerances (:class:`Tolerance`); :class:`WorstCase` the largest ``J``
over sampled points of a tolerance box.  Both follow the composite-objective protocol of
:func:`vibropower.design.evaluate` (a method ``evaluate(build, x, **kw) -> Evaluation``),
so :func:`vibropower.design.minimize` takes them as it takes a :class:`MeanPower`.

:class:`Tolerance` and :func:`tolerance` live in :mod:`vibropower.core.parameter_tolerances`
(so that the model-file reader, a lower layer, can make them) and are re-exported here.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError, UncertaintyError
from ..core.parameter_tolerances import Tolerance, tolerance
from ..models._derivatives import choose

__all__ = ["Tolerance", "tolerance", "Robust", "WorstCase"]


def _tolerances(spec, x: Mapping[str, float], what: str) -> dict[str, Tolerance]:
    if not isinstance(spec, Mapping) or not spec:
        raise UncertaintyError(f"{what} must be a non-empty mapping of parameter names to "
                               f"tolerances, got {spec!r}")
    out = {}
    for k, v in spec.items():
        choose([k], list(x), what)
        out[k] = tolerance(v, f"{what}[{k!r}]")
    return out


def _inner(objective) -> None:
    from .adjoint import check_objective

    check_objective(objective)


@dataclass(frozen=True)
class Robust:
    """``J + k sigma_J``: an objective plus ``k`` of its first-order standard deviations.

    ``sigma_J^2 = sum_t (dJ/dx_t s_t)^2`` over the toleranced parameters ``t`` (each of
    standard deviation ``s_t``, independent), ``dJ/dx_t`` from the adjoint gradient of
    :func:`~vibropower.design.evaluate`, as
    :func:`vibropower.uncertainty.objective_std` with ``frf=False``.  Its gradient,

        d(J + k sigma)/dx_i = g_i + k / sigma (sum_t H_it g_t s_t^2 + g_i^2 s_i ds_i/dx_i),

    needs the Hessian ``H`` only along one direction ``v = (g_t s_t^2)``: a central
    difference of the adjoint gradient at ``x +- h v``.  One evaluation costs three
    gradients (three forward and three adjoint solves, with the models' analytic
    derivatives where the build gives them), whatever the number of parameters.

    Parameters
    ----------
    objective : MeanPower or compatible
        ``J``; in dB (``db=True``) ``sigma`` is in dB too.
    sigma : mapping of str to tolerance
        ``{parameter: tolerance}`` as :func:`tolerance` reads it (a number is an absolute
        standard deviation; ``("relative", 0.1)``, ``("uniform relative", 0.2)``, ...).
        A parameter is one of ``x`` or of ``fixed``.
    k : float
        Standard deviations added, >= 0.
    fixed : mapping of str to float
        Nominal values of toleranced parameters that are not design variables (passed to
        ``build`` with ``x``, not varied by the optimiser).
    step : float
        Relative size of the Hessian-vector difference (the largest move of a parameter,
        as a fraction of its value).

    Examples
    --------
    >>> from vibropower.design import MeanPower
    >>> r = Robust(MeanPower("foundation", db=True), {"k": ("relative", 0.1)}, k=2)
    """

    objective: object
    sigma: Mapping = field(default_factory=dict)
    k: float = 2.0
    fixed: Mapping = field(default_factory=dict)
    step: float = 1e-4

    def __post_init__(self) -> None:
        _inner(self.objective)
        for name, ok in (("k", lambda v: v >= 0), ("step", lambda v: 0 < v < 0.1)):
            v = getattr(self, name)
            try:
                f = float(v)
            except (TypeError, ValueError):
                f = float("nan")
            if isinstance(v, bool) or not (np.isfinite(f) and ok(f)):
                want = ">= 0" if name == "k" else "in (0, 0.1)"
                raise InputError(f"Robust.{name} must be a number {want}, got {v!r}")

    def std(self, build, x: Mapping[str, float], **kw) -> tuple[float, float]:
        """``(J, sigma_J)`` at ``x``: the nominal objective and its standard deviation.

        Parameters
        ----------
        build : callable
            As :func:`~vibropower.design.gradient`.
        x : mapping of str to float
            The design parameters.
        **kw
            For :func:`~vibropower.design.evaluate` (``step``, ``adjoint``, the solve's).
        """
        from .adjoint import evaluate

        xf = {**dict(self.fixed), **dict(x)}
        tol = _tolerances(self.sigma, xf, "Robust.sigma")
        ev = evaluate(build, xf, self.objective, **kw)
        s = np.sqrt(sum((ev.grad[t] * tl.std(xf[t])) ** 2 for t, tl in tol.items()))
        return ev.value, float(s)

    def evaluate(self, build, x: Mapping[str, float], **kw):
        """``J + k sigma_J`` and its gradient with respect to ``x``.

        Parameters
        ----------
        build : callable
            As :func:`~vibropower.design.gradient`.
        x : mapping of str to float
            The design parameters.
        **kw
            For :func:`~vibropower.design.evaluate` (``step``, ``adjoint``, the solve's).

        Returns
        -------
        vibropower.design.Evaluation
            The value, the gradient over ``x``, the nominal result; its timings are the
            sum over the three gradients.
        """
        from .adjoint import Evaluation, evaluate

        t0 = time.perf_counter()
        xf = {**dict(self.fixed), **dict(x)}
        tol = _tolerances(self.sigma, xf, "Robust.sigma")
        ev = evaluate(build, xf, self.objective, **kw)
        g = ev.grad
        s = {t: tl.std(xf[t]) for t, tl in tol.items()}
        sigma = float(np.sqrt(sum((g[t] * s[t]) ** 2 for t in tol)))
        timings = dict(ev.timings)
        if sigma == 0.0 or self.k == 0:
            return Evaluation(ev.value + self.k * sigma, {n: g[n] for n in x}, ev.result,
                              timings)
        v = {t: g[t] * s[t] ** 2 for t in tol}
        size = max(abs(v[t]) / max(abs(xf[t]), 1e-3) for t in tol)
        h = self.step / size
        grads = []
        for sign in (1.0, -1.0):
            xs = dict(xf)
            for t in tol:
                xs[t] = xf[t] + sign * h * v[t]
            e = evaluate(build, xs, self.objective, **kw)
            for key, val in e.timings.items():
                timings[key] = timings.get(key, 0.0) + val
            grads.append(e.grad)
        grad = {}
        for n in x:
            hv = (grads[0][n] - grads[1][n]) / (2.0 * h)
            extra = g[n] ** 2 * s[n] * tol[n].dstd(xf[n]) if n in tol else 0.0
            grad[n] = float(g[n] + self.k * (hv + extra) / sigma)
        timings["robust"] = time.perf_counter() - t0
        return Evaluation(ev.value + self.k * sigma, grad, ev.result, timings)


@dataclass(frozen=True)
class WorstCase:
    """The largest ``J`` over a tolerance box, by sampling: ``max_s J(x + d_s)``.

    The points ``d_s`` are the box's centre, its ``2^m`` corners when ``2^m <= samples``
    (``m`` parameters) and uniform draws inside it up to ``samples`` in all, the same at
    every ``x`` (the same random seed): the maximum is then a smooth function of ``x`` almost
    everywhere, its gradient the adjoint gradient at the worst point (Danskin), with a
    relative box moving with ``x``.  One evaluation costs ``samples`` gradients.  A
    sampled maximum is a lower bound of the box's true maximum.

    Parameters
    ----------
    objective : MeanPower or compatible
    box : mapping of str to tolerance
        ``{parameter: tolerance}`` (:func:`tolerance`): the box is ``x +- half_width``
        (a uniform one's ``a``, a normal one's 2 standard deviations).
    samples : int
        Points per evaluation, >= 1.
    seed : int
        Of the draws.
    fixed : mapping of str to float
        Nominal values of boxed parameters that are not design variables.
    """

    objective: object
    box: Mapping = field(default_factory=dict)
    samples: int = 32
    seed: int = 0
    fixed: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        _inner(self.objective)
        if isinstance(self.samples, bool) or not isinstance(self.samples, (int, np.integer)) \
                or self.samples < 1:
            raise UncertaintyError(f"WorstCase.samples must be an integer >= 1, got "
                                   f"{self.samples!r}")

    def points(self, m: int) -> np.ndarray:
        """The box's points in units of its half-widths, ``(samples, m)`` in ``[-1, 1]``.

        Parameters
        ----------
        m : int
            Number of boxed parameters.
        """
        pts = [np.zeros(m)]
        if 2**m <= self.samples - 1:
            grid = np.array(np.meshgrid(*[[-1.0, 1.0]] * m, indexing="ij"))
            pts += list(grid.reshape(m, -1).T)
        rest = int(self.samples) - len(pts)
        if rest > 0:
            pts += list(np.random.default_rng(self.seed).uniform(-1.0, 1.0, (rest, m)))
        return np.array(pts[: int(self.samples)])

    def _worst(self, build, x: Mapping[str, float], kw):
        from .adjoint import evaluate

        xf = {**dict(self.fixed), **dict(x)}
        tol = _tolerances(self.box, xf, "WorstCase.box")
        names = list(tol)
        a = np.array([tol[t].half_width(xf[t]) for t in names])
        best = None
        for u in self.points(len(names)):
            xs = dict(xf)
            for t, ui, ai in zip(names, u, a, strict=True):
                xs[t] = xf[t] + ui * ai
            e = evaluate(build, xs, self.objective, **kw)
            if best is None or e.value > best[0].value:
                best = (e, u, xs)
        assert best is not None
        return best, tol, names, xf

    def worst(self, build, x: Mapping[str, float], **kw) -> tuple[float, dict]:
        """``(J, point)``: the worst sampled objective and where it is.

        Parameters
        ----------
        build : callable
            As :func:`~vibropower.design.gradient`.
        x : mapping of str to float
            The design parameters.
        **kw
            For :func:`~vibropower.design.evaluate`.
        """
        (e, _, xs), _, names, _ = self._worst(build, x, kw)
        return e.value, {n: xs[n] for n in names}

    def evaluate(self, build, x: Mapping[str, float], **kw):
        """The worst sampled ``J`` and its gradient with respect to ``x``.

        Parameters
        ----------
        build : callable
            As :func:`~vibropower.design.gradient`.
        x : mapping of str to float
            The design parameters.
        **kw
            For :func:`~vibropower.design.evaluate`.

        Returns
        -------
        vibropower.design.Evaluation
            At the worst point: its value, gradient over ``x`` and result.
        """
        from .adjoint import Evaluation

        (e, u, _), tol, names, xf = self._worst(build, x, kw)
        grad = {}
        for n in x:  # x_s = x + u a(x): a relative box moves with x
            d = 1.0
            if n in tol and tol[n].relative and xf[n]:
                d += u[names.index(n)] * tol[n].half_width(xf[n]) / xf[n]
            grad[n] = float(e.grad[n] * d)
        return Evaluation(e.value, grad, e.result, dict(e.timings))
