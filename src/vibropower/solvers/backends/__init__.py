"""The one backend layer: what a backend provides, the registry, and the choice.

Every solver asks :func:`choose` which backend runs a job; nothing else decides numpy
against compiled code.  A result says what ran (``res.backend``).

What a backend provides (:class:`Backend`), each a module or None (None: the numpy code
of the solver modules runs that part):

``chain()``
    The condensation step over a batch of frequencies for a whole chain: ``emm_numba(links,
    sizes, start_kind, start, end_kind, end, sl, rcond, robust, cancellation, terms,
    workers, own)`` returning ``(forces, velocities, extra)`` as
    :func:`vibropower.solvers.emm.emm_chunk`, with ``bytes_per_freq(sizes)``, ``LANES``,
    ``variant(links, start_kind, end_kind)``, ``BUILD_ERRORS``, ``COMPILE_SECONDS``,
    ``split(nf, workers)`` and ``run_all(fn, calls)`` (the thread pool).
``small()``
    Batched small solves: ``schur_batch(A, B, C, extra, probe)`` (``X = A^-1 B``,
    ``P = C X``, rcond), ``tree_batch`` (a tree's whole recursion; its parts' matrices
    handed over as ``table(mats)`` makes them) and ``audit_batch`` (its audit terms).
``audit()``
    The chain audit's passes over the kernel's audit terms: ``audit(...)``,
    ``interface_norms(...)``, ``work(n, nf, calls)``, ``is_cached()``.

A cupy or JAX backend would subclass :class:`Backend`, return modules with those
functions over device arrays, and :func:`register` itself; ``backend="cupy"`` is then
taken by the chain solver (:func:`choose`, and the result says ``"cupy"``), and
``"auto"`` keeps choosing between numpy and numba unless its :class:`CostModel` is given
the new one's prices.  ``Assembly.solve(backend="cupy")`` takes it as well: the tree
recursion runs its ``small()`` (a backend that provides none is refused by name).
"""

from __future__ import annotations

import sys
import warnings
from dataclasses import dataclass
from types import ModuleType
from typing import Protocol

from ...core.errors import BackendError, InputError
from .cost import CostModel


class Settings(Protocol):
    """What :func:`choose` reads of a solve's settings
    (:class:`vibropower.solvers.settings.Settings`, which imports this module)."""

    @property
    def numba(self) -> bool | str: ...  # noqa: D102

    @property
    def numba_solve_work(self) -> float: ...  # noqa: D102

    @property
    def cost_model(self) -> CostModel: ...  # noqa: D102

__all__ = ["Backend", "NumpyBackend", "NumbaBackend", "CostModel", "Job", "register",
           "get", "names", "choose"]


class Backend:
    """What a backend provides; the numpy backend provides nothing beyond the solvers'
    own numpy code (every method None), so it is the reference the others must match.

    Attributes
    ----------
    name : str
        What ``backend=`` and ``res.backend`` say.
    """

    name = "numpy"

    def available(self) -> bool:
        """Whether this backend can run here (its packages import, its code builds)."""
        return True

    def loaded(self) -> bool:
        """Whether its price is paid in this process (nothing left to import)."""
        return True

    def chain(self) -> ModuleType | None:
        """The whole-chain condensation over a batch of frequencies, or None."""
        return None

    def small(self) -> ModuleType | None:
        """Batched small solves and the tree recursion, or None."""
        return None

    def audit(self) -> ModuleType | None:
        """The audit's passes over the kernel's terms, or None."""
        return None

    def audit_ready(self, work: float, cost: CostModel, count: bool = True) -> bool:
        """Whether :meth:`audit`'s passes run now; never for a backend without them.

        Parameters
        ----------
        work : float
            The audit's work, in the units of ``cost.audit_price``.
        cost : CostModel
            Prices their compile (rent or buy).
        count : bool
            Whether to add ``work`` to ``cost``'s rent.
        """
        return False

    def failed(self, exc: Exception) -> None:
        """Mark it unusable in this process after ``exc`` (a build failure), warning once.

        Parameters
        ----------
        exc : Exception
            What the build raised.
        """

    def announce(self, module: ModuleType, which: object = None) -> None:
        """Say on stderr, once per ``which``, that ``module`` is about to compile.

        Parameters
        ----------
        module : module
            One of :meth:`chain`, :meth:`small`, :meth:`audit` (its ``is_cached`` and
            ``COMPILE_SECONDS``).
        which : object, optional
            The specialisation about to compile (the chain kernel's ``variant``).
        """

    def __repr__(self) -> str:
        return f"<backend {self.name!r}>"


