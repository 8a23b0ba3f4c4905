"""The evaluated system an assembly solves: parts on one grid, nodes (joints and loads).

:class:`System` is what :meth:`vibropower.Assembly.system` builds and every solver and
result reads: frozen, frequency-first, its DOFs numbered part by part.  It lives apart
from the :class:`~vibropower.Assembly` builder so that the results can hold it without
importing the builder (which makes results).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.dofs import format_ref, parse_ref
from ..core.errors import InputError
from ..core.substructure import Substructure

__all__ = ["System", "Node", "path_system", "chain_path", "restricted", "interface_dofs",
           "interface_fields", "dof_fields", "scatter_interfaces", "part_names"]


@dataclass(frozen=True)
class Node:
    """DOFs that move together: a joint, or one unjoined DOF.

    Attributes
    ----------
    dofs : tuple of int
        Global DOF indices (see :class:`System`).
    force : numpy.ndarray or None
        External force on the node, N, ``(nf,)``; None for none.
    velocity : numpy.ndarray or None
        Prescribed velocity, m/s, ``(nf,)``; None if not prescribed.
    """

    dofs: tuple[int, ...]
    force: np.ndarray | None = None
    velocity: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class System:
    """An assembly evaluated on a frequency grid, as the solvers take it.

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    parts : tuple of Substructure
        Named as in the assembly.
    offsets : tuple of int
        Global index of each part's first DOF; part ``p``'s DOFs are
        ``offsets[p] .. offsets[p] + parts[p].n_terminals - 1`` in its own order.
    nodes : tuple of Node
        Every global DOF is in exactly one node.
    node_of : numpy.ndarray
        ``(N,)`` node index of each global DOF.
    owner : numpy.ndarray
        ``(N,)`` index of the part that owns each global DOF.
    """

    omega: np.ndarray
    parts: tuple[Substructure, ...]
    offsets: tuple[int, ...]
    nodes: tuple[Node, ...]
    node_of: np.ndarray
    owner: np.ndarray

    @property
    def part_index(self) -> dict[str, int]:
        """Part name -> index (built once)."""
        cache = self.__dict__.setdefault("_part_index", {})
        if not cache:
            cache.update({p.name: i for i, p in enumerate(self.parts)})
        return cache

    @property
    def n_dofs(self) -> int:
        """Total number of substructure DOFs."""
        return int(self.node_of.size)

    def part_of(self, g: int) -> int:
        """Index of the part that owns global DOF ``g``.

        Parameters
        ----------
        g : int
            Global DOF index, ``0 <= g < n_dofs``.
        """
        return int(self.owner[g])

    def index(self, ref) -> int:
        """Global index of a DOF reference ``"name.dof"`` or ``(name, dof)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference.

        Raises
        ------
        InputError
            An unknown part or DOF, naming the known ones.
        """
        name, dof = parse_ref(ref)
        lookup = self.part_index
        if name not in lookup:
            names = [p.name for p in self.parts]
            shown = ", ".join(names[:20]) + (" ..." if len(names) > 20 else "")
            raise InputError(f"no substructure named {name!r} in this result ({shown})")
        sub = self.parts[lookup[name]]
        if dof not in sub.dofs:
            raise InputError(f"{name!r} has no DOF {dof!r} (its DOFs: {', '.join(sub.dofs)})")
        return self.offsets[lookup[name]] + sub.dofs.index(dof)

    def frequency_slice(self, sl: slice) -> System:
        """The same system on the frequencies ``omega[sl]`` (views of the matrices).

        Parameters
        ----------
        sl : slice
            Which frequencies.
        """
        parts = tuple(Substructure(self.omega[sl], p.form, p.matrix[sl], p.n_in, p.n_out,
                                   p.name, dofs=p.dofs,
                                   variance=None if p.variance is None else p.variance[sl],
                                   covariance=None if p.covariance is None
                                   else p.covariance[sl])
                      for p in self.parts)
        nodes = tuple(Node(n.dofs, None if n.force is None else n.force[sl],
                           None if n.velocity is None else n.velocity[sl])
                      for n in self.nodes)
        return System(self.omega[sl], parts, self.offsets, nodes, self.node_of, self.owner)

    def ref(self, g: int) -> str:
        """``"name.dof"`` of global DOF ``g``.

        Parameters
        ----------
        g : int
            Global DOF index, ``0 <= g < n_dofs``.
        """
        p = self.part_of(g)
        return format_ref(self.parts[p].name, self.parts[p].dofs[g - self.offsets[p]])


def path_system(omega: np.ndarray, subs, start_kind: str, start: np.ndarray,
                end_kind: str, end: np.ndarray) -> System:
    """The :class:`System` of a chain: ``S_k``'s outputs joined to ``S_(k+1)``'s inputs.

    The chain's own solver input as the one system every solver reads: what
    :meth:`vibropower.Chain.to_assembly` builds, without the builder's names and checks
    (the chain has made them).  Interface ``k`` (0-based) is ``S_k``'s inputs, the last
    one ``S_(n-1)``'s outputs; ``F_(n+1)`` is the force ``S_n`` exerts beyond it, so the
    force applied to ``S_n`` there is ``-F_(n+1)``.

    Parameters
    ----------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    subs : sequence of Substructure
        The chain's substructures, each with ``n_in`` inputs then ``n_out`` outputs.
    start_kind, end_kind : {"force", "velocity"}
        What is prescribed at interface 1 and at interface n+1.
    start, end : numpy.ndarray
        Their values, ``(nf, r_1)`` and ``(nf, r_(n+1))``.
    """
    subs = tuple(subs)
    sizes = [s.n_terminals for s in subs]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    nodes: list[Node] = []
    first, last = subs[0], subs[-1]
    for j in range(first.n_in):
        col = start[:, j]
        nodes.append(Node((j,), col if start_kind == "force" else None,
                          col if start_kind == "velocity" else None))
    for k in range(len(subs) - 1):
        a = int(offsets[k]) + subs[k].n_in
        b = int(offsets[k + 1])
        nodes.extend(Node((a + j, b + j)) for j in range(subs[k].n_out))
    base = int(offsets[-2]) + last.n_in
    for j in range(last.n_out):
        col = end[:, j]
        nodes.append(Node((base + j,), -col if end_kind == "force" else None,
                          col if end_kind == "velocity" else None))
    node_of = np.empty(int(offsets[-1]), dtype=int)
    for i, node in enumerate(nodes):
        node_of[list(node.dofs)] = i
    owner = np.repeat(np.arange(len(subs)), sizes)
    return System(np.asarray(omega), subs, tuple(int(o) for o in offsets[:-1]),
                  tuple(nodes), node_of, owner)


def part_names(subs) -> list[str]:
    """Unique assembly names for a chain's substructures: each its own name, a ``"."``
    made ``"_"`` (DOF references split at it), repeats given ``#2``, ``#3``, ...

    Parameters
    ----------
    subs : sequence of Substructure
        The chain's substructures, in order.
    """
    return unique_names([sub.name for sub in subs])


def unique_names(given) -> list[str]:
    """:func:`part_names` of the names alone.

    Parameters
    ----------
    given : sequence of str
        The substructures' names, in order.
    """
    names: list[str] = []
    seen: dict[str, int] = {}
    for name in given:
        base = name.replace(".", "_").strip() or "part"
        seen[base] = seen.get(base, 0) + 1
        names.append(base if seen[base] == 1 else f"{base}#{seen[base]}")
    return names


def interface_dofs(system: System) -> list[tuple[np.ndarray, float]]:
    """Per interface of a :func:`path_system`: its global DOFs and the sign of ``F_k``
    in the forces applied there (``-1`` at the far end, ``+1`` elsewhere).

    Parameters
    ----------
    system : System
        A :func:`path_system`.
    """
    parts, off = system.parts, system.offsets
    out = [(off[k] + np.arange(s.n_in), 1.0) for k, s in enumerate(parts)]
    last = parts[-1]
    out.append((off[-1] + last.n_in + np.arange(last.n_out), -1.0))
    return out


def interface_fields(system: System, f: np.ndarray, v: np.ndarray
                     ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``F_k``, ``V_k`` per interface (``(nf, r_k)`` each) of a :func:`path_system` from
    the forces applied to the parts and the velocities at every DOF, ``(nf, N)`` each.

    Parameters
    ----------
    system : System
        A :func:`path_system`.
    f, v : numpy.ndarray
        ``(nf, N)``.
    """
    ifs = interface_dofs(system)
    return ([f[:, i] if sign > 0 else -f[:, i] for i, sign in ifs],
            [v[:, i] for i, _ in ifs])


