"""Small validators shared by the models, with messages that name the model and field."""

from __future__ import annotations

import numpy as np

from ..core.errors import InputError


def positive(value, model: str, field: str, allow_zero: bool = False) -> np.ndarray:
    """Return ``value`` as a float array, requiring every entry > 0 (or >= 0)."""
    try:
        arr = np.asarray(value)
        if arr.dtype.kind not in "iuf":
            raise TypeError  # strings, objects, None, booleans: no number
        arr = arr.astype(float)
    except (TypeError, ValueError):
        raise InputError(f"{model}: {field} must be a number, got {value!r}") from None
    ok = arr >= 0 if allow_zero else arr > 0
    if not np.all(np.isfinite(arr)) or not np.all(ok):
        need = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{model}: {field} must be finite and {need}, got {value!r}")
    return arr


def loss_factor(value, model: str, field: str = "loss_factor") -> np.ndarray:
    """A structural loss factor, 0 <= eta < 10 (an unphysically large value is an error)."""
    arr = positive(value, model, field, allow_zero=True)
    if np.any(arr >= 10):
        raise InputError(f"{model}: {field} must be in [0, 10), got {value!r}")
    return arr


def scalar(arr: np.ndarray, model: str, field: str) -> float:
    """The one number of ``arr``, or an InputError saying that one number is needed."""
    if np.ndim(arr) != 0:
        raise InputError(f"{model}: {field} must be one number, got shape {np.shape(arr)}")
    return float(arr)


def positive_scalar(value, model: str, field: str, allow_zero: bool = False) -> float:
    """One finite number > 0 (or >= 0): :func:`positive` and :func:`scalar` in one."""
    return scalar(positive(value, model, field, allow_zero), model, field)
