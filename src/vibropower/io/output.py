"""Result files: power CSV (full precision), interface forces and velocities (.npz), plots.

File formats
------------
``power.csv``
    Header ``omega_rad_s,P1_W,...,P{n+1}_W``, one row per frequency, every value written
    with ``%.17g`` (round-trips a float64 exactly: powers span twenty decades).
``interfaces.npz``
    A NumPy archive, read with ``np.load(path, allow_pickle=False)``:

    ``omega``        float64 ``(nf,)``, rad/s
    ``F1 .. F{n+1}`` complex128 ``(nf, r_k)``: ``F_k``, N (force ``S_(k-1)`` exerts on ``S_k``)
    ``V1 .. V{n+1}`` complex128 ``(nf, r_k)``: ``V_k``, m/s
    ``P``            float64 ``(nf, n+1)``: ``P_k`` in column ``k-1``, W
    ``names``        unicode ``(n,)``: substructure names in chain order
    ``case``         int, the paper's boundary case 1-4; ``method``: unicode, the solver used

When a part of the result carries a matrix variance (a measured part,
:attr:`~vibropower.Substructure.variance`), every power column ``<col>`` gains a
``<col>_std`` column, its first-order standard deviation in W (``res.power_std``), after
all the columns above: the positional columns do not move.  With no variance nothing
changes.  The writers' ``std=`` (a function of the column's reference) gives the standard
deviations instead, and writes them whether or not a part carries a variance:
``vibropower run`` passes the first-order ones under the model file's tolerances.

For an assembly (a model file with ``[[join]]``, ``[[force]]``, ``[[velocity]]``):

``power.csv``
    ``omega_rad_s,<name>_W,...``: the net power into each substructure (what it absorbs).
``dofs.csv``
    ``omega_rad_s,<name.dof>_W,...``: the power into the substructure at every joined,
    forced or prescribed DOF (header fields with a comma or quote are quoted, RFC 4180).
``dofs.npz``
    ``omega`` ``(nf,)``; ``F``, ``V`` complex ``(nf, N)`` at every DOF; ``dofs`` unicode
    ``(N,)`` (``"name.dof"``); ``names``; ``method``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..core.errors import InputError, NonFiniteResultError

__all__ = [
    "parts_power_csv_writer",
    "dofs_power_csv_writer",
    "dofs_npz_writer",
    "require_finite",
    "has_variance",
    "power_header",
    "csv_writer",
    "power_csv_writer",
    "interfaces_npz_writer",
    "figure_writer",
    "read_power_csv",
]

Writer = Callable[[IO[bytes]], None]


def power_header(n_interfaces: int) -> list[str]:
    """``["omega_rad_s", "P1_W", ..., "P{n_interfaces}_W"]``.

    Parameters
    ----------
    n_interfaces : int
        Number of power columns.
    """
    return ["omega_rad_s", *(f"P{k}_W" for k in range(1, n_interfaces + 1))]


def csv_writer(columns: Sequence[str], table: np.ndarray) -> Writer:
    """A writer of ``table`` (rows of floats) under header ``columns``, at ``%.17g``,
    UTF-8 (part names in the header may be any text; the numbers are ASCII).

    Parameters
    ----------
    columns : sequence of str
        Header names.
    table : numpy.ndarray
        Rows of floats, shape ``(rows, len(columns))``.
    """
    table = np.asarray(table, dtype=float)
    if table.ndim != 2 or table.shape[1] != len(columns):
        raise ValueError(f"table of shape {table.shape} does not fit {len(columns)} columns")
    head = io.StringIO()
    csv.writer(head, lineterminator="").writerow(columns)  # quotes a field only if needed

    def write(fh: IO[bytes]) -> None:
        buf = io.StringIO()
        np.savetxt(buf, table, fmt="%.17g", delimiter=",", header=head.getvalue(), comments="")
        fh.write(buf.getvalue().encode("utf-8"))

    return write


def require_finite(result) -> None:
    """Raise :class:`~vibropower.core.errors.NonFiniteResultError` if ``result`` holds NaN or inf.

    A result file is read by other programs that take ``inf`` for a number: a non-finite
    value is never written, whatever the warnings said.

    Parameters
    ----------
    result : vibropower.Result or AssemblyResult
        A solved chain or assembly.
    """
    with np.errstate(all="ignore"):
        P = result.interface_powers() if _chain(result) else result.part_powers()
    if not _chain(result):  # an assembly: (nf, N) arrays over its DOFs
        refs = result.dofs
        named = [(f"F at {refs[j]}", result.dof_forces[:, j : j + 1]) for j in range(len(refs))]
        named += [(f"V at {refs[j]}", result.dof_velocities[:, j : j + 1])
                  for j in range(len(refs))]
        named += [(f"power into {n!r}", P[:, k : k + 1]) for k, n in enumerate(result.names)]
    else:
        named = [(f"F{k + 1}", x) for k, x in enumerate(result.interface_forces)]
        named += [(f"V{k + 1}", x) for k, x in enumerate(result.interface_velocities)]
        named += [(f"P{k + 1}", P[:, k : k + 1]) for k in range(P.shape[1])]
    for name, x in named:
        bad = ~np.all(np.isfinite(x), axis=1)
        if np.any(bad):
            i = int(np.argmax(bad))
            raise NonFiniteResultError(
                f"result {name} is not finite (inf or NaN) at {int(bad.sum())} frequencies "
                f"(first at {result.omega[i]:.6g} rad/s): nothing written; the values "
                "overflow (scale the boundary values down) or a matrix is singular there"
            )


def _chain(result) -> bool:
    """A chain's result (interfaces), not an assembly's (DOFs); both are assembly results."""
    return bool(getattr(result, "is_chain", False))


def has_variance(result) -> bool:
    """Whether a part of a solved chain or assembly carries a matrix variance.

    Parameters
    ----------
    result : vibropower.Result or AssemblyResult
        A solved chain or assembly.
    """
    parts = result.substructures if _chain(result) else result.system.parts
    return any(getattr(p, "variance", None) is not None for p in parts)


def _with_std(columns: list[str], table: list, stds: list[tuple[str, np.ndarray]],
              omega: np.ndarray | None = None):
    """``columns`` and ``table`` with ``<col>_std`` columns appended after the others;
    a :class:`~vibropower.core.errors.NonFiniteResultError` naming the first column that
    is not finite (a spread so large that it overflows), as :func:`require_finite` does
    for the values: a non-finite number is never written."""
    for c, s in stds:
        bad = ~np.isfinite(np.asarray(s, dtype=float))
        if np.any(bad):
            i = int(np.argmax(bad))
            at = f" (first at {omega[i]:.6g} rad/s)" if omega is not None else ""
            raise NonFiniteResultError(
                f"{c}_std, the first-order standard deviation of {c}, is not finite at "
                f"{int(bad.sum())} frequencies{at}: nothing written; a tolerance or FRF "
                "variance so large that the spread overflows?")
    return [*columns, *(f"{c}_std" for c, _ in stds)], [*table, *(s for _, s in stds)]


def power_csv_writer(result, n_interfaces: int | None = None, unit: str = "rad/s",
                     std: Callable[[int], np.ndarray] | None = None) -> Writer:
    """``omega`` and ``P_1 .. P_m`` of ``result`` (``m``: all ``n+1`` interfaces by default).

    With ``unit="hz"`` a ``frequency_Hz`` column follows ``omega_rad_s``.  When a
    substructure carries a variance, ``P1_W_std ...`` follow the powers
    (``result.power_std(k)``, W).

    Parameters
    ----------
    result : vibropower.Result
        A solved chain.
    n_interfaces : int, optional
        Number of interfaces written, from the first.
    unit : {"rad/s", "hz"}
        With ``"hz"`` a ``frequency_Hz`` column follows ``omega_rad_s``.
    std : callable, optional
        ``std(k)``, the standard deviation of ``P_k`` ``(nf,)``, W: the ``_std`` columns
        from it (e.g. under parameter tolerances) rather than from ``result.power_std``,
        written even when no substructure carries a variance.

    Raises
    ------
    NonFiniteResultError
        If the result holds NaN or inf.
    """
    require_finite(result)
    P = result.interface_powers()
    m = P.shape[1] if n_interfaces is None else int(n_interfaces)
    head, cols = _frequency_columns(result.omega, unit)
    header = [*head, *power_header(m)[1:]]
    table = [*cols, P[:, :m]]
    if std is not None or has_variance(result):
        header, table = _with_std(header, table, omega=result.omega, stds=[
            (header[len(head) + k - 1], _std_or_zero(result, k, P[:, k - 1], std))
            for k in range(1, m + 1)])
    return csv_writer(header, np.column_stack(table))


def _std_or_zero(result, k: int, p: np.ndarray, std=None) -> np.ndarray:
    """``result.power_std(k)`` (or ``std(k)``); zeros at an interface that carries no power
    (a blocked end: no derivative to take)."""
    if not np.any(p != 0):
        return np.zeros(p.shape)
    return result.power_std(k) if std is None else np.asarray(std(k), dtype=float)


def interfaces_npz_writer(result) -> Writer:
    """The forces, velocities and powers of ``result`` as documented in this module.

    Parameters
    ----------
    result : vibropower.Result
        A solved chain.

    Raises
    ------
    NonFiniteResultError
        If the result holds NaN or inf.
    """
    require_finite(result)
    arrays: dict[str, Any] = {"omega": np.asarray(result.omega, dtype=float)}
    for k in range(1, result.n + 2):
        arrays[f"F{k}"] = np.asarray(result.force(k), dtype=complex)
        arrays[f"V{k}"] = np.asarray(result.velocity(k), dtype=complex)
    arrays["P"] = result.interface_powers()
    arrays["names"] = np.array(result.names, dtype=str)
    arrays["case"] = np.array(result.case)
    arrays["method"] = np.array(result.method, dtype=str)

    def write(fh: IO[bytes]) -> None:
        np.savez(fh, **arrays)

    return write


def figure_writer(fig, dpi: int = 120) -> Writer:
    """A writer of the matplotlib figure ``fig`` as PNG.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    dpi : int
        Resolution of the PNG.
    """

    def write(fh: IO[bytes]) -> None:
        fig.savefig(fh, format="png", dpi=dpi)

    return write


def read_power_csv(path) -> tuple[list[str], np.ndarray]:
    """Read a power CSV back: ``(header, table)`` with ``table`` of shape ``(nf, columns)``.

    Parameters
    ----------
    path : path-like
        A ``power.csv`` written by :func:`power_csv_writer`.
    """
    name = Path(path).name
    with open(path, encoding="utf-8-sig", newline="") as fh:
        rows = csv.reader(fh)  # quoted names (a comma, a line break) as written
        header = next(rows, None)
        if not header:
            raise InputError(f"{name}: empty, no header line")
        table = []
        for i, row in enumerate(rows, start=2):
            if not any(v.strip() for v in row):
                continue
            if len(row) != len(header):
                raise InputError(f"{name}: row {i} has {len(row)} values for "
                                 f"{len(header)} columns")
            try:
                table.append([float(v) for v in row])
            except ValueError:
                raise InputError(f"{name}: row {i} holds a value that is not a number"
                                 ) from None
    return header, np.array(table, dtype=float).reshape(-1, len(header))


def _frequency_columns(omega: np.ndarray, unit: str) -> tuple[list[str], list[np.ndarray]]:
    """``omega_rad_s``, and with ``unit="hz"`` ``frequency_Hz`` after it."""
    if unit == "hz":
        w = np.asarray(omega, dtype=float)
        return ["omega_rad_s", "frequency_Hz"], [w, w / (2.0 * np.pi)]
    return ["omega_rad_s"], [omega]


def parts_power_csv_writer(result, unit: str = "rad/s",
                           std: Callable[[str], np.ndarray] | None = None) -> Writer:
    """``omega``, the input power and the net power into each part of an assembly result.

    Columns ``omega_rad_s[, frequency_Hz], input_power_W, <part>_W ...``: the power all
    external sources deliver, then each part's in :attr:`names` order; when a part
    carries a variance, ``input_power_W_std, <part>_W_std ...`` after them
    (``input_power_std()``, ``power_into_std(name)``, W).

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
        A solved assembly.
    unit : {"rad/s", "hz"}
        With ``"hz"`` a ``frequency_Hz`` column follows ``omega_rad_s``.
    std : callable, optional
        ``std(ref)`` ``(nf,)``, W, for ``ref`` ``"input"`` or a part's name: the ``_std``
        columns from it rather than from the result, written even with no variance.

    Raises
    ------
    NonFiniteResultError
        If the result holds NaN or inf.
    """
    require_finite(result)
    head, cols = _frequency_columns(result.omega, unit)
    columns = [*head, "input_power_W", *(f"{n}_W" for n in result.names)]
    table = [*cols, result.input_power(), result.part_powers()]
    if std is not None:
        columns, table = _with_std(columns, table, omega=result.omega, stds=[
            ("input_power_W", std("input")), *((f"{n}_W", std(n)) for n in result.names)])
    elif has_variance(result):
        columns, table = _with_std(columns, table, omega=result.omega, stds=[
            ("input_power_W", result.input_power_std()),
            *((f"{n}_W", result.power_into_std(n)) for n in result.names)])
    return csv_writer(columns, np.column_stack(table))


def reported_dofs(result) -> list[int]:
    """Global indices of the joined, forced or prescribed DOFs of an assembly result."""
    out = []
    for node in result.system.nodes:
        if len(node.dofs) > 1 or node.force is not None or node.velocity is not None:
            out.extend(node.dofs)
    return sorted(out)


def dofs_power_csv_writer(result, unit: str = "rad/s",
                          std: Callable[[str], np.ndarray] | None = None) -> Writer:
    """``omega`` and the power at every joined, forced or prescribed DOF.

    When a part carries a variance, ``<name.dof>_W_std`` columns follow
    (``result.power_std(ref)``, W).

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
        A solved assembly.
    unit : {"rad/s", "hz"}
        With ``"hz"`` a ``frequency_Hz`` column follows ``omega_rad_s``.
    std : callable, optional
        ``std("name.dof")`` ``(nf,)``, W: the ``_std`` columns from it rather than from
        the result, written even with no variance.
    """
    require_finite(result)
    idx = reported_dofs(result)
    refs = result.dofs
    head, cols = _frequency_columns(result.omega, unit)
    columns = [*head, *(f"{refs[g]}_W" for g in idx)]
    table = [*cols, result.dof_powers()[:, idx]]
    if std is not None or has_variance(result):
        get = result.power_std if std is None else std
        columns, table = _with_std(columns, table, omega=result.omega, stds=[
            (f"{refs[g]}_W", np.asarray(get(refs[g]), dtype=float)) for g in idx])
    return csv_writer(columns, np.column_stack(table))


def dofs_npz_writer(result) -> Writer:
    """Every DOF's force and velocity of an assembly result, as documented above.

    Parameters
    ----------
    result : vibropower.systems.assembly_result.AssemblyResult
        A solved assembly.
    """
    arrays: dict[str, Any] = {
        "omega": np.asarray(result.omega, dtype=float),
        "F": np.asarray(result.dof_forces, dtype=complex),
        "V": np.asarray(result.dof_velocities, dtype=complex),
        "dofs": np.array(result.dofs, dtype=str),
        "names": np.array(result.names, dtype=str),
        "method": np.array(result.method, dtype=str),
    }

    def write(fh: IO[bytes]) -> None:
        np.savez(fh, **arrays)

    return write