def dof_fields(system: System, forces, velocities) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`interface_fields`: the forces applied to the parts and the
    velocities at every DOF, ``(nf, N)`` each, from ``F_k``, ``V_k`` per interface.

    Parameters
    ----------
    system : System
        A :func:`path_system`.
    forces, velocities : sequence of numpy.ndarray
        ``(nf, r_k)`` per interface.
    """
    layout = [(k, range(s.n_in), range(s.n_in, s.n_terminals))
              for k, s in enumerate(system.parts)]
    return scatter_interfaces(system, layout, forces, velocities)


def scatter_interfaces(system: System, layout, forces, velocities
                       ) -> tuple[np.ndarray, np.ndarray]:
    """A chain's interface values at the DOFs of the system it was solved for: the forces
    applied to the parts and the velocities at every DOF, ``(nf, N)`` each.

    Part ``layout[k][0]`` is the chain's ``S_k``: its local DOFs ``layout[k][1]`` take
    ``F_k``, ``V_k`` column by column, its ``layout[k][2]`` ``-F_(k+1)``, ``V_(k+1)``
    (the force applied to ``S_k`` at its outputs).  One gather from the stacked
    interface columns: per-part scatters into ``(nf, N)`` cost as much as the solve at
    N ~ 500.

    Parameters
    ----------
    system : System
        The system (its offsets and size are read).
    layout : sequence of (int, sequence of int, sequence of int)
        Per chain substructure: its part index and its input and output DOFs, local.
    forces, velocities : sequence of numpy.ndarray
        ``F_k``, ``V_k``, ``(nf, r_k)`` per interface ``k = 1..n+1``.
    """
    starts = np.concatenate([[0], np.cumsum([x.shape[1] for x in forces])]).astype(int)
    col = np.empty(system.n_dofs, dtype=np.int64)
    sign = np.empty(system.n_dofs)
    for k, (p, inputs, outputs) in enumerate(layout):
        off = system.offsets[p]
        for j, a in enumerate(inputs):
            col[off + a], sign[off + a] = starts[k] + j, 1.0
        for j, a in enumerate(outputs):
            col[off + a], sign[off + a] = starts[k + 1] + j, -1.0
    F = np.take(_stacked(forces, starts), col, axis=1)
    F *= sign
    V = np.take(_stacked(velocities, starts), col, axis=1)
    return F, V


def _stacked(blocks, starts: np.ndarray) -> np.ndarray:
    """``[X_1 .. X_(n+1)]`` as one ``(nf, sum r)`` array: the array the blocks are column
    views of where they are (the compiled kernel's outputs: no copy), else concatenated."""
    base = blocks[0].base
    if (isinstance(base, np.ndarray) and base.ndim == 2 and base.flags.c_contiguous
            and base.shape == (blocks[0].shape[0], int(starts[-1]))
            and base.dtype == blocks[0].dtype):
        at = base.__array_interface__["data"][0]
        step = base.itemsize
        if all(b.base is base and b.strides == base.strides
               and b.__array_interface__["data"][0] == at + step * int(c)
               for b, c in zip(blocks, starts, strict=False)):
            return base
    return np.concatenate(blocks, axis=1)


def chain_path(result, idx: np.ndarray | None = None) -> System:
    """The :func:`path_system` of a solved chain (its end values read from the result),
    on the frequencies ``idx`` (all if None).

    Parameters
    ----------
    result : vibropower.Result
        A solved chain with its substructures (``Chain.solve`` keeps them).
    idx : numpy.ndarray, optional
        Sweep indices, ``(nb,)``; the parts' matrices are copied at those frequencies
        only (without their FRF variances: the solve needs none).
    """
    start_kind = "force" if result.case in (1, 3) else "velocity"
    end_kind = "velocity" if result.case in (1, 2) else "force"
    start = (result.interface_forces if start_kind == "force" else result.interface_velocities)[0]
    end = (result.interface_forces if end_kind == "force" else result.interface_velocities)[-1]
    subs = result.substructures
    omega = np.asarray(result.omega)
    if idx is not None:
        subs = tuple(restricted(s, idx) for s in subs)
        omega, start, end = omega[idx], start[idx], end[idx]
    return path_system(omega, subs, start_kind, start, end_kind, end)


def restricted(sub: Substructure, idx: np.ndarray) -> Substructure:
    """``sub`` on the frequencies ``idx`` only (its matrix copied there; no FRF variance).

    Parameters
    ----------
    sub : Substructure
        Any part.
    idx : numpy.ndarray
        Sweep indices, ``(nb,)``.
    """
    return Substructure(sub.omega[idx], sub.form, sub.matrix[idx], sub.n_in, sub.n_out,
                        sub.name, dofs=sub.dofs)
