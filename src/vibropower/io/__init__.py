"""Input and output: model files, result files, atomic writes.

The names below are loaded on first use (PEP 562), so that importing one writer (the
package root imports :mod:`.export` and :mod:`.uff`, the providers of
:mod:`vibropower.core.providers`) does not import the model-file reader and its TOML
parser.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "atomic_write",
    "atomic_write_all",
    "ModelSpec",
    "load_model",
    "interfaces_npz_writer",
    "power_csv_writer",
    "read_power_csv",
    "read_uff",
    "write_uff",
]

_WHERE = {
    "atomic_write": "atomic", "atomic_write_all": "atomic",
    "ModelSpec": "model_file", "load_model": "model_file",
    "interfaces_npz_writer": "output", "power_csv_writer": "output",
    "read_power_csv": "output", "read_uff": "uff", "write_uff": "uff",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
