"""What every model's ``derivatives(omega, params=None)`` shares: choosing the parameters.

A model's derivatives are with respect to its own numeric fields, named as the field is
stored: ``"stiffness"`` for a scalar, ``"stiffness[2]"`` for element 2 of an array
(the other elements held), ``"outputs[1]"`` for the position of a terminal.  Each
derivative is of the matrix :meth:`substructure` stores (mobility, impedance or series
compliance, the same form), frequency first ``(nf, n, n)``, per unit of the parameter.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence

import numpy as np

from ..core.errors import ParameterError

__all__ = ["choose", "element_names", "get_parameter"]


def element_names(field: str, value) -> list[str]:
    """``[field]`` for a scalar, ``[field[0], field[1], ...]`` for an array field."""
    size = np.size(value)
    if np.ndim(value) == 0:
        return [field]
    return [f"{field}[{i}]" for i in range(size)]


def choose(params: str | Sequence[str] | None, available: Sequence[str],
           where: str) -> list[str]:
    """The parameters asked for, all of ``available`` by default; an unknown name is a
    one-line :class:`~vibropower.core.errors.ParameterError` with "did you mean"."""
    if params is None:
        return list(available)
    asked = [params] if isinstance(params, str) else list(params)
    for p in asked:
        if not isinstance(p, str) or p not in available:
            close = difflib.get_close_matches(str(p), list(available), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            shown = ", ".join(available) if len(available) <= 12 else \
                ", ".join(available[:12]) + ", ..."
            raise ParameterError(f"{where}: no parameter {p!r} to differentiate "
                                 f"(has {shown}){hint}")
    return asked


def index_of(name: str) -> int | None:
    """``2`` for ``"field[2]"``, None for ``"field"``."""
    if name.endswith("]") and "[" in name:
        return int(name[name.index("[") + 1:-1])
    return None


_NAME = re.compile(r"^(\w+)(?:\[([\d,]+)\])?(?:\.(.+))?$")


def split_name(name: str) -> tuple[str, tuple[int, ...], str | None]:
    """``"parts[1].stiffness[0]"`` to ``("parts", (1,), "stiffness[0]")``."""
    m = _NAME.match(name)
    if m is None:
        raise ParameterError(f"parameter name {name!r} is not 'field', 'field[i]' or "
                             "'field[i].sub'")
    idx = tuple(int(v) for v in m.group(2).split(",")) if m.group(2) else ()
    return m.group(1), idx, m.group(3)


def get_parameter(model, name: str) -> float:
    """The value of a parameter named as :meth:`derivatives` names it.

    Parameters
    ----------
    model : a vibropower model
    name : str
        ``"stiffness"``, ``"stiffness[2]"``, ``"inertia[0,1]"``, ``"outputs[1]"``,
        ``"inputs[0].position[2]"``, ``"parts[1].mass"``.
    """
    field, idx, rest = split_name(name)
    v = getattr(model, field)
    if field == "parts":
        return get_parameter(v[idx[0]], rest or "")
    if field in ("inputs", "outputs"):
        t = v[idx[0]]
        if rest is not None:  # a rigid body's terminal position
            pos = t.position if hasattr(t, "position") else (
                t["position"] if isinstance(t, dict) else t[0])
            return float(pos[int(rest[rest.index("[") + 1:-1])])
        return float(t if np.ndim(t) == 0 and not isinstance(t, tuple) else t[0])
    if not idx:
        return float(v)
    return float(np.asarray(v, dtype=float)[idx])
