"""Results of a chain solve: interface forces, velocities, power flow, dissipation."""

from __future__ import annotations

import warnings
from dataclasses import FrozenInstanceError, dataclass, replace
from typing import ClassVar

import numpy as np

from ..core import providers
from ..core._docs import documented
from ..core.conventions import power
from ..core.dofs import parse_ref
from ..core.errors import InputError
from ..core.tolerances import BALANCE_TOL, RCOND_TOL
from .assembly_result import AssemblyResult
from .system import System, chain_path, dof_fields, part_names

__all__ = ["Result", "SolveTerms", "is_chain_result"]

#: What a chain result's ``forces`` / ``velocities`` say: both are spelt otherwise now.
_RENAMED = ("Result.{what} of a chain is its tuple of {per} per interface: read "
            "res.interface_{what} (or res.{k}(k)); on every result {what} is the (nf, N) "
            "array over DOFs, which a chain's result gives as res.dof_{what}")

#: The DOF view a chain result builds on demand (not pickled).
_VIEW = ("_system", "_dof_cache")

#: The sections of the four kept-matrix accessors (:meth:`Result.equivalent_mobility` ..).
_KEPT_MATRIX = """\
Parameters
----------
k : int
    Interface number, ``1 .. n+1``.

Raises
------
InputError
    If the matrix was not kept (solve with ``keep_matrices=True`` and the method that
    produces it), ``k`` is not an interface number, or the matrix is not defined at
    ``k`` for this boundary case."""


#: The sections of :meth:`Result.force` and :meth:`Result.velocity`.
_INTERFACE_OR_DOF = """\
Parameters
----------
k : int or str
    Interface number, ``1 .. n+1``, or a DOF reference ``"name.dof"``.

Raises
------
InputError
    If ``k`` is not an interface number, or the solve kept only the powers
    (``keep="power"``)."""


@dataclass(frozen=True)
class SolveTerms:
    """What a chain's solver hands its audit besides the forces and velocities: a typed
    record (the solvers' chunks carry these under string keys; the engine takes them
    into this at the result's boundary, :meth:`take`).

    Attributes
    ----------
    own : tuple or None
        The compiled kernel's audit terms (:class:`vibropower.solvers.terms.AuditTerms`:
        per substructure ``|Y|``, ``1/2 Re(x^H Y x)`` and which are valid, per interface
        ``|F_k|^2``, ``|V_k|^2``, ``P_k``), or None where the kernel did not run.
    stacks : tuple or None
        A ``keep="power"`` chunk's stacked forces and velocities and their column
        offsets, as the kernel wrote them.
    norms : tuple or None
        A ``keep="power"`` chunk's interface norms ``(|F_k|, |V_k|)``, ``(n+1, nf)``
        each, instead of its values.
    counted : bool
        The audit's work was counted in the cost model's rent already (a
        ``keep="power"`` solve counts all its chunks' up front).
    """

    own: tuple | None = None
    stacks: tuple | None = None
    norms: tuple | None = None
    counted: bool = False

    #: The solvers' keys for these fields.
    KEYS = {"own_terms": "own", "stacks": "stacks", "norms": "norms", "counted": "counted"}

    @classmethod
    def take(cls, mats: dict) -> SolveTerms | None:
        """The terms out of a solver's ``matrices`` dict (removed from it: what stays is
        what users read, the kept matrices and ``"rcond"``), or None if it has none.

        Parameters
        ----------
        mats : dict
            A solver's or a chunk's ``matrices`` / ``extra``; changed in place.
        """
        got = {field: mats.pop(key) for key, field in cls.KEYS.items() if key in mats}
        return cls(**got) if got else None


