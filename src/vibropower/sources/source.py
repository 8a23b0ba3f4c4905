"""A source as a part: its free mobility and its blocked forces (the Norton equivalent).

A running machine seen at its interface DOFs ``c`` is its free mobility ``Y_s`` (the
source alone, not running, unsupported at ``c``) and its blocked forces ``f_bl`` (the
forces it exerts on a rigid constraint at ``c`` while running).  On any receiver the
interface velocities are those of ``Y_s`` with ``f_bl`` applied at ``c`` as external
forces, ``v_c = Y_s (f_bl + f_c)`` with ``f_c`` the receiver's forces on it: this is
exact for a linear source (docs/theory.md, "Sources in assemblies").  :class:`Source`
is that part: added to an :class:`~vibropower.Assembly` it is the mobility
``Y_s`` with its blocked forces applied, so the power into every receiver part and
through every mount follows from the assembly solve.  With a force cross-spectrum (a
random source) it applies nothing and :func:`vibropower.random_power` takes
:attr:`Source.csd` at :meth:`Source.refs`.

The EN 12354-5 / EN 15657 quantities are functions here: :meth:`Source.free_velocity`
(ISO 9611), :func:`characteristic_power`, :func:`coupling_term` and
:func:`installed_power` (with :func:`noise_power`, what the forces' error adds to it
on average); :func:`receiver_mobility` gives a receiver's mobility at its
mounting points from an assembly solve.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..core.dofs import check_name
from ..core.errors import InputError, InterfaceError
from ..core.measured import CrossSpectrum, Spectrum, check_grids, same_grid
from ..core.substructure import Model, Substructure
from ..engine.assembly import solve_system
from ..systems.assembly import Assembly
from .inverse import BlockedForces

__all__ = ["Source", "characteristic_power", "coupling_term", "installed_power",
           "noise_power", "receiver_mobility"]


def _db10(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return 10.0 * np.log10(x)


class Source:
    """A source at its interface DOFs: free mobility and blocked forces, a part of assemblies.

    Parameters
    ----------
    name : str
        Its name in an assembly (DOFs ``"name.dof"``); no ``"."``.
    mobility : Substructure or Model
        The free source at its interface DOFs (mobility or impedance form), m s^-1 N^-1;
        a model is evaluated on the blocked forces' grid.  Its DOF labels are the
        interface's.
    blocked_forces : BlockedForces, Spectrum or CrossSpectrum
        Forces at the same DOF labels (any order), N, on the same grid: complex peak
        amplitudes ``(nf, n)`` (a deterministic source) or a cross-spectrum
        ``(nf, n, n)`` per unit bandwidth (a random one).  A ``Spectrum`` or
        ``CrossSpectrum`` must be of forces (``quantity="force"``).
    error_covariance : array_like, optional
        The blocked forces' error covariance ``(nf, n, n)``, N^2, in the blocked
        forces' DOF order; by default :meth:`BlockedForces.covariance` where the
        inverse had more indicators than forces (else none).  It is what
        ``installed_power(..., correct_noise=True)`` and :func:`noise_power` use.

    Attributes
    ----------
    name : str
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    dofs : tuple of str
        The interface DOF labels, in the mobility's order.
    Y : numpy.ndarray
        The free mobility ``(nf, n, n)``, m s^-1 N^-1.
    forces : numpy.ndarray or None
        Blocked forces ``(nf, n)``, N, in :attr:`dofs` order; None for a random source.
    csd : numpy.ndarray or None
        Blocked-force cross-spectrum ``(nf, n, n)``, N^2 per unit bandwidth; None for a
        deterministic source.
    error_covariance : numpy.ndarray or None
        The blocked forces' error covariance ``(nf, n, n)``, N^2, in :attr:`dofs`
        order, or None if unknown.

    Examples
    --------
    A 1 kg mass whose blocked force is 1 N, on a grounded 1e4 N/m spring: the power into
    the spring is that of the force on mass and spring together.

    >>> import numpy as np, vibropower as vp
    >>> w = np.array([50.0, 200.0])
    >>> ys = vp.Mass(1.0).substructure(w).renamed("pump", dofs=["foot"])
    >>> src = vp.Source("pump", ys, vp.Spectrum(w, np.ones(w.size), ["foot"], "force"))
    >>> asm = vp.Assembly(w)
    >>> asm.add(src), asm.add(vp.Spring(1e4, 0.1, ports=1, name="k"))
    ('pump', 'k')
    >>> asm.join("pump.foot", "k.in1")
    >>> res = asm.solve()
    >>> bool(np.allclose(res.power_into("k"), res.input_power()))
    True
    """

    def __init__(self, name: str, mobility: Substructure | Model,
                 blocked_forces: BlockedForces | Spectrum | CrossSpectrum,
                 error_covariance: ArrayLike | None = None) -> None:
        self.name = check_name(name, "Source name")
        if isinstance(blocked_forces, BlockedForces):
            w, dofs, values = blocked_forces.omega, blocked_forces.dofs, blocked_forces.values
            if (error_covariance is None and blocked_forces.noise_variance is not None
                    and blocked_forces.transfer is not None):
                error_covariance = blocked_forces.covariance()
        elif isinstance(blocked_forces, (Spectrum, CrossSpectrum)):
            if blocked_forces.quantity != "force":
                raise InputError(f"Source {name!r}: blocked_forces {blocked_forces.name!r} is a "
                                 f"{blocked_forces.quantity} spectrum: give forces "
                                 "(quantity='force')")
            w, dofs, values = blocked_forces.omega, blocked_forces.dofs, blocked_forces.values
        else:
            raise InputError(f"Source {name!r}: blocked_forces must be a BlockedForces, a force "
                             f"Spectrum or a force CrossSpectrum, got "
                             f"{type(blocked_forces).__name__}")
        if isinstance(mobility, Substructure):
            sub = mobility
        elif isinstance(mobility, Model):
            sub = mobility.substructure(w)
        else:
            raise InputError(f"Source {name!r}: mobility must be a Substructure or a model, got "
                             f"{type(mobility).__name__}")
        if sub.form == "series":
            raise InputError(f"Source {name!r}: mobility {sub.name!r} is a series element; a "
                             "source's free mobility is a matrix at its interface DOFs")
        check_grids(sub.omega, w, f"Source {name!r} mobility", "its blocked forces")
        missing = [d for d in sub.dofs if d not in dofs]
        extra = [d for d in dofs if d not in sub.dofs]
        if missing or extra:
            raise InputError(
                f"Source {name!r}: the mobility's DOFs ({', '.join(sub.dofs)}) and the blocked "
                f"forces' ({', '.join(dofs)}) differ: "
                + "; ".join([*(["no force at " + ", ".join(map(repr, missing))] if missing
                               else []),
                             *(["no mobility at " + ", ".join(map(repr, extra))] if extra
                               else [])]))
        order = [dofs.index(d) for d in sub.dofs]
        self.omega = sub.omega
        self.dofs: tuple[str, ...] = tuple(sub.dofs)
        self.mobility = sub.renamed(self.name)
        self.Y = sub.mobility()
        if values.ndim == 3:
            self.forces: np.ndarray | None = None
            self.csd: np.ndarray | None = np.ascontiguousarray(values[:, order][:, :, order])
        else:
            self.forces = np.ascontiguousarray(values[:, order])
            self.csd = None
        self.error_covariance: np.ndarray | None = None
        if error_covariance is not None:
            try:
                C = np.asarray(error_covariance, dtype=complex)
            except (TypeError, ValueError):
                raise InputError(f"Source {name!r}: error_covariance must be a complex array, "
                                 f"got {type(error_covariance).__name__}") from None
            n = len(dofs)
            if C.shape != (w.size, n, n) or not np.all(np.isfinite(C)):
                raise InputError(f"Source {name!r}: error_covariance must be finite, of shape "
                                 f"({w.size}, {n}, {n}), got {C.shape}")
            # a covariance is Hermitian and positive semi-definite: anything else would
            # give a meaningless noise power, unflagged
            scale = np.max(np.abs(C), axis=(1, 2))
            if np.any(np.abs(C - C.conj().transpose(0, 2, 1)).max(axis=(1, 2))
                      > 1e-8 * scale):
                raise InputError(f"Source {name!r}: error_covariance is not Hermitian")
            C = 0.5 * (C + C.conj().transpose(0, 2, 1))
            low = np.linalg.eigvalsh(C)[:, 0]
            if np.any(low < -1e-8 * scale):
                i = int(np.argmin(low / np.where(scale > 0, scale, 1.0)))
                raise InputError(f"Source {name!r}: error_covariance is not positive "
                                 f"semi-definite (eigenvalue {low[i]:.3g} at {w[i]:.6g} "
                                 "rad/s)")
            self.error_covariance = np.ascontiguousarray(C[:, order][:, :, order])

    @property
    def random(self) -> bool:
        """Whether the blocked forces are a cross-spectrum (a random source)."""
        return self.csd is not None

    def __repr__(self) -> str:
        kind = "random" if self.random else "deterministic"
        return (f"Source({self.name!r}, {kind}, {self.omega.size} frequencies, dofs "
                f"{', '.join(self.dofs)})"[:200])

    # -- a part of an assembly ------------------------------------------------------------
    def substructure(self, omega: np.ndarray) -> Substructure:
        """The free mobility on ``omega``, which must be the blocked forces' grid.

        Parameters
        ----------
        omega : numpy.ndarray
            rad/s, ``(nf,)``.

        Raises
        ------
        InterfaceError
            If ``omega`` is not the source's grid (its forces are known only there).
        """
        w = np.asarray(omega, dtype=float)
        if not same_grid(w, self.omega):
            raise InterfaceError(
                f"Source {self.name!r}: its blocked forces are on {self.omega.size} "
                f"frequencies, {self.omega[0]:.6g}..{self.omega[-1]:.6g} rad/s; the assembly's "
                f"grid differs ({w.size} frequencies): give Assembly(omega=source.omega)")
        return self.mobility

    def assembly_loads(self) -> list[tuple[str, np.ndarray]]:
        """The blocked forces as ``(dof, force (nf,))`` pairs; none for a random source.

        :meth:`vibropower.Assembly.add` applies them at the source's DOFs.
        """
        if self.forces is None:
            return []
        return [(d, self.forces[:, j]) for j, d in enumerate(self.dofs)]

    def refs(self, name: str | None = None) -> tuple[str, ...]:
        """The interface DOF references ``"name.dof"`` (for ``random_power(at=...)``).

        Parameters
        ----------
        name : str, optional
            The source's name in the assembly, if it was added under another.
        """
        label = self.name if name is None else check_name(name, "Source name")
        return tuple(f"{label}.{d}" for d in self.dofs)

    # -- EN 12354-5 / EN 15657 / ISO 9611 quantities ---------------------------------------
    def free_velocity(self) -> Spectrum | CrossSpectrum:
        """The free velocity ``v_f = Y_s f_bl`` at the interface (ISO 9611), m/s.

        A :class:`~vibropower.Spectrum` ``(nf, n)``, or for a random source the
        cross-spectrum ``Y_s S_ff Y_s^H``.
        """
        if self.csd is not None:
            return CrossSpectrum(self.omega, self.Y @ self.csd @ self.Y.conj().transpose(0, 2, 1),
                                 self.dofs, name=f"{self.name} free velocity")
        assert self.forces is not None
        return Spectrum(self.omega, np.einsum("fij,fj->fi", self.Y, self.forces), self.dofs,
                        name=f"{self.name} free velocity")

    def _auto_free(self) -> np.ndarray:
        """``|v_f,i|^2`` (or the free-velocity auto-spectra), ``(nf, n)``."""
        v = self.free_velocity().values
        return np.diagonal(v, axis1=1, axis2=2).real if v.ndim == 3 else np.abs(v) ** 2


def _receiver_matrix(source: Source, receiver: Substructure | Model | ArrayLike) -> np.ndarray:
    """A receiver's mobility at the source's DOFs, ``(nf, n, n)``."""
    n = len(source.dofs)
    if isinstance(receiver, Model) and not isinstance(receiver, Substructure):
        receiver = receiver.substructure(source.omega)
    if isinstance(receiver, Substructure):
        check_grids(receiver.omega, source.omega, f"receiver {receiver.name!r}",
                    f"source {source.name!r}")
        if receiver.n_terminals != n:
            raise InputError(f"receiver {receiver.name!r} has {receiver.n_terminals} DOFs, source "
                             f"{source.name!r} {n} ({', '.join(source.dofs)})")
        Y = receiver.mobility()
        if set(receiver.dofs) == set(source.dofs):  # by label; else in order
            order = [receiver.dofs.index(d) for d in source.dofs]
            Y = Y[:, order][:, :, order]
        return Y
    try:
        Y = np.asarray(receiver, dtype=complex)
    except (TypeError, ValueError):
        raise InputError(f"receiver must be a Substructure, a model or a mobility array, got "
                         f"{type(receiver).__name__}") from None
    nf = source.omega.size
    if Y.ndim == 0 or (Y.ndim == 1 and n == 1 and Y.size == nf):
        Y = np.broadcast_to(Y.reshape(-1, 1, 1), (nf, 1, 1)) if n == 1 else Y
    if Y.ndim == 2 and Y.shape == (n, n):
        Y = np.broadcast_to(Y, (nf, n, n))
    if Y.shape != (nf, n, n):
        raise InputError(f"receiver mobility must have shape ({nf}, {n}, {n}) or ({n}, {n}) for "
                         f"source {source.name!r}, got {np.shape(receiver)}")
    if not np.all(np.isfinite(Y)):
        raise InputError("receiver mobility has non-finite values")
    return Y


def characteristic_power(source: Source) -> np.ndarray:
    """The characteristic structure-borne power of each contact (EN 15657, EN 12354-5), W.

    ``P_c,i = 1/2 |v_f,i|^2 / |Y_s,ii|``, with ``v_f`` the free velocity of all the
    forces together and ``Y_s,ii`` the source's driving-point mobility; for a random
    source the free-velocity auto-spectrum replaces ``|v_f,i|^2`` (W per unit
    bandwidth).  Their sum is the source's characteristic power; what a receiver takes
    is ``P_c,i 10^(-D_C,i / 10)`` at one contact (:func:`coupling_term`).

    Parameters
    ----------
    source : Source
        The source (deterministic or random).

    Returns
    -------
    numpy.ndarray
        ``(nf, n)``, W (peak convention: ``1/2`` of the squared peak amplitude).
    """
    if not isinstance(source, Source):
        raise InputError(f"characteristic_power: source must be a vibropower.Source, got "
                         f"{type(source).__name__}")
    ys = np.abs(np.diagonal(source.Y, axis1=1, axis2=2))
    with np.errstate(divide="ignore", invalid="ignore"):
        return 0.5 * source._auto_free() / ys


def coupling_term(source: Source | ArrayLike,
                  receiver: Substructure | Model | ArrayLike) -> np.ndarray:
    """The EN 12354-5 coupling term ``D_C = 10 lg(|Y_s + Y_r|^2 / (|Y_s| Re Y_r))``, dB.

    The characteristic power less the power a receiver of driving-point mobility ``Y_r``
    takes, per contact: ``L_W,inst = L_W,c - D_C`` (exact for one contact).

    Parameters
    ----------
    source : Source or complex array_like
        A source (its driving-point mobilities ``Y_s,ii``) or the mobilities themselves,
        m s^-1 N^-1.
    receiver : Substructure, Model or complex array_like
        The receiver at the source's DOFs (its driving-point mobilities), or the
        mobilities themselves, broadcast against ``source``'s.

    Returns
    -------
    numpy.ndarray
        dB; ``(nf, n)`` for a :class:`Source`.  ``inf`` where ``Re Y_r <= 0``.

    Examples
    --------
    >>> import vibropower as vp
    >>> round(float(vp.sources.coupling_term(2e-4 + 1e-4j, 3e-5 + 1e-5j)), 2)
    9.86
    """
    if isinstance(source, Source):
        ys = np.diagonal(source.Y, axis1=1, axis2=2)
        yr = np.diagonal(_receiver_matrix(source, receiver), axis1=1, axis2=2)
    else:
        try:
            ys = np.asarray(source, dtype=complex)
            yr = np.asarray(receiver, dtype=complex)
        except (TypeError, ValueError):
            raise InputError("coupling_term: give a Source and a receiver, or two complex "
                             "mobilities (m s^-1 N^-1)") from None
        try:
            np.broadcast_shapes(ys.shape, yr.shape)
        except ValueError:
            raise InputError(f"coupling_term: source and receiver mobilities of shapes "
                             f"{ys.shape} and {yr.shape} do not broadcast") from None
    den = np.abs(ys) * yr.real
    return np.where(den > 0, _db10(np.abs(ys + yr) ** 2 / np.where(den > 0, den, 1.0)), np.inf)


def _coupled_power(source: Source, Yr: np.ndarray, csd: np.ndarray) -> np.ndarray:
    """``1/2 Re(Y_r S_f)_ii``, ``S_f = Z Y_s S Y_s^H Z^H``, ``Z = (Y_s + Y_r)^-1``: the
    power per contact of forces of cross-spectrum ``csd`` at the source's DOFs."""
    K = source.Y + Yr
    Svf = source.Y @ csd @ source.Y.conj().transpose(0, 2, 1)
    X = np.linalg.solve(K, Svf)  # Z S_vf
    Sf = np.linalg.solve(K, X.conj().transpose(0, 2, 1)).conj().transpose(0, 2, 1)
    return 0.5 * np.diagonal(Yr @ Sf, axis1=1, axis2=2).real


