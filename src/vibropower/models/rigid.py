"""Rigid body in 3-D with any number of terminals (the paper's section 3.1, eqs. 1-13)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError
from ..core.frequency import as_omega
from ..core.substructure import Substructure, unique_labels
from ._checks import positive_scalar
from ._derivatives import choose

__all__ = ["RigidBody", "Terminal", "inertia_tensor"]

_AXES = {"x": 0, "y": 1, "z": 2}


def inertia_tensor(
    jxx: float, jyy: float, jzz: float, jxy: float = 0.0, jxz: float = 0.0, jyz: float = 0.0
) -> np.ndarray:
    """Inertia tensor about the centre of gravity from moments and products of inertia.

    Follows the paper's sign convention: off-diagonal entries are ``-J_xy`` etc., with the
    products of inertia ``J_xy = integral x y dm``.

    Parameters
    ----------
    jxx, jyy, jzz : float
        Moments of inertia about the x, y, z axes through the centre of gravity, kg m^2.
    jxy, jxz, jyz : float
        Products of inertia ``integral x y dm`` etc., kg m^2.

    Returns
    -------
    numpy.ndarray
        Shape ``(3, 3)``, kg m^2.

    Examples
    --------
    >>> import vibropower as vp
    >>> vp.inertia_tensor(1.0, 2.0, 2.5, jxy=0.1)
    array([[ 1. , -0.1, -0. ],
           [-0.1,  2. , -0. ],
           [-0. , -0. ,  2.5]])
    """
    return np.array([[jxx, -jxy, -jxz], [-jxy, jyy, -jyz], [-jxz, -jyz, jzz]], dtype=float)


@dataclass(frozen=True)
class Terminal:
    """One terminal DOF of a rigid body.

    Parameters
    ----------
    position : sequence of 3 floats
        Point relative to the centre of gravity, m.
    direction : str or sequence of 3 floats
        ``"x"``, ``"y"``, ``"z"`` (translation, force), ``"rx"``, ``"ry"``, ``"rz"``
        (rotation, moment), or a vector giving a translation direction (normalised).
    label : str, optional
        The DOF label (``"foot1"``); by default direction and position, ``"z@(-1 0 0)"``
        (no commas, so that labels stay whole in CSV headers).
    """

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    direction: str | tuple[float, float, float] = "z"
    label: str | None = None

    def dof_label(self) -> str:
        """The label given, else ``"<direction>@(<x> <y> <z>)"``."""
        if self.label is not None:
            return self.label
        d = self.direction
        dname = d.lower() if isinstance(d, str) else "(" + " ".join(f"{c:g}" for c in d) + ")"
        try:
            pos = " ".join(f"{float(c):g}" for c in self.position)
        except (TypeError, ValueError):
            pos = str(self.position)
        return f"{dname}@({pos})"

    def participation(self, where: str) -> np.ndarray:
        """Row ``g`` with ``v_terminal = g . [v_cg, Omega]`` and load ``g f`` at the CG.

        Parameters
        ----------
        where : str
            The body, for error messages.

        Returns
        -------
        numpy.ndarray
            Shape ``(6,)``: translation then rotation components.
        """
        try:
            p = np.asarray(self.position, dtype=float)
        except (TypeError, ValueError):
            p = np.full(1, np.nan)  # refused below, in one line
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise InputError(f"{where}: position must be 3 finite numbers, got {self.position!r}")
        d = self.direction
        if isinstance(d, str):
            key = d.lower()
            if key in _AXES:
                u = np.eye(3)[_AXES[key]]
            elif len(key) == 2 and key[0] == "r" and key[1] in _AXES:
                return np.concatenate([np.zeros(3), np.eye(3)[_AXES[key[1]]]])
            else:
                raise InputError(
                    f"{where}: direction must be x, y, z, rx, ry, rz or a vector, got {d!r}"
                )
        else:
            try:
                u = np.asarray(d, dtype=float)
            except (TypeError, ValueError):
                u = np.zeros(0)  # refused below, in one line
            nrm = np.linalg.norm(u) if u.shape == (3,) else 0.0
            if not np.isfinite(nrm) or nrm == 0:
                raise InputError(f"{where}: direction vector must be 3 numbers, not all zero")
            u = u / nrm
        # v . u at p = u . (v_cg + Omega x p) = u . v_cg + (p x u) . Omega
        return np.concatenate([u, np.cross(p, u)])


def as_terminals(items: Sequence, where: str = "rigid body", what: str = "terminals"
               ) -> list[Terminal]:
    """``inputs`` or ``outputs`` as Terminals: each a Terminal, a dict of its fields or
    ``(position, direction[, label])``."""
    if isinstance(items, str | bytes | Terminal) or not isinstance(items,
                                                                  Sequence | np.ndarray):
        raise InputError(f"{where}: {what} must be a sequence of terminals, got {items!r}")
    out = []
    for t in items:
        try:
            if isinstance(t, Terminal):
                out.append(t)
            elif isinstance(t, dict):
                out.append(Terminal(**t))
            else:
                pos, direction, *label = t
                out.append(Terminal(tuple(pos), direction, *label))
        except (TypeError, ValueError):
            raise InputError(f"{where}: a terminal must be a Terminal, a dict of its fields "
                             f"or (position, direction[, label]), got {t!r}") from None
    return out


@dataclass(frozen=True)
class RigidBody:
    """A rigid body: mass, inertia tensor about its CG, and terminals at arbitrary points.

    Parameters
    ----------
    mass : float
        Total mass, kg.
    inertia : array_like
        Inertia tensor about the CG, shape ``(3, 3)``, kg m^2, symmetric positive
        definite (see :func:`inertia_tensor` for the products-of-inertia signs).
    inputs, outputs : sequence of Terminal or (position, direction)
        Input and output terminal DOFs, positions relative to the CG.
    name : str
        Name for messages and plots.

    Notes
    -----
    With participation rows ``g_i = [u_i, rho_i x u_i]`` for a force along ``u_i`` at
    ``rho_i`` (``[0, u_i]`` for a moment), the mobility is
    ``Y = G diag(m I, J)^-1 G^T / (j omega)``, which is the paper's eq. (13) written for one
    direction per terminal.

    Examples
    --------
    A 10 kg machine driven vertically at its CG, standing on two feet 0.5 m either side:
    each foot moves as the CG does (no pitch from a central force).

    >>> import numpy as np, vibropower as vp
    >>> body = vp.RigidBody(10.0, vp.inertia_tensor(1.0, 1.5, 2.0),
    ...                     inputs=[((0.0, 0.0, 0.0), "z")],
    ...                     outputs=[((-0.5, 0.0, 0.0), "z"), ((0.5, 0.0, 0.0), "z")])
    >>> sub = body.substructure(np.array([10.0]))
    >>> sub.dofs
    ('z@(0 0 0)', 'z@(-0.5 0 0)', 'z@(0.5 0 0)')
    >>> sub.mobility()[0, 0] * 1j * 10.0 * 10.0  # j w m Y: the first row is 1, 1, 1
    array([1.+0.j, 1.+0.j, 1.+0.j])
    """

    mass: float
    inertia: np.ndarray
    inputs: Sequence = field(default_factory=tuple)
    outputs: Sequence = field(default_factory=tuple)
    name: str = "rigid body"

    def static_mobility(self) -> np.ndarray:
        """Frequency-independent part ``G M6^-1 G^T`` (``Y = that / (j omega)``)."""
        where = f"rigid body {self.name!r}"
        m = positive_scalar(self.mass, where, "mass")
        try:
            if np.iscomplexobj(self.inertia):  # the cast would keep the real part, silently
                raise TypeError
            J = np.asarray(self.inertia, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{where}: inertia must be a finite 3x3 matrix of numbers, got "
                             f"{self.inertia!r}") from None
        if J.shape != (3, 3) or not np.all(np.isfinite(J)):
            raise InputError(f"{where}: inertia must be a finite 3x3 matrix, got shape {J.shape}")
        if not np.allclose(J, J.T, rtol=1e-10, atol=0):
            raise InputError(f"{where}: inertia tensor must be symmetric")
        principal = np.linalg.eigvalsh(J)
        if np.any(principal <= 0):
            raise InputError(f"{where}: inertia tensor must be positive definite")
        # J_1 <= J_2 + J_3 for any real mass distribution (J_1 = int y^2 + z^2 dm, ...)
        if principal[2] > (principal[0] + principal[1]) * (1 + 1e-9):
            raise InputError(
                f"{where}: principal moments of inertia {', '.join(f'{j:.6g}' for j in principal)}"
                " kg m^2 violate the triangle inequality (the largest must not exceed the sum "
                "of the other two): no body has them"
            )
        terms = (as_terminals(self.inputs, where, "inputs")
                 + as_terminals(self.outputs, where, "outputs"))
        if not terms:
            raise InputError(f"{where}: needs at least one terminal")
        G = np.array(
            [t.participation(f"{where}, terminal {i + 1}") for i, t in enumerate(terms)]
        )
        M6 = np.zeros((6, 6))
        M6[:3, :3] = m * np.eye(3)
        M6[3:, 3:] = J
        return G @ np.linalg.solve(M6, G.T)

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Mobility form on ``omega`` (rad/s, shape ``(nf,)``)."""
        w = as_omega(omega, f"rigid body {self.name!r}: omega")
        s = self.static_mobility()
        y = s[None, :, :] / (1j * w)[:, None, None]
        where = f"rigid body {self.name!r}"
        ins = as_terminals(self.inputs, where, "inputs")
        terms = ins + as_terminals(self.outputs, where, "outputs")
        dofs = unique_labels(t.dof_label() for t in terms)
        return Substructure.from_mobility(w, y, len(ins), name=self.name, dofs=dofs)

    def parameter_names(self) -> tuple[str, ...]:
        """What :meth:`derivatives` differentiates: ``mass``, the six independent entries
        of the inertia tensor ``inertia[i,j]`` (``i <= j``; an off-diagonal one moves
        ``J_ij`` and ``J_ji`` together, keeping the tensor symmetric) and the position
        coordinates of every translation terminal, ``inputs[k].position[c]`` and
        ``outputs[k].position[c]`` (``c`` 0, 1, 2 for x, y, z, m)."""
        where = f"rigid body {self.name!r}"
        names = ["mass"] + [f"inertia[{i},{j}]" for i in range(3) for j in range(i, 3)]
        for side in ("inputs", "outputs"):
            for k, t in enumerate(as_terminals(getattr(self, side), where, side)):
                if not (isinstance(t.direction, str) and t.direction.lower().startswith("r")):
                    names += [f"{side}[{k}].position[{c}]" for c in range(3)]
        return tuple(names)

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the mobility ``Y = G M6^-1 G^T / (j w)``.

        ``dY = -G M6^-1 dM6 M6^-1 G^T / (j w)`` for the mass and the inertia entries;
        a terminal's participation row ``g = [u, rho x u]`` moves with its position as
        ``dg/drho_c = [0, e_c x u]``, so ``dY = (dG M6^-1 G^T + G M6^-1 dG^T) / (j w)``."""
        where = f"rigid body {self.name!r}"
        names = choose(params, self.parameter_names(), where)
        w = as_omega(omega, f"{where}: omega")
        self.static_mobility()  # validates every field
        m = float(self.mass)
        J = np.asarray(self.inertia, dtype=float)
        terms = (as_terminals(self.inputs, where, "inputs")
                 + as_terminals(self.outputs, where, "outputs"))
        n_in = len(as_terminals(self.inputs, where, "inputs"))
        G = np.array([t.participation(where) for t in terms])
        M6 = np.zeros((6, 6))
        M6[:3, :3] = m * np.eye(3)
        M6[3:, 3:] = J
        A = np.linalg.solve(M6, G.T)  # M6^-1 G^T, (6, n)
        scale = 1.0 / (1j * w)[:, None, None]
        out = {}
        for name in names:
            dM6 = np.zeros((6, 6))
            if name == "mass":
                dM6[:3, :3] = np.eye(3)
                ds = -A.T @ dM6 @ A
            elif name.startswith("inertia["):
                i, j = (int(c) for c in name[len("inertia["):-1].split(","))
                dM6[3 + i, 3 + j] = dM6[3 + j, 3 + i] = 1.0
                ds = -A.T @ dM6 @ A
            else:
                side, rest = name.split("[", 1)
                k = int(rest.split("]", 1)[0])
                c = int(name[-2])
                row = k + (n_in if side == "outputs" else 0)
                t = terms[row]
                g = t.participation(where)
                dG = np.zeros_like(G)
                dG[row, 3:] = np.cross(np.eye(3)[c], g[:3])  # u is g[:3]
                ds = dG @ A + A.T @ dG.T
            out[name] = ds[None, :, :] * scale
        return out
