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

__all__ = ["System", "Node"]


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
                                   variance=None if p.variance is None else p.variance[sl])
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