def noise_power(source: Source, receiver: Substructure | Model | ArrayLike) -> np.ndarray:
    """The power the blocked forces' error adds on average into a receiver, W, ``(nf, n)``.

    Forces ``f + df`` with ``E df = 0``, ``E[df df^H] = C`` put on average ``P(f) +
    N`` into a receiver (the power is quadratic in the forces), with ``N_i = 1/2 Re(Y_r
    Z Y_s C Y_s^H Z^H)_ii`` per contact: the installed power of a random source of
    cross-spectrum ``C`` (:attr:`Source.error_covariance`) through the same coupling
    as the forces.  Large against ``P`` where the true forces drive the receiver
    poorly for their size (a pattern the receiver hardly takes): any error then adds
    relatively much power.

    Parameters
    ----------
    source : Source
        A source with an :attr:`~Source.error_covariance`.
    receiver : Substructure, Model or complex array_like
        As for :func:`installed_power`.

    Returns
    -------
    numpy.ndarray
        ``(nf, n)``, W (W per unit bandwidth for a random source); summed over the
        contacts it is ``>= 0`` for a passive receiver.
    """
    if not isinstance(source, Source):
        raise InputError(f"noise_power: source must be a vibropower.Source, got "
                         f"{type(source).__name__}")
    if source.error_covariance is None:
        raise InputError(f"noise_power: source {source.name!r} has no error covariance: make "
                         "it from vibropower.blocked_forces with more indicators than forces, "
                         "or give Source(..., error_covariance=...)")
    return _coupled_power(source, _receiver_matrix(source, receiver), source.error_covariance)