class Result(AssemblyResult):
    """Forces, velocities and power flow at every interface of a solved chain.

    A chain's result is the one result type, :class:`~vibropower.AssemblyResult`, of the
    system the chain is (:meth:`vibropower.Chain.system`: ``S_k``'s outputs joined to
    ``S_(k+1)``'s inputs, the end values as forces and prescribed velocities), with the
    paper's interface-numbered view on it: ``force(k)``, ``velocity(k)``, ``power(k)``,
    ``dissipated(k)``.  So ``isinstance(res, vp.AssemblyResult)`` holds and every
    accessor over DOFs answers for a chain too (:attr:`system`, :attr:`dofs`,
    :meth:`index`, :attr:`dof_forces`, :meth:`dof_powers`, :meth:`source_powers`,
    :meth:`part_slice`), read from the interface values without solving again.
    :meth:`input_power` is what the end values deliver, as on every result.  Where a
    chain's word differs, it says so: :meth:`powers` is deprecated
    (:meth:`interface_powers`); :meth:`check`, :meth:`to_xarray`, :meth:`to_dataframe`
    and :meth:`plot_power` are the chain's, over interfaces (:meth:`as_assembly_result`
    gives the assembly's, over DOFs).

    Interfaces are numbered 1..n+1 as in the paper; see :mod:`vibropower.core.conventions`.

    Attributes
    ----------
    omega : numpy.ndarray
        Angular frequencies, rad/s, shape ``(nf,)``.
    interface_forces, interface_velocities : tuple of numpy.ndarray
        ``F_k`` (N) and ``V_k`` (m/s), ``k = 1..n+1``, each ``(nf, r_k)``: the
        constructor's ``forces`` and ``velocities``.  Reading them as ``res.forces``,
        ``res.velocities`` is deprecated: on every other result those are the
        ``(nf, N)`` arrays over DOFs, which a chain's gives as :attr:`dof_forces`,
        :attr:`dof_velocities`.
    names : tuple of str
        Substructure names, as given (:attr:`system` names repeats ``#2``).
    case : int
        Boundary case 1-4 of the paper.
    method : str
        ``"emm"``, ``"eim"`` or ``"direct"``: the solver that produced this result.
    backend : str
        What ran the solve: ``"numpy"`` (numpy and LAPACK) or ``"numba"`` (the compiled
        kernel).
    matrices : dict
        Equivalent matrices and transmissibilities when the solve kept them.
    notes : tuple of str
        Why solvers tried before ``method`` were not applicable.
    substructures : tuple of Substructure
        The chain that was solved, for :meth:`check`.
    kept : {"all", "power"}
        What the solve kept (``Chain.solve(keep=...)``): ``"power"`` keeps only the
        interface powers, ``power_values`` ``(nf, n+1)``; ``forces`` and ``velocities``
        are then empty and :meth:`force` / :meth:`velocity` raise
        :class:`~vibropower.core.errors.InputError`.
    power_values : numpy.ndarray or None
        ``P_k`` of every interface, column ``k-1``, when ``kept == "power"``.
    audit : CheckReport or None
        With ``kept == "power"``, the audit made while solving (``check=True``): the
        only one possible, as F and V are gone; :meth:`check` returns it.
    terms : SolveTerms or None
        What the solver computed for the audit while it solved (the compiled kernel's
        terms), or None.

    Examples
    --------
    A 2 kg mass on a grounded spring (``K = 1e4`` N/m, loss factor 0.1) driven by 1 N:
    interface 1 is the force on the mass, interface 2 the mass on the spring, interface 3
    the ground (no DOFs).

    >>> import numpy as np, vibropower as vp
    >>> m, K, eta = 2.0, 1e4, 0.1
    >>> w = np.array([10.0, 100.0])
    >>> chain = vp.Chain([vp.Mass(m, ports=2), vp.Spring(K, eta, ports=1)], omega=w)
    >>> res = chain.solve(force_in=1.0, velocity_out=[])
    >>> res.force(1).shape, res.velocity(1).shape, res.force(3).shape  # (nf, r_k)
    ((2, 1), (2, 1), (2, 0))
    >>> [f"{abs(v):.4g}" for v in res.velocity(1)[:, 0]]  # |V_1|, m/s
    ['0.001015', '0.00995']
    >>> [f"{abs(f):.4g}" for f in res.force(2)[:, 0]]  # |F_2|, the spring's force, N
    ['1.02', '1']
    >>> Z = 1j * w * m + K * (1 + 1j * eta) / (1j * w)  # mass + spring impedance, N s/m
    >>> P = 0.5 * np.real(1 / Z)  # the closed form of P_1 = 1/2 Re(F^* V), W
    >>> [f"{p:.4g}" for p in res.power(1)]
    ['5.153e-05', '0.000495']
    >>> bool(np.allclose(res.power(1), P, rtol=1e-12))
    True
    >>> bool(np.allclose(res.power(2), P, rtol=1e-12))  # the rigid mass absorbs nothing
    True
    """

    is_chain: ClassVar[bool] = True
    # what __init__ stores (a plain class over the frozen dataclass: the fields differ)
    _omega: np.ndarray
    _forces: tuple
    _velocities: tuple
    _names: tuple
    case: int
    matrices: dict
    substructures: tuple
    power_values: np.ndarray | None  # type: ignore[assignment]  # (nf, n+1) interfaces
    terms: SolveTerms | None

    def __init__(self, omega: np.ndarray, forces, velocities, names, case: int,
                 method: str, matrices: dict | None = None, notes: tuple = (),
                 substructures: tuple = (), kept: str = "all",
                 power_values: np.ndarray | None = None, audit: object = None,
                 backend: str = "numpy", terms: SolveTerms | None = None) -> None:
        """A chain's solution from its interface values.

        Parameters
        ----------
        forces, velocities : sequence of numpy.ndarray
            ``F_k``, ``V_k``, ``(nf, r_k)`` per interface (:attr:`interface_forces`).
        omega, names, case, method, matrices, notes, substructures, kept, power_values
            As the attributes above.
        audit, backend, terms
            As the attributes above.
        """
        put = object.__setattr__  # frozen, as every result is
        put(self, "_omega", omega)
        put(self, "_forces", tuple(forces))
        put(self, "_velocities", tuple(velocities))
        put(self, "_names", tuple(names))
        put(self, "case", case)
        put(self, "method", method)
        put(self, "matrices", {} if matrices is None else matrices)
        put(self, "notes", tuple(notes))
        put(self, "substructures", tuple(substructures))
        put(self, "kept", kept)
        put(self, "power_values", power_values)
        put(self, "audit", audit)
        put(self, "backend", backend)
        put(self, "terms", terms)

    def __setattr__(self, name: str, value) -> None:
        raise FrozenInstanceError(f"cannot assign to field {name!r}")

    def __delattr__(self, name: str) -> None:
        raise FrozenInstanceError(f"cannot delete field {name!r}")

    def __getstate__(self) -> dict:
        # the DOF view is rebuilt on demand: a pickled result carries its interfaces once
        return {k: v for k, v in self.__dict__.items() if k not in _VIEW}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    # -- what the chain holds ------------------------------------------------------------
    @property
    def omega(self) -> np.ndarray:
        """Angular frequencies, rad/s, ``(nf,)``."""
        return self._omega

    @property
    def names(self) -> tuple:
        """Substructure names, as the chain gave them."""
        return self._names

    @property
    def interface_forces(self) -> tuple:
        """``F_k``, N, ``(nf, r_k)`` per interface ``k = 1..n+1`` (empty for a
        ``keep="power"`` result)."""
        return self._forces

    @property
    def interface_velocities(self) -> tuple:
        """``V_k``, m/s, ``(nf, r_k)`` per interface ``k = 1..n+1``."""
        return self._velocities

    @property
    def forces(self) -> tuple:  # type: ignore[override]
        """Deprecated: :attr:`interface_forces` (``F_k`` per interface).

        On every other result ``forces`` is the ``(nf, N)`` array over DOFs, which a
        chain's is :attr:`dof_forces`; a chain's ``forces`` was its tuple per interface,
        so one word meant two things.  It warns and returns the tuple.
        """
        warnings.warn(_RENAMED.format(what="forces", per="F_k", k="force"),
                      DeprecationWarning, stacklevel=2)
        return self._forces

    @property
    def velocities(self) -> tuple:  # type: ignore[override]
        """Deprecated: :attr:`interface_velocities`, as :attr:`forces`."""
        warnings.warn(_RENAMED.format(what="velocities", per="V_k", k="velocity"),
                      DeprecationWarning, stacklevel=2)
        return self._velocities

    # -- the one result over DOFs ----------------------------------------------------------
    @property
    def system(self) -> System:
        """The chain as the :class:`~vibropower.systems.system.System` it was solved as,
        its end values read from this result; parts named as
        :meth:`vibropower.Chain.to_assembly` names them (a repeat gets ``#2``, a ``"."``
        becomes ``"_"``).

        Raises
        ------
        InputError
            For a ``keep="power"`` result (its end values were not kept) or one without
            its substructures.
        """
        got = self.__dict__.get("_system")
        if got is None:
            if self.kept == "power":
                raise self._not_kept("the end values (and so the chain's system)")
            if not self.substructures:
                raise InputError("this result holds no substructures to build its system "
                                 "from")
            got = chain_path(self)
            names = part_names(got.parts)
            if any(p.name != n for p, n in zip(got.parts, names, strict=True)):
                got = replace(got, parts=tuple(
                    p if p.name == n else p.renamed(n)
                    for p, n in zip(got.parts, names, strict=True)))
            object.__setattr__(self, "_system", got)
        return got

    def _dof_fields(self) -> tuple[np.ndarray, np.ndarray]:
        got = self.__dict__.get("_dof_cache")
        if got is None:
            if self.kept == "power":
                raise self._not_kept("forces and velocities")
            got = dof_fields(self.system, self._forces, self._velocities)
            object.__setattr__(self, "_dof_cache", got)
        return got

    @property
    def dof_forces(self) -> np.ndarray:
        """The force applied to its part at every DOF of :attr:`system`, N, ``(nf, N)``:
        ``F_k`` at ``S_k``'s inputs, ``-F_(k+1)`` at its outputs (each interface DOF
        appears on both its parts).  Gathered once, on first use."""
        return self._dof_fields()[0]

    @property
    def dof_velocities(self) -> np.ndarray:
        """The velocity at every DOF of :attr:`system`, m/s, ``(nf, N)``."""
        return self._dof_fields()[1]

    def dof_powers(self) -> np.ndarray:
        """Power at every DOF of :attr:`system`, W, ``(nf, N)`` in :attr:`dofs` order.

        Raises
        ------
        InputError
            For a ``keep="power"`` result (it kept each interface's total only).
        """
        if self.kept == "power":
            raise self._not_kept("the powers at each DOF")
        return super().dof_powers()

    @property
    def n(self) -> int:
        """Number of substructures."""
        return len(self.names)

    def __repr__(self) -> str:
        # short whatever the chain: the arrays are what the accessors are for
        w = np.asarray(self.omega)
        grid = f"{w.size} frequencies {w[0]:g}..{w[-1]:g} rad/s" if w.size else "no frequencies"
        names = ", ".join(map(str, self.names[:4])) + (
            f", ... ({self.n} in all)" if self.n > 4 else ""
        )
        return (
            f"Result(case={self.case}, method={self.method!r}, {grid}, "
            f"substructures=[{names}])"
        )

    @property
    def rcond(self) -> np.ndarray | None:
        """``(nf,)`` worst reciprocal condition estimate the solver met (``matrices
        ["rcond"]``), or None if it computed none; as :attr:`AssemblyResult.rcond
        <vibropower.AssemblyResult.rcond>`."""
        return (self.matrices or {}).get("rcond")

    def _interface(self, k: int) -> int:
        return _index(k, self.n + 1, "interface")

    def _substructure(self, k: int) -> int:
        return _index(k, self.n, "substructure")

    def interface_sizes(self) -> tuple[int, ...]:
        """DOFs ``r_k`` of every interface ``k = 1..n+1`` (also of a ``keep="power"``
        result, from its substructures)."""
        if self._forces:
            return tuple(f.shape[1] for f in self._forces)
        subs = self.substructures
        return (subs[0].n_in, *(s.n_out for s in subs)) if subs else ()

    def _not_kept(self, what: str) -> InputError:
        return InputError(
            f"{what} were not kept: this chain was solved with keep='power' (interface "
            "powers only); solve with keep='all' (the default) for forces and velocities")

    def _by_name(self, name: str) -> int:
        """0-based index of the one substructure named ``name``, or of the part its
        :attr:`system` names so (a repeat's ``"k#2"``, ``"a_b"`` for ``"a.b"``; a
        repeated ``"k"`` is the first, as in :attr:`dofs`)."""
        hits = [i for i, n in enumerate(self.names) if n == name]
        if len(hits) == 1:
            return hits[0]
        renamed = part_names(self.substructures) if self.substructures else []
        if name in renamed:
            return renamed.index(name)
        shown = renamed or list(map(str, self.names))
        raise InputError(f"no substructure named {name!r} in this chain "
                         f"({', '.join(shown[:20])})")

    def _dof(self, ref) -> tuple[int, int, float]:
        """A DOF reference ``"name.dof"`` as ``(interface index, column, sign)``: the force
        applied *to* the named substructure there is ``sign * F_k[:, column]``."""
        name, dof = parse_ref(ref)
        i = self._by_name(name)
        if not self.substructures:
            raise InputError("this result holds no substructures to look DOF labels up in")
        sub = self.substructures[i]
        if dof not in sub.dofs:
            raise InputError(f"{name!r} has no DOF {dof!r} (its DOFs: {', '.join(sub.dofs)})")
        j = sub.dofs.index(dof)
        # S_k's inputs are interface k; its outputs interface k+1, where F_(k+1) is the
        # force S_k exerts, so the force on S_k is -F_(k+1)
        return (i, j, 1.0) if j < sub.n_in else (i + 1, j - sub.n_in, -1.0)

    def _value(self, k, blocks: tuple, what: str, signed: bool) -> np.ndarray:
        """Interface ``k``'s block, or one DOF's column of it (a force signed as applied
        to the named substructure)."""
        i, j, sign = self._dof(k) if _is_ref(k) else (self._interface(k), None, 1.0)
        if self.kept == "power":
            raise self._not_kept(what)
        if j is None:
            return blocks[i]
        return sign * blocks[i][:, j] if signed else blocks[i][:, j]

    @documented(_INTERFACE_OR_DOF)
    def force(self, k) -> np.ndarray:
        """``F_k``: force S_(k-1) exerts on S_k, N, shape ``(nf, r_k)``; or at one DOF.

        ``F_1`` is the external force on ``S_1``; ``F_(n+1)`` the force ``S_n`` exerts on
        what lies beyond it.  Complex peak amplitudes; the stored array, not a copy.
        Given a DOF reference ``"name.dof"`` instead, the force applied *to* that
        substructure at that DOF, ``(nf,)``, as :meth:`vibropower.AssemblyResult.force`
        (at an output DOF of ``S_k``, ``-F_(k+1)`` there).
"""
        return self._value(k, self._forces, "forces", signed=True)

    @documented(_INTERFACE_OR_DOF)
    def velocity(self, k) -> np.ndarray:
        """``V_k``: velocity at interface k, m/s, shape ``(nf, r_k)``; or at one DOF.

        Complex peak amplitudes; the stored array, not a copy.  Given a DOF reference
        ``"name.dof"``, the velocity there, ``(nf,)``.
"""
        return self._value(k, self._velocities, "velocities", signed=False)

    def power(self, k) -> np.ndarray:
        """``P_k = 1/2 Re(F_k^H V_k)``: power into S_k through interface k, W, ``(nf,)``.

        Time-averaged; positive when power flows downstream, into ``S_k`` (``P_(n+1)``
        into what lies beyond ``S_n``).  Available for ``keep="power"`` results too.
        Given a DOF reference ``"name.dof"``, the power into that substructure at that
        DOF, ``1/2 Re(conj(f) v)`` (not for ``keep="power"`` results).

        Parameters
        ----------
        k : int or str
            Interface number, ``1 .. n+1``, or a DOF reference ``"name.dof"``.

        Raises
        ------
        InputError
            If ``k`` is not an interface number.
        """
        if _is_ref(k):
            return power(self.force(k)[:, None], self.velocity(k)[:, None])
        i = self._interface(k)
        if self.power_values is not None:  # a copy: the kept array stays the result's
            return self.power_values[:, i].copy()
        return power(self._forces[i], self._velocities[i])

    def powers(self) -> np.ndarray:
        """Deprecated: :meth:`interface_powers` (the interface powers ``(nf, n+1)``).

        On an assembly result ``powers()`` is the power into each part; a chain's is its
        interface powers, so one word meant two things.  It warns and returns
        :meth:`interface_powers`; :meth:`power_into` gives what each part absorbs.
        """
        warnings.warn(
            "Result.powers() of a chain is its interface powers: call "
            "res.interface_powers() (or res.power_into(name) for the power into a part, "
            "as on an assembly result)", DeprecationWarning, stacklevel=2)
        return self.interface_powers()

    def part_powers(self) -> np.ndarray:
        """Net power into every substructure, W, ``(nf, n)``: column ``k-1`` is
        :meth:`dissipated` ``(k)`` (also of a ``keep="power"`` result), as
        :meth:`AssemblyResult.part_powers <vibropower.AssemblyResult.part_powers>`."""
        if not self.n:
            return np.zeros((np.size(self.omega), 0))
        return np.column_stack([self.dissipated(k) for k in range(1, self.n + 1)])

    def _need_values(self, what: str) -> None:
        if self.kept == "power":
            raise self._not_kept(what)

    def interface_powers(self) -> np.ndarray:
        """All interface powers, W, shape ``(nf, n+1)``; column ``k-1`` is ``P_k``.

        A new array, or for a ``keep="power"`` result a read-only view of the kept one (a
        copy of a long chain's powers would double the memory ``keep="power"`` saves)."""
        if self.power_values is not None:  # keep="power": the array itself, read-only
            view = self.power_values.view()
            view.flags.writeable = False
            return view
        return np.column_stack([self.power(k) for k in range(1, self.n + 2)])

    def dissipated(self, k: int) -> np.ndarray:
        """Power dissipated in S_k, W, shape ``(nf,)``: ``P_k - P_(k+1)``, to round-off.

        At least 0 (up to round-off) for a passive substructure.  Taken from ``S_k``'s own
        matrix and forces where its form gives it accurately
        (:meth:`~vibropower.Substructure.absorbed_power`: mobility and series forms), so
        that a nearly rigid part's small share is not the difference of two large
        transmitted powers; else, and for a ``keep="power"`` result, the difference.

        Parameters
        ----------
        k : int
            Substructure number, ``1 .. n``.

        Raises
        ------
        InputError
            If ``k`` is not a substructure number.
        """
        i = self._substructure(k)
        if self.kept != "power" and self.substructures:
            sub = self.substructures[i]
            f = np.concatenate([self._forces[i], -self._forces[i + 1]], axis=1)
            own = sub.absorbed_power(f)
            if own is not None:
                return own
        return self.power(i + 1) - self.power(i + 2)

    def power_into(self, k_or_name) -> np.ndarray:
        """Net power into a substructure, ``P_k - P_(k+1)``, W, ``(nf,)``.

        The assembly result's word for :meth:`dissipated`: what the substructure absorbs.

        Parameters
        ----------
        k_or_name : int or str
            Substructure number, ``1 .. n``, or name.
        """
        if isinstance(k_or_name, str):
            k_or_name = self._by_name(k_or_name) + 1
        return self.dissipated(k_or_name)

    @property  # a method elsewhere: here both spellings work (see below)
    def input_power(self) -> np.ndarray:  # type: ignore[override]
        """Power the end values deliver, W, ``(nf,)``: ``P_1 - P_(n+1)``.

        As on every result (:meth:`AssemblyResult.input_power
        <vibropower.AssemblyResult.input_power>`, the power of all sources): ``P_1`` is
        what the start puts in and ``-P_(n+1)`` what a driven far end does, nothing for
        a blocked or free end (``V_(n+1) = 0`` or ``F_(n+1) = 0``), so it is the sum of
        :meth:`dissipated` over the chain.  ``res.power(1)`` is the start's alone.  Call
        it, ``res.input_power()``; ``res.input_power`` without the call still gives the
        same array (the spelling before 0.2).
        """
        p = self.power(1)
        if self.interface_sizes()[-1]:  # a far end with DOFs may be driven
            p = p - self.power(self.n + 1)
        return p.view(_CallableSpectrum)

    def as_assembly_result(self) -> AssemblyResult:
        """This solution over DOFs: the :class:`~vibropower.AssemblyResult` of the chain's
        system, read from this result without solving again.

        The chain is the :meth:`vibropower.Chain.system` it was solved as (``S_k``'s
        outputs joined to ``S_(k+1)``'s inputs, the end values as forces and prescribed
        velocities), and its interface values are that system's DOF values: at ``S_k``'s
        inputs the force applied is ``F_k``, at its outputs ``-F_(k+1)``; the velocity is
        ``V_k``, ``V_(k+1)``.  So every assembly-result accessor answers for the chain:
        ``power_into(name)`` is ``P_k - P_(k+1)``, ``dof_powers()`` the power at every
        terminal DOF, ``input_power()`` what the end values deliver
        (``P_1 - P_(n+1)``), ``check()`` the assembly audit.  A new ``(nf, N)`` pair of
        arrays (each interface DOF appears on both its parts), not a view of the stored
        ones.  Parts are named as :meth:`vibropower.Chain.to_assembly` names them (a
        repeated name gets ``#2``, ``#3``; a ``"."`` becomes ``"_"``).

        Raises
        ------
        InputError
            For a ``keep="power"`` result (no forces and velocities were kept) or one
            without its substructures.

        Examples
        --------
        >>> import numpy as np, vibropower as vp
        >>> chain = vp.Chain([vp.Mass(2.0, ports=2, name="m"),
        ...                   vp.Spring(1e4, 0.1, ports=1, name="k")],
        ...                  omega=np.array([10.0, 100.0]))
        >>> res = chain.solve(force_in=1.0, velocity_out=[])
        >>> dofs = res.as_assembly_result()
        >>> dofs
        AssemblyResult(2 parts, 3 DOFs, nf=2, 10..100 rad/s, method='emm')
        >>> bool(np.allclose(dofs.power_into("k"), res.power_into("k"), rtol=1e-12))
        True
        >>> bool(np.allclose(dofs.input_power(), res.input_power(), rtol=1e-12))
        True
        """
        f, v = self._dof_fields()
        return AssemblyResult(self.system, f, v, self.method,
                              rcond=self.rcond, notes=self.notes,
                              backend=self.backend)

    def _matrix(self, key: str, k: int, hint: str) -> np.ndarray:
        if key not in self.matrices:
            raise InputError(
                f"{hint} not kept: solve with keep_matrices=True and method={hint_method(key)!r}"
            )
        mat = self.matrices[key][self._interface(k)]
        if mat is None:
            raise InputError(f"{hint} is not defined at interface {k} for this boundary case")
        return mat

    @documented(_KEPT_MATRIX)
    def equivalent_mobility(self, k: int) -> np.ndarray:
        """EMM ``M_ke``: ``V_k = M_ke F_k + N_k w``, shape ``(nf, r_k, r_k)``.

        m/(N s); ``w`` is the prescribed end vector.  Kept by an EMM solve with
        ``keep_matrices=True``."""
        return self._matrix("equivalent_mobility", k, "equivalent mobility")

    @documented(_KEPT_MATRIX)
    def velocity_transmissibility(self, k: int) -> np.ndarray:
        """VTM ``N_k``: ``V_k`` per unit prescribed end vector ``w``, ``(nf, r_k, r_(n+1))``.

        Kept by an EMM solve with ``keep_matrices=True``; see
        :meth:`equivalent_mobility`."""
        return self._matrix("velocity_transmissibility", k, "velocity transmissibility")

    @documented(_KEPT_MATRIX)
    def equivalent_impedance(self, k: int) -> np.ndarray:
        """EIM ``Z_ke``: ``F_k = Z_ke V_k + T_k w``, shape ``(nf, r_k, r_k)``.

        N s/m; ``w`` is the prescribed end vector.  Kept by an EIM solve with
        ``keep_matrices=True``."""
        return self._matrix("equivalent_impedance", k, "equivalent impedance")

    @documented(_KEPT_MATRIX)
    def force_transmissibility(self, k: int) -> np.ndarray:
        """FTM ``T_k``: ``F_k`` per unit prescribed end vector ``w``, ``(nf, r_k, r_(n+1))``.

        Kept by an EIM solve with ``keep_matrices=True``; see
        :meth:`equivalent_impedance`."""
        return self._matrix("force_transmissibility", k, "force transmissibility")

    def contributions(self, k_or_name, band: tuple[float, float] | None = None):
        """The power into substructure ``k`` (or by name) split by path (terminal DOF).

        See :func:`vibropower.design.contributions`: band means of the power through each
        terminal DOF, sorted, with shares of ``P_k`` (a share can be negative: power
        flowing back out through that DOF).

        Parameters
        ----------
        k_or_name : int or str
            Substructure number (1..n) or name.
        band : (float, float), optional
            ``(omega_lo, omega_hi)``, rad/s; default the whole sweep.
        """
        return providers.contributions(self, k_or_name, band=band)

    def check(self, balance_tol: float | None = None, rcond_tol: float | None = None):
        """Check power balance, passivity and conditioning; see :mod:`vibropower.audit.checks`.

        Parameters
        ----------
        balance_tol : float, optional
            Relative power-balance residual to flag (default
            :data:`vibropower.audit.checks.BALANCE_TOL`).
        rcond_tol : float, optional
            Reciprocal condition number to flag (default
            :data:`vibropower.audit.checks.RCOND_TOL`).

        Returns
        -------
        vibropower.audit.checks.CheckReport
            ``report.ok`` is False, and ``report.messages`` says where, when accuracy is
            in doubt, a value is not finite or a substructure generates power.

        Examples
        --------
        >>> import numpy as np, vibropower as vp
        >>> chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4, 0.1, ports=1)],
        ...                  omega=np.array([10.0, 100.0]))
        >>> report = chain.solve(force_in=1.0, velocity_out=[]).check()
        >>> report.ok, report.messages
        (True, ())
        """
        if self.kept == "power":
            default = balance_tol in (None, BALANCE_TOL) and rcond_tol in (None, RCOND_TOL)
            if self.audit is None or not default:
                raise InputError(
                    "a keep='power' result keeps no forces and velocities to check: its "
                    "audit is made while solving (check=True, default tolerances)"
                    + (" and this one was solved with check=False" if self.audit is None
                       else ""))
            return self.audit
        return providers.check_chain(  # vibropower.audit.checks.check_result
            self,
            BALANCE_TOL if balance_tol is None else balance_tol,
            RCOND_TOL if rcond_tol is None else rcond_tol,
        )

    def to_xarray(self):
        """An :class:`xarray.Dataset` of powers, forces and velocities, labelled.

        Dims ``frequency``, ``interface``, ``substructure``, ``dof``; coords ``omega``
        (rad/s), ``frequency_hz``, DOF labels; attrs with units and the method.  See
        :mod:`vibropower.io.export` (needs the ``data`` extra).
        """
        return providers.to_xarray(self)

    def to_dataframe(self, what: str = "power"):
        """A :class:`pandas.DataFrame` of powers (``"power"``) or ``"interfaces"`` data.

        Parameters
        ----------
        what : {"power", "interfaces"}
            ``"power"``: one row per frequency, index ``omega_rad_s``, columns
            ``frequency_Hz, P1_W, ..., P{n+1}_W``.  ``"interfaces"``: one row per
            frequency and interface DOF (index ``omega_rad_s, interface, dof``), complex
            columns ``force_N`` and ``velocity_m_s``.  See
            :func:`vibropower.io.export.to_dataframe`.
        """
        return providers.to_dataframe(self, what)

    def plot_power(self, interfaces=None, ax=None, **kwargs):
        """Plot power levels in dB re 1e-12 W; see :func:`vibropower.app.plotting.plot_power`.

        Parameters
        ----------
        interfaces : sequence of int, optional
            Interfaces ``k`` (1-based) whose ``P_k`` to draw; default every interface
            with DOFs except a blocked end.
        ax : matplotlib.axes.Axes, optional
            Axes to draw into; default a new figure.
        **kwargs
            ``title``, ``labels``, ``unit`` and ``ax.plot`` keywords, as for
            :func:`vibropower.app.plotting.plot_power`.

        Returns
        -------
        (Figure, Axes, list of Line2D)
        """
        return providers.plot_power(self, interfaces=interfaces, ax=ax, **kwargs)