class NumpyBackend(Backend):
    """Batched LAPACK through numpy, and frequency-last elimination of the smallest
    blocks (:mod:`vibropower.solvers.kernels`): the solver modules' own code."""


class NumbaBackend(Backend):
    """The compiled kernels (``vibropower[fast]``): :mod:`.._numba` (chain),
    :mod:`.._numba_small` (tree, small solves), :mod:`.._numba_audit` (audit passes).

    Imported on first use only, so ``import vibropower`` never imports numba; a kernel
    that fails to build warns once and the backend is unavailable from then on.  The
    import and compile state live in this instance (the registry's).
    """

    name = "numba"
    _MODULES = {"chain": "_numba", "small": "_numba_small", "audit": "_numba_audit"}

    def __init__(self) -> None:
        self._mods: dict[str, ModuleType | None] = {}
        self._broken = False
        self._announced: set = set()
        self._audit_cached: bool | None = None

    def _load(self, part: str) -> ModuleType | None:
        if self._broken:
            return None
        if part not in self._mods:
            import importlib

            try:
                mod: ModuleType | None = importlib.import_module(
                    f"{__package__.rsplit('.', 1)[0]}.{self._MODULES[part]}")
            except ImportError:
                mod = None
            self._mods[part] = mod
        return self._mods[part]

    def available(self) -> bool:
        """Whether numba imports and the kernels have not failed to build here."""
        return self._load("chain") is not None and self._load("small") is not None

    def loaded(self) -> bool:
        """Whether the chain kernel is imported in this process already."""
        return not self._broken and (
            f"{__package__.rsplit('.', 1)[0]}._numba" in sys.modules)

    def chain(self) -> ModuleType | None:
        """:mod:`vibropower.solvers._numba`, or None where it does not import."""
        return self._load("chain")

    def small(self) -> ModuleType | None:
        """:mod:`vibropower.solvers._numba_small`, or None."""
        return self._load("small") if self._load("chain") is not None else None

    def audit(self) -> ModuleType | None:
        """:mod:`vibropower.solvers._numba_audit`, or None."""
        return self._load("audit") if self._load("chain") is not None else None

    def audit_ready(self, work: float, cost: CostModel, count: bool = True) -> bool:
        """Whether to audit by the compiled passes (the kernel is loaded: they are used
        only on its terms): compiled in this process already, in numba's cache (asked
        once), or ``cost`` buys them now (:meth:`CostModel.buys_audit`; announced on
        stderr, as they compile now).

        Parameters
        ----------
        work : float
            This audit's work (``audit().work(n, nf, calls)``).
        cost : CostModel
            The solve's (``settings.cost_model``).
        count : bool
            False: this audit's work was counted already (a ``keep="power"`` solve
            counts all its chunks' up front).

        Returns
        -------
        bool
        """
        mod = self.audit()
        if mod is None:
            return False
        if mod.compiled():
            return True
        if self._audit_cached is None:
            self._audit_cached = bool(mod.is_cached())
        if self._audit_cached:
            return True
        if not cost.buys_audit(work, count):
            return False
        lo, hi = mod.COMPILE_SECONDS
        print(f"vibropower: compiling the audit's passes (about {lo}-{hi} s; cached "
              "afterwards)", file=sys.stderr, flush=True)
        return True

    def failed(self, exc: Exception) -> None:
        """Warn once and use the numpy paths from now on (same results, up to round-off).

        Parameters
        ----------
        exc : Exception
            What the build raised.
        """
        self._broken = True  # first: the warning may be raised as an error (-W error)
        first = str(exc).splitlines()[0] if str(exc) else ""
        warnings.warn(
            f"vibropower: the compiled kernel (vibropower[fast]) failed to build here "
            f"({type(exc).__name__}: {first}); using the numpy paths", RuntimeWarning,
            stacklevel=3)

    def announce(self, module: ModuleType, which: object = None) -> None:
        """Say once per ``(module, which)`` on stderr when it is not in numba's cache.

        Parameters
        ----------
        module : module
            A kernel module (its ``is_cached`` and ``COMPILE_SECONDS``).
        which : object, optional
            The specialisation about to compile.
        """
        key = (module.__name__, which)
        if key in self._announced:
            return
        self._announced.add(key)
        cached = getattr(module, "is_cached", lambda *_: None)(
            *(() if which is None else (which,)))
        if cached is False:  # None: unknown (say nothing rather than something wrong)
            lo, hi = module.COMPILE_SECONDS
            print(f"vibropower: compiling the solver kernel (first use, about {lo}-{hi} s; "
                  "cached afterwards)", file=sys.stderr, flush=True)


