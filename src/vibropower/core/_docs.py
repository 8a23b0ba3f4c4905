"""numpy-style docstring sections that several methods share, written once.

:data:`SUBSTRUCTURE` and :data:`DERIVATIVES` are those of every model's ``substructure``
and ``derivatives``: each model documents what its own method computes (the formulas)
and takes these sections, so that the contract every model keeps (frequency first,
``(nf, n, n)``, per unit of the parameter) is written once.  :func:`documented` appends
sections to a method's own docstring (the result types use it for their own repeated
sections too).  In ``core``, not ``models``: the
:class:`~vibropower.core.substructure.Model` protocol documents the same
``substructure``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import TypeVar

__all__ = ["SUBSTRUCTURE", "DERIVATIVES", "documented"]

F = TypeVar("F", bound=Callable)

#: The sections of ``substructure(omega)``.
SUBSTRUCTURE = """\
Parameters
----------
omega : array_like
    Angular frequencies, rad/s, shape ``(nf,)``.

Returns
-------
Substructure
    Its matrices on ``omega``, frequency first: ``(nf, n, n)``."""

#: The sections of ``derivatives(omega, params=None)``.
DERIVATIVES = """\
Parameters
----------
omega : array_like
    Angular frequencies, rad/s, shape ``(nf,)``.
params : str or sequence of str, optional
    Names from :meth:`parameter_names` (default all).

Returns
-------
dict of str to numpy.ndarray
    ``{name: dM/dp}``, each ``(nf, n, n)`` complex: the derivative of the matrix
    :meth:`substructure` stores (same form; the mobility ``Y`` for a model that stores
    one), per unit of the parameter."""


def documented(sections: str) -> Callable[[F], F]:
    """A decorator appending ``sections`` (:data:`SUBSTRUCTURE`, :data:`DERIVATIVES`) to
    the method's own docstring, which says what the method computes.

    Parameters
    ----------
    sections : str
        numpy-style sections, unindented.

    Returns
    -------
    callable
        The decorator; it returns the method itself, its ``__doc__`` completed.
    """
    def deco(fn: F) -> F:
        fn.__doc__ = inspect.cleandoc(fn.__doc__ or "") + "\n\n" + sections
        return fn
    return deco
