"""Gradient-based design optimisation on scipy.optimize with the adjoint gradient."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError
from .adjoint import Evaluation, check_objective, check_parameters, evaluate

__all__ = ["minimize", "DesignOptimum", "OutsideModelError"]

#: The methods of scipy.optimize.minimize (compared as scipy does, ignoring case).
OPTIMIZERS = ("Nelder-Mead", "Powell", "CG", "BFGS", "Newton-CG", "L-BFGS-B", "TNC",
              "COBYLA", "COBYQA", "SLSQP", "trust-constr", "dogleg", "trust-ncg",
              "trust-exact", "trust-krylov")
#: Restarts of a run that ended far below its objective's scale (see :func:`minimize`).
_RESTARTS = 8


@dataclass(frozen=True)
class DesignOptimum:
    """The outcome of :func:`minimize`.

    Attributes
    ----------
    x : dict of str to float
        The optimum.
    value : float
        The objective there.
    x0, value0 : dict, float
        The start and its objective.
    history : list of (dict, float)
        Every objective evaluation in order: parameters and value.
    iterates : list of (dict, float)
        The optimiser's accepted iterates (one per iteration).
    result, result0 : vibropower.Result or vibropower.systems.assembly_result.AssemblyResult
        The forward solves at ``x`` and ``x0``.
    constraints : numpy.ndarray
        The inequality constraint values at ``x`` (all >= 0 when feasible).
    success : bool
    message : str
    scipy : scipy.optimize.OptimizeResult
    """

    x: dict
    value: float
    x0: dict
    value0: float
    history: list
    iterates: list
    result: object
    result0: object
    constraints: np.ndarray
    success: bool
    message: str
    scipy: object = field(repr=False, default=None)


class OutsideModelError(InputError):
    """The optimiser stepped to parameters that ``build`` (or the objective) refuses.

    Attributes
    ----------
    x : dict of str to float
        The parameters it tried.
    reason : InputError
        What was refused there.
    """

    def __init__(self, x: dict, reason: InputError) -> None:
        self.x = x
        self.reason = reason
        at = ", ".join(f"{k} = {v:.6g}" for k, v in x.items())
        super().__init__(f"minimize: the optimiser tried {at}, where the model fails: "
                         f"{reason}; give bounds within what the model accepts")


def _constraint_funs(constraints) -> list[tuple[str, Callable]]:
    out = []
    for c in constraints:
        if callable(c):
            out.append(("ineq", c))
        elif isinstance(c, Mapping) and callable(c.get("fun")):
            kind = c.get("type", "ineq")
            if not isinstance(kind, str) or kind not in ("ineq", "eq"):
                raise InputError(f"constraint type must be 'ineq' or 'eq', got {kind!r}")
            out.append((kind, c["fun"]))
        else:
            raise InputError(
                "each constraint must be a callable c(x) >= 0 or a dict {'type', 'fun'}"
            )
    return out


def minimize(
    build: Callable[[Mapping[str, float]], object],
    x0: Mapping[str, float],
    objective,
    bounds: Mapping[str, tuple[float | None, float | None]] | None = None,
    constraints: Sequence = (),
    *,
    optimizer: str | None = None,
    options: dict | None = None,
    adjoint: str = "auto",
    step: float = 1e-6,
    **solve_kw,
) -> DesignOptimum:
    """Minimise ``objective`` over the named parameters of ``build``.

    Each iteration costs one forward solve, one adjoint solve and the model-only
    evaluations of :func:`~vibropower.design.gradient`.  Parameters are scaled by their
    start values (or by 1 where that is 0), so stiffnesses in N/m and positions in m are
    alike to the optimiser.  An objective whose start value is below 1 in magnitude (a
    mean power in W, ~1e-7) is divided by that magnitude, so that it starts at +-1: the
    optimisers' absolute tolerances (L-BFGS-B's ``gtol`` of 1e-5) would otherwise stop
    them at the start.  A run that ends more than ten times below that scale is
    restarted from its end with the scale of its end value (up to 8 times, within
    ``maxiter`` in all), so that a run in W ends where the same run in dB does.

    Parameters
    ----------
    build : callable
        ``build(x)`` returns a :class:`~vibropower.Chain` or an
        :class:`~vibropower.Assembly`; see :func:`gradient`.
    x0 : mapping of str to float
        Start values; their keys are the parameters varied.
    objective : MeanPower or compatible
        Use ``db=True`` for a better scaled problem.  A :class:`~vibropower.design.Robust`
        or :class:`~vibropower.design.WorstCase` (any object with ``evaluate(build, x,
        **kw)``) is evaluated by that method.
    bounds : mapping of str to (lo, hi), optional
        Simple bounds (``None`` for unbounded); e.g. positions kept on the raft.
    constraints : sequence
        Static constraints on the parameters, cheap to evaluate (no solve): a callable
        ``c(x) -> array`` feasible where every entry is ``>= 0``, or a dict
        ``{"type": "ineq" | "eq", "fun": c}``.  Their derivatives are taken by scipy's
        finite differences (they cost no solve).
    optimizer : {"SLSQP", "L-BFGS-B", ...}, optional
        The scipy.optimize method; default SLSQP with constraints, L-BFGS-B without.
        (``method``, like every other keyword, goes to :meth:`Chain.solve`.)
    options : dict, optional
        Passed to scipy.optimize.minimize.
    adjoint, step : see :func:`gradient`.
    **solve_kw
        Passed to :meth:`vibropower.Chain.solve` (or :meth:`vibropower.Assembly.solve`).

    Returns
    -------
    DesignOptimum

    Raises
    ------
    OutsideModelError
        An :class:`~vibropower.InputError` from ``build`` or the objective at a point the
        optimiser stepped to (not the start): the message names the point; bound the
        parameters to what the model accepts.
    """
    from scipy import optimize

    x0 = check_parameters(x0, "x0")
    check_objective(objective)
    if optimizer is not None and not callable(optimizer) and (
            not isinstance(optimizer, str)
            or optimizer.lower() not in {m.lower() for m in OPTIMIZERS}):
        raise InputError(f"optimizer must be one of {', '.join(OPTIMIZERS)} (or a "
                         f"callable), got {optimizer!r}")
    names = list(x0)
    if not names:
        raise InputError("minimize needs at least one parameter in x0")
    start = np.array([float(x0[k]) for k in names])
    scale = np.where(start != 0, np.abs(start), 1.0)
    bounds = dict(bounds or {})
    unknown = set(bounds) - set(names)
    if unknown:
        raise InputError(f"bounds given for parameters not in x0: {', '.join(sorted(unknown))}")
    sb = []
    for k, s in zip(names, scale, strict=True):
        pair = bounds.get(k, (None, None))
        try:
            lo, hi = (None if b is None else float(b) for b in pair)
        except (TypeError, ValueError):
            lo = hi = np.nan
        if (lo is not None and np.isnan(lo)) or (hi is not None and np.isnan(hi)) or (
                lo is not None and hi is not None and not lo <= hi):
            raise InputError(f"bounds[{k!r}] must be (lo, hi) with numbers lo <= hi or "
                             f"None, got {pair!r}")
        sb.append((None if lo is None else lo / s, None if hi is None else hi / s))
    cons = _constraint_funs(constraints)
    if optimizer is None:
        optimizer = "SLSQP" if cons else "L-BFGS-B"

    def to_x(u: np.ndarray) -> dict:
        return {k: float(v) for k, v in zip(names, u * scale, strict=True)}

    cache: dict = {}
    history: list = []

    def run(u: np.ndarray) -> Evaluation:
        key = u.tobytes()
        if key not in cache:
            cache.clear()  # keep one: scipy asks for fun and jac at the same point
            try:
                ev = evaluate(build, to_x(u), objective, step=step, adjoint=adjoint,
                              **solve_kw)
            except InputError as exc:
                if not history:  # the start: the caller's own values
                    raise
                raise OutsideModelError(to_x(u), exc) from None
            cache[key] = ev
            history.append((to_x(u), ev.value))
        return cache[key]

    scipy_cons = [{"type": kind, "fun": (lambda u, c=c: np.atleast_1d(c(to_x(u))))}
                  for kind, c in cons]
    first = run(start / scale)
    # The objective as the optimiser sees it: divided by its magnitude where that is
    # below 1 (a power in W), so that the optimisers' absolute tolerances mean something.
    # A power falls by decades on the way (1e-7 W to 1e-11 W on the raft): a run that
    # ends far below its scale is restarted there, with the scale of its end value.
    scale_f = [1.0]

    def rescale(value: float) -> bool:
        f = abs(float(value))
        new = f if 0.0 < f < 1.0 else 1.0
        changed = new < 0.1 * scale_f[0]
        scale_f[0] = new
        return changed

    def fun(u):
        ev = run(np.asarray(u, dtype=float))
        fs = scale_f[0]
        return ev.value / fs, np.array([ev.grad[k] for k in names]) * scale / fs

    iterates = [(dict(x0), first.value)]

    def callback(u, *args):
        iterates.append((to_x(np.asarray(u)), run(np.asarray(u, dtype=float)).value))

    kw = {"constraints": scipy_cons} if cons else {}
    opts = dict(options or {})
    budget = opts.get("maxiter")
    u = start / scale
    rescale(first.value)
    for _ in range(_RESTARTS + 1):
        res = optimize.minimize(fun, u, jac=True, method=optimizer, bounds=sb,
                                options=opts, callback=callback, **kw)
        u = np.asarray(res.x, dtype=float)
        if budget is not None:
            budget -= int(getattr(res, "nit", budget))
            opts["maxiter"] = budget
        if (budget is not None and budget <= 0) or not rescale(run(u).value):
            break
    best = run(np.asarray(res.x, dtype=float))
    xbest = to_x(np.asarray(res.x, dtype=float))
    cvals = (np.concatenate([np.atleast_1d(c(xbest)) for kind, c in cons if kind == "ineq"])
             if any(kind == "ineq" for kind, _ in cons) else np.zeros(0))
    return DesignOptimum(
        x=xbest, value=best.value, x0={k: float(x0[k]) for k in names}, value0=first.value,
        history=history, iterates=iterates, result=best.result, result0=first.result,
        constraints=cvals, success=bool(res.success), message=str(res.message), scipy=res,
    )
