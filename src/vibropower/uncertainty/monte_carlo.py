"""Monte Carlo: the reference for first order, and for what it misses (large spreads)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import InputError, NumericalWarning, UncertaintyError
from ..core.substructure import Substructure
from ..models.parameters import with_parameter
from ..systems.assembly import Assembly
from ..systems.assembly_result import AssemblyResult
from ..systems.chain import Chain
from .first_order import (
    check_sigma,
    kind_of,
    part_covariance_sqrt,
    resolve_tolerances,
    spectrum,
)

__all__ = ["MonteCarlo", "monte_carlo"]


@dataclass(frozen=True)
class MonteCarlo:
    """The draws of :func:`monte_carlo`.

    Attributes
    ----------
    omega : numpy.ndarray
        ``(nf,)``, rad/s.
    powers : dict of str to numpy.ndarray
        Per reference asked for, ``(samples, nf)`` W: ``power(ref)`` for ``"name.dof"``,
        ``power_into(name)`` for a part name, ``input_power()`` for ``"input"``.
    values : numpy.ndarray or None
        ``(samples,)``: the objective per draw, when one was given.
    """

    omega: np.ndarray
    powers: dict = field(default_factory=dict)
    values: np.ndarray | None = None

    def std(self, ref: str) -> np.ndarray:
        """Sample standard deviation of a power over the draws, W, ``(nf,)``.

        Parameters
        ----------
        ref : str
            One of the references of :attr:`powers`.
        """
        return self.powers[ref].std(axis=0, ddof=1)

    def mean(self, ref: str) -> np.ndarray:
        """Sample mean of a power over the draws, W, ``(nf,)``.

        Parameters
        ----------
        ref : str
            One of the references of :attr:`powers`.
        """
        return self.powers[ref].mean(axis=0)


def covariance_factor(covariance: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^H = C`` per line, ``(nf, m, m)``, from the eigenvalues of the
    Hermitian ``C``: ``U sqrt(max(lambda, 0))``, so that a singular ``C`` (fewer sets than
    entries, an error shared by every entry) has one too, where a Cholesky factor fails.

    Parameters
    ----------
    covariance : numpy.ndarray
        ``(nf, m, m)``, Hermitian positive semi-definite (rounding below zero is clipped).

    Returns
    -------
    numpy.ndarray
        ``(nf, m, m)`` complex.
    """
    lam, u = np.linalg.eigh(covariance)
    return u * np.sqrt(np.maximum(lam, 0.0))[:, None, :]


def _noisy(sub: Substructure, rng: np.random.Generator,
           lines: str = "independent") -> Substructure:
    """``sub`` with a circular complex normal error of its variance (or covariance across
    its entries) added: ``sqrt(V/2) (N1 + j N2)`` per entry, or ``L (N1 + j N2) / sqrt(2)``
    over the flattened entries with ``L L^H = C`` (then ``E[dM dM^H] = C``, ``E[dM dM^T] =
    0``).  With ``lines="correlated"`` one draw ``z`` serves every line: ``sqrt(V) z`` per
    entry, or ``S z`` with ``S`` the Hermitian square root of ``C`` at each line."""
    assert sub.variance is not None
    shape = sub.variance.shape
    if lines == "correlated":
        m = shape[1] * shape[2]
        z = (rng.standard_normal(m) + 1j * rng.standard_normal(m)) / np.sqrt(2.0)
        if sub.covariance is None:
            d = np.sqrt(sub.variance) * z.reshape(shape[1:])[None]
        else:
            d = np.einsum("fab,b->fa", part_covariance_sqrt(sub), z).reshape(shape)
    elif sub.covariance is None:
        s = np.sqrt(sub.variance / 2.0)
        d = s * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
    else:
        cov = sub.covariance  # the parts are drawn many times: factor each once
        factor = sub.cached("covariance factor", lambda: covariance_factor(cov))
        flat = (shape[0], shape[1] * shape[2])
        z = (rng.standard_normal(flat) + 1j * rng.standard_normal(flat)) / np.sqrt(2.0)
        d = np.einsum("fab,fb->fa", factor, z).reshape(shape)
    return Substructure(sub.omega, sub.form, sub.matrix + d, sub.n_in, sub.n_out, sub.name,
                        dofs=sub.dofs)


