"""Validated tuning settings of the progressive solvers, and the backend choice.

(Module ``settings``, so that ``vibropower.solvers.options`` is the context manager.)

:data:`OPTIONS` is a mapping with a fixed set of keys, each checked on assignment, so a
typo or a bad value fails where it is made (an :class:`~vibropower.core.errors.InputError`
naming the key) instead of being ignored deep inside a solver.  :func:`options` changes
settings for a block and restores them on exit.  The top-level driver reads the mapping
once per solve (:meth:`Options.snapshot`) and passes the frozen :class:`Settings` down.

Keys
----
``"chunk_size"``
    Frequencies per chunk, or ``None`` to pick it from ``"memory_budget"``.  The
    recursions store ``O(n r^2)`` numbers per frequency for the back substitution, so a
    long chain is solved a frequency chunk at a time to bound memory.
``"memory_budget"``
    Bytes of recursion storage per chunk when ``chunk_size`` is None.
``"small_r"``
    Largest pivot-block size sent to the frequency-last elimination
    (:mod:`vibropower.solvers.kernels`) instead of LAPACK; LAPACK's per-matrix
    overhead loses to vectorised elimination only for the smallest blocks.
``"max_chunk"``
    Cap on the automatic chunk for the LAPACK path: step arrays of a few hundred
    frequencies stay in cache and in malloc's arena (no page faults), which measured
    5-15 % faster than one big chunk; 0 or None: no cap.
``"robust_velocity"``
    Where recovering ``V_k`` from ``S_k``'s inputs cancels (an isolator with a small mid
    mass), recover it from ``S_(k-1)``'s outputs too and keep the better, per frequency
    (costs 3-8 % of a solve; gains up to ~4 digits in such velocities).
``"numba"``
    With ``backend="auto"``, whether to run on the compiled kernels
    (:mod:`vibropower.solvers.backends`): ``"auto"`` (the default) when the cost model
    says they pay (``"cost_model"``), so that small jobs never pay numba's import; True
    whenever numba is installed and the kernel covers the solve; False means the numpy
    path.  An assembly's solve under ``backend="auto"`` counts its own work only,
    against ``"numba_solve_work"``: which solver it takes, and any fallback, must not
    depend on what the process solved before.
``"cost_model"``
    The :class:`~vibropower.solvers.backends.CostModel` of ``numba="auto"`` for chains:
    rent (the measured wall time of the numpy recursion) or buy (numba's import, ~0.8 s),
    its state held in the instance; assign a new one for a fresh count, or
    ``CostModel(price=0)`` to buy at once.
``"numba_work"``
    Deprecated (a ``DeprecationWarning``): the old cost model's threshold in units of
    work (frequencies times the sum of cubed matrix sizes).  Assigning it sets
    ``"cost_model"`` to ``CostModel(price=numba_work * 2e-9)``, the seconds it stood for.
``"numba_solve_work"``
    With ``numba="auto"``, the work (frequencies times the sum over the parts of the cube
    of each one's matrix size) from which one assembly solve under ``backend="auto"``
    runs on the compiled kernels, whatever the process solved before: the numpy and
    compiled paths round differently, and the audit's fallback thresholds must see the
    same numbers in every process.  Below it a solve takes milliseconds on numpy (the
    two-rafts example: 3e5); above it the kernels save more per solve and a study of a
    few solves repays numba's import.
``"numba_r"``
    Largest interface size sent to the compiled kernel (its unblocked LU loses to
    LAPACK on large blocks).
``"rcond"``
    Compute the per-frequency conditioning estimate returned as ``matrices["rcond"]``.
``"workers"``
    Threads the compiled kernel runs on, each on its own range of frequency blocks
    (results do not depend on it, bit for bit); default the number of cores this process
    may use (``os.sched_getaffinity``), 1 the serial kernel.  The numpy path is serial
    (its LAPACK calls use the BLAS threads).  The dense direct solve runs its
    per-frequency factorisations on as many threads, each on one BLAS thread (results
    bit for bit those of one worker).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, MutableMapping
from contextlib import contextmanager
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from ..core.errors import InputError
from . import backends
from .backends.cost import CostModel


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask), at least 1."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)

__all__ = ["OPTIONS", "Options", "Settings", "options", "BACKENDS", "check_backend",
           "backend_for_work"]

#: Values of the ``backend`` argument of the solvers when the package is imported (the
#: registry, :func:`vibropower.solvers.backends.names`, may hold more later).
BACKENDS = ("auto", "numpy", "numba")


@dataclass(frozen=True)
class Settings:
    """One solve's settings, read once from :data:`OPTIONS` by the top-level driver.

    Made by :meth:`Options.snapshot`, which validates every value; the fields are the
    keys of :data:`OPTIONS` (the module docstring says what each does).

    Attributes
    ----------
    chunk_size : int or None
        Frequencies per chunk (>= 1); None: chosen from ``memory_budget``.
    memory_budget : float
        Bytes of recursion storage per chunk when ``chunk_size`` is None (> 0); default
        256e6.
    small_r : int
        Largest pivot block (>= 0) eliminated by :mod:`vibropower.solvers.kernels`
        instead of LAPACK; default 2.
    max_chunk : int or None
        Cap on the automatic chunk of the numpy (LAPACK) path; 0 or None: no cap;
        default 512.
    rcond : bool
        Compute the per-frequency conditioning estimate ``matrices["rcond"]``; default
        True.
    robust_velocity : bool
        Recover a cancelling ``V_k`` from both sides and keep the better; default True.
    numba : bool or "auto"
        Whether ``backend="auto"`` uses the compiled kernel: True when installed,
        False never, ``"auto"`` (default) once the cost model says it pays.
    numba_r : int
        Largest interface size (>= 0) the compiled kernel takes; default 16.
    cost_model : CostModel
        Rent or buy of the compiled chain kernel under ``numba="auto"``
        (:class:`~vibropower.solvers.backends.CostModel`); default one per process.
    numba_solve_work : float
        The same measure for one assembly solve alone (>= 0), from which
        ``backend="auto"`` takes the compiled kernels (:func:`backend_for_work`);
        default 2e6.
    workers : int
        Threads of the compiled kernel (>= 1); default the cores this process may use
        (:data:`OPTIONS` counts them once, at import).
    """

    chunk_size: int | None = None
    memory_budget: float = 256e6
    small_r: int = 2
    max_chunk: int | None = 512
    rcond: bool = True
    robust_velocity: bool = True
    numba: bool | str = "auto"
    numba_r: int = 16
    # not compared: a snapshot is the same settings whatever its model has rented
    cost_model: CostModel = field(default_factory=CostModel, compare=False)
    numba_solve_work: float = 2e6
    workers: int = field(default_factory=usable_cores)


def _bool(key: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise InputError(f"option {key!r} must be True or False, got {v!r}")
    return v


def _bool_or_auto(key: str, v: Any) -> bool | str:
    if v == "auto" and isinstance(v, str):
        return v
    if not isinstance(v, bool):
        raise InputError(f"option {key!r} must be True or False, or 'auto', got {v!r}")
    return v


def _nonnegative(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
        raise InputError(f"option {key!r} must be a number >= 0, got {v!r}")
    return float(v)


def _int(low: int, none: bool = False) -> Callable[[str, Any], int | None]:
    def check(key: str, v: Any) -> int | None:
        if v is None and none:
            return None
        if isinstance(v, bool) or not isinstance(v, int) and not (
                isinstance(v, float) and v.is_integer()):
            raise InputError(f"option {key!r} must be an integer >= {low}"
                             f"{' or None' if none else ''}, got {v!r}")
        if v < low:
            raise InputError(f"option {key!r} must be >= {low}, got {v!r}")
        return int(v)
    return check


def _cost_model(key: str, v: Any) -> CostModel:
    if not isinstance(v, CostModel):
        raise InputError(f"option {key!r} must be a vibropower.solvers.backends.CostModel, "
                         f"got {v!r}")
    return v


#: Seconds a unit of the deprecated ``numba_work`` stood for (the old model's rate).
_WORK_SECONDS = 2e-9


def _translate(key: str, value: Any, stacklevel: int = 4) -> tuple[str, Any]:
    """The deprecated ``numba_work`` as the ``cost_model`` it stands for (the warning
    ``stacklevel`` frames up: the line that set it)."""
    if key != "numba_work":
        return key, value
    import warnings

    warnings.warn("OPTIONS['numba_work'] is deprecated: set OPTIONS['cost_model'] = "
                  "CostModel(price=seconds) (vibropower.solvers.backends)",
                  DeprecationWarning, stacklevel=stacklevel)
    return "cost_model", CostModel(price=_nonnegative(key, value) * _WORK_SECONDS)


def _positive(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
        raise InputError(f"option {key!r} must be a number > 0, got {v!r}")
    return float(v)


_CHECKS: dict[str, Callable[[str, Any], Any]] = {
    "chunk_size": _int(1, none=True),
    "memory_budget": _positive,
    "small_r": _int(0),
    "max_chunk": _int(0, none=True),
    "rcond": _bool,
    "robust_velocity": _bool,
    "numba": _bool_or_auto,
    "numba_r": _int(0),
    "cost_model": _cost_model,
    "numba_solve_work": _nonnegative,
    "workers": _int(1),
}
_DEFAULTS = {f.name: f.default_factory() if f.default is MISSING  # type: ignore[operator]
             else f.default for f in fields(Settings)}


def _default(key: str) -> Any:
    """``key``'s default: a fresh :class:`CostModel` for ``"cost_model"`` (its state is
    its own), else the value of :data:`_DEFAULTS`."""
    return CostModel() if key == "cost_model" else _DEFAULTS[key]


class Options(MutableMapping):
    """A mapping of the solver settings that refuses unknown keys and bad values.

    Reads and assignments work as on a dict (``OPTIONS["numba"] = False``); deleting a
    key, or :meth:`clear`, restores its default (the set of keys is fixed).
    """

    def __init__(self) -> None:
        self._values = dict(_DEFAULTS)

    def __getitem__(self, key: str) -> Any:
        try:
            return self._values[key]
        except KeyError:
            raise _unknown(key) from None

    def __setitem__(self, key: str, value: Any) -> None:
        key, value = _translate(key, value, 3)
        if key not in _CHECKS:
            raise _unknown(key)
        self._values[key] = _CHECKS[key](key, value)

    def __delitem__(self, key: str) -> None:
        if key not in _DEFAULTS:
            raise _unknown(key)
        self._values[key] = _default(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __repr__(self) -> str:
        return f"Options({self._values!r})"

    def clear(self) -> None:
        """Restore every default (the keys are fixed, so nothing is removed; the cost
        model is a new one, with nothing rented)."""
        self._values = {k: _default(k) for k in _DEFAULTS}

    def update(self, *args, **kwargs) -> None:
        """As :meth:`dict.update`, validated as a whole: nothing changes if one is bad.

        Parameters
        ----------
        *args : mapping or iterable of (key, value) pairs, optional
            At most one, as for :class:`dict`.
        **kwargs
            Further ``key=value`` settings.

        Raises
        ------
        InputError
            An unknown key or a bad value (named).
        """
        self._update(dict(*args, **kwargs), 4)

    def _update(self, new: dict, stacklevel: int) -> None:
        checked = {}
        for k, v in (_translate(*kv, stacklevel + 1) for kv in new.items()):
            if k not in _CHECKS:
                raise _unknown(k)
            checked[k] = _CHECKS[k](k, v)
        self._values.update(checked)

    def snapshot(self, **overrides: Any) -> Settings:
        """The current settings, frozen, with ``overrides`` (validated) applied.

        Parameters
        ----------
        **overrides
            ``key=value`` for this snapshot only; a value of None keeps the process-wide
            setting (so ``chunk_size=None`` cannot be forced here).

        Returns
        -------
        Settings

        Raises
        ------
        InputError
            An unknown key or a bad value (named).
        """
        values = dict(self._values)
        for k, v in (_translate(*kv, 4) for kv in overrides.items()):
            if k not in _CHECKS:
                raise _unknown(k)
            if v is not None:  # None: keep the process-wide value
                values[k] = _CHECKS[k](k, v)
        return Settings(**values)


def _unknown(key: Any) -> InputError:
    return InputError(f"unknown solver option {key!r}; valid options: {', '.join(_DEFAULTS)}")


#: The process-wide solver settings; see the module docstring.
OPTIONS = Options()


@contextmanager
def options(**changes: Any) -> Iterator[Options]:
    """Change solver settings for a block, restoring the previous ones on exit.

    >>> with vibropower.options(numba=False, chunk_size=128):  # doctest: +SKIP
    ...     res = chain.solve(force_in=[1.0], velocity_out=0)

    Parameters
    ----------
    **changes
        ``key=value`` for any key of :data:`OPTIONS` (``chunk_size``, ``numba``, ...),
        validated as :meth:`Options.update` does.

    Yields
    ------
    Options
        :data:`OPTIONS` itself, changed; every key is restored on exit, also on error.

    Raises
    ------
    InputError
        For an unknown key or a bad value, before anything changes.
    """
    old = dict(OPTIONS)
    OPTIONS._update(changes, 5)  # the warning of a deprecated key names the with-line
    try:
        yield OPTIONS
    finally:
        OPTIONS.update(old)


def check_backend(backend: Any) -> str:
    """``backend`` if it is ``"auto"`` or a registered backend, else an InputError naming it.

    Parameters
    ----------
    backend : object
        The ``backend`` argument of a solve: ``"auto"``, ``"numpy"``, ``"numba"`` or a
        backend added by :func:`vibropower.solvers.backends.register` (only a str passes).

    Returns
    -------
    str
        ``backend``, unchanged.
    """
    if not isinstance(backend, str) or backend not in backends.names():
        raise InputError(f"backend must be one of {', '.join(backends.names())}, "
                         f"got {backend!r}")
    return backend


def backend_for_work(work: float, settings: Settings) -> str:
    """The backend of ``backend="auto"`` for one assembly solve of ``work``.

    :func:`vibropower.solvers.backends.choose` of an assembly job: from the settings and
    this solve alone, so that the same system with the same options takes the same path
    in any process (a kernel that failed to build in this process counts as not
    installed: it warned).

    Parameters
    ----------
    work : float
        Frequencies times the sum over the parts (or steps) of the cube of each one's
        matrix size.
    settings : Settings
        The solve's settings (:meth:`Options.snapshot`).

    Returns
    -------
    str
        ``"numpy"`` or ``"numba"``.
    """
    return backends.choose("auto", backends.Job("assembly", given_work=work), settings).name
