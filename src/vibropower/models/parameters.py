"""Setting one model parameter by name: a copy of a frozen model with that field changed.

Names are those of the models' ``derivatives()`` (``"stiffness[2]"``,
``"inputs[0].position[1]"``, ``"parts[1].mass"``); see :mod:`._derivatives`.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ._derivatives import split_name
from .rigid import Terminal, as_terminals

__all__ = ["with_parameter"]


def with_parameter(model, name: str, value: float):
    """A copy of ``model`` with one parameter (named as :meth:`derivatives` names it) set.

    Parameters
    ----------
    model : a vibropower model (a frozen dataclass)
    name : str
        As :func:`get_parameter`.
    value : float
        The new value, in the parameter's SI unit.
    """
    field, idx, rest = split_name(name)
    v = getattr(model, field)
    if field == "parts":
        parts = list(v)
        parts[idx[0]] = with_parameter(parts[idx[0]], rest or "", value)
        return replace(model, parts=type(v)(parts) if isinstance(v, tuple) else parts)
    if field in ("inputs", "outputs"):
        items = list(v)
        if rest is not None:
            t = as_terminals([items[idx[0]]], "model", field)[0]
            pos = list(t.position)
            pos[int(rest[rest.index("[") + 1:-1])] = float(value)
            items[idx[0]] = Terminal(tuple(pos), t.direction, t.label)  # type: ignore[arg-type]
        else:
            t = items[idx[0]]
            items[idx[0]] = (float(value), t[1]) if isinstance(t, tuple | list) \
                else float(value)
        return replace(model, **{field: items})
    if not idx:
        return replace(model, **{field: float(value)})
    arr = np.array(v, dtype=float)
    arr[idx] = value
    if field == "inertia":
        arr[idx[::-1]] = value
    return replace(model, **{field: arr})