def read_power(result, ref) -> np.ndarray:
    """The power ``ref`` names, from a solved assembly or chain, W, ``(nf,)``.

    Parameters
    ----------
    result : AssemblyResult or Result
        A solved assembly or chain.
    ref : str or int
        ``"input"``, a part name (the net power into it), ``"name.dof"``; for a chain
        also an interface number.
    """
    if ref == "input":
        return result.input_power()
    if isinstance(result, AssemblyResult) and not result.is_chain:
        if not isinstance(ref, str):  # interfaces are numbered on a chain only
            raise InputError(f"refs: an assembly's powers are named ('part', 'part.dof' or "
                             f"'input'), got {ref!r}")
        return result.power(ref) if "." in ref else result.power_into(ref)
    return spectrum(result, ref, kind_of(ref))


def monte_carlo(
    system,
    samples: int = 1000,
    *,
    seed: int | None = None,
    refs: Sequence[str] = (),
    tolerances: Mapping[str, float] | None = None,
    frf: bool = True,
    x: Mapping[str, float] | None = None,
    sigma: Mapping[str, float] | None = None,
    objective=None,
    client=None,
    lines: str = "independent",
    **solve_kw,
) -> MonteCarlo:
    """Draw the uncertain inputs ``samples`` times, solve each draw, keep the powers.

    Every draw adds to each part that has a :attr:`~vibropower.Substructure.variance` a
    circular complex normal error of that variance, correlated across the part's entries
    where it has a :attr:`~vibropower.Substructure.covariance` (``frf``; ``L z`` with ``L
    L^H = C`` per line from ``C``'s eigenvalues, singular ``C`` too), and to each parameter a
    normal deviate of its standard deviation: model fields by ``tolerances`` for an
    Assembly or a Chain, design parameters by ``sigma`` for a ``build`` (then ``x`` is
    the nominal point).  One draw at a time (each a full solve); no loop over frequency.
    The draws' audit warnings (:class:`~vibropower.NumericalWarning`) are not shown: a
    noisy draw of a lightly damped part is often non-passive at some lines.

    The same seed gives the same draws.  With a ``client``, draw ``i`` takes its random
    numbers from its own stream, ``numpy.random.SeedSequence(seed).spawn(samples)[i]``,
    so that they do not depend on how the draws are batched over the workers (they are
    then not the serial run's draws, which share one stream: the same distribution).

    Parameters
    ----------
    system : Assembly, Chain or callable
        What to draw; a callable is ``build(x)`` returning a Chain or an Assembly.
    samples : int
        Number of draws, >= 1.
    seed : int, optional
        For :func:`numpy.random.default_rng`: the same seed gives the same draws.
    refs : sequence of str
        Powers to keep: ``"name.dof"``, a part name (net power into it), ``"input"``.
    tolerances : mapping of str to float, optional
        ``{"part.parameter": sigma}``, as :func:`~vibropower.uncertainty.power_std`.
    frf : bool
        Draw the parts' matrix errors.
    x : mapping of str to float, optional
        The nominal parameters of a ``build``.
    sigma : mapping of str to float, optional
        Their absolute standard deviations.
    objective : MeanPower or compatible, optional
        Also keep ``objective.value(result)`` per draw.
    client : dask.distributed.Client, optional
        Solve the draws on its workers, in batches (``vibropower[dask]``), as
        :func:`vibropower.studies.variants.sweep` does.
    lines : {"independent", "correlated"}
        The FRF errors independent across lines (a new draw at each), or the same draw
        at every line of the sweep scaled to the line's variance (``sqrt(V) z``, or ``S
        z`` with ``S`` the Hermitian square root of the covariance): the reference for
        :func:`~vibropower.uncertainty.band_power_std`'s ``lines="correlated"``.
    **solve_kw
        For ``solve`` (a chain's boundary values, ``method``, ...).

    Returns
    -------
    MonteCarlo
    """

    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise UncertaintyError(f"samples must be an integer >= 1, got {samples!r}")
    if not isinstance(lines, str) or lines not in ("independent", "correlated"):
        raise UncertaintyError("monte_carlo: lines must be 'independent' or 'correlated' "
                               f"(a bound is not a distribution to draw), got {lines!r}")
    make: Callable[[np.random.Generator], object]
    if callable(system) and not isinstance(system, (Assembly, Chain)):
        if x is None:
            raise InputError("monte_carlo(build, ...) needs the nominal parameters x")
        sig = check_sigma(sigma, list(x))
        if tolerances:
            raise InputError("tolerances name model fields of an Assembly or a Chain; for "
                             "a build give sigma on its parameters")
        build = system

        def make(rng):
            xs = dict(x)
            for k, s in sig.items():
                xs[k] = float(s.draw(x[k], rng))
            return _with_frf_noise(build(xs), rng, frf, lines)
    elif isinstance(system, (Assembly, Chain)):
        if sigma:
            raise InputError("sigma names a build's parameters; for an Assembly or a Chain "
                             "give tolerances on its parts' fields, 'part.parameter'")
        tol = check_sigma(tolerances, what="tolerances")
        names = system.names if isinstance(system, Assembly) else \
            tuple(s.name for s in system.substructures)
        models = system.models
        draws = resolve_tolerances(names, models, tol)

        def make(rng):
            new = list(models)
            for k, param, v0, s in draws:
                new[k] = with_parameter(new[k], param, float(s.draw(v0, rng)))
            if isinstance(system, Assembly):
                return _with_frf_noise(system.replaced(dict(zip(names, new, strict=True))),
                                       rng, frf, lines)
            return _with_frf_noise(Chain(new, omega=system.omega), rng, frf, lines)
    else:
        raise InputError("monte_carlo draws an Assembly, a Chain or a build(x), got "
                         f"{type(system).__name__}")
    refs = list(refs)
    if client is None:  # one stream for every draw
        one = np.random.default_rng(seed)
        batches = [_draws(make, [one] * int(samples), refs, objective, solve_kw)]
    else:
        streams = np.random.SeedSequence(seed).spawn(int(samples))
        # a few batches per worker: each task pays its scheduling once for many solves
        size = max(1, -(-len(streams) // (4 * max(1, len(client.nthreads())))))
        futures = [client.submit(_draws, make, streams[i:i + size], refs, objective,
                                 solve_kw, pure=False)
                   for i in range(0, len(streams), size)]
        batches = client.gather(futures)
    omega = batches[0][0]
    powers = {r: np.concatenate([b[1][r] for b in batches]) for r in refs}
    values = np.concatenate([b[2] for b in batches]) if objective is not None else None
    return MonteCarlo(np.asarray(omega), powers, values)


def _draws(make, streams, refs, objective, solve_kw):
    """One draw per item of ``streams`` (a ``SeedSequence`` of its own, or one shared
    ``Generator``): ``(omega, {ref: (k, nf)}, values (k,))``, one solve per draw (a task
    of :func:`monte_carlo`'s client too)."""
    powers: dict[str, list] = {r: [] for r in refs}
    values = []
    omega = None
    for stream in streams:
        with warnings.catch_warnings():
            # a draw is perturbed on purpose: a lightly damped measured part drawn
            # non-passive at a line is what the noise does, not a finding on the model
            warnings.simplefilter("ignore", NumericalWarning)
            res = make(np.random.default_rng(stream)).solve(**solve_kw)
        omega = res.omega
        for r in refs:
            powers[r].append(read_power(res, r))
        if objective is not None:
            values.append(objective.value(res))
    return omega, {r: np.array(v) for r, v in powers.items()}, np.array(values)


def _with_frf_noise(system, rng: np.random.Generator, frf: bool,
                    lines: str = "independent"):
    """The system with every measured part (a Substructure with a variance) redrawn."""

    if not frf:
        return system
    if isinstance(system, Assembly):
        new = {n: _noisy(m, rng, lines) for n, m in zip(system.names, system.models, strict=True)
               if isinstance(m, Substructure) and m.variance is not None}
        return system.replaced(new) if new else system
    assert isinstance(system, Chain)
    if not any(s.variance is not None for s in system.substructures):
        return system
    return Chain([_noisy(s, rng, lines) if s.variance is not None else s
                  for s in system.substructures])
