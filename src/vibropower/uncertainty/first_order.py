"""First-order (linear) propagation of matrix-entry variances and parameter tolerances.

Every power ``P_f`` at one frequency is a function of the parts' matrices at that
frequency only, so one adjoint solve with unit weight on every line gives, at each
frequency, the kernel ``K_p = dP_f / dM_p(f)`` of every part (the adjoint of
:mod:`vibropower.design.assembly_adjoint` or of a chain): ``dP_f = Re sum_ij K_p,ij
dM_p,ij``.  For a circular complex error of variance ``V = E|dM|^2`` (real and imaginary
parts ``V / 2`` each), independent across entries and frequencies,

    Var P_f = 1/2 sum_p sum_ij |K_p,ij(f)|^2 V_p,ij(f),

and, where a part's entries are correlated (``Substructure.covariance``, ``C_ab = E[dM_a
conj(dM_b)]`` over the row-major flattened entries, ``E[dM dM^T] = 0``), its term is the
quadratic form ``1/2 k^T C conj(k)`` of the flattened kernel ``k`` (``dP = Re z``, ``z =
k^T dM``: ``Var Re z = 1/2 (E|z|^2 + Re E z^2)`` and ``E z^2 = 0``), whose diagonal is
the sum above; the lines stay independent, unless band values or an objective are asked
for with ``lines="correlated"`` (the same error at every line) or ``"bound"`` (the largest
any correlation across lines can give): :func:`frf_band_variance`.

and a model parameter ``x`` of standard deviation ``sigma`` adds ``(sigma Re sum_ij
K_p,ij dM_p,ij/dx)^2`` (independent parameters), ``dM/dx`` from the model's own
:meth:`derivatives`.  See docs/theory.md, "Uncertainty to first order".
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import providers
from ..core.errors import InputError, NumericalWarning, ParameterError, UncertaintyError
from ..design.adjoint import chain_sensitivities, evaluate
from ..design.assembly_adjoint import assembly_sensitivities
from ..design.objectives import MeanPower, Term
from ..design.robust import Tolerance, tolerance
from ..models._derivatives import choose, get_parameter
from ..studies.bands import band_power
from ..systems.assembly import Assembly
from ..systems.assembly_result import AssemblyResult
from ..systems.chain import Chain

__all__ = ["power_std", "power_into_std", "input_power_std", "band_power_std",
           "objective_std", "check_sigma", "Nominal", "nominal", "frf_band_variance",
           "covariance_sqrt", "part_covariance_sqrt", "LINES", "check_lines"]


@dataclass(frozen=True)
class Nominal:
    """An Assembly or a Chain solved once, with its models (:func:`nominal`).

    Given as ``system`` to :func:`power_std`, :func:`power_into_std`,
    :func:`input_power_std` or :func:`band_power_std`, many spreads share this one solve
    (one adjoint each), where the Assembly or Chain itself is solved again by each call.

    Attributes
    ----------
    result : AssemblyResult or Result
        The nominal solve.
    models : tuple
        The parts as given (models or evaluated substructures).
    names : tuple of str
        Their names.
    """

    result: object
    models: tuple
    names: tuple


def nominal(system, **solve_kw) -> Nominal:
    """Solve ``system`` once for the first-order functions (parameter tolerances too).

    Parameters
    ----------
    system : Assembly or Chain
        The system with its models.
    **solve_kw
        For ``Assembly.solve`` or ``Chain.solve``.

    Returns
    -------
    Nominal

    Examples
    --------
    >>> import vibropower as vp
    >>> from vibropower import uncertainty as vu
    >>> a = vp.Assembly(omega=vp.log_sweep(10.0, 400.0, 30))
    >>> _ = a.add(vp.Mass(2.0, name="m")), a.add(vp.Spring(2e4, 0.05, ports=1, name="s"))
    >>> a.join("m.in1", "s.in1"); a.force("m.in1", 5.0)
    >>> tol = {"s.stiffness": 2e3}
    >>> once = vu.nominal(a)
    >>> bool(np.allclose(vu.power_into_std(once, "s", tolerances=tol),
    ...                  vu.power_into_std(a, "s", tolerances=tol)))
    True
    """

    if not isinstance(system, (Assembly, Chain)):
        raise InputError(f"nominal needs an Assembly or a Chain, got {type(system).__name__}")
    return Nominal(*solved_system(system, solve_kw))


@dataclass(frozen=True)
class DofLines:
    """``P_f = sum_d sign_d 1/2 Re(conj(f_d) v_d)`` at every line of an assembly, as an
    objective of unit weight per line (the adjoint's protocol).

    Attributes
    ----------
    dofs : numpy.ndarray
        Global DOF indices.
    signs : numpy.ndarray
        Their signs, ``+1`` or ``-1``.
    """

    dofs: np.ndarray
    signs: np.ndarray

    def weights(self, omega: np.ndarray) -> np.ndarray:
        return np.ones(np.size(omega))

    def spectrum(self, result) -> np.ndarray:
        f, v = result.dof_forces[:, self.dofs], result.dof_velocities[:, self.dofs]
        return 0.5 * np.real(np.conj(f) * v) @ self.signs

    def power_value(self, result) -> float:
        return float(self.spectrum(result).sum())

    def value(self, result) -> float:
        return self.power_value(result)

    def chain_rule(self, power_value: float) -> float:
        return 1.0

    def sources(self, result, idx: np.ndarray):
        aF = np.zeros((idx.size, result.dof_forces.shape[1]), dtype=complex)
        aV = np.zeros_like(aF)
        c = self.signs[None, :] / 4.0
        aF[:, self.dofs] = c * result.dof_velocities[idx][:, self.dofs]
        aV[:, self.dofs] = c * result.dof_forces[idx][:, self.dofs]
        return aF, aV


@dataclass(frozen=True)
class _ChainLines(MeanPower):
    """A chain's :class:`~vibropower.design.MeanPower` target at unit weight per line."""

    def weights(self, omega: np.ndarray) -> np.ndarray:
        return np.ones(np.size(omega))


class _ChainInput(_ChainLines):
    """A chain's input power at unit weight per line, ``P_1 - P_(n+1)``
    (:meth:`vibropower.Result.input_power`: what its end values deliver)."""

    def terms(self, subs) -> list[Term]:
        first, last = subs[0].n_in, subs[-1].n_out
        out = [Term(0, np.arange(first), 1.0)]
        if last:  # a far end with DOFs may be driven
            out.append(Term(len(subs), np.arange(last), -1.0))
        return out


def is_assembly_result(obj) -> bool:
    """Whether ``obj`` is a general assembly's result, read over DOFs (not a chain's,
    though a chain's :class:`~vibropower.Result` is an ``AssemblyResult`` too).

    Parameters
    ----------
    obj : object
        Anything.
    """
    return isinstance(obj, AssemblyResult) and not obj.is_chain  # a chain's is one too


def solved_system(system, solve_kw: dict):
    """``(result, models, names)``: the result, and the parts as given (models) when the
    system itself (an Assembly or a Chain) was given, else None.

    Parameters
    ----------
    system : Assembly, Chain, Nominal, AssemblyResult or Result
        What the first-order functions were given.
    solve_kw : dict
        Keywords for its solve (none for a result or a Nominal).
    """
    if isinstance(system, Nominal):
        if solve_kw:
            raise InputError(f"solve keywords ({', '.join(solve_kw)}) with a Nominal: give "
                             "them to vibropower.uncertainty.nominal")
        return system.result, system.models, system.names
    if solve_kw.get("keep", "all") != "all":
        # the adjoint reads every DOF's force and velocity, which keep="power" drops
        raise InputError(f"keep={solve_kw['keep']!r}: first-order spreads need the forces "
                         "and velocities (keep='all', the default)")
    if isinstance(system, Assembly):
        return system.solve(**solve_kw), system.models, system.names
    if isinstance(system, Chain):
        return (system.solve(**solve_kw), system.models,
                tuple(s.name for s in system.substructures))
    if solve_kw:
        raise InputError(f"solve keywords ({', '.join(solve_kw)}) need an Assembly or a "
                         "Chain to solve, not a result")
    if is_assembly_result(system) or hasattr(system, "substructures"):
        if getattr(system, "kept", "all") != "all":
            raise InputError("a result solved with keep='power': first-order spreads and "
                             "the FRF noise's shift need its forces and velocities "
                             "(solve with keep='all', the default)")
        return system, None, None
    raise InputError("give a solved result (AssemblyResult or Result), an Assembly or a "
                     f"Chain, got {type(system).__name__}")


def objective_lines(result, ref, kind: str):
    """The per-line objective of unit weights for ``ref`` (the adjoint's protocol).

    Parameters
    ----------
    result : AssemblyResult or Result
        A solved assembly or chain.
    ref : int, str or tuple
        As :func:`power_std`.
    kind : {"dof", "into", "interface", "input"}
        What ``ref`` names (:func:`kind_of`).
    """
    if is_assembly_result(result):
        if kind == "interface":
            raise InputError(f"an assembly has no interface numbers, got {ref!r}: give a "
                             "part name or 'name.dof'")
        if kind == "input":
            nodes = [n for n in result.system.nodes
                     if n.force is not None or n.velocity is not None]
            dofs = np.array([d for n in nodes for d in n.dofs], dtype=int)
        elif kind == "into":
            sl = result.part_slice(ref)
            dofs = np.arange(sl.start, sl.stop)
        else:
            dofs = np.array([result.index(ref)])
        return DofLines(dofs, np.ones(dofs.size))
    if kind == "input":
        return _ChainInput(1)
    if kind == "into" and _is_int(ref):
        # substructure k, as res.power_into(k): a MeanPower's number is an interface
        n = len(result.substructures)
        if not 1 <= int(ref) <= n:
            raise InputError(f"substructure number must be in 1..{n}, got {ref}")
        return _ChainLines(result.substructures[int(ref) - 1].name, net=True)
    return _ChainLines(ref, net=kind == "into")


def _is_int(ref) -> bool:
    return isinstance(ref, (int, np.integer)) and not isinstance(ref, bool)


def spectrum(result, ref, kind: str) -> np.ndarray:
    """The nominal ``P_f`` ``(nf,)`` of :func:`objective_lines`'s target, chain or assembly."""
    obj = objective_lines(result, ref, kind)
    if isinstance(obj, DofLines):
        return obj.spectrum(result)
    total = np.zeros(result.omega.size)
    for t in obj.terms(result.substructures):
        F = result.interface_forces[t.interface][:, t.dofs]
        V = result.interface_velocities[t.interface][:, t.dofs]
        total += t.sign * 0.5 * np.real(np.conj(F) * V).sum(axis=1)
    return total


def kind_of(ref) -> str:
    """``"input"``, ``"interface"`` (a chain's interface number ``k``: ``res.power(k)``),
    ``"dof"`` (``"name.dof"``) or ``"into"`` (a part name: ``res.power_into(name)``)."""
    if isinstance(ref, str) and ref == "input":
        return "input"
    if _is_int(ref):
        return "interface"
    return "dof" if isinstance(ref, tuple) or "." in str(ref) else "into"


def parts_of(result) -> tuple:
    """The parts of a solved assembly or chain, in its order.

    Parameters
    ----------
    result : AssemblyResult or Result
        A solved assembly or chain.
    """
    return result.system.parts if is_assembly_result(result) else result.substructures


def _kernels(result, objective, adjoint: str) -> list:
    if is_assembly_result(result):
        return assembly_sensitivities(result, objective, adjoint)[1]
    return chain_sensitivities(result, objective, adjoint)[1]


def check_sigma(sigma, known=None, what: str = "sigma") -> dict[str, Tolerance]:
    """``sigma`` as ``{name: Tolerance}``; a name not in ``known`` is a one-line
    :class:`~vibropower.core.errors.ParameterError` with "did you mean".

    Parameters
    ----------
    sigma : mapping of str to float, tuple or Tolerance, or None
        Per parameter a number (an absolute standard deviation, normal, in the
        parameter's unit) or a short form of :func:`vibropower.design.tolerance`:
        ``("relative", r)``, ``("uniform", a)``, ``("uniform relative", r)``.
    known : sequence of str, optional
        The names allowed.
    what : str
        How to name ``sigma`` in messages.
    """
    if sigma is None:
        return {}
    if not isinstance(sigma, Mapping):
        raise UncertaintyError(f"{what} must be a mapping of parameter names to standard "
                               f"deviations, got {type(sigma).__name__}")
    out = {}
    for k, v in sigma.items():
        if known is not None:
            choose([k], list(known), what)
        out[k] = tolerance(v, f"{what}[{k!r}]")
    return out


def resolve_tolerances(names, models, tolerances) -> list[tuple[int, str, float, Tolerance]]:
    """``[(part index, parameter, nominal value, Tolerance)]`` of ``"part.parameter"`` keys.

    The one reading of a tolerance's key for first order, second order and Monte Carlo:
    the part by name, the parameter among the model's own (``parameter_names``).

    Parameters
    ----------
    names : sequence of str
        The parts' names, in the system's order.
    models : sequence
        The parts as given (models or evaluated substructures).
    tolerances : mapping of str to Tolerance
        Checked (:func:`check_sigma`).

    Returns
    -------
    list of tuple

    Raises
    ------
    ParameterError
        A part the system does not have, or a parameter its model does not have (each
        with "did you mean").
    """
    names = list(names)
    out = []
    for ref, t in tolerances.items():
        part, _, param = ref.partition(".")
        if part not in names:
            close = difflib.get_close_matches(part, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ParameterError(f"tolerances: {ref!r}: no part named {part!r}{hint}; the "
                                 f"parts are {', '.join(map(repr, names))}")
        k = names.index(part)
        m = models[k]
        known = m.parameter_names() if hasattr(m, "parameter_names") else ()
        choose([param], list(known), f"tolerances: part {part!r}")
        out.append((k, param, get_parameter(m, param), t))
    return out


def frf_line_variance(part, kernel: np.ndarray, freq_index) -> np.ndarray:
    """``Var P_f`` ``(nf_k,)`` from one part's FRF noise, its kernel ``dP_f/dM_ij``
    ``(nf_k, n, n)`` on the lines ``freq_index``: ``1/2 sum_ij |K_ij|^2 V_ij``, or with a
    covariance across the entries ``1/2 k^T C conj(k)``, ``k`` the row-major flattened
    kernel.

    Parameters
    ----------
    part : Substructure
        With a ``variance`` (and perhaps a ``covariance``).
    kernel : numpy.ndarray
        ``(nf_k, n, n)``.
    freq_index : array_like of int
        The part's lines the kernel is at.

    Returns
    -------
    numpy.ndarray
        ``(nf_k,)``, W^2 (or the objective's unit squared).
    """
    if part.covariance is None:
        return 0.5 * np.einsum("fij,fij->f", np.abs(kernel) ** 2, part.variance[freq_index])
    k = kernel.reshape(kernel.shape[0], -1)
    c = part.covariance[freq_index]
    return 0.5 * np.einsum("fa,fab,fb->f", k, c, np.conj(k), optimize=True).real


#: How the FRF noise of a part is taken across the lines of a band (or of an objective's
#: sweep): ``"independent"`` (a new error at every line, the default), ``"correlated"``
#: (the same error at every line, scaled to that line's variance or covariance) or
#: ``"bound"`` (the largest standard deviation any correlation across lines can give).
LINES = ("independent", "correlated", "bound")


def check_lines(lines, what: str = "lines") -> str:
    """``lines`` if it is one of :data:`LINES`, else a one-line :class:`UncertaintyError`.

    Parameters
    ----------
    lines : str
        The FRF noise's correlation across lines.
    what : str
        How to name it in the message.
    """
    if not isinstance(lines, str) or lines not in LINES:
        raise UncertaintyError(f"{what} must be one of {', '.join(map(repr, LINES))} (the "
                               f"FRF noise's correlation across lines), got {lines!r}")
    return lines


def covariance_sqrt(covariance: np.ndarray) -> np.ndarray:
    """The Hermitian square root ``S = U sqrt(max(lambda, 0)) U^H`` of ``C`` per line,
    ``(nf, m, m)``: ``S S^H = C``, and ``S = diag(sqrt(V))`` for a diagonal ``C``, so that
    ``dM(f) = S(f) z`` with one ``z`` for every line is the error "the same at every line"
    of ``lines="correlated"`` (an eigenvector factor's arbitrary phases would change from
    line to line).

    Parameters
    ----------
    covariance : numpy.ndarray
        ``(nf, m, m)``, Hermitian positive semi-definite (rounding below zero clipped).

    Returns
    -------
    numpy.ndarray
        ``(nf, m, m)`` complex, Hermitian.
    """
    lam, u = np.linalg.eigh(covariance)
    return np.einsum("fam,fm,fbm->fab", u, np.sqrt(np.maximum(lam, 0.0)), np.conj(u),
                     optimize=True)


def part_covariance_sqrt(part) -> np.ndarray:
    """:func:`covariance_sqrt` of a part's covariance, factored once per part
    (:meth:`Substructure.cached <vibropower.Substructure.cached>`: first order and Monte
    Carlo read the same factor).

    Parameters
    ----------
    part : Substructure
        With a :attr:`~vibropower.Substructure.covariance`.

    Returns
    -------
    numpy.ndarray
        ``(nf, n*n, n*n)`` complex, Hermitian.
    """
    return part.cached("covariance sqrt", lambda: covariance_sqrt(part.covariance))


def frf_band_variance(parts, kernels, L: np.ndarray, lines: str = "independent"
                      ) -> np.ndarray:
    """``Var`` of the values ``L @ P`` ``(nb,)`` from the parts' FRF noise, to first order.

    ``P_f`` changes by ``dP_f = Re sum_p k_p(f)^T dM_p(f)`` (``k_p`` a part's flattened
    kernel); the parts are independent of each other, and across the lines of one part

    - ``"independent"``: ``sum_p sum_f L_bf^2 Var_p P_f`` (:func:`frf_line_variance`);
    - ``"correlated"``: ``dM_p(f) = S_p(f) z_p``, one circular ``z_p`` (``E z z^H = I``)
      for every line, ``S_p`` the Hermitian square root of the part's covariance (or
      ``sqrt(V)`` per entry): ``1/2 sum_p |sum_f L_bf S_p(f)^T k_p(f)|^2``;
    - ``"bound"``: ``sum_p (sum_f L_bf sigma_p,f)^2``, ``sigma_p,f`` the line's standard
      deviation from part ``p``: the largest any correlation across lines can give
      (Minkowski's inequality), reached where the part's power errors at the lines are
      fully correlated.  It is at least each of the other two.

    Parameters
    ----------
    parts : sequence of Substructure
        The solved system's parts (those with a ``variance`` count).
    kernels : sequence of Sensitivity
        ``dP_f/dM`` of the parts (their ``index``, ``kernel`` and ``freq_index``).
    L : numpy.ndarray
        ``(nb, nf)`` weights of the band values (``np.ones((1, nf))`` for a sum).
    lines : {"independent", "correlated", "bound"}

    Returns
    -------
    numpy.ndarray
        ``(nb,)``.
    """
    check_lines(lines)
    var = np.zeros(L.shape[0])
    coherent: dict[int, np.ndarray] = {}
    for s in kernels:
        part = parts[s.index]
        if part.variance is None:
            continue
        Lk = L[:, s.freq_index]
        if lines == "correlated":
            k = s.kernel.reshape(s.kernel.shape[0], -1)
            if part.covariance is None:
                a = np.sqrt(part.variance[s.freq_index].reshape(k.shape)) * k
            else:  # S^T k = conj(S) k for the Hermitian S
                a = np.einsum("fab,fb->fa", np.conj(part_covariance_sqrt(part)[s.freq_index]), k)
            w = Lk @ a
            coherent[s.index] = coherent.get(s.index, 0) + w
            continue
        v = frf_line_variance(part, s.kernel, s.freq_index)
        if lines == "independent":
            var = var + (Lk**2) @ v
        else:
            w = np.abs(Lk) @ np.sqrt(np.maximum(v, 0.0))  # Minkowski: |L|, not L
            coherent[s.index] = coherent.get(s.index, 0) + w
    for w in coherent.values():
        var = var + (0.5 * np.sum(np.abs(w) ** 2, axis=-1) if lines == "correlated"
                     else w**2)
    return var


def _pieces(result, kernels, frf: bool, tolerances, models, names):
    """``(Var P_f from the FRF noise (nf,), [(sigma_x, dP_f/dx (nf,)), ...])``."""
    nf = result.omega.size
    var = np.zeros(nf)
    parts = parts_of(result)
    if frf:
        for s in kernels:
            if parts[s.index].variance is not None:
                var[s.freq_index] += frf_line_variance(parts[s.index], s.kernel,
                                                       s.freq_index)
    lines = []
    if tolerances:
        if models is None:
            raise InputError("tolerances need the models: give the Assembly or the Chain "
                             "(with the solve keywords), not a result")
        keys = [(k, param, t.std(v0))
                for k, param, v0, t in resolve_tolerances(names, models, tolerances)]
        omega = np.asarray(result.omega)
        for p, param, sigma in keys:
            s = kernels[p]
            dm = models[p].derivatives(omega, [param])[param][s.freq_index]
            dp = np.zeros(nf)
            dp[s.freq_index] = np.einsum("fij,fij->f", s.kernel, dm).real
            lines.append((sigma, dp))
    return var, lines


def _variance(result, kernels, frf: bool, tolerances, models, names) -> np.ndarray:
    """``Var P_f`` ``(nf,)`` from the kernels of every part."""
    var, lines = _pieces(result, kernels, frf, tolerances, models, names)
    for sigma, dp in lines:
        var = var + (sigma * dp) ** 2
    return var


def _std(system, ref, kind, tolerances, frf, adjoint, solve_kw) -> np.ndarray:
    result, models, names = solved_system(system, solve_kw)
    tol = check_sigma(tolerances, what="tolerances")
    objective = objective_lines(result, ref, kind)
    kernels = _kernels(result, objective, adjoint)
    return np.sqrt(_variance(result, kernels, frf, tol, models, names))


def band_power_std(system, ref, bands: str = "third-octave", how: str = "mean", *,
                   tolerances=None, frf: bool = True, adjoint: str = "auto",
                   lines: str = "independent", **solve_kw):
    """Octave or third-octave band values of a power and their standard deviations.

    A band value is linear in the spectrum, ``P_b = sum_f L_bf P_f`` (the exact
    piecewise-linear integral of :func:`vibropower.band_power`), so to first order the FRF
    noise, independent across lines (the default), gives ``sum_f L_bf^2 Var_frf P_f`` and
    a parameter, the same at every line, ``(sigma sum_f L_bf dP_f/dx)^2``.  With
    ``lines="correlated"`` each part's FRF error is the same draw at every line (scaled to
    the line's variance): ``1/2 sum_p |sum_f L_bf S_p^T k_p|^2``; ``lines="bound"`` gives
    the largest standard deviation any correlation of the FRF noise across lines can give,
    ``sum_p (sum_f L_bf sigma_p,f)^2`` (:func:`frf_band_variance`).  The parts stay
    independent of each other, and the tolerances are the same at every line whatever
    ``lines`` says.

    Parameters
    ----------
    system, tolerances, frf, adjoint, **solve_kw
        As :func:`power_std`.
    lines : {"independent", "correlated", "bound"}
        The FRF noise's correlation across the lines of a band.
    ref : str or int
        ``"name.dof"`` (``power``), a part name (``power_into``) or ``"input"``; for a
        chain also an interface number ``k`` (``res.power(k)``, ``P_k``).
    bands : {"third-octave", "octave"}
    how : {"mean", "integral"}
        As :func:`vibropower.band_power` (bands wholly inside the sweep).

    Returns
    -------
    bands : vibropower.studies.bands.BandPower
        The nominal band values (W, or W Hz for ``"integral"``), ``std`` and ``lines``
        set (so that
        :func:`~vibropower.studies.bands.bands_csv_writer` writes ``_std`` columns and
        ``bands.interval()`` gives the confidence interval).
    std : numpy.ndarray
        ``(nb,)``, their standard deviations, same unit.
    """
    import warnings

    check_lines(lines)
    result, models, names = solved_system(system, solve_kw)
    tol = check_sigma(tolerances, what="tolerances")
    kind = kind_of(ref)
    objective = objective_lines(result, ref, kind)
    kernels = _kernels(result, objective, adjoint)
    _, params = _pieces(result, kernels, False, tol, models, names)
    nominal = spectrum(result, ref, kind)
    omega = np.asarray(result.omega)
    bp = band_power(omega, nominal, bands, how)
    with warnings.catch_warnings():  # the same sweep: any sparse-band note was given above
        warnings.simplefilter("ignore", NumericalWarning)
        L = band_power(omega, np.eye(omega.size), bands, how).values  # (nb, nf)
    vb = frf_band_variance(parts_of(result), kernels, L, lines) if frf else np.zeros(L.shape[0])
    for sigma, dp in params:
        vb = vb + (sigma * (L @ dp)) ** 2
    std = np.sqrt(vb)
    return dataclasses.replace(bp, std=std, lines=lines), std


def power_std(system, ref, *, tolerances=None, frf: bool = True, adjoint: str = "auto",
              **solve_kw) -> np.ndarray:
    """Standard deviation of ``res.power(ref)``, W, ``(nf,)``, to first order.

    Parameters
    ----------
    system : AssemblyResult, Result, Assembly, Chain or Nominal
        A solved result (the parts' matrix variances only), the system to solve with
        ``solve_kw`` (then ``tolerances`` may be given too), or the system solved once
        with its models (:func:`nominal`: many spreads, one solve).
    ref : str or tuple of str
        For an assembly the DOF, ``"name.dof"`` (:meth:`AssemblyResult.power`); for a
        chain a :class:`~vibropower.design.MeanPower` target (interface number,
        substructure name or DOF).
    tolerances : mapping of str to float, optional
        ``{"part.parameter": sigma}``: absolute standard deviations of model parameters
        (named as the model's ``parameter_names()``, e.g. ``"mount.stiffness"``),
        independent of each other and of the FRF noise.
    frf : bool
        Include the parts' matrix variances (:attr:`Substructure.variance`).
    adjoint : str
        The adjoint solver, as :func:`vibropower.design.gradient` takes it.
    **solve_kw
        For ``Assembly.solve`` or ``Chain.solve``.

    Returns
    -------
    numpy.ndarray
        ``(nf,)``, W.
    """
    return _std(system, ref, "dof", tolerances, frf, adjoint, solve_kw)


def power_into_std(system, name, *, tolerances=None, frf: bool = True,
                   adjoint: str = "auto", **solve_kw) -> np.ndarray:
    """Standard deviation of ``res.power_into(name)`` (net power into a part), W, ``(nf,)``.

    Parameters
    ----------
    system, tolerances, frf, adjoint, **solve_kw
        As :func:`power_std`.
    name : str or int
        The part (for a chain, the substructure: its net absorbed power); for a chain
        also the substructure's number ``k``, ``1 .. n``, as ``res.power_into(k)`` (``P_k
        - P_(k+1)``, not the interface power ``P_k`` of :func:`power_std`).

    Returns
    -------
    numpy.ndarray
        ``(nf,)``, W.
    """
    return _std(system, name, "into", tolerances, frf, adjoint, solve_kw)


def input_power_std(system, *, tolerances=None, frf: bool = True, adjoint: str = "auto",
                    **solve_kw) -> np.ndarray:
    """Standard deviation of ``res.input_power()``, W, ``(nf,)``.

    Parameters
    ----------
    system, tolerances, frf, adjoint, **solve_kw
        As :func:`power_std`.

    Returns
    -------
    numpy.ndarray
        ``(nf,)``, W.
    """
    return _std(system, None, "input", tolerances, frf, adjoint, solve_kw)


def objective_std(build, x, objective, sigma=None, *, frf: bool = True,
                  lines: str = "independent", **solve_kw) -> tuple[float, float]:
    """A design objective and its standard deviation under parameter tolerances.

    ``Var J = sum_x (dJ/dx sigma_x)^2 + 1/2 sum_p sum_f,ij |dJ/dM_p,ij(f)|^2 V_p,ij(f)``:
    the gradient of :func:`vibropower.design.gradient` (the models' analytic derivatives
    where the build says which fields a parameter moves) and, with ``frf``, the measured
    parts' variances (or covariances across their entries), the lines independent; or,
    with ``lines="correlated"`` or ``"bound"``, as :func:`band_power_std` takes them
    (the objective's lines as one band of unit weights: its own weights are in the
    kernels).

    Parameters
    ----------
    build : callable
        ``build(x)`` returning a Chain or an Assembly, as :func:`~vibropower.design.gradient`.
    x : mapping of str to float
        The nominal parameters.
    objective : vibropower.design.MeanPower or compatible
    sigma : mapping of str to float, optional
        Absolute standard deviations of (some of) the parameters of ``x``, independent.
    frf : bool
        Add the parts' matrix variances.
    lines : {"independent", "correlated", "bound"}
        The FRF noise's correlation across the lines, as :func:`band_power_std`.
    **solve_kw
        Passed to the gradient (``step``, ``adjoint``) and the solve.

    Returns
    -------
    value : float
        The objective at ``x``.
    std : float
        Its first-order standard deviation, in the objective's unit (W or dB).
    """

    check_lines(lines)
    sig = check_sigma(sigma, list(x))
    ev = evaluate(build, x, objective, **solve_kw)
    var = sum((ev.grad[k] * s.std(x[k])) ** 2 for k, s in sig.items())
    result: Any = ev.result  # a chain's or an assembly's result
    parts = parts_of(result)
    if frf and any(p.variance is not None for p in parts):
        adjoint = solve_kw.get("adjoint", "auto")
        ones = np.ones((1, np.size(result.omega)))
        var += float(frf_band_variance(parts, _kernels(result, objective, adjoint),
                                       ones, lines)[0])
    return ev.value, float(np.sqrt(var))


# fills the slots of vibropower.core.providers (the results' power_std and kin)
providers.power_std.provide(power_std)
providers.power_into_std.provide(power_into_std)
providers.input_power_std.provide(input_power_std)
