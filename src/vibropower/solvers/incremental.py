"""Extending a solved chain without re-solving it (seed conclusion 6).

The EMM recursion runs from the far end towards the excitation, so everything stored for
``S_k .. S_n`` (``M_ke``, ``u_k = N_k w`` and the step matrices ``[G_k | h_k]``) is
independent of what lies before ``S_k``.  Adding a substructure at the excitation end is
therefore one more recursion step: :meth:`ChainState.extend` costs one Schur sweep, and
the new input mobility, input force/velocity and input power follow at once.  The full
set of interface quantities, when wanted, is one forward sweep of matrix-vector products
(:meth:`ChainState.solve`).

States are persistent: ``extend`` returns a new state that shares the old one's storage,
so several alternative front ends can be tried on one solved tail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import providers
from ..core.conventions import power
from ..core.errors import InputError, InterfaceError, NotApplicableError
from ..core.substructure import Substructure
from ..systems.chain import Chain
from ..systems.results import Result
from ._linalg import matvec, solve
from .emm import emm_blocks, forward_and_recover
from .settings import OPTIONS
from .step import StepResult, condense

__all__ = ["ChainState", "prepare", "from_chain"]


@dataclass(frozen=True, eq=False)
class ChainState:
    """The solved downstream part of a chain, ready to be extended at its start.

    Parameters
    ----------
    omega : numpy.ndarray
        Angular frequencies, rad/s, shape ``(nf,)``.

    Attributes
    ----------
    sub : Substructure or None
        The first substructure of this state (None for the bare end condition).
    equivalent_mobility : numpy.ndarray
        ``M_1e`` at this state's first interface, ``(nf, r_1, r_1)``.
    u : numpy.ndarray
        ``N_1 w``: the velocity at the first interface when it carries no force, ``(nf, r_1)``.
    step : numpy.ndarray or None
        ``[G | h]`` of this state's first substructure (``F_2 = G F_1 - h``); None for a
        series element or the bare end.
    parent : ChainState or None
        The state of the chain without ``sub``.
    end : numpy.ndarray
        The prescribed end velocity ``w``, ``(nf, r_(n+1))``.
    rcond : numpy.ndarray
        Smallest rcond estimate over the steps so far, ``(nf,)``.
    """

    omega: np.ndarray
    sub: Substructure | None
    equivalent_mobility: np.ndarray
    u: np.ndarray
    step: np.ndarray | None
    parent: ChainState | None
    end: np.ndarray
    rcond: np.ndarray

    # -- growing ------------------------------------------------------------------
    def extend(self, sub: Substructure) -> ChainState:
        """The chain with ``sub`` added before the current first substructure.

        One recursion step (:func:`vibropower.solvers.step.condense`, the step every
        progressive solve runs): ``A = m22 + M_1e``, ``[G | h] = A^-1 [m21 | u]``,
        ``M_0e = m11 - m12 G``, ``u_0 = m12 h``.

        Parameters
        ----------
        sub : Substructure
            The substructure to put first; its outputs join this state's first
            interface.
        """
        r1 = self.equivalent_mobility.shape[1]
        if sub.n_out != r1:
            raise InterfaceError(
                f"{sub.name!r} has {sub.n_out} outputs but the chain starts with {r1} inputs"
            )
        if sub.nf != self.omega.size:
            raise InterfaceError(f"{sub.name!r} has a different frequency grid")
        st = condense(emm_blocks(sub, slice(None)), self.equivalent_mobility,
                      self.u[:, :, None])
        rc = self.rcond if st.rcond is None else np.minimum(self.rcond, st.rcond)
        return ChainState(self.omega, sub, st.equivalent_mobility, st.tail[:, :, 0],
                          st.matrix, self, self.end, rc)

    # -- end quantities ---------------------------------------------------------------
    def input(self, force_in=None, velocity_in=None) -> tuple[np.ndarray, np.ndarray]:
        """``(F_1, V_1)`` at this state's first interface from one prescribed vector.

        Parameters
        ----------
        force_in : array_like, optional
            ``F_1`` (N), as :meth:`vibropower.Chain.solve` takes it.
        velocity_in : array_like, optional
            ``V_1`` (m/s), likewise; give exactly one of the two.
        """
        F, V = _start(self, force_in, velocity_in)
        return F, V

    def input_power(self, force_in=None, velocity_in=None) -> np.ndarray:
        """``P_1 = 1/2 Re(F_1^H V_1)``, W, ``(nf,)``.

        Parameters
        ----------
        force_in : array_like, optional
            ``F_1`` (N), as :meth:`vibropower.Chain.solve` takes it.
        velocity_in : array_like, optional
            ``V_1`` (m/s), likewise; give exactly one of the two.
        """
        F, V = self.input(force_in, velocity_in)
        return power(F, V)

    # -- everything -------------------------------------------------------------------
    def substructures(self) -> list[Substructure]:
        """The chain's substructures in order."""
        out: list[Substructure] = []
        s: ChainState | None = self
        while s is not None and s.sub is not None:
            out.append(s.sub)
            s = s.parent
        return out

    def solve(self, force_in=None, velocity_in=None) -> Result:
        """All interface forces, velocities and powers (one forward sweep).

        Parameters
        ----------
        force_in : array_like, optional
            ``F_1`` (N), as :meth:`vibropower.Chain.solve` takes it.
        velocity_in : array_like, optional
            ``V_1`` (m/s), likewise; give exactly one of the two.
        """
        F1, _ = _start(self, force_in, velocity_in)
        states: list[ChainState] = []
        subs: list[Substructure] = []
        s: ChainState | None = self
        while s is not None and s.sub is not None:
            states.append(s)
            subs.append(s.sub)
            s = s.parent
        if not states:
            raise InputError("the state has no substructures yet: extend it first")
        # the chain solve's forward sweep and guarded velocity recovery, on the stored steps
        blocks = [emm_blocks(sub, slice(None)) for sub in subs]
        steps = [StepResult(st.equivalent_mobility, st.u[:, :, None], st.step, None)
                 for st in states]
        nf = self.omega.size
        forces, velocities = forward_and_recover(
            blocks, steps, F1, self.end, "velocity", -np.ones((nf, 1), complex), {},
            OPTIONS["robust_velocity"])
        chain = Chain(subs)
        return Result(omega=self.omega, forces=tuple(forces), velocities=tuple(velocities),
                      names=chain.names, case=1 if force_in is not None else 2,
                      method="emm", matrices={"rcond": self.rcond},
                      substructures=chain.substructures)


