"""Design objectives: scalar functions of a solved chain or assembly, linear in DOF powers.

An objective here is a band average of powers ``p = 1/2 Re(conj(F_kj) V_kj)`` through
chosen interface DOFs, with a sign per DOF, optionally in dB.  Because it is a weighted
sum of such terms, its Wirtinger derivatives are known in closed form
(:meth:`MeanPower.sources`), which is all the adjoint needs: any objective following
the same protocol (``value``, ``sources``, ``chain_rule``) plugs into
:func:`vibropower.design.gradient` and :func:`vibropower.design.minimize`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.conventions import P_REF
from ..core.dofs import parse_ref
from ..core.errors import InputError
from ..systems.system import unique_names

__all__ = ["MeanPower", "band_weights", "Term", "resolve_target", "assembly_dofs"]


@dataclass(frozen=True)
class Term:
    """``sign * sum_j 1/2 Re(conj(F_kj) V_kj)`` over DOFs ``dofs`` of interface ``k``.

    Attributes
    ----------
    interface : int
        0-based interface index (interface ``k`` of the paper is ``k - 1``).
    dofs : numpy.ndarray
        DOF indices within the interface, shape ``(m,)``.
    sign : float
        +1 for power into the substructure downstream of the interface, -1 for power into
        the one upstream of it (through its output DOFs).
    """

    interface: int
    dofs: np.ndarray
    sign: float


def band_weights(omega: np.ndarray, band: tuple[float, float] | None) -> np.ndarray:
    """Weights ``w`` with ``sum_f w_f P_f`` = mean of ``P`` over the band.

    The mean is the trapezoid integral in omega over the sweep points inside the band
    (edges included), divided by the width those points span: every rad/s weighs alike,
    whatever the spacing of the sweep (a log sweep is not biased to low frequencies).

    Parameters
    ----------
    omega : numpy.ndarray
        Sweep, rad/s, shape ``(nf,)``, increasing.
    band : (float, float) or None
        ``(omega_lo, omega_hi)`` rad/s; None for the whole sweep.

    Returns
    -------
    numpy.ndarray
        Shape ``(nf,)``, non-negative, summing to 1, zero outside the band.
    """
    w = np.asarray(omega, dtype=float)
    if band is None:
        inside = np.ones(w.size, dtype=bool)
    else:
        lo, hi = (float(b) for b in band)
        if not lo <= hi:
            raise InputError(f"band must be (omega_lo, omega_hi) with lo <= hi, got {band!r}")
        tol = 1e-12 * max(abs(hi), 1.0)
        inside = (w >= lo - tol) & (w <= hi + tol)
    idx = np.nonzero(inside)[0]
    if idx.size == 0:
        raise InputError(f"no sweep frequency lies in the band {band!r} rad/s")
    out = np.zeros(w.size)
    if idx.size == 1:
        out[idx] = 1.0
        return out
    wb = w[idx]
    d = np.diff(wb)
    tw = np.zeros(idx.size)
    tw[:-1] += d / 2
    tw[1:] += d / 2
    out[idx] = tw / (wb[-1] - wb[0])
    return out


def _find(names: tuple[str, ...], name: str) -> int:
    hits = [i for i, n in enumerate(names) if n == name]
    if len(hits) == 1:
        return hits[0]
    # the chain's system's names (a repeat's "k#2", "a_b" for "a.b"), as its result's
    # dofs and as_assembly_result() name the parts
    renamed = unique_names(names)
    if name in renamed:
        return renamed.index(name)
    if not hits:
        raise InputError(f"no substructure named {name!r}; the chain has {', '.join(names)}")
    raise InputError(f"{len(hits)} substructures are named {name!r}: refer to an interface")


def resolve_target(target, subs, net: bool = False) -> list[Term]:
    """The power terms a target stands for, in a chain of substructures ``subs``.

    Parameters
    ----------
    target : int, str or (str, str)
        An interface number ``k`` (1..n+1, all its DOFs); a substructure name (the power
        into it through its input interface, or with ``net`` the net power it absorbs,
        inputs minus outputs); a DOF reference ``"name.dof"`` or ``(name, dof)`` (the
        power into that substructure through that one DOF: for an output DOF it is minus
        the power leaving through it).
    subs : sequence of Substructure
        The chain.
    net : bool
        For a substructure name: subtract the power leaving through its outputs.
    """
    names = tuple(s.name for s in subs)
    sizes = [subs[0].n_in] + [s.n_out for s in subs]
    if isinstance(target, (int, np.integer)) and not isinstance(target, bool):
        k = int(target)
        if not 1 <= k <= len(subs) + 1:
            raise InputError(f"interface must be in 1..{len(subs) + 1}, got {k}")
        return [Term(k - 1, np.arange(sizes[k - 1]), 1.0)]
    if isinstance(target, str) and "." not in target:
        i = _find(names, target)
        terms = [Term(i, np.arange(sizes[i]), 1.0)]
        if net and sizes[i + 1]:
            terms.append(Term(i + 1, np.arange(sizes[i + 1]), -1.0))
        return terms
    if isinstance(target, (str, tuple)):
        name, dof = parse_ref(target)
        i = _find(names, name)
        s = subs[i]
        if dof not in s.dofs:
            raise InputError(
                f"substructure {name!r} has no DOF {dof!r}; its DOFs are {', '.join(s.dofs)}"
            )
        j = s.dofs.index(dof)
        if j < s.n_in:
            return [Term(i, np.array([j]), 1.0)]
        return [Term(i + 1, np.array([j - s.n_in]), -1.0)]
    raise InputError(f"target must be an interface number, a name or 'name.dof', got {target!r}")


def _is_assembly(result) -> bool:
    from ..systems.assembly_result import AssemblyResult

    return isinstance(result, AssemblyResult) and not result.is_chain  # not a chain's


def assembly_dofs(target, result) -> np.ndarray:
    """Global DOF indices a target stands for in a solved assembly.

    A part name stands for all its DOFs (their powers sum to ``power_into(name)``, the
    net power it absorbs); ``"name.dof"`` or ``(name, dof)`` for that one DOF
    (``power(ref)``).  An interface number has no meaning in an assembly.

    Parameters
    ----------
    target : str or (str, str)
    result : vibropower.systems.assembly_result.AssemblyResult

    Returns
    -------
    numpy.ndarray
        Shape ``(m,)``, int.
    """
    if isinstance(target, (int, np.integer)) and not isinstance(target, bool):
        raise InputError(
            f"target {target!r}: an interface number applies to a Chain only; for an "
            "assembly give a part name (power_into) or a DOF reference 'name.dof' (power)"
        )
    if isinstance(target, str) and "." not in target:
        sl = result.part_slice(target)
        return np.arange(sl.start, sl.stop)
    if isinstance(target, (str, tuple)):
        return np.array([result.index(target)])
    raise InputError(f"target must be a part name or 'name.dof', got {target!r}")


@dataclass(frozen=True)
class MeanPower:
    """Mean over a band of the power into a substructure, through a DOF or an interface.

    ``J = sum_f w_f sum_terms sign * 1/2 Re(F^H V)`` with the band weights of
    :func:`band_weights`; with ``db`` the objective is ``10 log10(J / 1e-12 W)``.

    Parameters
    ----------
    target : int, str or (str, str)
        Interface number, substructure name or DOF reference; see :func:`resolve_target`.
        For an :class:`~vibropower.Assembly` (see :func:`assembly_dofs`): a part name is
        ``power_into(name)`` (all its DOFs: the net power it absorbs), ``"name.dof"`` is
        ``power(ref)``; an interface number is an error.
    band : (float, float), optional
        ``(omega_lo, omega_hi)`` in rad/s; default the whole sweep.
    db : bool
        Minimise the level in dB re 1e-12 W rather than the power in W (better scaled
        for an optimiser; needs ``J > 0``).
    net : bool
        For a substructure name of a chain: the net power it absorbs (inputs minus
        outputs).  No effect for an assembly, whose part power is always the net.

    Examples
    --------
    >>> obj = MeanPower("foundation", band=(20.0, 500.0), db=True)
    """

    target: int | str | tuple
    band: tuple[float, float] | None = None
    db: bool = False
    net: bool = False

    def terms(self, subs) -> list[Term]:
        """The power terms of the target in the chain ``subs``.

        Parameters
        ----------
        subs : sequence of Substructure
            The chain's substructures.
        """
        return resolve_target(self.target, subs, self.net)

    def weights(self, omega: np.ndarray) -> np.ndarray:
        """Band weights, shape ``(nf,)``.

        Parameters
        ----------
        omega : numpy.ndarray
            Angular frequencies, rad/s, shape ``(nf,)``.
        """
        return band_weights(omega, self.band)

    def power_value(self, result) -> float:
        """The band mean in W (before any dB conversion).

        Parameters
        ----------
        result : vibropower.Result or AssemblyResult
            A solved chain or assembly.
        """
        w = self.weights(result.omega)
        if _is_assembly(result):
            d = assembly_dofs(self.target, result)
            p = 0.5 * np.einsum("ij,ij->i", np.conj(result.dof_forces[:, d]),
                                result.dof_velocities[:, d]).real
            return float(w @ p)
        total = 0.0
        power_only = getattr(result, "kept", "all") == "power"
        sizes = result.interface_sizes() if power_only else ()
        for t in self.terms(result.substructures):
            if power_only:  # a whole interface's power is kept; a DOF's is not
                if sorted(np.asarray(t.dofs).tolist()) != list(range(sizes[t.interface])):
                    raise result._not_kept(f"forces and velocities (the power through "
                                           f"{self.target!r} alone needs them)")
                p = result.power(t.interface + 1)
            else:
                F = result.interface_forces[t.interface][:, t.dofs]
                V = result.interface_velocities[t.interface][:, t.dofs]
                p = 0.5 * np.einsum("ij,ij->i", np.conj(F), V).real
            total += t.sign * float(w @ p)
        return total

    def value(self, result) -> float:
        """The objective of a solved chain: W, or dB re 1e-12 W with ``db``.

        Parameters
        ----------
        result : vibropower.Result or AssemblyResult
            A solved chain or assembly.
        """
        j = self.power_value(result)
        return self._level(j) if self.db else j

    def _level(self, j: float) -> float:
        if not j > 0:
            raise InputError(f"objective in dB needs a positive mean power, got {j:g} W")
        return 10.0 * np.log10(j / P_REF)

    def chain_rule(self, power_value: float) -> float:
        """``d objective / d J_W``: 1 in W, ``10 / (ln 10 J)`` in dB.

        Parameters
        ----------
        power_value : float
            ``J`` in W, from :meth:`power_value`.
        """
        if not self.db:
            return 1.0
        self._level(power_value)
        return 10.0 / (np.log(10.0) * power_value)

    def sources(
        self, result, idx: np.ndarray
    ) -> tuple[list[np.ndarray] | np.ndarray, list[np.ndarray] | np.ndarray]:
        """Wirtinger derivatives ``dJ/dconj(F_k)`` and ``dJ/dconj(V_k)`` of the W objective.

        For ``p = 1/2 Re(conj(F) V) = 1/4 (conj(F) V + conj(V) F)``:
        ``dp/dconj(F) = V / 4`` and ``dp/dconj(V) = F / 4``, and ``dp = 2 Re(g^H dx)``.

        Parameters
        ----------
        result : vibropower.Result
        idx : numpy.ndarray
            Frequency indices kept (those with non-zero weight), shape ``(nb,)``.

        Returns
        -------
        gF, gV : list of numpy.ndarray
            Per interface, complex, shape ``(nb, r_k)`` (zeros where the target is not).
            For an assembly result, two arrays ``(nb, N)`` over its global DOFs: the
            derivatives with respect to the force applied to each part at each DOF and
            that DOF's velocity.
        """
        w = self.weights(result.omega)[idx]
        if _is_assembly(result):
            d = assembly_dofs(self.target, result)
            aF = np.zeros((idx.size, result.dof_forces.shape[1]), dtype=complex)
            aV = np.zeros_like(aF)
            c = (w / 4.0)[:, None]
            aF[:, d] = c * result.dof_velocities[idx][:, d]
            aV[:, d] = c * result.dof_forces[idx][:, d]
            return aF, aV
        if getattr(result, "kept", "all") == "power":  # the adjoint's sources are F, V
            raise result._not_kept("forces and velocities (sensitivities need them)")
        gF = [np.zeros((idx.size, f.shape[1]), dtype=complex) for f in result.interface_forces]
        gV = [np.zeros_like(g) for g in gF]
        for t in self.terms(result.substructures):
            F = result.interface_forces[t.interface][idx][:, t.dofs]
            V = result.interface_velocities[t.interface][idx][:, t.dofs]
            c = (t.sign * w / 4.0)[:, None]
            gF[t.interface][:, t.dofs] += c * V
            gV[t.interface][:, t.dofs] += c * F
        return gF, gV
