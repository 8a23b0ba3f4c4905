"""Named parameters of a model file: ``build(x)`` for a TOML model (the CLI's optimiser).

A parameter is one or more *paths* into the file's ``[[substructure]]`` tables, joined by
``+``: ``"lower isolators.stiffness[0]"`` (element 0 of the set's stiffness, which becomes
a list of ``count`` values if it was a scalar), ``"raft.outputs[2]"`` (a beam terminal
position).  Paths joined by ``+`` move together by the same amount, which is how one
isolator moves on the raft and on the foundation at once:
``"raft.outputs[0]+foundation.inputs[0]"``.  The parameter's value is that of its first
path.
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path

from ..core.errors import InputError

__all__ = ["ModelFileBuild", "parse_path"]

_PATH = re.compile(r"^(?P<name>[^.]+)\.(?P<key>\w+)(\[(?P<index>\d+)\])?$")


def parse_path(path: str) -> tuple[str, str, int | None]:
    """``"name.key[i]"`` to ``(name, key, i)`` (``i`` None without an index).

    Parameters
    ----------
    path : str
        ``"substructure name.key"`` or ``"name.key[i]"`` (``i`` from 0).
    """
    m = _PATH.match(path.strip())
    if m is None:
        raise InputError(
            f"parameter path {path!r} is not 'substructure name.key' or 'name.key[i]'"
        )
    index = m.group("index")
    return m.group("name"), m.group("key"), None if index is None else int(index)


class ModelFileBuild:
    """``build(x)`` returning the chain of a model file with parameters ``x`` set.

    Parameters
    ----------
    model : path-like
        The ``.toml`` model file.
    parameters : sequence of str
        Parameter names, each ``path`` or ``path+path+...`` (see the module docstring).

    Attributes
    ----------
    x0 : dict of str to float
        The file's own values of the parameters.
    solve_kw : dict
        The file's boundary values and solver, for :func:`~vibropower.design.gradient`.
    """

    def __init__(self, model: str | Path, parameters) -> None:
        from ..io.model_file import load_model

        self.path = Path(model)
        spec = load_model(self.path)  # checks the file once, with its own messages
        if spec.assembly is not None:
            raise InputError(f"{self.path.name}: an assembly model file; the optimiser "
                             "takes chain files only (vibropower.design.minimize takes "
                             "an Assembly from Python)")
        self.data = tomllib.loads(self.path.read_text(encoding="utf-8"))
        self.title = spec.title
        self.solve_kw = {**spec.boundary, "method": spec.method}
        self.omega = spec.omega
        self.parameters = {p: [parse_path(q) for q in p.split("+")] for p in parameters}
        self._base = {p: [self._get(self.data, *q) for q in paths]
                      for p, paths in self.parameters.items()}
        self.x0 = {p: v[0] for p, v in self._base.items()}

    def _table(self, data: dict, name: str) -> dict:
        tables = data.get("substructure", [])
        # an unnamed table is S1, S2, ... by its place, as the model file names it
        names = [t.get("name", f"S{i + 1}") for i, t in enumerate(tables)]
        for t, own in zip(tables, names, strict=True):
            if own == name:
                return t
        raise InputError(f"{self.path.name}: no substructure named {name!r} (have {names})")

    def _number(self, path: str, v) -> float:
        """A file value the optimiser may vary: a number (not a string, table or bool)."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            shown = repr(v) if isinstance(v, (str, bool)) else f"a {type(v).__name__}"
            raise InputError(f"{self.path.name}: {path} is {shown}, not a number: only "
                             "numeric values can be varied")
        return float(v)

    def _get(self, data, name, key, index) -> float:
        t = self._table(data, name)
        if key not in t:
            raise InputError(f"{self.path.name}: substructure {name!r} has no key {key!r}")
        v = t[key]
        if index is None:
            if isinstance(v, list):
                raise InputError(f"{name}.{key} is a list: give an index, {name}.{key}[i]")
            return self._number(f"{name}.{key}", v)
        if not isinstance(v, list):  # a scalar shared by all count: element i is it
            count = t.get("count")
            if isinstance(count, bool) or not isinstance(count, int):
                raise InputError(f"{name}.{key} is a scalar and {name} has no count: "
                                 f"vary {name}.{key} itself")
            if not 0 <= index < count:
                raise InputError(f"{name}.{key}[{index}]: {name} has count = {count}, so "
                                 f"the index must be in 0..{count - 1}")
            return self._number(f"{name}.{key}", v)
        if not 0 <= index < len(v) or isinstance(v[index], (dict, list)):
            raise InputError(f"{name}.{key}[{index}] is not a number in the file")
        return self._number(f"{name}.{key}[{index}]", v[index])

    def _set(self, data, name, key, index, value) -> None:
        t = self._table(data, name)
        if index is None:
            t[key] = value
            return
        v = t[key]
        if not isinstance(v, list):
            count = t.get("count")
            if not isinstance(count, int):
                raise InputError(f"{name}.{key} is a scalar and {name} has no count: "
                                 f"vary {name}.{key} itself")
            v = t[key] = [v] * count
        v[index] = value

    def values(self, x: Mapping[str, float]) -> dict:
        """The model data with ``x`` applied (a deep copy).

        Parameters
        ----------
        x : mapping of str to float
            Parameter values by path (``"name.key"`` or ``"name.key[i]"``).
        """
        data = copy.deepcopy(self.data)
        for p, value in x.items():
            if p not in self.parameters:
                raise InputError(f"unknown parameter {p!r}; varied: {', '.join(self.parameters)}")
            shift = float(value) - self.x0[p]
            for q, base in zip(self.parameters[p], self._base[p], strict=True):
                self._set(data, *q, base + shift)
        return data

    def __call__(self, x: Mapping[str, float]):
        """The model's :class:`~vibropower.Chain` with ``x`` set (evaluated, not solved)."""
        from ..io.model_file import parse_model

        return parse_model(self.values(x), self.path).chain

    def isolator_count(self, p: str) -> int | None:
        """For an isolator-stiffness parameter, how many isolators share the weight.

        Parameters
        ----------
        p : str
            A parameter path.
        """
        name, key, index = self.parameters[p][0]
        t = self._table(self.data, name)
        if t.get("type") != "isolators" or key != "stiffness":
            return None
        v = t["stiffness"]
        return len(v) if isinstance(v, list) else int(t.get("count", 1))
