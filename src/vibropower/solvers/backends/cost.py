"""The cost model of ``backend="auto"``: when compiled code pays for itself.

Compiled code has a price paid once per process (importing numba and loading the cached
kernel, ~0.8 s; compiling the audit's passes, ~2.5 s when they are not cached) and saves
time on every solve after.  A :class:`CostModel` decides *rent or buy*: run the numpy
path (pay rent) until the rent paid, with this solve's predicted rent added, reaches the
price, then buy.  That is never more than about twice the better choice in hindsight
(the ski-rental bound), whatever the run of solves that follows.

The kernel's rent is the **measured** wall time of the numpy recursion (the solver times
each chunk it runs on numpy under ``backend="auto"``); this solve's rent before it runs
is predicted by :meth:`CostModel.predict`, a model calibrated on this machine's numpy
path with a per-step term (``docs/benchmarks.md``: within 2x of measured at r = 3, 4, 6,
12).  The audit passes' rent is counted in their own work units (substructures times
frequencies, with a per-call term), as before.

The state (rent paid, what was bought) lives in the instance, which is injectable:
``OPTIONS["cost_model"]`` holds the process's (a new one after ``OPTIONS.clear()``),
``with options(cost_model=CostModel())`` uses another, and ``CostModel(price=0)`` buys
the kernel at once (the test suite's; the audit passes still rent up to
``audit_price``).  An assembly solve does not rent: it decides from its own work alone
(:meth:`CostModel.per_solve`), so that the same system takes the same path in every
process (issue 24; docs/theory.md, "auto").
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

from ...core.errors import InputError

__all__ = ["CostModel"]


@dataclass
class CostModel:
    """Rent-or-buy of the compiled kernels, with its state in the instance.

    Parameters
    ----------
    price : float
        Seconds that buying the compiled chain kernel costs once per process (importing
        numba, loading the cached kernel); default 0.8, measured 0.75-0.9 s here.
    per_cube : float
        The numpy recursion's seconds per frequency and step per cubed step-matrix size
        (a step of an r-DOF two-port has a 2r x 2r matrix).
    per_step : float
        The numpy recursion's seconds per frequency and step, whatever its size (the
        per-matrix overhead of the batched LAPACK calls).
    audit_price : float
        The audit passes' compile, in their work units (substructures times
        frequencies): the numpy audit costs ~2e-7 s per unit, ~1e-7 of which the passes
        save, so ~2.2 s of compile is repaid at 3e7.

    Attributes
    ----------
    rent : float
        Seconds of numpy recursion paid under ``backend="auto"`` so far.
    audit_rent : float
        Audit work (units of ``audit_price``) done by the numpy audit so far.
    bought : set of str
        What this model decided to buy (``"kernel"``, ``"audit"``).
    """

    price: float = 0.8
    per_cube: float = 6e-10
    per_step: float = 1.4e-6
    audit_price: float = 3e7
    rent: float = 0.0
    audit_rent: float = 0.0
    bought: set[str] = field(default_factory=set)
    # one model is shared by the threads a process solves on (users', Dask's)
    _lock: Any = field(default_factory=threading.Lock, init=False, repr=False,
                       compare=False)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_lock", None)  # a lock does not pickle: a new one on the other side
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def __post_init__(self) -> None:
        for name in ("price", "per_cube", "per_step", "audit_price"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v >= 0:
                raise InputError(f"CostModel: {name} must be a number >= 0, got {v!r}")

    def predict(self, nf: int, sizes: tuple[int, ...]) -> float:
        """Seconds the numpy recursion is predicted to take.

        Parameters
        ----------
        nf : int
            Frequencies.
        sizes : tuple of int
            Each step's matrix size (``2r`` for a two-port between r-DOF interfaces).

        Returns
        -------
        float
            ``nf * sum(per_cube * m**3 + per_step)`` over the steps.
        """
        return float(nf) * sum(self.per_cube * m ** 3 + self.per_step for m in sizes)

    def buys(self, predicted: float, loaded: bool = False) -> bool:
        """Whether a solve predicted to cost ``predicted`` s on numpy runs compiled.

        Parameters
        ----------
        predicted : float
            :meth:`predict` of this solve.
        loaded : bool
            The kernel is loaded in this process already (its price is paid).

        Returns
        -------
        bool
            True once bought (or loaded), or when the rent paid plus ``predicted``
            reaches :attr:`price`.
        """
        with self._lock:
            if loaded or "kernel" in self.bought or self.rent + predicted >= self.price:
                self.bought.add("kernel")
                return True
            return False

    def pay(self, seconds: float) -> None:
        """Add ``seconds`` of measured numpy recursion to the rent.

        Parameters
        ----------
        seconds : float
            Wall time of a chunk the numpy path ran under ``backend="auto"``.
        """
        with self._lock:
            self.rent += max(float(seconds), 0.0)

    def buys_audit(self, work: float, count: bool = True) -> bool:
        """Whether to compile the audit's passes now (rent or buy in audit work units).

        Parameters
        ----------
        work : float
            This audit's work (:func:`vibropower.solvers._numba_audit.work`).
        count : bool
            False: this audit's work was counted already.

        Returns
        -------
        bool
        """
        with self._lock:
            if "audit" in self.bought:
                return True
            if not count:
                return False
            self.audit_rent += work
            if self.audit_rent < self.audit_price:
                return False
            self.bought.add("audit")
            return True

    @staticmethod
    def per_solve(work: float, threshold: float) -> bool:
        """The assembly rule: compiled iff this solve's own ``work`` reaches ``threshold``.

        Parameters
        ----------
        work : float
            Frequencies times the sum of the parts' (or steps') cubed sizes.
        threshold : float
            ``OPTIONS["numba_solve_work"]``.

        Returns
        -------
        bool
        """
        return work >= threshold
