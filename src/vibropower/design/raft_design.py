"""The raft benchmark as a design problem: named parameters, analytic isolator derivatives,
and the static deflection of the lower isolators under the machines' weight."""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..core.errors import InputError
from ..studies.raft import RaftParameters, raft_force, raft_models, raft_omega, raft_parameters
from ..systems.chain import Chain

__all__ = ["RaftBuild", "static_deflections", "equal_share_min_stiffness", "GRAVITY"]

#: Standard gravity, m/s^2.
GRAVITY = 9.80665

_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")
#: Per-isolator fields: a scalar default becomes a tuple when one element is varied.
_PER_ISOLATOR = {
    "lower_stiffness": "lower", "lower_loss_factor": "lower", "lower_mass": "lower",
    "upper_stiffness": "upper", "upper_loss_factor": "upper", "upper_mass": "upper",
}
#: Chain position of each isolator set.
_SET_INDEX = {"upper": 1, "lower": 3}


def equal_share_min_stiffness(weight: float, count: int, max_deflection: float) -> float:
    """Least isolator stiffness for a static deflection limit, the weight shared equally.

    ``K_min = weight / (count * max_deflection)``: the simple rule (the raft's
    :func:`static_deflections` shares the load by the isolators' positions instead).

    Parameters
    ----------
    weight : float
        Static load carried by the set, N.
    count : int
        Isolators sharing it.
    max_deflection : float
        m.

    Returns
    -------
    float
        N/m.
    """
    if not (weight > 0 and count >= 1 and max_deflection > 0):
        raise InputError("weight, count and max_deflection must be positive")
    return float(weight) / (int(count) * float(max_deflection))


def static_deflections(p: RaftParameters, include_raft: bool = False,
                       g: float = GRAVITY) -> np.ndarray:
    """Static deflection of each lower isolator under the machines' weight, m.

    Model: the raft is taken as rigid for the static load share (heave and pitch on the
    lower isolators' static stiffnesses ``K_i``, the real part of ``K*``); the machines'
    weights ``m_i g`` act at their centres of gravity (``machine_cg``), and, with
    ``include_raft``, the raft's weight at its middle.  Equilibrium of force and moment
    about ``x = 0``::

        [sum K_i      sum K_i x_i  ] [w    ]   [sum W_j    ]
        [sum K_i x_i  sum K_i x_i^2] [theta] = [sum W_j x_j],   delta_i = w + theta x_i

    Parameters
    ----------
    p : RaftParameters
    include_raft : bool
        Add the raft's own weight.
    g : float
        m/s^2.

    Returns
    -------
    numpy.ndarray
        ``delta_i``, m, shape ``(n_lower,)``; positive is downwards (compression).
    """
    x = np.asarray(p.lower_positions, dtype=float)
    K = np.broadcast_to(np.asarray(p.lower_stiffness, dtype=float), x.shape)
    loads = [(m * g, cg) for m, cg in zip(p.machine_masses, p.machine_cg, strict=True)]
    if include_raft:
        loads.append((p.raft_mass * g, p.raft_length / 2))
    W = sum(w for w, _ in loads)
    Mom = sum(w * c for w, c in loads)
    a = np.array([[K.sum(), (K * x).sum()], [(K * x).sum(), (K * x * x).sum()]])
    w0, theta = np.linalg.solve(a, [W, Mom])
    return w0 + theta * x