def installed_power(source: Source, receiver: Substructure | Model | ArrayLike,
                    correct_noise: bool = False) -> np.ndarray:
    """The power a source delivers into a receiver through each contact, W, ``(nf, n)``.

    All contacts coupled: the interface forces are ``f = (Y_s + Y_r)^-1 v_f``, the
    velocities ``v = Y_r f`` and the power through contact ``i`` is
    ``1/2 Re(conj(f_i) v_i)`` (a random source: ``1/2 Re(Y_r S_f)_ii`` with
    ``S_f = Z S_vf Z^H``, ``Z = (Y_s + Y_r)^-1``).  The sum over contacts is the
    installed power, as an assembly of the source and the receiver gives it.

    Parameters
    ----------
    source : Source
        The source (deterministic or random).
    receiver : Substructure, Model or complex array_like
        The receiver's mobility at the source's DOFs, ``(nf, n, n)`` or ``(n, n)``
        (a Substructure's DOFs by label when they are the source's, else in order);
        :func:`receiver_mobility` gives it for a receiver assembly.
    correct_noise : bool
        Subtract what the blocked forces' error adds on average, :func:`noise_power`
        (from :attr:`Source.error_covariance`): the estimate is then unbiased for the
        power of the forces' mean, where the plain one is biased upward.  Where the
        corrected total at a frequency is negative (the noise explains all the power
        seen there), every contact's power is set to zero at that frequency; this
        clipping biases a band sum upward where it acts, so for band levels band the
        plain power and :func:`noise_power` separately and subtract.

    Returns
    -------
    numpy.ndarray
        ``(nf, n)``, W (W per unit bandwidth for a random source).
    """
    if not isinstance(source, Source):
        raise InputError(f"installed_power: source must be a vibropower.Source, got "
                         f"{type(source).__name__}")
    Yr = _receiver_matrix(source, receiver)
    if source.csd is not None:
        p = _coupled_power(source, Yr, source.csd)
    else:
        vf = source.free_velocity().values
        f = np.linalg.solve(source.Y + Yr, vf[..., None])[..., 0]
        v = np.einsum("fij,fj->fi", Yr, f)
        p = 0.5 * np.real(np.conj(f) * v)
    if not correct_noise:
        return p
    p = p - noise_power(source, Yr)
    # per contact a power may be negative (it flows back there); the total may not
    return np.where(np.sum(p, axis=1, keepdims=True) < 0, 0.0, p)


