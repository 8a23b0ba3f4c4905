"""A chain of substructures ``S_1 .. S_n`` joined at interfaces ``1 .. n+1``."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal

import numpy as np

from ..core import providers
from ..core.errors import BoundaryError, InputError, InterfaceError
from ..core.substructure import Model, Substructure, evaluate_model
from .system import System, path_system

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from .results import Result

__all__ = ["Chain"]

Method = Literal["auto", "progressive", "emm", "eim", "direct"]
Backend = Literal["auto", "numpy", "numba"]


class Chain:
    """A chain of substructures, ``S_k``'s outputs joined to ``S_(k+1)``'s inputs.

    Parameters
    ----------
    substructures : sequence of Substructure or Model
        In chain order.  Models (anything with ``.substructure(omega)``) are evaluated
        on ``omega``.
    omega : array_like, optional
        Angular frequencies, rad/s; required when models are given, otherwise taken from
        the substructures, whose grids must agree.

    Raises
    ------
    InterfaceError
        If ``S_k`` has a different number of outputs than ``S_(k+1)`` has inputs, or the
        frequency grids differ; the message names both substructures.

    Examples
    --------
    A 2 kg mass on a grounded spring (``K = 1e4`` N/m, loss factor 0.1), driven by 1 N:

    >>> import numpy as np, vibropower as vp
    >>> w = np.array([10.0, 70.0, 500.0])
    >>> chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4, 0.1, ports=1)], omega=w)
    >>> chain.interface_sizes
    (1, 1, 0)
    >>> res = chain.solve(force_in=1.0, velocity_out=[])
    >>> res.method
    'emm'
    >>> bool(np.allclose(res.power(1), res.power(2)))  # the rigid mass absorbs nothing
    True
    """

    def __init__(self, substructures: Sequence[Substructure | Model], omega=None) -> None:
        if isinstance(substructures, (str, bytes)) or not hasattr(substructures, "__iter__"):
            raise InputError(
                "substructures must be a sequence of Substructure or models, got "
                f"{type(substructures).__name__}"
            )
        subs = list(substructures)
        if not subs:
            raise InputError("a chain needs at least one substructure")
        if omega is not None:
            from ..core.frequency import as_omega

            omega = as_omega(omega, "the chain's omega")
        built: list[Substructure] = []
        for i, s in enumerate(subs):
            if isinstance(s, Substructure):
                built.append(s)
            elif isinstance(s, Model):
                if omega is None:
                    raise InputError(
                        f"substructure {i + 1} ({s.name!r}) is a model: give the chain an omega"
                    )
                built.append(_evaluate(s, omega, i))
            else:
                raise InputError(
                    f"substructure {i + 1} is of type {type(s).__name__}, not a Substructure "
                    "or model"
                )
        ref = built[0].omega if omega is None else omega
        ref_name = f"substructure {built[0].name!r}" if omega is None else "the chain's omega"
        for s in built:
            if s.omega.shape != ref.shape or not np.allclose(s.omega, ref, rtol=1e-12, atol=0):
                raise InterfaceError(
                    f"substructure {s.name!r} has a different frequency grid "
                    f"({s.omega.size} points, {s.omega[0]:g}..{s.omega[-1]:g} rad/s) from "
                    f"{ref_name} ({ref.size} points, {ref[0]:g}..{ref[-1]:g} rad/s)"
                )
        for a, b in zip(built, built[1:], strict=False):
            if a.n_out != b.n_in:
                raise InterfaceError(
                    f"substructure {a.name!r} has {a.n_out} outputs but the next one, "
                    f"{b.name!r}, has {b.n_in} inputs"
                )
        self.substructures: tuple[Substructure, ...] = tuple(built)
        #: What each position was given as (a model, or the Substructure itself): the
        #: models' own derivatives (``derivatives(omega)``) serve the adjoint gradient.
        self.models: tuple[Substructure | Model, ...] = tuple(subs)
        self.omega: np.ndarray = np.asarray(ref, dtype=float)

    # -- structure --------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.substructures)

    def __getitem__(self, k: int) -> Substructure:
        return self.substructures[k]

    def __repr__(self) -> str:
        names = ", ".join(s.name for s in self.substructures)
        return f"Chain([{names}], nf={self.omega.size}, interfaces={self.interface_sizes})"

    @property
    def names(self) -> tuple[str, ...]:
        """Substructure names in chain order."""
        return tuple(s.name for s in self.substructures)

    @property
    def interface_sizes(self) -> tuple[int, ...]:
        """``(r_1, ..., r_(n+1))``: DOFs at each interface."""
        return (self.substructures[0].n_in, *(s.n_out for s in self.substructures))

    # -- solving ----------------------------------------------------------------------
    def boundary_values(
        self, force_in=None, velocity_in=None, velocity_out=None, force_out=None
    ) -> tuple[str, np.ndarray, str, np.ndarray]:
        """Validate boundary values and return ``(start_kind, start, end_kind, end)``.

        Each value is a vector with one entry per interface DOF (constant over frequency),
        an ``(nf, r)`` array, or a scalar: 0 (a blocked or free end, any size) or the one
        value of a 1-DOF interface.

        Parameters
        ----------
        force_in, velocity_in : array_like, optional
            ``F_1`` (N, the external force on ``S_1``) or ``V_1`` (m/s): exactly one is
            given, the other None.  Shape ``(r_1,)``, ``(nf, r_1)`` or a scalar as above;
            complex amplitudes (peak, ``exp(+j omega t)``).
        velocity_out, force_out : array_like, optional
            ``V_(n+1)`` (m/s) or ``F_(n+1)`` (N, the force ``S_n`` exerts beyond it):
            exactly one, likewise, shape ``(r_(n+1),)`` or ``(nf, r_(n+1))``;
            ``velocity_out=0`` is a blocked end, ``force_out=0`` a free one, ``[]`` an end
            with no DOFs.

        Returns
        -------
        start_kind, end_kind : {"force", "velocity"}
            What is prescribed at interface 1 and at interface n+1.
        start, end : numpy.ndarray
            Contiguous complex ``(nf, r_1)`` and ``(nf, r_(n+1))``.

        Raises
        ------
        BoundaryError
            Neither or both of a pair given, a wrong length or shape, a non-zero scalar
            for an interface of 0 or several DOFs, values that are not numbers or not
            finite.
        """
        r = self.interface_sizes
        nf = self.omega.size
        start = _pick("start", force_in, velocity_in, "force_in", "velocity_in")
        end = _pick("end", velocity_out, force_out, "velocity_out", "force_out")
        vals = []
        for (label, value), size in zip((start, end), (r[0], r[-1]), strict=True):
            vals.append(_vector(label, value, size, nf))
        kind = {"force_in": "force", "velocity_in": "velocity"}[start[0]]
        kind_end = {"force_out": "force", "velocity_out": "velocity"}[end[0]]
        return kind, vals[0], kind_end, vals[1]

    def solve(
        self,
        force_in: ArrayLike | None = None,
        velocity_in: ArrayLike | None = None,
        velocity_out: ArrayLike | None = None,
        force_out: ArrayLike | None = None,
        method: Method = "auto",
        keep_matrices: bool = False,
        check: bool = True,
        chunk_size: int | None = None,
        backend: Backend = "auto",
        workers: int | None = None,
        keep: Literal["all", "power"] = "all",
    ) -> Result:
        """Forces, velocities and power at every interface.

        Give exactly one of ``force_in`` / ``velocity_in`` (interface 1) and one of
        ``velocity_out`` / ``force_out`` (interface n+1).  The four combinations are the
        paper's cases 1-4.

        Parameters
        ----------
        force_in, velocity_in : array_like, optional
            ``F_1`` (N) or ``V_1`` (m/s): shape ``(r_1,)``, ``(nf, r_1)``, or a scalar
            (0 for any interface, any value for a 1-DOF interface).
        velocity_out, force_out : array_like, optional
            ``V_(n+1)`` or ``F_(n+1)``, likewise; ``velocity_out=0`` for a blocked end.
        method : {"auto", "progressive", "emm", "eim", "direct"}
            ``"auto"`` and ``"progressive"`` use EMM for cases 1-2 and EIM for cases
            3-4 (as the paper does) when the substructures' own forms allow it equally;
            otherwise the recursion that inverts fewer substructure matrices goes first
            (a chain of beams and rigid bodies is solved by EMM in every case, since
            converting their mobilities to impedances loses digits).  They fall back to
            the other progressive solver when a substructure lacks the needed form;
            ``"auto"`` falls back further to the direct solver.
        keep_matrices : bool
            Keep the equivalent matrices (EMM/EIM) and transmissibilities in the result.
        check : bool
            Check the power balance of every substructure, passivity and conditioning,
            and warn (:class:`~vibropower.core.errors.NumericalWarning`, naming the
            substructure and frequencies) when accuracy is in doubt; see
            :meth:`Result.check`.
        chunk_size : int, optional
            Frequencies per chunk of the progressive solvers (bounded memory for long
            sweeps); default automatic, see ``vibropower.solvers.OPTIONS``.
        backend : {"auto", "numpy", "numba"}
            How the progressive recursions run: ``"numba"`` the compiled kernel
            (``pip install vibropower[fast]``; a
            :class:`~vibropower.core.errors.BackendError` if it cannot be used here),
            ``"numpy"`` never, ``"auto"`` when installed and ``OPTIONS["numba"]`` is on
            (falling back to numpy, with one warning, if it fails to build).  Solves the
            kernel does not cover (``keep_matrices``, interfaces over
            ``OPTIONS["numba_r"]`` DOFs) run on numpy under every backend; the direct
            solver has no backend.
        workers : int, optional
            Threads the compiled kernel runs on, each on its own range of frequencies
            (the results do not depend on it); default ``OPTIONS["workers"]``, the cores
            this process may use; 1 runs it serially.
        keep : {"all", "power"}
            ``"all"``: every ``F_k`` and ``V_k``.  ``"power"``: only the interface powers
            ``P_k`` (``res.power(k)``, ``res.interface_powers()``, ``res.dissipated(k)``), for long
            chains whose forces and velocities would not fit in memory: the progressive
            solve streams frequency chunks and drops each chunk's F and V once its powers
            (and, with ``check``, its audit) are taken; ``res.force(k)`` and
            ``res.velocity(k)`` then raise :class:`~vibropower.core.errors.InputError`.  Not
            with ``keep_matrices``.

        Returns
        -------
        vibropower.systems.results.Result

        Raises
        ------
        BoundaryError
            Boundary values missing, doubled, of the wrong length or not finite.
        SingularSystemError
            The system is singular at some frequencies (named in the message).

        Examples
        --------
        >>> import numpy as np, vibropower as vp
        >>> w = np.array([10.0, 100.0])
        >>> chain = vp.Chain([vp.Mass(1.0), ], omega=w)
        >>> res = chain.solve(force_in=2.0, velocity_out=[])  # a free 1 kg mass
        >>> np.round(res.velocity(1)[:, 0], 3)  # V = F / (j w m)
        array([0.-0.2j , 0.-0.02j])
        """
        start_kind, start, end_kind, end = self.boundary_values(
            force_in, velocity_in, velocity_out, force_out
        )
        return providers.solve_chain(  # vibropower.engine.chain.solve_chain
            self, start_kind, start, end_kind, end, method, keep_matrices, check, chunk_size,
            backend, workers, keep,
        )

    def system(self, force_in=None, velocity_in=None, velocity_out=None,
               force_out=None) -> System:
        """The chain with its end values as the one system every solver reads.

        The :class:`~vibropower.systems.system.System` an :class:`~vibropower.Assembly`
        builds (:meth:`vibropower.Assembly.system`): ``S_k``'s outputs joined to
        ``S_(k+1)``'s inputs, the end values as forces and prescribed velocities at the
        end DOFs (``-F_(n+1)`` is the force applied to ``S_n``).  The chain's direct solve,
        its audit's refinement and its dense adjoint are this system's.  Parts keep their
        names as given (:meth:`to_assembly` makes them unique).

        Parameters
        ----------
        force_in, velocity_in, velocity_out, force_out : array_like, optional
            The end values, one of each pair, exactly as for :meth:`solve` (validated by
            :meth:`boundary_values`).

        Returns
        -------
        vibropower.systems.system.System
        """
        start_kind, start, end_kind, end = self.boundary_values(
            force_in, velocity_in, velocity_out, force_out)
        return path_system(self.omega, self.substructures, start_kind, start, end_kind, end)

    def to_assembly(self, force_in=None, velocity_in=None, velocity_out=None, force_out=None):
        """The same system as an :class:`~vibropower.Assembly`, end values included.

        ``S_k``'s outputs are joined to ``S_(k+1)``'s inputs; the end values (given as to
        :meth:`solve`) become forces and prescribed velocities at the end DOFs.  Parts keep
        their names (repeats get ``#2``, ``#3``; a ``"."`` becomes ``"_"``).  Solving it
        gives the chain's numbers: ``res.power(f"{name}.{dof}")`` at ``S_k``'s first input
        DOF is the share of ``P_k`` through that DOF, and ``power_into(name)`` is
        ``P_k - P_(k+1)``.

        Parameters
        ----------
        force_in, velocity_in, velocity_out, force_out : array_like, optional
            The end values, one of each pair, exactly as for :meth:`solve` (validated by
            :meth:`boundary_values`).

        Returns
        -------
        vibropower.Assembly
        """
        from .assembly import chain_assembly

        return chain_assembly(
            self, self.boundary_values(force_in, velocity_in, velocity_out, force_out)
        )

    def state(self, velocity_out=0):
        """The solved downstream state of this chain, ready to extend at the excitation end.

        Adding a substructure in front then costs one recursion step (the paper's conclusion 6):
        ``chain.state().extend(new_first_substructure)``; see
        :class:`vibropower.solvers.incremental.ChainState`.

        Parameters
        ----------
        velocity_out : array_like
            Prescribed end velocity ``V_(n+1)`` (the paper's cases 1 and 2); 0 for a blocked end.
        """
        return providers.incremental(self, velocity_out)  # solvers.incremental.from_chain


def _evaluate(model: Model, omega: np.ndarray, i: int) -> Substructure:
    """``model.substructure(omega)``; a value its own checks let through still names it."""
    return evaluate_model(model, omega, f"substructure {i + 1} "
                                        f"({getattr(model, 'name', '?')!r})")


def _pick(where: str, a, b, name_a: str, name_b: str):
    if (a is None) == (b is None):
        got = "both" if a is not None else "neither"
        raise BoundaryError(f"give exactly one of {name_a} and {name_b} at the {where}, got {got}")
    return (name_a, a) if a is not None else (name_b, b)


def _vector(label: str, value, size: int, nf: int) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=complex)
    except (TypeError, ValueError):
        raise BoundaryError(f"{label} must be numbers, got {value!r}") from None
    if v.ndim == 0:
        if v != 0 and size == 0:
            raise BoundaryError(
                f"{label} is {complex(v)!r} but the interface has no DOFs: give [] or 0 "
                "(there is nothing there to drive or hold)"
            )
        if v != 0 and size > 1:
            raise BoundaryError(
                f"{label} is the scalar {complex(v)!r} but the interface has {size} DOFs: give "
                f"{size} values (a scalar is taken only as 0, or for a 1-DOF interface)"
            )
        v = np.full((nf, size), complex(v))
    elif v.ndim == 1:
        if v.shape[0] != size:
            raise BoundaryError(
                f"{label} has {v.shape[0]} values but the interface has {size} DOFs"
            )
        v = np.broadcast_to(v, (nf, size))
    elif v.ndim == 2:
        if v.shape != (nf, size):
            raise BoundaryError(f"{label} must have shape ({nf}, {size}), got {v.shape}")
    else:
        raise BoundaryError(f"{label} must be a vector or an (nf, r) array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise BoundaryError(f"{label} has non-finite values")
    return np.ascontiguousarray(v)
