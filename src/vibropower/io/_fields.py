"""Typed reading of TOML tables with messages that say where a value is and what it must be.

Nothing here evaluates text as code: numbers come from the TOML parser, complex numbers
from Python's ``complex()`` constructor, which only parses literals.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

import numpy as np

from ..core.errors import ModelFileError

__all__ = ["Table", "REQUIRED", "type_name", "as_complex", "coherence_averages",
           "check_coherence"]

REQUIRED = object()


def type_name(value: Any) -> str:
    """The TOML name of a parsed value's type, for messages."""
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__}"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def as_complex(value: Any, where: str) -> complex:
    """A number, or a string Python's ``complex()`` reads (e.g. ``"0.5-0.25j"``)."""
    if _is_number(value):
        return complex(value)
    if isinstance(value, str):
        try:
            return complex(value.replace(" ", ""))
        except ValueError:
            pass
    raise ModelFileError(f"{where} must be a number or a complex string like '1-2j', got {value!r}")


class Table:
    """A TOML table under validation.

    Parameters
    ----------
    data : dict
        The parsed table.
    where : str
        Its location for messages, e.g. ``"raft.toml: substructure 2 ('upper')"``.
    allowed : iterable of str
        Valid keys; any other key is rejected, naming the nearest valid one.
    """

    def __init__(self, data: Any, where: str, allowed: Iterable[str]) -> None:
        if not isinstance(data, dict):
            raise ModelFileError(f"{where} must be a table, got {type_name(data)}")
        self.data = data
        self.where = where
        allowed = list(allowed)
        for key in data:
            if key not in allowed:
                near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                valid = ", ".join(sorted(allowed))
                raise ModelFileError(f"{where}: unknown key {key!r}{hint}; valid keys: {valid}")

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            raise ModelFileError(f"{self.where}: missing required key {key!r}")
        return default

    def _wrong(self, key: str, what: str, value: Any) -> ModelFileError:
        return ModelFileError(
            f"{self.where}: {key} must be {what}, got {type_name(value)} {value!r}"
        )

    def number(self, key: str, default: Any = REQUIRED) -> Any:
        """A float (TOML integer or float)."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if not _is_number(v):
            raise self._wrong(key, "a number", v)
        return float(v)

    def integer(self, key: str, default: Any = REQUIRED) -> Any:
        """An integer."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._wrong(key, "an integer", v)
        return v

    def string(self, key: str, default: Any = REQUIRED, choices: Iterable[str] | None = None):
        """A string, optionally one of ``choices``."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if not isinstance(v, str):
            raise self._wrong(key, "a string", v)
        if choices is not None and v not in choices:
            choices = list(choices)
            near = difflib.get_close_matches(v, choices, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise ModelFileError(
                f"{self.where}: {key} must be one of {', '.join(map(repr, choices))}, "
                f"got {v!r}{hint}"
            )
        return v

    def boolean(self, key: str, default: Any = REQUIRED) -> Any:
        """A boolean."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if not isinstance(v, bool):
            raise self._wrong(key, "true or false", v)
        return v

    def numbers(self, key: str, default: Any = REQUIRED, scalar: bool = True) -> Any:
        """A number or an array of numbers (``scalar=False``: an array only)."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if scalar and _is_number(v):
            return float(v)
        if not isinstance(v, list) or not v or not all(_is_number(x) for x in v):
            what = (
                "a number or a non-empty array of numbers"
                if scalar
                else ("a non-empty array of numbers")
            )
            raise self._wrong(key, what, v)
        return np.array(v, dtype=float)

    def matrix(self, key: str, default: Any = REQUIRED) -> Any:
        """A rectangular array of arrays of numbers, as a 2-D float array."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        ok = (
            isinstance(v, list)
            and v
            and all(isinstance(row, list) and all(_is_number(x) for x in row) for row in v)
        )
        if not ok or len({len(row) for row in v}) != 1:
            raise self._wrong(key, "a rectangular array of arrays of numbers", v)
        return np.array(v, dtype=float)

    def tables(self, key: str, default: Any = REQUIRED) -> list:
        """An array of tables."""
        v = self._get(key, default)
        if v is default and key not in self.data:
            return v
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self._wrong(key, "an array of tables", v)
        return v

    def raw(self, key: str, default: Any = REQUIRED) -> Any:
        """The value as parsed, unchecked."""
        return self._get(key, default)


def check_coherence(t: Table, g2: np.ndarray) -> None:
    """Refuse a measured part's ``coherence`` outside ``(0, 1]`` (one number or an array)."""
    bad = ~np.isfinite(g2) | (g2 <= 0) | (g2 > 1)
    if np.any(bad):
        got = g2 if g2.ndim == 0 else g2[bad].flat[0]
        raise ModelFileError(f"{t.where}: coherence must be in (0, 1], got {float(got)!r}")


def coherence_averages(t: Table) -> int | None:
    """A measured part's ``averages``: required with ``coherence`` (an integer >= 1),
    refused without it, None when neither is given (the FRF noise is estimated from
    both: ``mobility`` and ``uff`` parts alike)."""
    if "coherence" not in t:
        if "averages" in t:
            raise ModelFileError(f"{t.where}: averages needs coherence (the FRF's noise is "
                                 "estimated from both)")
        return None
    averages = t.integer("averages")
    if averages < 1:
        raise ModelFileError(f"{t.where}: averages must be an integer >= 1, got {averages}")
    return averages

