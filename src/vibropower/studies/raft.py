"""The flexible floating raft of the paper's section 6, exactly as ``docs/raft.md`` defines it.

Five substructures in a chain, all motion vertical in one plane (plus machine pitch):

========  ==========================================================  ===========
``S_1``   two rigid machines, inputs at the CGs, outputs at CG -/+ b   2 in, 4 out
``S_2``   four massless upper isolators (a series element)            4 in, 4 out
``S_3``   free-free raft beam, 30 modes (2 rigid + 28 elastic)        4 in, 4 out
``S_4``   four massless lower isolators (a series element)            4 in, 4 out
``S_5``   clamped-clamped foundation beam, 30 elastic modes           4 in, 0 out
========  ==========================================================  ===========

Forces ``f11 = 1 N`` and ``f12 = 2 N`` act at the machine CGs; the foundation is clamped at
both ends and carries no further outputs, so the chain is the paper's case 1 with
``V_6`` empty.  Every value of the benchmark is a field of :class:`RaftParameters` and can
be overridden by keyword::

    import vibropower.studies.raft as raft
    res = raft.solve_raft(raft_omega1=169.0)
    res = raft.solve_raft(raft_omega1=70.0, lower_stiffness=2e6, points=500)
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, fields, replace

import numpy as np

from ..core.conventions import power_db
from ..core.errors import InputError
from ..core.frequency import log_sweep
from ..models import Beam, Group, IsolatorSet, RigidBody, inertia_tensor
from ..systems.chain import Chain, Method
from ..systems.results import Result

__all__ = [
    "band_average_db",
    "RaftParameters",
    "Group",
    "RAFT_OMEGA1_VALUES",
    "raft_parameters",
    "raft_models",
    "raft_chain",
    "raft_omega",
    "raft_force",
    "solve_raft",
    "dissipation_shares",
]

#: The three raft fundamental frequencies of the paper's figures 5-7, rad/s.
RAFT_OMEGA1_VALUES: tuple[float, ...] = (70.0, 169.0, 1200.0)




@dataclass(frozen=True)
class RaftParameters:
    """Every value of the raft benchmark (``docs/raft.md``); SI units, rad/s.

    Attributes
    ----------
    machine_masses : tuple of float
        ``m1, m2``, kg (2500 each, the paper).
    machine_pitch_inertia : tuple of float
        ``J1, J2`` about the CG for pitch, kg m^2 (414.6 each, the paper).
    machine_cg : tuple of float
        Raft x of the machine centres of gravity, m (1.5 and 4.2, assumed).
    mount_offset : float
        ``b``: each machine sits on mounts at CG - b and CG + b, m (1, the paper).
    forces : tuple of complex
        ``f11, f12`` at the CGs, N (1 and 2, in phase: lambda = 2, the paper).
    upper_stiffness, upper_loss_factor, upper_mass : float
        Upper isolators ``S_2``: ``K_l`` N/m (1.67e6), ``eta_l`` (0.3), ``M_l`` kg (0).
    raft_length, raft_mass, raft_omega1, raft_loss_factor : float
        Raft ``S_3``: m (6), kg (1000), first elastic natural frequency rad/s (70; the
        paper also uses 169 and 1200), ``delta`` (0.05).
    raft_modes : int
        Raft modes in the sum, the two rigid-body modes included (30).
    lower_positions : tuple of float
        Raft x of the lower isolators, m (0.3, 2.1, 3.9, 5.7, assumed).
    lower_stiffness, lower_loss_factor, lower_mass : float
        Lower isolators ``S_4``: ``K`` N/m (4.12e6), ``eta`` (0.2), ``M`` kg (0).
    foundation_length, foundation_mass, foundation_omega1, foundation_loss_factor : float
        Foundation ``S_5``: m (8), kg (1250), rad/s (120), ``delta`` (0.05).
    foundation_modes : int
        Elastic modes of the clamped-clamped foundation (30).
    raft_offset : float
        Foundation x under raft x = 0, m (1.0): the lower isolators meet the foundation
        at ``lower_positions + raft_offset``.
    omega_min, omega_max : float
        Sweep range, rad/s (1 to 2000).
    points : int
        Logarithmically spaced frequencies (2000).
    """

    machine_masses: tuple = (2500.0, 2500.0)
    machine_pitch_inertia: tuple = (414.6, 414.6)
    machine_cg: tuple = (1.5, 4.2)
    mount_offset: float = 1.0
    forces: tuple = (1.0, 2.0)
    upper_stiffness: float = 1.67e6
    upper_loss_factor: float = 0.3
    upper_mass: float = 0.0
    raft_length: float = 6.0
    raft_mass: float = 1000.0
    raft_omega1: float = 70.0
    raft_loss_factor: float = 0.05
    raft_modes: int = 30
    lower_positions: tuple = (0.3, 2.1, 3.9, 5.7)
    lower_stiffness: float = 4.12e6
    lower_loss_factor: float = 0.2
    lower_mass: float = 0.0
    foundation_length: float = 8.0
    foundation_mass: float = 1250.0
    foundation_omega1: float = 120.0
    foundation_loss_factor: float = 0.05
    foundation_modes: int = 30
    raft_offset: float = 1.0
    omega_min: float = 1.0
    omega_max: float = 2000.0
    points: int = 2000

    @property
    def upper_positions(self) -> tuple[float, ...]:
        """Raft x of the four upper mounts (0.5, 2.5, 3.2, 5.2 m by default)."""
        b = self.mount_offset
        return tuple(x for cg in self.machine_cg for x in (cg - b, cg + b))

    @property
    def foundation_positions(self) -> tuple[float, ...]:
        """Foundation x of the lower isolators (1.3, 3.1, 4.9, 6.7 m by default)."""
        return tuple(x + self.raft_offset for x in self.lower_positions)


def raft_parameters(**overrides) -> RaftParameters:
    """The benchmark's :class:`RaftParameters` with ``overrides`` applied.

    Parameters
    ----------
    **overrides
        Fields of :class:`RaftParameters` to change.

    Raises
    ------
    InputError
        For a name that is not a field, naming the nearest valid one.
    """
    names = [f.name for f in fields(RaftParameters)]
    for key in overrides:
        if key not in names:
            near = difflib.get_close_matches(key, names, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(f"raft: unknown parameter {key!r}{hint}")
    return replace(RaftParameters(), **overrides)


def raft_models(params: RaftParameters | None = None, **overrides) -> list:
    """The five substructure models ``S_1 .. S_5`` of the raft, in chain order.

    Parameters
    ----------
    params : RaftParameters, optional
        Default :func:`raft_parameters` (the paper's values).
    **overrides
        Fields of :class:`RaftParameters` to change, e.g. ``raft_omega1=169.0``.
    """
    p = params if params is not None else raft_parameters(**overrides)
    if params is not None and overrides:
        p = replace(params, **overrides)
    if not (len(p.machine_masses) == len(p.machine_pitch_inertia) == len(p.machine_cg)):
        raise InputError("raft: machine_masses, machine_pitch_inertia and machine_cg disagree")
    b = float(p.mount_offset)
    machines = []
    for i, (m, j, _cg) in enumerate(
        zip(p.machine_masses, p.machine_pitch_inertia, p.machine_cg, strict=True)
    ):
        # Only pitch (J_yy) is excited by vertical forces at x offsets; the other two
        # moments never enter, so they take the same positive value.
        machines.append(
            RigidBody(
                mass=m,
                inertia=inertia_tensor(j, j, j),
                inputs=[((0.0, 0.0, 0.0), "z")],
                outputs=[((-b, 0.0, 0.0), "z"), ((b, 0.0, 0.0), "z")],
                name=f"machine {i + 1}",
            )
        )
    n_up, n_low = len(p.upper_positions), len(p.lower_positions)
    return [
        Group(machines, name="machines"),
        IsolatorSet(
            p.upper_stiffness,
            p.upper_loss_factor,
            p.upper_mass,
            count=n_up,
            name="upper isolators",
        ),
        Beam(
            "free-free",
            length=p.raft_length,
            mass=p.raft_mass,
            omega1=p.raft_omega1,
            n_modes=p.raft_modes,
            loss_factor=p.raft_loss_factor,
            inputs=list(p.upper_positions),
            outputs=list(p.lower_positions),
            name="raft",
        ),
        IsolatorSet(
            p.lower_stiffness,
            p.lower_loss_factor,
            p.lower_mass,
            count=n_low,
            name="lower isolators",
        ),
        Beam(
            "clamped-clamped",
            length=p.foundation_length,
            mass=p.foundation_mass,
            omega1=p.foundation_omega1,
            n_modes=p.foundation_modes,
            loss_factor=p.foundation_loss_factor,
            inputs=list(p.foundation_positions),
            outputs=[],
            name="foundation",
        ),
    ]


def raft_omega(params: RaftParameters | None = None, **overrides) -> np.ndarray:
    """The benchmark sweep: ``points`` log-spaced frequencies, ``omega_min..omega_max`` rad/s.

    Parameters
    ----------
    params : RaftParameters, optional
        Default :func:`raft_parameters` (the paper's values).
    **overrides
        Fields of :class:`RaftParameters` to change, e.g. ``raft_omega1=169.0``.
    """
    p = params if params is not None else raft_parameters(**overrides)
    return log_sweep(p.omega_min, p.omega_max, p.points)


def raft_force(params: RaftParameters | None = None, **overrides) -> np.ndarray:
    """``F_1 = [f11, f12]``, N, shape ``(2,)``.

    Parameters
    ----------
    params : RaftParameters, optional
        Default :func:`raft_parameters` (the paper's values).
    **overrides
        Fields of :class:`RaftParameters` to change, e.g. ``raft_omega1=169.0``.
    """
    p = params if params is not None else raft_parameters(**overrides)
    return np.asarray(p.forces, dtype=complex)


def raft_chain(omega: np.ndarray | None = None, raft_omega1: float = 70.0, **overrides) -> Chain:
    """The raft as a :class:`~vibropower.Chain` on ``omega`` (default: the benchmark sweep).

    Parameters
    ----------
    omega : array_like, optional
        Angular frequencies, rad/s.
    raft_omega1 : float
        First elastic natural frequency of the raft, rad/s.
    **overrides
        Any other field of :class:`RaftParameters`.
    """
    p = raft_parameters(raft_omega1=raft_omega1, **overrides)
    w = raft_omega(p) if omega is None else np.asarray(omega, dtype=float)
    return Chain(raft_models(p), omega=w)


def solve_raft(
    omega: np.ndarray | None = None,
    raft_omega1: float = 70.0,
    method: Method = "auto",
    **overrides,
) -> Result:
    """Solve the raft: forces at the machine CGs, foundation clamped (the paper's case 1).


    Parameters
    ----------
    omega : array_like, optional
        Angular frequencies, rad/s (default: 1..2000 rad/s, 2000 log points, or as
        ``omega_min``, ``omega_max``, ``points`` override).
    raft_omega1 : float
        First elastic natural frequency of the raft, rad/s (70, 169, 1200 in the paper).
    method : str
        Solver, as :meth:`vibropower.Chain.solve` (``"direct"`` for the yardstick).
    **overrides
        Any other field of :class:`RaftParameters`.

    Returns
    -------
    vibropower.Result
        ``P_1 .. P_5`` are the powers into machines, upper isolators, raft, lower
        isolators and foundation; ``P_6`` is identically zero (no outputs).

    Examples
    --------
    >>> from vibropower.studies.raft import solve_raft
    >>> res = solve_raft(raft_omega1=70.0, points=50)
    >>> res.case, res.method, res.interface_powers().shape
    (1, 'emm', (50, 6))
    >>> bool((res.power(1) >= res.power(5)).all())  # power only dissipates on the way
    True
    """
    p = raft_parameters(raft_omega1=raft_omega1, **overrides)
    w = raft_omega(p) if omega is None else np.asarray(omega, dtype=float)
    chain = Chain(raft_models(p), omega=w)
    return chain.solve(force_in=raft_force(p), velocity_out=0, method=method)


def band_average_db(
    result: Result, k: int, lo: float, hi: float, over: str = "log"
) -> float:
    """Band-averaged level of ``P_k`` in dB re 1e-12 W over ``lo <= omega <= hi`` (rad/s).

    Parameters
    ----------
    result : Result
        A raft (or any) solve.
    k : int
        Interface.
    lo, hi : float
        Band edges, rad/s.
    over : {"log", "linear"}
        Average the power (W, not dB) over ``log omega`` (what a log-spaced sweep's plain
        mean gives; each decade weighs the same) or over ``omega`` (each rad/s weighs the
        same, which favours the top of the band).  Both by the trapezoid rule.

    Returns
    -------
    float
        ``10 log10(mean P_k / 1e-12 W)``.
    """
    if not isinstance(over, str) or over not in ("log", "linear"):
        raise InputError(f"over must be 'log' or 'linear', got {over!r}")
    w = result.omega
    band = (w >= lo) & (w <= hi)
    if np.count_nonzero(band) < 2:
        raise InputError(f"band {lo:g}..{hi:g} rad/s holds fewer than 2 frequencies")
    p, wb = result.power(k)[band], w[band]
    x = np.log(wb) if over == "log" else wb
    return float(power_db(np.trapezoid(p, x) / (x[-1] - x[0])))


def dissipation_shares(result: Result) -> np.ndarray:
    """Share of the sweep's input power dissipated in each substructure.

    The powers are integrated over the sweep in omega (trapezoid rule), so the shares
    weigh every rad/s alike; with a blocked end they sum to one.

    Parameters
    ----------
    result : vibropower.Result
        A raft solve.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``: ``integral (P_k - P_(k+1)) / integral P_1``.
    """
    P = result.interface_powers()
    w = result.omega
    if w.size < 2:
        total = P[:, 0].sum()
        return (P[:, :-1] - P[:, 1:]).sum(axis=0) / total
    integral = np.trapezoid(P, w, axis=0)
    return (integral[:-1] - integral[1:]) / integral[0]
