"""Exception and warning classes.

Every error vibropower raises for bad input subclasses both :class:`VibropowerError`
and a built-in (``ValueError`` or ``FileNotFoundError``), so callers may catch either.
"""

from __future__ import annotations

__all__ = [
    "VibropowerError",
    "InputError",
    "ModelFileError",
    "InterfaceError",
    "BoundaryError",
    "SingularSystemError",
    "NotApplicableError",
    "BackendError",
    "NonFiniteResultError",
    "OutputError",
    "NumericalWarning",
    "MissingDependencyError",
    "ParameterError",
    "UncertaintyError",
    "warn_at_caller",
]


class VibropowerError(Exception):
    """Base class of every vibropower error."""


class InputError(VibropowerError, ValueError):
    """A value given to vibropower is wrong: the message names it and what was expected."""


class ModelFileError(InputError):
    """A model file is malformed: the message names the file and the key at fault."""


class InterfaceError(InputError):
    """Two adjacent substructures do not fit: interface sizes or frequency grids differ."""


class BoundaryError(InputError):
    """Boundary values are missing, doubled or of the wrong length."""


class ParameterError(InputError):
    """A named parameter is not one the model has (a derivative, a tolerance): says which."""


class UncertaintyError(InputError):
    """An uncertainty input is invalid (variance < 0, coherence outside [0, 1], no samples)."""


class SingularSystemError(VibropowerError, ArithmeticError):
    """A matrix that must be inverted is singular at some frequencies."""


class NotApplicableError(VibropowerError):
    """A solver cannot represent a substructure (e.g. EMM and a singular impedance)."""


class BackendError(VibropowerError, RuntimeError):
    """The solver backend asked for (``backend="numba"``) cannot run here."""


class NonFiniteResultError(VibropowerError, ArithmeticError):
    """A result holds NaN or inf (overflow, or a singular matrix): it is not written."""


class OutputError(VibropowerError, OSError):
    """A result file cannot be written: the message names the file asked for (never the
    hidden temporary it is written through) and the system's reason."""


class NumericalWarning(UserWarning):
    """Results are computed but their accuracy is in doubt (ill-conditioning, imbalance)."""


class MissingDependencyError(VibropowerError, ImportError):
    """An optional package a feature needs is not installed: the message says which extra."""


def warn_at_caller(message: str, category: type[Warning] = NumericalWarning) -> None:
    """Warn naming the first line outside vibropower, however deep the call.

    A fixed ``stacklevel`` names the caller only from the one path it was counted on;
    a function reached through a provider's slot (``res.plot_power()``) and directly
    (``vp.plot_power(res)``) is a frame apart on the two.

    Parameters
    ----------
    message : str
        The warning's text.
    category : type of Warning
        Default :class:`NumericalWarning`.
    """
    import os
    import sys
    import types
    import warnings

    # the package's folder, with its separator: a sibling "vibropower_x/" is outside
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
    level = 2  # stacklevel 2: the frame that called this one
    frame: types.FrameType | None = sys._getframe(1)
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(here):
        frame = frame.f_back
        level += 1
    warnings.warn(message, category, stacklevel=level)