@dataclass
class RaftBuild:
    """``build(x)`` for :func:`vibropower.design.gradient`: the raft chain for parameters x.

    Parameter names are the scalar fields of :class:`~vibropower.studies.raft.RaftParameters`
    (``"raft_omega1"``, ``"raft_mass"``, ``"upper_stiffness"``, ...) or one element of a
    tuple field, ``"lower_positions[2]"``; the per-isolator fields (``lower_stiffness``,
    ``lower_loss_factor``, ``lower_mass`` and the upper ones) may be indexed too,
    ``"lower_stiffness[0]"``: the set then gets one value per isolator.

    Parameters
    ----------
    omega : array_like, optional
        Sweep, rad/s (default the benchmark's, as ``fixed`` sets it).
    fixed : dict
        Other :class:`RaftParameters` overrides held fixed.

    Notes
    -----
    The isolators' stiffness and loss factor have analytic derivatives
    (:meth:`matrix_derivatives`): massless isolators are a series compliance
    ``C_i = j w / (K_i (1 + j eta_i))``, so ``dC_i/dK_i = -C_i / K_i`` and
    ``dC_i/deta_i = -j C_i / (1 + j eta_i)``.  Every other parameter that only moves
    model fields (the beams' masses, frequencies, loss factors, lengths, the mount
    positions, the machines' masses and inertias) takes the models' own analytic
    ``derivatives`` (:meth:`model_parameters` says which fields it moves); the rest
    (``forces``, the mode counts) is differenced on the models alone.
    """

    omega: np.ndarray | None = None
    fixed: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        base = raft_parameters(**self.fixed)
        self.omega = raft_omega(base) if self.omega is None else np.asarray(self.omega, float)
        self._base = base

    @property
    def force(self) -> np.ndarray:
        """``F_1``, N, shape ``(2,)``."""
        return raft_force(self._base)

    @property
    def solve_kw(self) -> dict:
        """Boundary values of the benchmark: forces at the CGs, foundation blocked."""
        return {"force_in": self.force, "velocity_out": 0}

    def parameters(self, x: Mapping[str, float]) -> RaftParameters:
        """The :class:`RaftParameters` for ``x``.

        Parameters
        ----------
        x : mapping of str to float
            Values of the design parameters.
        """
        p = self._base
        names = {f.name for f in fields(RaftParameters)}
        updates: dict = {}
        for key, value in x.items():
            m = _INDEXED.match(key)
            if m is None:
                if key not in names:
                    raft_parameters(**{key: value})  # raises, naming the nearest field
                if isinstance(getattr(p, key), tuple):
                    raise InputError(f"raft parameter {key!r} is a tuple: vary {key}[i]")
                updates[key] = float(value)
                continue
            name, i = m.group(1), int(m.group(2))
            if name not in names:
                raft_parameters(**{name: value})
            current = updates.get(name, getattr(p, name))
            if not isinstance(current, tuple):
                if name not in _PER_ISOLATOR:
                    raise InputError(f"raft parameter {name!r} is a scalar: vary {name!r}")
                count = len(p.lower_positions if _PER_ISOLATOR[name] == "lower"
                            else p.upper_positions)
                current = (float(current),) * count
            if not 0 <= i < len(current):
                raise InputError(f"{key!r}: index out of range 0..{len(current) - 1}")
            updates[name] = tuple(float(value) if j == i else v for j, v in enumerate(current))
        return replace(p, **updates)

    def __call__(self, x: Mapping[str, float]) -> Chain:
        """The raft :class:`~vibropower.Chain` for ``x`` (models evaluated, not solved)."""
        return Chain(raft_models(self.parameters(x)), omega=self.omega)

    def deflections(self, x: Mapping[str, float], include_raft: bool = False) -> np.ndarray:
        """Lower isolators' static deflections for ``x``, m; see :func:`static_deflections`.

        Parameters
        ----------
        x : mapping of str to float
            Values of the design parameters.
        include_raft : bool
            Add the raft's own weight to the lower isolators' load; see
            :func:`static_deflections`.
        """
        return static_deflections(self.parameters(x), include_raft)

    def model_parameters(self, x: Mapping[str, float]) -> dict:
        """Which model fields each parameter moves, for the models' analytic derivatives.

        Parameters
        ----------
        x : mapping of str to float
            Values of the design parameters.

        Returns
        -------
        dict
            ``{name: [(chain index, model parameter, d field / d name), ...]}`` for every
            parameter of ``x`` that only moves model fields (not ``forces``, not the
            mode counts, not the sweep).
        """
        p = self.parameters(x)
        out: dict = {}
        for key in x:
            m = _INDEXED.match(key)
            name, i = (m.group(1), int(m.group(2))) if m else (key, None)
            entries = _raft_fields(p, name, i)
            if entries:
                out[key] = entries
        return out

    def matrix_derivatives(self, x: Mapping[str, float], chain: Chain,
                           freq_index: np.ndarray) -> dict:
        """Analytic ``dC/dx`` for isolator stiffnesses and loss factors (massless sets).

        Parameters
        ----------
        x : mapping of str to float
            Values of the design parameters.
        chain : vibropower.Chain
            The chain built for ``x``.
        freq_index : numpy.ndarray
            Frequency indices the derivatives are needed at, shape ``(nb,)``.

        Returns
        -------
        dict
            ``{name: {chain index: dC (nb, r, r)}}`` for the parameters it covers.
        """
        p = self.parameters(x)
        out: dict = {}
        for key in x:
            m = _INDEXED.match(key)
            name, i = (m.group(1), int(m.group(2))) if m else (key, None)
            if name not in ("lower_stiffness", "lower_loss_factor",
                            "upper_stiffness", "upper_loss_factor"):
                continue
            side = _PER_ISOLATOR[name]
            k = _SET_INDEX[side]
            s = chain.substructures[k]
            if s.form != "series":  # isolators with mid masses: leave it to the models
                continue
            c = np.diagonal(s.matrix[freq_index], axis1=1, axis2=2)  # (nb, r)
            r = c.shape[1]
            K = np.broadcast_to(np.asarray(getattr(p, f"{side}_stiffness"), float), (r,))
            eta = np.broadcast_to(np.asarray(getattr(p, f"{side}_loss_factor"), float), (r,))
            if name.endswith("stiffness"):
                d = -c / K[None, :]
            else:
                d = -1j * c / (1 + 1j * eta[None, :])
            if i is not None:
                mask = np.zeros(r)
                mask[i] = 1.0
                d = d * mask[None, :]
            out[key] = {k: d[:, :, None] * np.eye(r)[None]}
        return out


