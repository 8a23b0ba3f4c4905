"""The assembly sections of a model file: ``[[join]]``, ``[[force]]``, ``[[velocity]]``,
``[[source]]``.

A model file with any of these describes an :class:`~vibropower.Assembly` instead of a
chain (and then has no ``[boundary]``)::

    [[join]]
    dofs = ["machine.foot1", "mounts.top1"]    # two or more DOFs, "name.dof"

    [[force]]
    dof = "machine.drive"
    value = 1.0                                # N; complex as a string, "0.5-0.25j"

    [[velocity]]
    dof = "hull.w@2"
    value = 0                                  # m/s; 0 grounds the DOF

    [[source]]                                 # a source measured elsewhere (Norton)
    name = "pump"
    blocked_forces = "pump-forces.csv"         # force spectrum (.csv, .npz, .uff), N
    # or cross_spectrum = "pump-csd.csv"       # a random source, N^2 per unit bandwidth
    [source.mobility]                          # its free mobility: a substructure table
    type = "uff"
    file = "pump-free.uff"
    inputs = ["1:z", "2:z"]

A source is its free mobility at its interface DOFs (labels those of its blocked forces)
with its blocked forces applied there, as :class:`vibropower.Source` is: this layer
builds the same two things (the part and its forces) without importing it.

See ``docs/model-files.md`` ("Assemblies", "Sources").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import InputError, ModelFileError, VibropowerError
from ..core.measured import GRID_RTOL, CrossSpectrum, Spectrum, same_grid
from ..core.substructure import Substructure
from ..systems.assembly import Assembly
from ._fields import Table, as_complex, type_name

__all__ = ["ASSEMBLY_SECTIONS", "SOURCE_KEYS", "SourceEntry", "RandomLoads", "read_sources",
           "build_assembly"]

#: Top-level arrays of tables that make a model file an assembly.
ASSEMBLY_SECTIONS = ("join", "force", "velocity", "source")
#: Keys of a ``[[source]]`` table.
SOURCE_KEYS = ("name", "mobility", "dofs", "blocked_forces", "cross_spectrum", "amplitude",
               "convention")


@dataclass(frozen=True)
class SourceEntry:
    """One ``[[source]]``, read and checked: its free mobility (a model, evaluated on the
    assembly's grid later) and its blocked forces on their own grid.

    Attributes
    ----------
    where : str
        ``"<file>: source <k> ('<name>')"``, for messages.
    name : str
        The part's name in the assembly.
    model : object
        The free mobility: anything with ``substructure(omega)``.
    dofs : tuple of str or None
        Labels given to the mobility's DOFs, in its order (None: its own).
    field : str
        ``"blocked_forces"`` or ``"cross_spectrum"``: the key the forces came from.
    forces : vibropower.Spectrum or vibropower.CrossSpectrum
        The blocked forces (N) or their cross-spectrum (N^2 per unit bandwidth).
    """

    where: str
    name: str
    model: Any
    dofs: tuple[str, ...] | None
    field: str
    forces: Spectrum | CrossSpectrum

    @property
    def omega(self) -> np.ndarray:
        """The blocked forces' grid, rad/s."""
        return self.forces.omega

    def values_on(self, omega: np.ndarray) -> np.ndarray:
        """The forces on ``omega`` (rad/s): as they are on their own grid, else
        interpolated in real and imaginary parts (a file that does not cover ``omega``
        is refused, naming the field).

        Parameters
        ----------
        omega : numpy.ndarray
            rad/s, ``(nf,)``.
        """
        w, v = self.forces.omega, self.forces.values
        if same_grid(w, omega):
            return v
        lo, hi = w[0] * (1 - GRID_RTOL), w[-1] * (1 + GRID_RTOL)
        if omega[0] < lo or omega[-1] > hi:
            raise ModelFileError(
                f"{self.where}: {self.field}: {self.forces.name!r} covers {w[0]:.6g}.."
                f"{w[-1]:.6g} rad/s, not the sweep's {omega[0]:.6g}..{omega[-1]:.6g} rad/s "
                "(no extrapolation)")
        flat = v.reshape(w.size, -1)
        out = np.empty((omega.size, flat.shape[1]), dtype=complex)
        for c in range(flat.shape[1]):  # per entry, each vectorised over frequency
            out[:, c] = (np.interp(omega, w, flat[:, c].real)
                         + 1j * np.interp(omega, w, flat[:, c].imag))
        return out.reshape(omega.size, *v.shape[1:])


@dataclass(frozen=True)
class RandomLoads:
    """The random sources of an assembly file, for :func:`vibropower.random_power`.

    Attributes
    ----------
    at : tuple of str
        The excited DOFs ``"name.dof"``, every random source's interface in file order.
    csd : numpy.ndarray
        ``(nf, r, r)`` force cross-spectrum over ``at``, N^2 per unit bandwidth (block
        diagonal: the sources are independent of one another).
    names : tuple of str
        The random sources.
    """

    at: tuple[str, ...]
    csd: np.ndarray
    names: tuple[str, ...]


def _label_list(t: Table, key: str) -> tuple[str, ...] | None:
    v = t.raw(key, None)
    if v is None:
        return None
    if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
        raise ModelFileError(f"{t.where}: {key} must be a non-empty array of DOF labels "
                             f"(strings), got {type_name(v)} {v!r}"[:300])
    if len(set(v)) != len(v):
        twice = next(x for x in v if v.count(x) > 1)
        raise ModelFileError(f"{t.where}: {key}: label {twice!r} is given twice")
    return tuple(v)


def _read_forces(t: Table, base: Path) -> tuple[str, Spectrum | CrossSpectrum]:
    """``(field, forces)`` from ``blocked_forces`` or ``cross_spectrum`` (exactly one)."""
    given = [k for k in ("blocked_forces", "cross_spectrum") if k in t]
    if len(given) != 1:
        raise ModelFileError(f"{t.where}: give exactly one of blocked_forces (a force "
                             "spectrum file) and cross_spectrum (a force cross-spectrum "
                             f"file), got {' and '.join(given) or 'neither'}")
    field = given[0]
    rel = t.string(field)
    path = base / rel
    amplitude = t.string("amplitude", "peak", ("peak", "rms"))
    convention = t.string("convention", "rms", ("rms", "peak"))
    if field == "blocked_forces" and "convention" in t:
        raise ModelFileError(f"{t.where}: convention is for a cross_spectrum file (UFF); "
                             "a blocked_forces spectrum takes amplitude")
    if field == "cross_spectrum" and "amplitude" in t:
        raise ModelFileError(f"{t.where}: amplitude is for a blocked_forces file (UFF); "
                             "a cross_spectrum takes convention")
    uff = path.suffix.lower() in (".uff", ".unv")
    try:
        if field == "blocked_forces":
            forces: Spectrum | CrossSpectrum = (
                Spectrum.from_uff(path, amplitude=amplitude) if uff
                else Spectrum.from_csv(path, quantity="force"))
        else:
            forces = (CrossSpectrum.from_uff(path, convention=convention) if uff
                      else CrossSpectrum.from_csv(path, quantity="force"))
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {field}: {exc}") from None
    if forces.quantity != "force":
        raise ModelFileError(f"{t.where}: {field}: {rel!r} holds {forces.quantity} data: "
                             "give the source's blocked forces (a force spectrum, N)")
    return field, forces


def read_sources(top: Table, fname: str, base: Path,
                 make_part: Callable[[Any, str, str, Path], Any]) -> list[SourceEntry]:
    """The ``[[source]]`` tables of a model file, read and checked (files relative to
    ``base``).

    Parameters
    ----------
    top : Table
        The model file's top-level table.
    fname : str
        The file name, for messages.
    base : pathlib.Path
        The model file's directory.
    make_part : callable
        ``make_part(entry, where, default_name, base)``: a substructure table to its
        model (the model file's own reader of ``[[substructure]]`` tables).

    Raises
    ------
    ModelFileError
        Naming the file, the source and the key at fault.
    """
    out = []
    for k, entry in enumerate(top.tables("source", [])):
        where = f"{fname}: source {k + 1}"
        if isinstance(entry, dict) and isinstance(entry.get("name"), str):
            where = f"{where} ({entry['name']!r})"
        t = Table(entry, where, SOURCE_KEYS)
        name = t.string("name")
        if "mobility" not in t:
            raise ModelFileError(f"{where}: missing required key 'mobility' (the free "
                                 "source at its interface: a table with a type, as a "
                                 "[[substructure]])")
        raw = t.raw("mobility")
        if not isinstance(raw, dict):
            raise ModelFileError(f"{where}: mobility must be a table (type = ..., as a "
                                 f"[[substructure]]), got {type_name(raw)} {raw!r}"[:300])
        if "name" in raw:
            raise ModelFileError(f"{where}: mobility: no name here: the source's name is "
                                 "the part's")
        model = make_part({**raw, "name": name}, f"{where}: mobility", name, base)
        field, forces = _read_forces(t, base)
        out.append(SourceEntry(where, name, model, _label_list(t, "dofs"), field, forces))
    return out


def _source_part(src: SourceEntry, omega: np.ndarray) -> tuple[Substructure, np.ndarray]:
    """The source's free mobility on ``omega``, its DOFs labelled, and its forces (or
    their cross-spectrum) on ``omega`` in the mobility's DOF order."""
    try:
        sub = src.model.substructure(omega)
    except ModelFileError:
        raise
    except VibropowerError as exc:
        raise ModelFileError(f"{src.where}: mobility: {exc}") from None
    if sub.form == "series":
        raise ModelFileError(f"{src.where}: mobility: a series element; a source's free "
                             "mobility is a matrix at its interface DOFs")
    if src.dofs is not None:
        if len(src.dofs) != len(sub.dofs):
            raise ModelFileError(f"{src.where}: dofs has {len(src.dofs)} labels but the "
                                 f"mobility has {len(sub.dofs)} DOFs ({', '.join(sub.dofs)})")
        sub = sub.renamed(src.name, dofs=list(src.dofs))
    else:
        sub = sub.renamed(src.name)
    have = src.forces.dofs
    missing = [d for d in sub.dofs if d not in have]
    extra = [d for d in have if d not in sub.dofs]
    if missing or extra:
        parts = ([f"no force at {', '.join(map(repr, missing))}"] if missing else []) + (
            [f"no mobility at {', '.join(map(repr, extra))}"] if extra else [])
        raise ModelFileError(
            f"{src.where}: {src.field}: its DOFs ({', '.join(have)}) are not the mobility's "
            f"({', '.join(sub.dofs)}): {'; '.join(parts)}"[:400])
    order = [have.index(d) for d in sub.dofs]
    values = src.values_on(omega)
    values = values[:, order][:, :, order] if values.ndim == 3 else values[:, order]
    return sub, values


def build_assembly(top: Table, fname: str, subs: list, omega: np.ndarray,
                   sources: Sequence[SourceEntry] = ()) -> tuple[Assembly, RandomLoads | None]:
    """An :class:`Assembly` of the evaluated ``subs`` and ``sources`` with the file's joins
    and loads, and the random sources' loads (None if there are none).

    Parameters
    ----------
    top : Table
        The model file's top-level table.
    fname : str
        The file name, for messages.
    subs : list
        The evaluated substructures, in file order.
    omega : numpy.ndarray
        Angular frequencies, rad/s, shape ``(nf,)``.
    sources : sequence of SourceEntry
        The file's ``[[source]]`` tables (:func:`read_sources`).

    Raises
    ------
    ModelFileError
        Naming the file, the section and entry number, and the key at fault.
    """
    asm = Assembly(omega)
    for i, sub in enumerate(subs):
        try:
            asm.add(sub)
        except InputError as exc:
            raise ModelFileError(f"{fname}: substructure {i + 1} ({sub.name!r}): {exc}") from None
    at: list[str] = []
    blocks: list[np.ndarray] = []
    random_names: list[str] = []
    for src in sources:
        sub, values = _source_part(src, omega)
        _call(src.where, asm.add, sub)
        refs = [f"{src.name}.{d}" for d in sub.dofs]
        if values.ndim == 3:  # random: random_power takes it
            at += refs
            blocks.append(values)
            random_names.append(src.name)
        else:  # deterministic: its blocked forces applied at its interface (vp.Source)
            for j, ref in enumerate(refs):
                _call(src.where, asm.force, ref, values[:, j])
    for j, entry in enumerate(top.tables("join", [])):
        t = Table(entry, f"{fname}: join {j + 1}", ("dofs",))
        refs = t.raw("dofs")
        if not isinstance(refs, list) or len(refs) < 2 or not all(
            isinstance(r, str) for r in refs
        ):
            raise ModelFileError(
                f"{t.where}: dofs must be an array of two or more 'name.dof' strings, got "
                f"{type_name(refs)} {refs!r}"
            )
        _call(t.where, asm.join, *refs)
    if not top.tables("force", []) and not top.tables("velocity", []) and not sources:
        raise ModelFileError(f"{fname}: no [[force]] or [[velocity]]: nothing drives the "
                             "assembly (give a force or a prescribed velocity at a DOF, or a "
                             "[[source]])")
    for section, method in (("force", asm.force), ("velocity", asm.velocity)):
        for j, entry in enumerate(top.tables(section, [])):
            t = Table(entry, f"{fname}: {section} {j + 1}", ("dof", "value"))
            ref = t.string("dof")
            value = as_complex(t.raw("value"), f"{t.where}: value")
            _call(t.where, method, ref, value)
    try:
        asm.system()  # every reference resolved, no conflicting sources
    except InputError as exc:
        raise ModelFileError(f"{fname}: {exc}") from None
    if not blocks:
        return asm, None
    deterministic = [s.name for s in sources if s.forces.values.ndim == 2]
    if top.tables("force", []) or deterministic or any(
            as_complex(e.get("value"), "value") != 0 for e in top.tables("velocity", [])):
        what = (f"source {deterministic[0]!r} (blocked forces)" if deterministic
                else "[[force]]" if top.tables("force", []) else "a non-zero [[velocity]]")
        raise ModelFileError(
            f"{fname}: source {random_names[0]!r} is random (a cross_spectrum) and {what} is "
            "deterministic: a random run takes random sources and grounds only (their "
            "coherent part would be lost)")
    r = len(at)
    csd = np.zeros((omega.size, r, r), dtype=complex)
    i = 0
    for b in blocks:  # independent sources: block diagonal
        csd[:, i:i + b.shape[1], i:i + b.shape[1]] = b
        i += b.shape[1]
    return asm, RandomLoads(tuple(at), csd, tuple(random_names))


def _call(where: str, fn, *args) -> None:
    try:
        fn(*args)
    except InputError as exc:
        raise ModelFileError(f"{where}: {exc}") from None
