"""Stationary random excitation: mean power spectral densities from a force CSD matrix.

A chain is driven at its input interface (an assembly at any set of DOFs, ``at=``) by
random forces with cross-spectral density
matrix ``S_FF`` (``(nf, r_1, r_1)``, Hermitian positive semi-definite), its far end held
homogeneous (blocked, ``V_(n+1) = 0``, or free, ``F_(n+1) = 0``).  The system is linear,
so every interface force and velocity is a transfer of the input force,
``F_k = A_k F_1`` and ``V_k = B_k F_1`` (``(nf, r_k, r_1)``, found by ``r_1`` unit-force
solves), and the mean power into ``S_k`` per unit bandwidth is

    p_k = 1/2 Re tr(B_k S_FF A_k^H)

(derivation in ``docs/theory.md``).  ``S_FF`` follows the library's peak-amplitude
convention: a force made of harmonics ``Re(F_m e^{j w_m t})`` with independent random
phases has ``S_FF(w_m) df = E[F_m F_m^H]``.  The usual one-sided PSD of an analyser,
``G_FF`` with mean square ``int G df``, is half of it: pass ``convention="rms"`` to give
``G_FF`` (then ``p_k = Re tr(B_k G_FF A_k^H)``).  Units: ``S_FF`` in N^2/Hz gives ``p_k``
in W/Hz; integrate over a band with :func:`vibropower.band_power` (``how="integral"``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..core.errors import BoundaryError, InputError
from ..engine.assembly import solve_system
from ..systems.assembly import Assembly
from ..systems.assembly_result import AssemblyResult
from ..systems.chain import Chain, Method

__all__ = ["RandomResult", "AssemblyRandomResult", "random_power", "check_csd"]


@dataclass(frozen=True)
class RandomResult:
    """Mean power spectral densities of a randomly excited chain.

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, shape ``(nf,)``.
    psd : numpy.ndarray
        ``p_k``: mean power into ``S_k`` through interface ``k`` per unit bandwidth,
        shape ``(nf, n + 1)`` (column ``k - 1``), W per unit of ``S_FF``'s bandwidth.
    velocity_csd : tuple of numpy.ndarray
        ``S_VV,k = B_k S_FF B_k^H``, ``(nf, r_k, r_k)`` per interface, (m/s)^2 per unit
        bandwidth (same convention as ``S_FF``).
    force_csd : tuple of numpy.ndarray
        ``S_FF,k = A_k S_FF A_k^H``, likewise, N^2 per unit bandwidth.
    names : tuple of str
        Substructure names.
    convention : str
        ``"peak"`` or ``"rms"``, as given.
    """

    omega: np.ndarray
    psd: np.ndarray
    velocity_csd: tuple
    force_csd: tuple
    names: tuple
    convention: str

    @property
    def frequency_hz(self) -> np.ndarray:
        """The sweep in Hz, shape ``(nf,)``."""
        return self.omega / (2 * np.pi)

    def power(self, k: int) -> np.ndarray:
        """``p_k``, shape ``(nf,)``.

        Parameters
        ----------
        k : int
            Interface, 1-based.
        """
        if int(k) != k or not 1 <= k <= self.psd.shape[1]:
            raise InputError(f"interface must be in 1..{self.psd.shape[1]}, got {k!r}")
        return self.psd[:, int(k) - 1]

    def to_dataframe(self):
        """A :class:`pandas.DataFrame`: index ``omega_rad_s``; ``frequency_Hz``, ``p1..``.

        Columns ``p{k}`` hold ``p_k`` (W per unit of ``S_FF``'s bandwidth).
        """
        from ..io.export import need_pandas

        pd = need_pandas()
        data = {"frequency_Hz": self.frequency_hz}
        data.update({f"p{k + 1}": self.psd[:, k] for k in range(self.psd.shape[1])})
        return pd.DataFrame(data, index=pd.Index(self.omega, name="omega_rad_s"))

    def to_xarray(self):
        """An :class:`xarray.Dataset` with ``psd`` (frequency, interface) and the sweep."""
        from ..io.export import need_xarray

        xr = need_xarray()
        return xr.Dataset(
            {"psd": (("frequency", "interface"), self.psd,
                     {"long_name": "p_k, mean power into S_k per unit bandwidth",
                      "units": "W per unit bandwidth of S_FF (W/Hz for N^2/Hz)"})},
            coords={
                "omega": ("frequency", self.omega, {"units": "rad/s"}),
                "frequency_hz": ("frequency", self.frequency_hz, {"units": "Hz"}),
                "interface": ("interface", np.arange(1, self.psd.shape[1] + 1)),
            },
            attrs={"convention": self.convention, "substructures": ", ".join(self.names)},
        )

    def dissipated(self, k: int) -> np.ndarray:
        """Mean power density dissipated in ``S_k``, ``p_k - p_(k+1)``, shape ``(nf,)``.

        Parameters
        ----------
        k : int
            Substructure, 1-based.
        """
        if int(k) != k or not 1 <= k < self.psd.shape[1]:
            raise InputError(f"substructure must be in 1..{self.psd.shape[1] - 1}, got {k!r}")
        return self.psd[:, int(k) - 1] - self.psd[:, int(k)]


def check_csd(S, nf: int, r: int, where: str = "S_FF") -> np.ndarray:
    """Validate a cross-spectral density matrix and return it as ``(nf, r, r)`` complex.

    Accepts ``(nf, r, r)``, ``(r, r)`` (constant), ``(nf,)`` or a scalar (``r == 1``).

    Parameters
    ----------
    S : array_like
        The cross-spectral density of the input forces, N^2 per unit bandwidth (e.g.
        N^2/Hz; the powers are then W/Hz).
    nf : int
        Number of frequencies.
    r : int
        DOFs of the input interface.
    where : str
        The argument's name, for messages.

    Raises
    ------
    InputError
        If the shape does not fit, or ``S`` is not Hermitian positive semi-definite (to a
        relative 1e-10) at some frequency.
    """
    try:
        s = np.asarray(S, dtype=complex)
    except (TypeError, ValueError):
        raise InputError(f"{where} must be numbers (a CSD matrix, N^2 per unit bandwidth), "
                         f"got {S!r:.60}") from None
    if s.ndim == 0 or (s.ndim == 1 and r == 1 and s.shape[0] == nf):
        s = np.broadcast_to(s.reshape(-1, 1, 1), (nf, 1, 1)) if r == 1 else s
    if s.ndim == 2 and s.shape == (r, r):
        s = np.broadcast_to(s, (nf, r, r))
    if s.shape != (nf, r, r):
        raise InputError(
            f"{where} must have shape (nf, r, r) = ({nf}, {r}, {r}) or ({r}, {r}), got "
            f"{np.shape(S)}"
        )
    if not np.all(np.isfinite(s)):
        raise InputError(f"{where} has non-finite values")
    scale = np.max(np.abs(s), axis=(1, 2))
    herm = np.max(np.abs(s - np.conj(np.swapaxes(s, 1, 2))), axis=(1, 2))
    if np.any(herm > 1e-10 * scale):
        i = int(np.argmax(herm - 1e-10 * scale))
        raise InputError(f"{where} is not Hermitian (at frequency index {i})")
    lam = np.linalg.eigvalsh(0.5 * (s + np.conj(np.swapaxes(s, 1, 2))))
    if np.any(lam[:, 0] < -1e-10 * scale):
        i = int(np.argmin(lam[:, 0] / np.where(scale > 0, scale, 1)))
        raise InputError(
            f"{where} is not positive semi-definite (eigenvalue {lam[i, 0]:.3g} at frequency "
            f"index {i})"
        )
    return np.ascontiguousarray(s)


def random_power(
    system,
    S_FF,
    at=None,
    velocity_out=None,
    force_out=None,
    method: Method = "auto",
    convention: str = "peak",
) -> RandomResult:
    """Mean power spectral density into every substructure under random forces.

    Parameters
    ----------
    system : vibropower.Chain or vibropower.Assembly
        The structure.  An assembly is driven only by the random forces: its own forces
        must be absent and its prescribed velocities zero (grounds).
    S_FF : array_like
        Force cross-spectral density at the excited DOFs, ``(nf, r, r)`` or ``(r, r)``,
        Hermitian positive semi-definite; N^2 per unit bandwidth (e.g. N^2/Hz).
    at : sequence of str, optional
        The excited DOFs: for a chain its input interface's (``None``); for an assembly
        the ``r`` DOF references (``"name.dof"``) that ``S_FF``'s rows and columns stand
        for, in that order.
    velocity_out, force_out : 0, optional
        The far end: blocked (``velocity_out=0``, the default) or free (``force_out=0``);
        it must be homogeneous, since a deterministic end value would add a coherent part.
    method : str
        Solver, as :meth:`vibropower.Chain.solve` (or :meth:`vibropower.Assembly.solve`).
    convention : {"peak", "rms"}
        ``S_FF`` of peak amplitudes (``p = 1/2 Re tr(B S A^H)``) or a one-sided RMS PSD
        (``p = Re tr(B G A^H)``).

    Returns
    -------
    RandomResult or AssemblyRandomResult
        For a chain, by interface; for an assembly, by DOF and part
        (:class:`AssemblyRandomResult`).

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> w = np.array([10.0, 100.0])
    >>> chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Damper(5.0)], omega=w)
    >>> rr = vp.random_power(chain, np.ones((2, 1, 1)))   # unit white force, blocked end
    >>> bool(np.allclose(rr.power(2), rr.power(1)))          # all of it into the damper
    True
    """
    if not isinstance(convention, str) or convention not in ("peak", "rms"):
        raise InputError(f"random_power: convention must be 'peak' or 'rms', got {convention!r}")
    if isinstance(system, Assembly):
        if velocity_out is not None or force_out is not None:
            raise BoundaryError("random_power: an assembly's boundaries are its own "
                                "(Assembly.velocity(ref, 0)); give no velocity_out or force_out")
        return _random_assembly(system, S_FF, at, method, convention)
    if not isinstance(system, Chain):
        raise InputError(
            f"random_power: system must be a Chain or an Assembly, got {type(system).__name__}"
        )
    if at is not None:
        raise InputError("random_power: a chain is excited at its input interface: give at=None")
    if velocity_out is None and force_out is None:
        velocity_out = 0
    end = {"velocity_out": velocity_out} if force_out is None else {"force_out": force_out}
    if velocity_out is not None and force_out is not None:
        raise BoundaryError("random_power: give one of velocity_out and force_out, not both")
    value = np.asarray(next(iter(end.values())), dtype=complex)
    if np.any(value != 0):
        raise BoundaryError(
            "random_power: the far end must be homogeneous (velocity_out=0 or force_out=0)"
        )
    r = system.interface_sizes[0]
    nf = system.omega.size
    if r == 0:
        raise InputError("random_power: the chain's input interface has no DOFs")
    S = check_csd(S_FF, nf, r)
    # Transfer matrices from the input force: one solve per unit force, each vectorised
    # over the sweep; the checks run on the first only (they do not depend on the load).
    cols = [
        system.solve(force_in=np.eye(r)[j], **end, method=method, check=(j == 0))
        for j in range(r)
    ]
    n_if = len(system) + 1
    A = [np.stack([c.force(k) for c in cols], axis=-1) for k in range(1, n_if + 1)]
    B = [np.stack([c.velocity(k) for c in cols], axis=-1) for k in range(1, n_if + 1)]
    half = 0.5 if convention == "peak" else 1.0
    # tr(B S A^H) = sum_ijl B_ij S_jl conj(A_il)
    psd = np.column_stack(
        [half * np.einsum("fij,fjl,fil->f", b, S, np.conj(a)).real
         for a, b in zip(A, B, strict=True)]
    )
    svv = tuple(np.einsum("fij,fjl,fml->fim", b, S, np.conj(b)) for b in B)
    sff = tuple(np.einsum("fij,fjl,fml->fim", a, S, np.conj(a)) for a in A)
    return RandomResult(system.omega, psd, svv, sff, system.names, convention)


@dataclass(frozen=True, eq=False)
class AssemblyRandomResult:
    """Mean power spectral densities of a randomly excited assembly, by DOF and part.

    The accessors are those of :class:`~vibropower.AssemblyResult`, as mean densities:
    W per unit of ``S_FF``'s bandwidth (W/Hz for N^2/Hz).

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    psd : numpy.ndarray
        ``(nf, N)``: mean power into the part at every DOF, ``1/2 Re (B S_FF A^H)_dd``
        with ``A``, ``B`` the ``(nf, N, r)`` force and velocity transfers from the excited
        DOFs (``Re`` without the 1/2 for ``convention="rms"``).
    velocity_psd : numpy.ndarray
        ``(nf, N)``: ``(B S_FF B^H)_dd``, (m/s)^2 per unit bandwidth.
    input_psd : numpy.ndarray
        ``(nf,)``: power the random forces deliver, ``1/2 Re tr(B_at S_FF)``.
    at : tuple of str
        The excited DOFs, in ``S_FF``'s order.
    layout : vibropower.AssemblyResult
        The first unit-force solve: the DOF and part lookup (and its audit).
    convention : str
        ``"peak"`` or ``"rms"``.
    """

    omega: np.ndarray
    psd: np.ndarray
    velocity_psd: np.ndarray
    input_psd: np.ndarray
    at: tuple[str, ...]
    layout: AssemblyResult
    convention: str

    @property
    def names(self) -> tuple[str, ...]:
        """Part names."""
        return self.layout.names

    @property
    def dofs(self) -> tuple[str, ...]:
        """Every DOF reference ``"name.dof"``, in the order of the columns of :attr:`psd`."""
        return self.layout.dofs

    def power(self, ref) -> np.ndarray:
        """Mean power density into the part at a DOF, ``(nf,)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        """
        return self.psd[:, self.layout.index(ref)]

    def power_into(self, name: str) -> np.ndarray:
        """Mean power density into a part (the sum over its DOFs), ``(nf,)``.

        Parameters
        ----------
        name : str
            Part name.
        """
        return self.psd[:, self.layout.part_slice(name)].sum(axis=1)

    def powers(self) -> np.ndarray:
        """Mean power density into every part, ``(nf, n_parts)`` in :attr:`names` order."""
        return np.column_stack([self.power_into(n) for n in self.names])

    def input_power(self) -> np.ndarray:
        """Mean power density the random forces deliver, ``(nf,)``."""
        return self.input_psd


def _random_assembly(asm: Assembly, S_FF, at, method, convention: str):
    if not isinstance(method, str) or method not in ("auto", "progressive", "direct"):
        raise InputError(f"random_power: method must be one of auto, progressive, direct for "
                         f"an assembly, got {method!r}")
    system = asm.system()
    if at is None or isinstance(at, str) or not hasattr(at, "__iter__"):
        raise InputError("random_power: give at=[DOF references] for an assembly, one per "
                         f"row of S_FF, got {at!r}")
    refs = tuple(at)
    if not refs:
        raise InputError("random_power: at names no DOF")
    idx = [system.index(r) for r in refs]
    if len(set(idx)) != len(idx):
        raise InputError(f"random_power: a DOF is listed twice in at={list(refs)!r}")
    for node in system.nodes:
        where = system.ref(node.dofs[0])
        if node.force is not None and np.any(node.force != 0):
            raise BoundaryError(
                f"random_power: the assembly has its own force at {where!r}: a deterministic "
                "load would add a coherent part; make it part of S_FF or remove it")
        if node.velocity is not None and np.any(node.velocity != 0):
            raise BoundaryError(
                f"random_power: the assembly prescribes a velocity at {where!r}: only "
                "zero velocities (grounds) go with random forces")
    nf, r = system.omega.size, len(refs)
    S = check_csd(S_FF, nf, r)
    node_of = system.node_of
    unit = np.ones(nf, dtype=complex)
    cols = []
    for j, g in enumerate(idx):  # one unit-force solve per excited DOF, over the sweep
        nodes = tuple(dataclasses.replace(n, force=unit if k == node_of[g] else None)
                      for k, n in enumerate(system.nodes))
        cols.append(solve_system(dataclasses.replace(system, nodes=nodes), method,
                                 check=(j == 0), backend="auto"))
    A = np.stack([c.forces for c in cols], axis=-1)  # (nf, N, r)
    B = np.stack([c.velocities for c in cols], axis=-1)
    half = 0.5 if convention == "peak" else 1.0
    BS = np.einsum("fdj,fjl->fdl", B, S)
    psd = half * np.einsum("fdl,fdl->fd", BS, np.conj(A)).real
    vpsd = np.einsum("fdl,fdl->fd", BS, np.conj(B)).real
    # the sources' power: the random forces times the velocities of their nodes
    p_in = half * np.einsum("fjj->f", BS[:, idx, :]).real  # 1/2 Re tr(B_at S)
    return AssemblyRandomResult(system.omega, psd, vpsd, p_in, refs, cols[0], convention)