def _start(state: ChainState, force_in, velocity_in):
    nf, r = state.u.shape
    if (force_in is None) == (velocity_in is None):
        raise InputError("give exactly one of force_in and velocity_in")
    value = force_in if force_in is not None else velocity_in
    v = np.broadcast_to(np.asarray(value, dtype=complex), (nf, r))
    if force_in is not None:
        return v, matvec(state.equivalent_mobility, v) + state.u
    return solve(state.equivalent_mobility, (v - state.u)[..., None])[..., 0], v


def prepare(omega: np.ndarray, velocity_out) -> ChainState:
    """The bare far end: a prescribed end velocity ``w`` (``0`` for a blocked end).

    Build a chain from its far end by :meth:`ChainState.extend`, e.g.
    ``prepare(omega, 0).extend(foundation).extend(isolators)...``.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, ``(nf,)``.
    velocity_out : array_like
        ``V_(n+1)``: ``(r,)``, ``(nf, r)``; a scalar 0 with no size means an end with no
        DOFs, as for a substructure without outputs.
    """
    w = np.asarray(omega, dtype=float)
    nf = w.size
    v = np.asarray(velocity_out, dtype=complex)
    if v.ndim == 0:
        if v != 0:
            raise NotApplicableError("give velocity_out as a vector, one value per DOF")
        v = np.zeros((nf, 0), complex)
    v = np.ascontiguousarray(np.broadcast_to(v, (nf, v.shape[-1])))
    r = v.shape[1]
    return ChainState(w, None, np.zeros((nf, r, r), complex), v.copy(), None, None, v,
                      np.ones(nf))


def from_chain(chain: Chain, velocity_out) -> ChainState:
    """The state of a whole chain with a prescribed end velocity (seed cases 1 and 2).

    Parameters
    ----------
    chain : vibropower.Chain
        The chain.
    velocity_out : array_like
        ``V_(n+1)``, m/s (0 for a blocked end), as :meth:`vibropower.Chain.solve` takes
        it: ``(r,)`` or ``(nf, r)``, or a scalar (0 for any end, any value for an end of
        one DOF).
    """
    r = chain.interface_sizes
    # validated and shaped as a solve would (a scalar was taken as 0 before)
    end = chain.boundary_values(np.zeros(r[0]), None, velocity_out, None)[3]
    state = prepare(chain.omega, end)
    for sub in reversed(chain.substructures):
        state = state.extend(sub)
    return state


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.incremental.provide(from_chain)
