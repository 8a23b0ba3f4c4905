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
is linear in the lines, so its slope and Hessian are the band values of theirs.

The FRF noise of a measured part moves the mean too, at second order: for circular noise
``E P - P = sum_ij V_ij (dx/dM_ij)^H Q (dx/dM_ij)`` (``P = x^H Q x``, ``x`` holomorphic in
the entries), which :func:`frf_mean_shift` gets from ``n`` right-hand sides of the solved
system per noisy part of ``n`` equations, and :func:`second_order` adds to the mean; the
noise's variance stays first order.  See docs/uncertainty.md, "Second order".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError, UncertaintyError
from ..design.adjoint import node_monolithic, path_monolithic
from ..models.parameters import with_parameter
from ..studies.bands import band_power
from ..systems.assembly import Assembly
from ..systems.chain import Chain
from ..systems.system import interface_dofs
from .first_order import (
    DofLines,
    band_power_std,
    check_lines,
    check_sigma,
    input_power_std,
    is_assembly_result,
    kind_of,
    objective_lines,
    parts_of,
    power_into_std,
    power_std,
    resolve_tolerances,
    solved_system,
)
from .monte_carlo import read_power

__all__ = ["SecondOrder", "second_order", "frf_mean_shift"]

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
    frf_shift : numpy.ndarray or None
        ``(n,)``: the part of ``mean - nominal`` that the parts' FRF noise gives
        (:func:`frf_mean_shift`), included in ``mean``; None without a measured part (or
        with ``frf=False``).
    """

    nominal: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    std1: np.ndarray
    hessian: np.ndarray
    parameters: tuple
    bands: object = None
    frf_shift: np.ndarray | None = None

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

    names = system.names if isinstance(system, Assembly) else \
        tuple(s.name for s in system.substructures)
    return resolve_tolerances(names, system.models, tol)


def _has_variance(system) -> bool:
    """Whether a part of the Assembly or Chain is measured (carries a matrix variance)."""
    return any(getattr(m, "variance", None) is not None for m in system.models)


def _moved(system, params: list, moves: Mapping[int, float]):
    """The system with parameter ``i`` of ``params`` moved by ``moves[i]``."""

    models = list(system.models)
    for i, d in moves.items():
        k, name, v0, _ = params[i]
        models[k] = with_parameter(models[k], name, v0 + d)
    if isinstance(system, Assembly):
        return system.replaced(dict(zip(system.names, models, strict=True)))
    return Chain(models, omega=system.omega)


def second_order(system, ref, *, tolerances=None, bands: str | None = None,
                 how: str = "mean", step: float | None = None, frf: bool = True,
                 adjoint: str = "auto", lines: str = "independent",
                 **solve_kw) -> SecondOrder:
    """Mean and standard deviation of a power under parameter tolerances and FRF noise,
    to second order.

    The FRF noise of the measured parts (their :attr:`~vibropower.Substructure.variance`)
    adds its own mean shift (:func:`frf_mean_shift`, ``frf_shift``) to the tolerances'
    ``1/2 tr(H S)``; its variance stays first order.

    Parameters
    ----------
    system : Assembly or Chain
        The system (its models carry the toleranced parameters), solved with ``solve_kw``.
    ref : str or int
        ``"name.dof"``, a part name, ``"input"`` (as :func:`monte_carlo` reads it); for a
        chain also an interface number.
    tolerances : mapping of str to tolerance, optional
        ``{"part.parameter": tolerance}`` as :func:`power_std` takes them (a few: the
        Hessian costs ``2 p^2`` solves).  None or empty: the FRF noise alone (a part with
        a variance needed).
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
        Include the parts' matrix variances: their first-order variance and their
        second-order mean shift.
    adjoint : str
        For the first-order part, as :func:`power_std`.
    lines : {"independent", "correlated", "bound"}
        With ``bands``: the FRF noise's correlation across a band's lines in its (first
        order) variance, as :func:`band_power_std`; the mean shift does not depend on it
        (a band's mean is the sum of its lines').  Without ``bands`` only the default.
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
    >>> Y = a.system().parts[1].matrix                   # the spring, measured at 20 dB
    >>> b = a.replaced({"s": vp.Substructure.from_mobility(a.omega, Y, 1, name="s",
    ...                                                    variance=np.abs(Y) ** 2 / 100)})
    >>> noisy = vu.second_order(b, "s")
    >>> bool(np.all(noisy.mean == noisy.nominal + noisy.frf_shift)), noisy.hessian.shape
    (True, (40, 0, 0))
    """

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
    check_lines(lines)
    if bands is None and lines != "independent":
        raise UncertaintyError(f"second_order: lines={lines!r} is a band's correlation "
                               "across its lines: give bands= too")
    tol = check_sigma(tolerances, what="tolerances")
    noisy = frf and _has_variance(system)
    if not tol and not noisy:
        raise UncertaintyError("second_order needs tolerances (at least one parameter) or "
                               "a measured part (a Substructure with a variance, frf=True)")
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
        p = read_power(res, ref) if isinstance(ref, str) else res.power(ref)
        if bands is None:
            return np.asarray(p, dtype=float)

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
    g = np.stack([(plus[i] - minus[i]) / (2.0 * h[i]) for i in range(n_p)], axis=-1) \
        if n_p else np.zeros((p0.size, 0))

    def first(tol_i, frf_i):
        kw = {"tolerances": tol_i, "frf": frf_i, "adjoint": adjoint, **solve_kw}
        if bands is not None:
            return band_power_std(system, ref, bands, how, lines=lines, **kw)
        if ref == "input":
            return None, input_power_std(system, **kw)
        if isinstance(ref, str) and kind_of(ref_s) == "into":
            return None, power_into_std(system, ref, **kw)
        return None, power_std(system, ref, **kw)

    # first order as the library gives it (adjoint gradient, FRF noise): unchanged
    bp, std1 = first(tol or None, frf)
    # the FRF noise's variance to first order, beside the quadratic in the tolerances;
    # its mean shift to second order (independent of the tolerances: no cross term)
    var_frf = first(None, True)[1] ** 2 if noisy else 0.0
    frf_shift = frf_mean_shift(system, ref, bands, how, **solve_kw) if noisy else None
    S = sig**2
    HS = H * S[None, None, :]                       # H S, S diagonal
    shift = 0.5 * np.einsum("nii->n", HS)
    if frf_shift is not None:
        shift = shift + frf_shift
    var = (var_frf + np.einsum("ni,i->n", g**2, S) + 0.5 * np.einsum("nij,nji->n", HS, HS)
           + 0.25 * np.einsum("i,ni->n", kurt * S**2, np.einsum("nii->ni", H) ** 2))
    std = np.sqrt(np.maximum(var, 0.0))
    if bp is not None:
        import dataclasses

        bp = dataclasses.replace(bp, std=std, lines=lines)
    return SecondOrder(p0, p0 + shift, std, np.asarray(std1), H,
                       tuple(tol), bp, frf_shift)


# -- the mean shift of the FRF noise --------------------------------------------------------
#: Bound on the batched monolithic systems of one block of lines, bytes: the lines are
#: solved in batched blocks, more than one only where the whole sweep would not fit.
_BLOCK_BYTES = 2**28


def frf_mean_shift(system, ref, bands: str | None = None, how: str = "mean",
                   **solve_kw) -> np.ndarray:
    """The mean shift a power takes from the parts' FRF noise, to second order.

    A power is a Hermitian form of the solved state, ``P = x^H Q x``, and the state is
    holomorphic in a part's matrix entries ``M_ij``.  For circular noise (``E dM = 0``,
    ``E dM^2 = 0``, ``E|dM_ij|^2 = V_ij``, independent across entries) the second-order
    term of the state has no mean and ``E P(M + dM) = P + sum_ij V_ij (dx/dM_ij)^H Q
    (dx/dM_ij)``: the Laplacian of ``P`` in each entry's real and imaginary parts times
    ``V_ij / 4``.  The part enters the monolithic system ``A x = b`` (that of the
    adjoint: :func:`~vibropower.design.assembly_adjoint.assembly_system`,
    :func:`~vibropower.design.adjoint.path_monolithic`) as rows ``y_row - M y_s = 0``, so
    ``dx/dM_ij = y_s,j A^-1 e_row(i)`` and

        E P - P = sum_i (sum_j V_ij |y_s,j|^2) g_i^H Q g_i,    g_i = A^-1 e_row(i):

    one batched solve with ``n`` right-hand sides per noisy part of ``n`` equations, at
    every line at once, however many entries it has.  Where a part's entries are
    correlated (its :attr:`~vibropower.Substructure.covariance`, ``C_ab = E[dM_a
    conj(dM_b)]``), ``E P - P = sum_ab C_ab (dx/dM_b)^H Q (dx/dM_a) = sum_ijkl C_ij,kl
    y_s,j conj(y_s,l) g_k^H Q g_i``, from the same solve.  A band value is linear in its lines:
    its shift is the band value of theirs (same sign across a band: the shifts add up
    where the spreads add in quadrature).

    Parameters
    ----------
    system : Assembly, Chain, AssemblyResult, Result or Nominal
        The system (solved with ``solve_kw``) or a solved result; its parts with a
        :attr:`~vibropower.Substructure.variance` are the noisy ones.
    ref : str or int
        ``"name.dof"``, a part name (the net power into it), ``"input"``; for a chain also
        an interface number (``res.power(k)``).
    bands : {"third-octave", "octave"}, optional
        Band values (``vibropower.band_power``) instead of lines.
    how : {"mean", "integral"}
        With ``bands``.
    **solve_kw
        For ``solve``.

    Returns
    -------
    numpy.ndarray
        ``(nf,)`` W per line, or ``(nb,)`` per band: ``E P - P``; zeros without a noisy
        part.

    Examples
    --------
    A grounded spring measured with noise ``V`` under a mass on a damper, driven by
    ``F``: the damper's mean power rises by ``V c |F|^2 / (2 |1 + Z Y|^4)`` (``Z = c + j
    omega m``, ``Y`` the spring's mobility) and the spring's falls by as much.

    >>> import numpy as np
    >>> import vibropower as vp
    >>> from vibropower import uncertainty as vu
    >>> w = vp.log_sweep(10.0, 400.0, 30)
    >>> Y = (1j * w / (2e4 * (1 + 0.05j)))[:, None, None]
    >>> V = np.abs(Y) ** 2 / 100                       # 20 dB SNR
    >>> a = vp.Assembly(omega=w)
    >>> _ = a.add(vp.Mass(2.0, name="m")), a.add(vp.Damper(8.0, ports=1, name="c"))
    >>> _ = a.add(vp.Substructure.from_mobility(w, Y, 1, name="s", variance=V))
    >>> a.join("m.in1", "c.in1", "s.in1"); a.force("m.in1", 5.0)
    >>> exact = V[:, 0, 0] * 8.0 * 25.0 / (2 * np.abs(1 + (8.0 + 2j * w) * Y[:, 0, 0]) ** 4)
    >>> bool(np.allclose(vu.frf_mean_shift(a, "c"), exact, rtol=1e-9))
    True
    >>> bool(np.allclose(vu.frf_mean_shift(a, "s"), -exact, rtol=1e-9))
    True
    """

    result, _, _ = solved_system(system, solve_kw)
    objective = objective_lines(result, ref, kind_of(ref))
    shift = _line_shift(result, objective)
    if bands is None:
        return shift
    return band_power(np.asarray(result.omega), shift, bands, how).values


def _line_shift(result, objective) -> np.ndarray:
    """``E P_f - P_f`` ``(nf,)`` of ``objective``'s power under every noisy part's noise."""

    parts = parts_of(result)
    noisy = [k for k, p in enumerate(parts) if p.variance is not None]
    nf = np.size(result.omega)
    shift = np.zeros(nf)
    if not noisy:
        return shift
    assembly = is_assembly_result(result)
    n_x = sum(s.n_terminals for s in parts)  # the node unknowns: one per DOF
    per = max(1, _BLOCK_BYTES // (16 * n_x * n_x))
    for start in range(0, nf, per):  # one block for any sweep that fits in memory
        idx = np.arange(start, min(nf, start + per))
        if assembly:  # the direct system in node unknowns, its rows the parts' own
            path = result.system.frequency_slice(idx)
            ms, unknowns = node_monolithic(path, result.dof_forces[idx], result.dof_velocities[idx])
        else:
            ms, path, unknowns = path_monolithic(result, idx)
        x = ms.x
        blocks = [b for b in ms.blocks if b[0] in noisy]
        rows = np.concatenate([b[1] for b in blocks])
        E = np.zeros((idx.size, n_x, rows.size), dtype=complex)
        E[:, rows, np.arange(rows.size)] = 1.0
        Gn = _equilibrated_solve(ms.A, E)  # A^-1 e_row(i), in the node unknowns
        if assembly:
            G, off = _dof_layout(unknowns, Gn), None
        else:
            G, off = _interface_layout(path, unknowns, Gn)
        q = _quadratic(result, objective, G, off)        # g_i^H Q g_i, (nb, m)
        c = 0
        for k, r, cols, _ in blocks:
            cov = parts[k].covariance
            if cov is None:
                u2 = np.abs(x[:, cols]) ** 2                 # |y_s,j|^2
                w = np.einsum("fij,fj->fi", parts[k].variance[idx], u2)
                shift[idx] += np.einsum("fi,fi->f", w, q[:, c:c + r.size])
            else:
                # sum_ab C_ab (dx/dM_b)^H Q (dx/dM_a), a = (i, j), b = (k, l):
                # C_ij,kl y_j conj(y_l) g_k^H Q g_i
                n, y = r.size, x[:, cols]
                g = _quadratic_cross(result, objective, G, off, slice(c, c + n))
                c4 = cov[idx].reshape(idx.size, n, y.shape[1], n, y.shape[1])
                shift[idx] += np.einsum("fijkl,fj,fl,fki->f", c4, y, np.conj(y), g,
                                        optimize=True).real
            c += r.size
    return shift


def _dof_layout(unknowns, G: np.ndarray) -> np.ndarray:
    """States ``G`` ``(nb, N, m)`` in node unknowns as ``[f, v]`` at every DOF,
    ``(nb, 2N, m)`` (their homogeneous map: a state of a unit source in a part's row)."""
    nb, N, m = G.shape
    flat = np.moveaxis(G, 2, 1).reshape(nb * m, N)
    f, v = (np.moveaxis(a.reshape(nb, m, N), 1, 2)
            for a in unknowns.values(flat, homogeneous=True))
    return np.concatenate([f, v], axis=1)


def _interface_layout(path, unknowns, G: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """States ``G`` ``(nb, N, m)`` of a chain's path system in node unknowns
    (:func:`~vibropower.design.adjoint.path_monolithic`) in the chain's interface layout
    ``[F_1, V_1, ..., F_n+1, V_n+1]``, and the first column of each interface."""
    fv = _dof_layout(unknowns, G)
    N = path.n_dofs
    f, v = fv[:, :N], fv[:, N:]
    ifs = interface_dofs(path)
    off = [0]
    for dofs, _ in ifs:
        off.append(off[-1] + 2 * dofs.size)
    out = np.empty((G.shape[0], off[-1], G.shape[2]), dtype=complex)
    for k, (dofs, sign) in enumerate(ifs):
        r = dofs.size
        out[:, off[k]:off[k] + r] = sign * f[:, dofs]
        out[:, off[k] + r:off[k + 1]] = v[:, dofs]
    return out, off


def _equilibrated_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``X`` with ``A X = B``, batched, equilibrated as the forward solve is (rows, then
    columns, to unit max-norm: ``A' = Dr A Dc``, ``A' (Dc^-1 X) = Dr B``)."""
    tiny = np.finfo(float).tiny
    mag = np.abs(A)
    dr = 1.0 / np.maximum(mag.max(axis=2), tiny)
    dc = 1.0 / np.maximum((mag * dr[:, :, None]).max(axis=1), tiny)
    As = A * (dr[:, :, None] * dc[:, None, :])
    return dc[:, :, None] * np.linalg.solve(As, dr[:, :, None] * B)


def _quadratic(result, objective, G: np.ndarray, offsets) -> np.ndarray:
    """``g^H Q g`` ``(nb, m)`` of the power ``x^H Q x`` that ``objective`` reads, for the
    ``m`` states ``G`` ``(nb, n_x, m)`` in the monolithic layout: an assembly's ``[f,
    v]``, a chain's ``[F_1, V_1, ..., F_n+1, V_n+1]`` (interface ``k`` from
    ``offsets[k]``)."""

    if isinstance(objective, DofLines):
        N = G.shape[1] // 2
        f, v = G[:, objective.dofs, :], G[:, N + objective.dofs, :]
        return np.einsum("fdm,d->fm", 0.5 * np.real(np.conj(f) * v), objective.signs)
    out = np.zeros((G.shape[0], G.shape[2]))
    for t in objective.terms(result.substructures):
        r = (offsets[t.interface + 1] - offsets[t.interface]) // 2
        f = G[:, offsets[t.interface] + t.dofs, :]
        v = G[:, offsets[t.interface] + r + t.dofs, :]
        out += t.sign * 0.5 * np.real(np.conj(f) * v).sum(axis=1)
    return out


def _quadratic_cross(result, objective, G: np.ndarray, offsets, cs: slice) -> np.ndarray:
    """``g_k^H Q g_i`` ``(nb, m, m)`` (``[k, i]``, Hermitian) of :func:`_quadratic`'s
    power for the states ``G[:, :, cs]``: with ``P = 1/2 Re(conj(f) v) = 1/4 (conj(f) v +
    conj(v) f)``, ``1/4 (conj(f_k) v_i + conj(v_k) f_i)`` summed as the power sums."""

    def cross(f, v, signs):
        fv = np.einsum("fdk,fdi,d->fki", np.conj(f), v, signs)
        vf = np.einsum("fdk,fdi,d->fki", np.conj(v), f, signs)
        return 0.25 * (fv + vf)

    if isinstance(objective, DofLines):
        N = G.shape[1] // 2
        return cross(G[:, objective.dofs, cs], G[:, N + objective.dofs, cs], objective.signs)
    m = len(range(*cs.indices(G.shape[2])))
    out = np.zeros((G.shape[0], m, m), dtype=complex)
    for t in objective.terms(result.substructures):
        r = (offsets[t.interface + 1] - offsets[t.interface]) // 2
        f = G[:, offsets[t.interface] + t.dofs, cs]
        v = G[:, offsets[t.interface] + r + t.dofs, cs]
        out += cross(f, v, np.full(np.size(t.dofs), float(t.sign)))
    return out
