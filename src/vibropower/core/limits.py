"""Memory limits: estimate what a model or a sweep needs before allocating it.

A model file with ``count = 1000000`` isolators, or an ``.npz`` whose header claims
7 TiB, must get a one-line refusal naming the estimate and the limit, not a
``MemoryError`` (or the machine swapping) half way through.

The limit is :data:`MEMORY_LIMIT` bytes when set, else half the physical memory.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "MemoryLimitError",
    "MEMORY_LIMIT",
    "memory_limit",
    "check_memory",
    "check_model_memory",
    "model_terminals",
    "format_bytes",
    "count_argument",
]

#: Bytes one model, data file or solve may need; ``None``: half the physical memory.
MEMORY_LIMIT: int | None = None

#: Bytes per complex128 matrix entry.
COMPLEX = 16


class MemoryLimitError(InputError):
    """A model, data file or sweep would need more memory than the limit allows."""


def memory_limit() -> int:
    """The limit in bytes: :data:`MEMORY_LIMIT`, else half the physical memory (or 4 GiB)."""
    if MEMORY_LIMIT is not None:
        return int(MEMORY_LIMIT)
    try:
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        phys = 8 * 2**30
    return max(int(phys) // 2, 2**28)


def format_bytes(n: float) -> str:
    """``1.5 GiB`` style.

    Parameters
    ----------
    n : float
        A number of bytes.
    """
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_memory(nbytes: float, what: str) -> None:
    """Raise :class:`MemoryLimitError` if ``nbytes`` exceeds the limit.

    Parameters
    ----------
    nbytes : float
        The estimate, bytes.
    what : str
        What needs it, for the message (``"isolator set 'mounts' (2000000 terminals)"``).
    """
    limit = memory_limit()
    if not nbytes <= limit:
        raise MemoryLimitError(
            f"{what} needs about {format_bytes(nbytes)} of memory, over the limit of "
            f"{format_bytes(limit)} (vibropower.core.limits.MEMORY_LIMIT)"
        )


def matrix_stack_bytes(nf: int, n: int, copies: float = 3.0) -> float:
    """A ``(nf, n, n)`` complex stack and its working copies, bytes."""
    return float(nf) * float(n) * float(n) * COMPLEX * copies


def model_terminals(model) -> int | None:
    """Terminal DOFs a model will have, from its parameters alone (None: unknown).

    Cheap: no matrix is built.  Used to refuse a model before evaluating it.

    Parameters
    ----------
    model : object
        A model of :mod:`vibropower.models`.
    """
    # a model that knows its size says so (IsolatorSet, Group, Substructure, Plate ...)
    n_terms = getattr(model, "n_terminals", None)
    if isinstance(n_terms, int):
        return n_terms
    if isinstance(getattr(type(model), "n_terminals", None), property):
        return None  # it knows it cannot tell
    ports = getattr(model, "ports", None)
    if isinstance(ports, int):
        return ports
    try:
        return len(model.inputs) + len(model.outputs)
    except (AttributeError, TypeError):
        pass
    shapes = getattr(model, "shapes", None)
    if shapes is not None:

        return int(np.shape(shapes)[0]) if np.ndim(shapes) == 2 else None
    return None


def check_model_memory(model, nf: int, what: str) -> None:
    """Refuse ``model`` on ``nf`` frequencies if its matrices would exceed the limit.

    Parameters
    ----------
    model : model or Substructure
        A model of :mod:`vibropower.models` (or anything with ``substructure``).
    nf : int
        Number of frequencies.
    what : str
        The model, for the message.
    """
    n = model_terminals(model)
    if n is not None:
        p = model_modes(model)
        if p:  # the modal sum's (nf, p) factors and its (nf, n, p) intermediate
            check_memory(matrix_stack_bytes(nf, n) + float(nf) * p * COMPLEX * (3 + n),
                         f"{what}: {n} terminal DOFs and {p} modes on {nf} frequencies")
        else:
            check_memory(
                matrix_stack_bytes(nf, n), f"{what}: {n} terminal DOFs on {nf} frequencies"
            )


def model_modes(model) -> int:
    """Modes a model sums over, from its parameters alone (0: none, or unknown).

    Parameters
    ----------
    model : object
        A model of :mod:`vibropower.models`.
    """
    p = getattr(model, "n_modes", None)
    if isinstance(p, int | np.integer) and not isinstance(p, bool) and p > 0:
        return int(p)
    shapes = getattr(model, "shapes", None)
    if shapes is not None and np.ndim(shapes) == 2:
        return int(np.shape(shapes)[1])
    return 0


def count_argument(value: Any, name: str, low: int = 1) -> int | None:
    """A keyword argument that is a count (``chunk_size=``, ``batch_size=``, ...): None,
    or an integer (Python or numpy, not a bool) ``>= low``, as an int.

    Parameters
    ----------
    value : object
        What the caller gave.
    name : str
        The argument's name, for the message.
    low : int
        The least count accepted.

    Raises
    ------
    InputError
        Naming the argument, in one line.
    """
    if value is None:
        return None
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) \
            or value < low:
        raise InputError(f"{name} must be an integer >= {low} or None, got {value!r}")
    return int(value)
