"""Results of an assembly solve: force, velocity and power at every labelled DOF."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..core import providers
from ..core.conventions import power
from ..core.dofs import format_ref
from ..core.errors import InputError
from ..core.tolerances import BALANCE_TOL, RCOND_TOL
from ._exports import Exports
from .uncertain import Uncertain

if TYPE_CHECKING:
    from .system import System

__all__ = ["AssemblyResult"]


@dataclass(frozen=True, eq=False)
class AssemblyResult(Uncertain, Exports):
    """Forces, velocities and power at every DOF of a solved :class:`~vibropower.Assembly`.

    Signs follow :mod:`vibropower.core.conventions`: ``force(ref)`` is the force applied *to*
    that substructure at that DOF, ``power(ref) = 1/2 Re(conj(f) v)`` the power flowing
    into it there.

    Attributes
    ----------
    system : vibropower.systems.assembly.System
        What was solved (parts, offsets, nodes).
    forces, velocities : numpy.ndarray
        ``(nf, N)``: N, m/s at every global DOF (see :meth:`index`).
    method : str
        ``"progressive"`` or ``"direct"``.
    rcond : numpy.ndarray or None
        ``(nf,)`` worst reciprocal condition estimate the solver met.
    notes : tuple of str
        Why a solver tried first was not used.
    own_power : numpy.ndarray or None
        ``(nf, n_parts)``: each part's ``1/2 Re(f^H Y f)`` from its own matrix and the
        solved forces, where the compiled tree kernel formed it in the pass that computes
        ``Y f`` (the audit then reads it instead of forming ``Y f`` again); else None.
    backend : str
        What ran the solve: ``"numpy"`` (numpy, LAPACK, scipy.sparse) or ``"numba"`` (the
        compiled kernels).
    kept : {"all", "power"}
        What the solve kept (``Assembly.solve(keep=...)``): with ``"power"``, ``forces``
        and ``velocities`` are empty, :meth:`force` and :meth:`velocity` raise, and the
        powers are read from ``power_values``.
    power_values : tuple of numpy.ndarray or None
        With ``kept == "power"``: the powers per DOF ``(nf, N)``, per part
        ``(nf, n_parts)`` and of the sources ``(nf,)``.
    audit : CheckReport or None
        With ``kept == "power"`` and ``check=True``: the audit made while solving,
        which :meth:`check` returns.

    Examples
    --------
    A 1 kg mass on two grounded springs, driven by 1 N at 50, 100 and 200 rad/s: the
    springs dissipate in proportion to their loss stiffness ``k eta`` (1000 and 400 N/m),
    the mass nothing, and together all that the force delivers.

    >>> import numpy as np, vibropower as vp
    >>> asm = vp.Assembly(omega=np.array([50.0, 100.0, 200.0]))
    >>> for part in (vp.Mass(1.0, name="m"), vp.Spring(1e4, 0.1, ports=1, name="k"),
    ...              vp.Spring(2e4, 0.02, ports=1, name="c")):
    ...     _ = asm.add(part)
    >>> asm.join("m.in1", "k.in1", "c.in1")
    >>> asm.force("m.in1", 1.0)
    >>> res = asm.solve()
    >>> res
    AssemblyResult(3 parts, 3 DOFs, nf=3, 50..200 rad/s, method='progressive')
    >>> np.round(1e3 * res.power_into("k"), 4)  # mW
    array([0.033 , 0.1244, 0.9808])
    >>> np.round(1e3 * res.power_into("c"), 4)
    array([0.0132, 0.0498, 0.3923])
    >>> np.round(1e3 * res.input_power(), 4)
    array([0.0462, 0.1741, 1.3731])
    >>> bool(np.max(np.abs(res.power_into("m"))) < 1e-15), res.check().ok
    (True, True)
    >>> bool(np.allclose(res.force("k.in1") + res.force("c.in1") + res.force("m.in1"), 1.0))
    True
    """

    system: System
    forces: np.ndarray
    velocities: np.ndarray
    method: str
    rcond: np.ndarray | None = None
    notes: tuple[str, ...] = ()
    own_power: np.ndarray | None = None
    backend: str = "numpy"
    kept: str = "all"
    power_values: tuple | None = field(default=None, repr=False)
    audit: object = field(default=None, repr=False)

    #: Whether this is a chain's result (:class:`~vibropower.Result`: this type with the
    #: interface-numbered view of the paper), whose ``forces`` are per interface.
    is_chain: ClassVar[bool] = False

    # -- lookup -------------------------------------------------------------------------
    @property
    def omega(self) -> np.ndarray:
        """Angular frequencies, rad/s, ``(nf,)``."""
        return self.system.omega

    @property
    def names(self) -> tuple[str, ...]:
        """Part names, in the order they were added."""
        return tuple(p.name for p in self.system.parts)

    @property
    def dofs(self) -> tuple[str, ...]:
        """``"name.dof"`` of every global DOF, in index order."""
        return tuple(
            format_ref(p.name, d) for p in self.system.parts for d in p.dofs
        )

    def index(self, ref) -> int:
        """Global index of a DOF reference ``"name.dof"`` or ``(name, dof)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        """
        return self.system.index(ref)

    def _part(self, name: str) -> int:
        lookup = self.system.part_index
        if name not in lookup:
            shown = ", ".join(self.names[:20]) + (" ..." if len(self.names) > 20 else "")
            raise InputError(f"no substructure named {name!r} in this result ({shown})")
        return lookup[name]

    def part_slice(self, name: str) -> slice:
        """Global DOF indices of a part, as a slice.

        Parameters
        ----------
        name : str
            Part name.
        """
        p = self._part(name)
        off = self.system.offsets[p]
        return slice(off, off + self.system.parts[p].n_terminals)

    @property
    def dof_forces(self) -> np.ndarray:
        """The force applied to its part at every global DOF, N, ``(nf, N)``: on an
        assembly's result :attr:`forces` itself; on a chain's, gathered from ``F_k``."""
        return self.forces

    @property
    def dof_velocities(self) -> np.ndarray:
        """The velocity at every global DOF, m/s, ``(nf, N)``: :attr:`velocities`."""
        return self.velocities

    # -- quantities ---------------------------------------------------------------------
    def force(self, ref) -> np.ndarray:
        """Force applied to the substructure at that DOF, N, ``(nf,)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        """
        g = self.index(ref)
        self._need_values("forces")
        return self.dof_forces[:, g]

    def _need_values(self, what: str) -> None:
        if self.kept == "power":
            raise InputError(
                f"{what} were not kept: this assembly was solved with keep='power' (powers "
                "only); solve with keep='all' (the default) for forces and velocities")

    def velocity(self, ref) -> np.ndarray:
        """Velocity at that DOF, m/s, ``(nf,)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        """
        g = self.index(ref)
        self._need_values("velocities")
        return self.dof_velocities[:, g]

    def power(self, ref) -> np.ndarray:
        """Power into the substructure at that DOF, ``1/2 Re(conj(f) v)``, W, ``(nf,)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        """
        g = self.index(ref)
        if self.power_values is not None:
            return self.power_values[0][:, g].copy()
        return 0.5 * np.real(np.conj(self.dof_forces[:, g]) * self.dof_velocities[:, g])

    def power_into(self, name: str) -> np.ndarray:
        """Net power into a substructure (what it dissipates), W, ``(nf,)``.

        Parameters
        ----------
        name : str
            Part name.
        """
        sl = self.part_slice(name)
        if self.power_values is not None:
            return self.power_values[1][:, self._part(name)].copy()
        own = self.system.parts[self._part(name)].absorbed_power(self.dof_forces[:, sl])
        return power(self.dof_forces[:, sl], self.dof_velocities[:, sl]) if own is None else own

    def powers(self) -> np.ndarray:
        """Net power into every part, W, ``(nf, n_parts)`` in :attr:`names` order: the
        same as :meth:`part_powers` (on a chain's result, deprecated: its interface
        powers, :meth:`~vibropower.Result.interface_powers`)."""
        return self.part_powers()

    def part_powers(self) -> np.ndarray:
        """Net power into every part, W, ``(nf, n_parts)`` in :attr:`names` order.

        As :meth:`power_into`: from each part's own matrix where its form gives it
        accurately (:meth:`~vibropower.Substructure.absorbed_power`), else the sum of its
        DOFs' powers (:meth:`power_through`).  The one spelling on every result (a
        chain's ``powers()`` is still its interface powers, deprecated)."""
        if self.power_values is not None:
            return self.power_values[1].copy()
        out = self.power_through()
        offs, sizes = self.system.offsets, [p.n_terminals for p in self.system.parts]
        for j, part in enumerate(self.system.parts):
            sl = slice(offs[j], offs[j] + sizes[j])
            own = part.absorbed_power(self.dof_forces[:, sl]) if sizes[j] else None
            if own is not None:
                out[:, j] = own
        return out

    def power_through(self) -> np.ndarray:
        """Net power through every part's DOFs, the sum of :meth:`dof_powers` per part, W,
        ``(nf, n_parts)``: what the audit holds against the part's own-matrix value."""
        per_dof = self.dof_powers()
        sizes = np.array([p.n_terminals for p in self.system.parts])
        offs = np.asarray(self.system.offsets)
        out = np.zeros((per_dof.shape[0], sizes.size))
        some = sizes > 0  # reduceat cannot express an empty segment
        if per_dof.shape[1]:
            out[:, some] = np.add.reduceat(per_dof, offs[some], axis=1)
        return out

    def dof_powers(self) -> np.ndarray:
        """Power at every DOF, W, ``(nf, N)`` in :attr:`dofs` order."""
        if self.power_values is not None:
            return self.power_values[0].copy()
        return 0.5 * np.real(np.conj(self.dof_forces) * self.dof_velocities)

    def source_powers(self) -> dict[str, np.ndarray]:
        """Power each external source delivers, W, keyed by a DOF of its node."""
        self._need_values("forces and velocities")
        out: dict[str, np.ndarray] = {}
        for node in self.system.nodes:
            d = list(node.dofs)
            if node.velocity is not None:
                reaction = self.dof_forces[:, d].sum(axis=1)  # what the source applies
                p = 0.5 * np.real(np.conj(reaction) * node.velocity)
            elif node.force is not None:
                p = 0.5 * np.real(np.conj(node.force) * self.dof_velocities[:, d[0]])
            else:
                continue
            out[self.system.ref(d[0])] = p
        return out

    def input_power(self) -> np.ndarray:
        """Power delivered by all external sources, W, ``(nf,)``: the sum of
        :meth:`source_powers`, gathered for all sources at once."""
        if self.power_values is not None:
            return self.power_values[2].copy()
        total = np.zeros(self.omega.size)
        nodes = self.system.nodes
        held = [(n, n.velocity) for n in nodes if n.velocity is not None]
        forced = [(n, n.force) for n in nodes if n.velocity is None and n.force is not None]
        if held:
            if all(len(n.dofs) == 1 for n, _ in held):  # no joint held: no sums (a tree
                # grounds each leaf DOF alone)
                reaction = self.dof_forces[:, [n.dofs[0] for n, _ in held]]
            else:
                idx = np.concatenate([np.asarray(n.dofs, dtype=int) for n, _ in held])
                starts = np.cumsum([0] + [len(n.dofs) for n, _ in held[:-1]])
                reaction = np.add.reduceat(self.dof_forces[:, idx], starts, axis=1)
            v = np.stack([vel for _, vel in held], axis=1)  # (nf,) spectra
            # in place on the gathered copies (the same ufuncs, no (nf, n) temporaries)
            reaction = np.asarray(reaction, dtype=complex)
            np.multiply(np.conj(reaction, out=reaction), v, out=reaction)
            total += 0.5 * np.sum(reaction.real, axis=1)
        if forced:
            f = np.stack([frc for _, frc in forced], axis=1)
            v = self.dof_velocities[:, [n.dofs[0] for n, _ in forced]]
            f = np.asarray(f, dtype=complex)
            np.multiply(np.conj(f, out=f), v, out=f)
            total += 0.5 * np.sum(f.real, axis=1)
        return total

    def contributions(self, name: str, band: tuple[float, float] | None = None):
        """The power into part ``name`` split by the DOFs it enters through, largest first.

        One row per DOF of the part: the band mean of ``power(name.dof)``, its share of the
        mean ``power_into(name)`` (the rows sum to it), and its least and greatest value
        over the band.  A share can be negative: power flowing back out through that DOF.
        See :func:`vibropower.design.contributions`.

        Parameters
        ----------
        name : str
            Part name.
        band : (float, float), optional
            ``(omega_lo, omega_hi)``, rad/s; default the whole sweep.

        Returns
        -------
        pandas.DataFrame or numpy.ndarray
            Columns ``path, side, mean_W, share, min_W, max_W`` (W; a structured array
            without pandas).
        """
        return providers.contributions(self, name, band=band)

    # -- audit --------------------------------------------------------------------------
    def check(self, balance_tol: float | None = None, rcond_tol: float | None = None):
        """Audit power balance, passivity, finiteness and conditioning.

        Each part's absorbed power is computed from its own matrix and compared with the
        power through its DOFs; the sources' power is compared with the sum over parts.

        Parameters
        ----------
        balance_tol : float, optional
            Largest power-balance residual accepted, relative to the part's (or the
            assembly's) scale; default :data:`vibropower.audit.checks.BALANCE_TOL`.
        rcond_tol : float, optional
            Reciprocal condition estimate below which a solve is reported as
            near-singular; default :data:`vibropower.audit.checks.RCOND_TOL`.

        Returns
        -------
        vibropower.audit.checks.CheckReport
        """
        if self.kept == "power":  # F and V are gone: the audit made while solving
            if self.audit is None:
                raise InputError("this keep='power' assembly was solved with check=False: "
                                 "there is no audit to give; solve with check=True")
            return self.audit
        return providers.check_assembly(  # vibropower.audit.assembly_checks
            self,
            BALANCE_TOL if balance_tol is None else balance_tol,
            RCOND_TOL if rcond_tol is None else rcond_tol,
        )

    def to_xarray(self):
        """An :class:`xarray.Dataset` over every DOF and part, labelled.

        Dims ``frequency``, ``dof``, ``part``: ``force``, ``velocity``, ``power`` per DOF,
        ``power_into`` per part, ``input_power``; see :mod:`vibropower.io.export` (needs
        the ``data`` extra).
        """
        return providers.to_xarray(self)

    def to_dataframe(self, what: str = "power"):
        """A :class:`pandas.DataFrame`: ``"power"`` per frequency or ``"dofs"`` per DOF.

        Parameters
        ----------
        what : {"power", "dofs"}
            ``"power"``: index ``omega_rad_s``, columns ``frequency_Hz, input_power_W`` and
            ``<part>_W``.  ``"dofs"``: index ``omega_rad_s, dof``, columns ``force_N``,
            ``velocity_m_s`` (complex) and ``power_W``.
        """
        return providers.to_dataframe(self, what)

    def plot_power(self, names=None, ax=None, **kwargs):
        """Power into each part in dB re 1e-12 W; see :func:`vibropower.app.plotting.plot_parts`.

        Parameters
        ----------
        names : list of str, optional
            Parts to plot (default: all).
        ax : matplotlib.axes.Axes, optional
            Axes to draw on (default: a new figure).
        **kwargs
            Passed on to :func:`vibropower.app.plotting.plot_parts`.
        """
        return providers.plot_parts(self, names=names, ax=ax, **kwargs)

    def __repr__(self) -> str:
        nf = self.omega.size
        span = f", {self.omega[0]:.4g}..{self.omega[-1]:.4g} rad/s" if nf else ""
        return (
            f"AssemblyResult({len(self.names)} parts, {self.system.n_dofs} DOFs, "
            f"nf={nf}{span}, method={self.method!r})"
        )