_REGISTRY: dict[str, Backend] = {"numpy": NumpyBackend(), "numba": NumbaBackend()}


def register(backend: Backend) -> None:
    """Add (or replace) a backend under ``backend.name``.

    Parameters
    ----------
    backend : Backend
        Its ``name`` may not be ``"auto"``.
    """
    if not isinstance(backend, Backend) or not isinstance(backend.name, str) \
            or backend.name == "auto":
        raise InputError(f"register: expected a Backend with a name other than 'auto', "
                         f"got {backend!r}")
    _REGISTRY[backend.name] = backend


def get(name: str) -> Backend:
    """The registered backend ``name`` (``"numpy"``, ``"numba"``, ...).

    Parameters
    ----------
    name : str

    Returns
    -------
    Backend
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(f"backend must be one of {', '.join(names())}, "
                         f"got {name!r}") from None


def names() -> tuple[str, ...]:
    """Valid values of ``backend=``: ``"auto"`` and every registered backend."""
    return ("auto", *_REGISTRY)


@dataclass(frozen=True)
class Job:
    """What a solve asks a backend for, as the cost model prices it.

    Attributes
    ----------
    kind : {"chain", "assembly"}
        ``"chain"`` rents (:meth:`CostModel.buys`); ``"assembly"`` decides from its own
        work alone (:meth:`CostModel.per_solve`), so that its path, and any fallback,
        is the same in every process.
    nf : int
        Frequencies.
    sizes : tuple of int
        Each step's (or part's) matrix size.
    given_work : float or None
        The work, where the caller has it and not the sizes.
    """

    kind: str
    nf: int = 0
    sizes: tuple[int, ...] = ()
    given_work: float | None = None

    @property
    def work(self) -> float:
        """Frequencies times the sum of cubed sizes (``OPTIONS["numba_solve_work"]``'s
        measure)."""
        if self.given_work is not None:
            return self.given_work
        return float(self.nf) * sum(m ** 3 for m in self.sizes)


_MISSING = ("backend='numba': the compiled kernel is not available here (numba is not "
            "installed, or failed to build: pip install vibropower[fast])")


def choose(backend: str, job: Job, settings: Settings) -> Backend:
    """The backend that runs ``job``: the one place numpy against compiled is decided.

    Parameters
    ----------
    backend : str
        ``"auto"`` or a registered name (:func:`names`).
    job : Job
        The solve, as the cost model prices it.
    settings : Settings
        The solve's settings: ``numba`` (False: numpy under ``"auto"``; True: numba
        wherever it is available; ``"auto"``: the cost model), ``cost_model`` and
        ``numba_solve_work``.

    Returns
    -------
    Backend

    Raises
    ------
    BackendError
        ``backend`` names a backend that is not available here.
    InputError
        ``backend`` is not a backend's name.
    """
    if backend != "auto":
        chosen = get(backend)
        if not chosen.available():
            raise BackendError(_MISSING if backend == "numba" else
                               f"backend={backend!r} is not available here")
        return chosen
    numpy, numba = _REGISTRY["numpy"], _REGISTRY["numba"]
    if not settings.numba:
        return numpy
    if settings.numba == "auto":
        cost = settings.cost_model
        if job.kind == "assembly":
            if not cost.per_solve(job.work, settings.numba_solve_work):
                return numpy
        elif not cost.buys(cost.predict(job.nf, job.sizes),
                           loaded=numba.loaded() and numba.available()):
            return numpy
    return numba if numba.available() else numpy