def receiver_mobility(assembly: Assembly, at: Sequence[str], dofs: Sequence[str] | None = None,
                      name: str = "receiver") -> Substructure:
    """A receiver assembly's mobility at its mounting points, from unit-force solves.

    Parameters
    ----------
    assembly : vibropower.Assembly
        The receiver alone (with its own grounds, no forces).
    at : sequence of str
        The DOF references ``"part.dof"`` where a source would stand, in the source's
        order.
    dofs : sequence of str, optional
        Labels of the result (the source's, so that it matches by label).
    name : str
        The substructure's name.

    Returns
    -------
    Substructure
        Mobility ``(nf, n, n)``: column ``j`` the velocities at ``at`` for a unit force at
        ``at[j]`` (one solve each).
    """
    if not isinstance(assembly, Assembly):
        raise InputError(f"receiver_mobility: assembly must be a vibropower.Assembly, got "
                         f"{type(assembly).__name__}")
    if isinstance(at, str) or not hasattr(at, "__iter__") or not list(at):
        raise InputError(f"receiver_mobility: at must be a non-empty list of DOF references, "
                         f"got {at!r}")
    refs = list(at)
    system = assembly.system()
    idx = [system.index(r) for r in refs]
    if len(set(idx)) != len(idx):
        raise InputError(f"receiver_mobility: a DOF is listed twice in at={refs!r}")
    for node in system.nodes:
        if (node.force is not None and np.any(node.force != 0)) or (
                node.velocity is not None and np.any(node.velocity != 0)):
            raise InputError(f"receiver_mobility: the receiver has its own load at "
                             f"{system.ref(node.dofs[0])!r}: give it passive (forces absent, "
                             "prescribed velocities zero)")
    unit = np.ones(system.omega.size, dtype=complex)
    cols = []
    for j, g in enumerate(idx):  # one solve per mounting point, each vectorised over the sweep
        k = system.node_of[g]
        nodes = tuple(dataclasses.replace(n, force=unit if i == k else None)
                      for i, n in enumerate(system.nodes))
        res = solve_system(dataclasses.replace(system, nodes=nodes), "auto", check=(j == 0),
                           backend="auto")
        cols.append(res.velocities[:, idx])
    return Substructure.from_mobility(system.omega, np.stack(cols, axis=2), len(refs),
                                      name=name, dofs=dofs)