#: Scalar fields of the raft beam (chain index 2) and of the foundation (4).
_BEAM_FIELDS = {"raft": 2, "foundation": 4}


def _raft_fields(p: RaftParameters, name: str, i: int | None) -> list:
    """``[(chain index, model parameter, coefficient)]`` that ``name`` (element ``i``)
    moves, or ``[]``."""
    if name in _PER_ISOLATOR:
        k = _SET_INDEX[_PER_ISOLATOR[name]]
        field_ = name.split("_", 1)[1]
        value = getattr(p, name)
        if not isinstance(value, tuple):
            return [(k, field_, 1.0)]
        if i is not None:
            return [(k, f"{field_}[{i}]", 1.0)]
        return [(k, f"{field_}[{j}]", 1.0) for j in range(len(value))]
    beam, _, field_ = name.partition("_")
    if beam in _BEAM_FIELDS and field_ in ("mass", "omega1", "loss_factor", "length"):
        return [(_BEAM_FIELDS[beam], field_, 1.0)]
    n_low = len(p.lower_positions)
    if name == "lower_positions" and i is not None:
        return [(2, f"outputs[{i}]", 1.0), (4, f"inputs[{i}]", 1.0)]
    if name == "raft_offset":
        return [(4, f"inputs[{j}]", 1.0) for j in range(n_low)]
    if name == "machine_cg" and i is not None:
        return [(2, f"inputs[{2 * i}]", 1.0), (2, f"inputs[{2 * i + 1}]", 1.0)]
    if name == "machine_masses" and i is not None:
        return [(0, f"parts[{i}].mass", 1.0)]
    if name == "machine_pitch_inertia" and i is not None:
        return [(0, f"parts[{i}].inertia[{a},{a}]", 1.0) for a in range(3)]
    if name == "mount_offset":
        out = []
        for j in range(len(p.machine_cg)):
            out += [(2, f"inputs[{2 * j}]", -1.0), (2, f"inputs[{2 * j + 1}]", 1.0),
                    (0, f"parts[{j}].outputs[0].position[0]", -1.0),
                    (0, f"parts[{j}].outputs[1].position[0]", 1.0)]
        return out
    return []
