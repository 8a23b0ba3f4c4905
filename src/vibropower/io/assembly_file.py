"""The assembly sections of a model file: ``[[join]]``, ``[[force]]``, ``[[velocity]]``.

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

See ``docs/model-files.md`` ("Assemblies").
"""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError, ModelFileError
from ..systems.assembly import Assembly
from ._fields import Table, as_complex, type_name

__all__ = ["ASSEMBLY_SECTIONS", "build_assembly"]

#: Top-level arrays of tables that make a model file an assembly.
ASSEMBLY_SECTIONS = ("join", "force", "velocity")


def build_assembly(top: Table, fname: str, subs: list, omega: np.ndarray) -> Assembly:
    """An :class:`Assembly` of the evaluated ``subs`` with the file's joins and sources.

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
    if not top.tables("force", []) and not top.tables("velocity", []):
        raise ModelFileError(f"{fname}: no [[force]] or [[velocity]]: nothing drives the "
                             "assembly (give a force or a prescribed velocity at a DOF)")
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
    return asm


def _call(where: str, fn, *args) -> None:
    try:
        fn(*args)
    except InputError as exc:
        raise ModelFileError(f"{where}: {exc}") from None
