"""Per-path contributions: the power into a substructure split by the DOFs it enters by.

Works on a chain's :class:`~vibropower.Result` (paths: the substructure's terminal DOFs at
its input and output interfaces) and on an
:class:`~vibropower.systems.assembly_result.AssemblyResult` (paths: every DOF of the part).
"""

from __future__ import annotations

import numpy as np

from ..core import providers
from ..core.errors import InputError
from .objectives import band_weights

__all__ = ["contributions", "path_powers"]


def _is_assembly(result) -> bool:
    from ..systems.assembly_result import AssemblyResult

    return isinstance(result, AssemblyResult) and not result.is_chain  # not a chain's


def _assembly_paths(result, name):
    if not isinstance(name, str):
        raise InputError(f"an assembly's parts are named: give a part name, not {name!r}")
    sl = result.part_slice(name)
    sub = result.system.parts[result.system.part_index[name]]
    p = 0.5 * (np.conj(result.dof_forces[:, sl]) * result.dof_velocities[:, sl]).real
    sides = ("in",) * sub.n_in + ("out",) * (sub.n_terminals - sub.n_in)
    return tuple(sub.dofs), sides, p


def _index(result, k_or_name) -> int:
    names = tuple(result.names)
    if isinstance(k_or_name, str):
        hits = [i for i, n in enumerate(names) if n == k_or_name]
        if len(hits) != 1:
            raise InputError(
                f"{len(hits)} substructures named {k_or_name!r}; the chain has {', '.join(names)}"
            )
        return hits[0]
    ok = not isinstance(k_or_name, bool | np.bool_) and isinstance(
        k_or_name, int | np.integer | float | np.floating) and 1 <= k_or_name <= len(names) \
        and float(k_or_name).is_integer()
    if not ok:
        raise InputError(f"substructure must be a name or in 1..{len(names)}, got {k_or_name!r}")
    return int(k_or_name) - 1


def path_powers(result, k_or_name) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """Power into substructure ``k`` through each of its terminal DOFs, per frequency.

    ``p_j = 1/2 Re(conj(f_j) v_j)`` with ``f`` the force applied *to* the substructure:
    ``F_k`` at its inputs, ``-F_(k+1)`` at its outputs (so an output's value is minus the
    power leaving through it).  Input columns sum to ``P_k``; all columns to the net power
    ``P_k - P_(k+1)``.

    For an assembly result, every DOF of the part: ``p_j = power(name.dof)``, summing to
    ``power_into(name)``; ``sides`` then say whether the DOF is one of the part's own
    inputs or outputs (``Substructure.n_in``), which implies no direction of flow.

    Parameters
    ----------
    result : vibropower.Result or vibropower.systems.assembly_result.AssemblyResult
    k_or_name : int or str
        Substructure number (1..n) or name (an assembly: a part name).

    Returns
    -------
    labels : tuple of str
        The DOF labels (``Substructure.dofs``; ``in1..`` if the result has no substructures).
    sides : tuple of str
        ``"in"`` or ``"out"`` per column.
    powers : numpy.ndarray
        W, shape ``(nf, n_in + n_out)``.
    """
    if _is_assembly(result):
        return _assembly_paths(result, k_or_name)
    i = _index(result, k_or_name)
    if getattr(result, "kept", "all") == "power":  # per-DOF powers need F and V
        raise result._not_kept("forces and velocities (the paths' powers need them)")
    F_in, V_in = result.interface_forces[i], result.interface_velocities[i]
    F_out, V_out = result.interface_forces[i + 1], result.interface_velocities[i + 1]
    p_in = 0.5 * (np.conj(F_in) * V_in).real
    p_out = -0.5 * (np.conj(F_out) * V_out).real
    n_in, n_out = p_in.shape[1], p_out.shape[1]
    if result.substructures:
        labels = tuple(result.substructures[i].dofs)
    else:
        labels = (*(f"in{j + 1}" for j in range(n_in)), *(f"out{j + 1}" for j in range(n_out)))
    sides = ("in",) * n_in + ("out",) * n_out
    return labels, sides, np.concatenate([p_in, p_out], axis=1)


def contributions(result, k_or_name, band: tuple[float, float] | None = None):
    """The power into a substructure split by path (terminal DOF), largest first.

    Each row is one terminal DOF of the substructure: the mean over the band (default:
    the whole sweep, each rad/s weighing alike, see
    :func:`~vibropower.design.band_weights`) of ``1/2 Re(conj(f_j) v_j)``, the power into
    the substructure through that DOF.  The ``"in"`` rows sum to the mean of ``P_k``
    (the power into it through its input interface); with the ``"out"`` rows (minus the
    power leaving through each output) they sum to the net power it absorbs.

    A path's share can be **negative**: power flowing back out through that DOF while
    more comes in through others.  Into the raft benchmark's foundation, two of the four
    lower mounts give power back over 20-500 rad/s (the foundation is driven at four
    points in different phases, and part of what one mount delivers leaves by another).

    For an assembly result (:meth:`AssemblyResult.contributions
    <vibropower.systems.assembly_result.AssemblyResult.contributions>`), the rows are every DOF of
    the part (``power(name.dof)``), they sum to the mean of ``power_into(name)`` (the net
    power the part absorbs) and ``share`` is of that total.

    Parameters
    ----------
    result : vibropower.Result or vibropower.systems.assembly_result.AssemblyResult
    k_or_name : int or str
        Substructure number (1..n) or name; for an assembly, a part name.
    band : (float, float), optional
        ``(omega_lo, omega_hi)`` rad/s.

    Returns
    -------
    pandas.DataFrame or numpy.ndarray
        Columns ``path`` (DOF label), ``side`` (``"in"``/``"out"``), ``mean_W`` (band
        mean), ``share`` (of the mean input power ``P_k``; an assembly: of the mean
        ``power_into``), ``min_W`` and ``max_W`` (over the band's frequencies); sorted by
        ``mean_W``, descending.  A DataFrame when pandas is importable (``attrs`` holds
        ``total_in_W`` and ``net_W``; for an assembly both are the mean ``power_into``),
        else a numpy structured array with the same fields.
    """
    labels, sides, p = path_powers(result, k_or_name)
    w = band_weights(result.omega, band)
    inside = w > 0
    mean = w @ p
    if _is_assembly(result):  # the share is of the whole: every DOF counts
        total_in = float(mean.sum())
    else:
        total_in = float(sum(m for m, s in zip(mean, sides, strict=True) if s == "in"))
    share = mean / total_in if total_in != 0 else np.full(mean.shape, np.nan)
    pmin = p[inside].min(axis=0) if p.shape[1] else np.zeros(0)
    pmax = p[inside].max(axis=0) if p.shape[1] else np.zeros(0)
    order = np.argsort(-mean, kind="stable")
    width = max([len(s) for s in labels] + [1])
    table = np.zeros(
        len(order),
        dtype=[("path", f"U{width}"), ("side", "U3"), ("mean_W", float), ("share", float),
               ("min_W", float), ("max_W", float)],
    )
    for row, j in enumerate(order):
        table[row] = (labels[j], sides[j], mean[j], share[j], pmin[j], pmax[j])
    try:
        import pandas as pd
    except ImportError:
        return table
    df = pd.DataFrame({name: table[name] for name in table.dtype.names or ()})
    df.attrs["total_in_W"] = total_in
    df.attrs["net_W"] = float(mean.sum())
    df.attrs["band"] = band
    return df


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.contributions.provide(contributions)