def is_chain_result(obj) -> bool:
    """Whether ``obj`` is a chain's result (:class:`Result`: an assembly result with the
    interface-numbered view) rather than a general assembly's.

    Parameters
    ----------
    obj : object
        Anything.
    """
    return bool(getattr(obj, "is_chain", False))


def hint_method(key: str) -> str:
    """The solver that produces a kept matrix."""
    return "emm" if key in ("equivalent_mobility", "velocity_transmissibility") else "eim"


def _is_ref(k) -> bool:
    """A DOF reference (``"name.dof"`` or ``(name, dof)``) rather than an interface."""
    return isinstance(k, tuple) or (isinstance(k, str) and "." in k)


class _CallableSpectrum(np.ndarray):
    """A ``(nf,)`` spectrum that is also its own getter: ``x()`` is ``x`` as an ndarray.

    Lets ``Result.input_power`` (a property before 0.2) be called as the assembly
    result's method is, with either spelling giving the numbers; arithmetic on it gives
    plain arrays.
    """

    def __call__(self) -> np.ndarray:
        return self.view(np.ndarray)

    def __array_wrap__(self, arr, context=None, return_scalar=False):
        arr = np.asarray(arr)
        return arr[()] if return_scalar else arr


def _index(k, top: int, what: str) -> int:
    """1-based ``k`` (an integer, not a bool) in ``1..top`` as a 0-based index."""
    ok = not isinstance(k, bool | np.bool_) and isinstance(k, int | np.integer | float |
                                                           np.floating) \
        and 1 <= k <= top and float(k).is_integer()  # range first: no float(10**400)
    if not ok:
        raise InputError(f"{what} must be in 1..{top}, got {k!r}")
    return int(k) - 1
