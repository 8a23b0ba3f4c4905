"""An assembly of substructures joined at labelled DOFs, in any topology.

Substructures are added under unique names; their DOFs are referred to as ``"name.dof"``
(see :mod:`vibropower.core.dofs`).  :meth:`Assembly.join` ties two or more DOFs rigidly (equal
velocities; the forces applied to the joined substructures there sum to the external
force on the joint), :meth:`Assembly.force` and :meth:`Assembly.velocity` apply sources.
A DOF that is neither joined, forced nor prescribed is free (no force).

Trees (joints of any size, chains included) are solved progressively from the leaves
(:mod:`vibropower.solvers.tree`); loops by a sparse direct solve
(:mod:`vibropower.solvers.assembly_direct`), which is also the yardstick for every
topology.  Signs and shapes follow :mod:`vibropower.core.conventions`.
"""

from __future__ import annotations

import cmath
import contextlib
import gc
from typing import Literal

import numpy as np

from ..core import providers
from ..core.dofs import DofRef, check_name, format_ref, parse_ref
from ..core.errors import BoundaryError, InputError, InterfaceError
from ..core.frequency import as_omega
from ..core.limits import count_argument
from ..core.substructure import Model, Substructure, evaluate_model
from .system import Node, System, part_names

__all__ = ["Assembly", "System", "Node"]

Method = Literal["auto", "progressive", "direct"]


class Assembly:
    """Substructures joined at labelled DOFs: trees, joints of three or more, loops.

    Parameters
    ----------
    omega : array_like, optional
        Angular frequencies, rad/s, ``(nf,)``.  Needed when models (rather than
        :class:`~vibropower.Substructure` objects) are added; otherwise taken from the
        substructures, whose grids must agree.

    Examples
    --------
    Two masses on one grounded spring, driven at the joint:

    >>> import numpy as np, vibropower as vp
    >>> asm = vp.Assembly(omega=np.array([10.0, 100.0]))
    >>> asm.add(vp.Mass(1.0, name="a"))
    'a'
    >>> asm.add(vp.Mass(2.0, name="b"))
    'b'
    >>> asm.add(vp.Spring(1e4, 0.1, ports=1, name="k"))
    'k'
    >>> asm.join("a.in1", "b.in1", "k.in1")
    >>> asm.force("a.in1", 1.0)
    >>> res = asm.solve()
    >>> bool(np.allclose(res.input_power(), res.power_into("k")))
    True
    """

    def __init__(self, omega=None) -> None:
        # checked now: a bad grid is the caller's mistake here, not at the first solve
        self.omega = None if omega is None else as_omega(omega, "Assembly omega")
        self._items: dict[str, Substructure | Model] = {}
        self._joins: list[tuple[tuple[str, str], ...]] = []
        self._forces: list[tuple[tuple[str, str], object]] = []
        self._velocities: list[tuple[tuple[str, str], object]] = []
        self._joints: tuple | None = None  # the joins' DOF groups (system() keeps them)

    # -- building -----------------------------------------------------------------------
    def add(self, part: Substructure | Model, name: str | None = None) -> str:
        """Add a substructure or model; returns its (unique) name.

        Parameters
        ----------
        part : Substructure or Model
            A model (anything with ``.name`` and ``.substructure(omega)``) is evaluated
            when the assembly is solved.  A model that also has ``assembly_loads()``
            (:class:`~vibropower.core.substructure.LoadedModel`, e.g.
            :class:`vibropower.Source`) brings its forces: each ``(dof, force)`` it
            returns is applied now as ``force("name.dof", force)``.
        name : str, optional
            Name in the assembly (default the part's own ``name``); no ``"."``.

        Raises
        ------
        InputError
            If the name is taken or cannot be used in references.
        """
        if not isinstance(part, (Substructure, Model)):
            raise InputError(
                f"Assembly.add: expected a Substructure or a model, got {type(part).__name__}"
            )
        label = check_name(part.name if name is None else name)
        if label in self._items:
            raise InputError(f"Assembly.add: the name {label!r} is already used; pass name=...")
        self._items[label] = part
        loads = getattr(part, "assembly_loads", None)  # core.substructure.LoadedModel
        if callable(loads):  # a part with its own forces (a vp.Source)
            for dof, value in loads():
                self.force((label, dof), value)
        return label

    def join(self, *refs) -> None:
        """Join DOFs rigidly: equal velocities, forces summing to the joint's external force.

        ``join(a, b, c, ...)`` joins two or more DOFs into one joint;
        ``join([a1, a2, ...], [b1, b2, ...])`` joins two equal-length lists pairwise.
        Joining a DOF that is already in a joint merges the two joints.

        Parameters
        ----------
        *refs : str, tuple of str, or list of them
            Two or more DOF references (``"name.dof"`` or ``(name, dof)``), or two
            equal-length lists of them.
        """
        if len(refs) == 2 and all(isinstance(r, (list, np.ndarray)) for r in refs):
            a, b = (list(r) for r in refs)
            if len(a) != len(b):
                raise InputError(
                    f"Assembly.join: the two lists have {len(a)} and {len(b)} DOFs"
                )
            for x, y in zip(a, b, strict=True):
                self.join(x, y)
            return
        if len(refs) < 2:
            raise InputError("Assembly.join: give two or more DOF references")
        parsed = tuple(self._ref(r, "Assembly.join") for r in refs)
        if len(set(parsed)) != len(parsed):
            raise InputError(f"Assembly.join: a DOF is listed twice in {list(refs)!r}")
        self._joins.append(parsed)

    def force(self, ref: DofRef, value) -> None:
        """External force at a DOF (on its joint if joined), N: scalar or ``(nf,)``.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        value : complex or array_like
            The force, N: a scalar for every frequency or an ``(nf,)`` spectrum.
            Forces given twice at one joint add.
        """
        self._forces.append((self._ref(ref, "Assembly.force"), value))

    def velocity(self, ref: DofRef, value) -> None:
        """Prescribed velocity at a DOF (its joint if joined), m/s; 0 grounds it.

        Parameters
        ----------
        ref : str or tuple of str
            A DOF reference, ``"name.dof"`` or ``(name, dof)``.
        value : complex or array_like
            The velocity, m/s: a scalar for every frequency or an ``(nf,)`` spectrum.
        """
        self._velocities.append((self._ref(ref, "Assembly.velocity"), value))

    def _ref(self, ref, where: str) -> tuple[str, str]:
        name, dof = parse_ref(ref)
        if name not in self._items:
            known = ", ".join(repr(k) for k in self._items) or "none yet"
            raise InputError(f"{where}: no substructure named {name!r} (added: {known})")
        return name, dof

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the parts, in the order they were added."""
        return tuple(self._items)

    def replaced(self, parts) -> Assembly:
        """A copy with some parts replaced (same names, joins, forces and velocities).

        Parameters
        ----------
        parts : mapping of str to Substructure or Model
            New part by name; each name must be one of :attr:`names`.
        """
        for name in parts:
            if name not in self._items:
                raise InputError(f"Assembly.replaced: no part named {name!r} (parts: "
                                 f"{', '.join(self._items)})")
        new = Assembly(self.omega)
        new._items = {k: parts.get(k, v) for k, v in self._items.items()}
        new._joins = list(self._joins)
        new._forces = list(self._forces)
        new._velocities = list(self._velocities)
        return new

    @property
    def models(self) -> tuple[Substructure | Model, ...]:
        """The parts as added (models or Substructures), in the order added."""
        return tuple(self._items.values())

    def __repr__(self) -> str:
        return (
            f"Assembly({len(self._items)} parts, {len(self._joins)} joins, "
            f"{len(self._forces)} forces, {len(self._velocities)} velocities)"
        )

    # -- evaluation ---------------------------------------------------------------------
    def system(self) -> System:
        """Evaluate the parts on the grid and resolve references: the solvers' input.

        Raises
        ------
        InputError
            Unknown DOF labels, mismatched grids, conflicting sources (the message names
            the DOF).
        """
        if not self._items:
            raise InputError("an assembly needs at least one substructure")
        omega = self.grid()
        parts: list[Substructure] = []
        agree = {id(omega)}  # grids found equal (parts often share one array)
        for name, item in self._items.items():
            sub = (item if isinstance(item, Substructure)
                   else evaluate_model(item, omega, f"part {name!r}"))
            if id(sub.omega) in agree:
                pass
            elif sub.omega.shape != omega.shape or not (
                np.array_equal(sub.omega, omega)
                or np.allclose(sub.omega, omega, rtol=1e-12, atol=0)
            ):
                raise InterfaceError(
                    f"part {name!r} has a different frequency grid ({_span(sub.omega)}) from "
                    f"the assembly's ({_span(omega)})"
                )
            agree.add(id(sub.omega))  # alive in parts: the id is not reused meanwhile
            same = isinstance(sub.name, str) and sub.name == name  # a model's name may be any
            parts.append(sub if same else sub.renamed(name))
        offsets = np.concatenate([[0], np.cumsum([p.n_terminals for p in parts])])
        index = {p.name: i for i, p in enumerate(parts)}
        lookup = [{d: j for j, d in enumerate(p.dofs)} for p in parts]
        offs = offsets.tolist()  # list indexing: numpy scalars cost ~10x in these loops

        def glob(ref: tuple[str, str]) -> int:
            name, dof = ref
            p = index[name]
            if dof not in lookup[p]:
                labels = parts[p].dofs
                shown = ", ".join(labels[:12]) + (" ..." if len(labels) > 12 else "")
                raise InputError(
                    f"DOF reference {format_ref(name, dof)!r}: {name!r} has no DOF {dof!r} "
                    f"(its DOFs: {shown})"
                )
            return int(offs[p]) + lookup[p][dof]

        # the joints' DOF groups depend on the joins and the parts' labels alone: kept
        # for the next solve (the joins only grow, by join(); parts only by add())
        key = (len(self._joins), tuple((p.name, p.dofs) for p in parts))
        if self._joints is not None and self._joints[0] == key:
            node_of, node_list, members, plain = self._joints[1:]
        else:
            node_of, members = self._group(glob, int(offsets[-1]))
            node_list = node_of.tolist()
            plain = [Node(tuple(m)) for m in members]  # frozen: shared by the systems
            self._joints = (key, node_of, node_list, members, plain)
        nf = omega.size
        force: dict[int, np.ndarray] = {}
        velocity: dict[int, np.ndarray] = {}
        for ref, value in self._forces:
            k = node_list[glob(ref)]
            spec = _spectrum(value, nf, "force", ref)
            force[k] = force[k] + spec if k in force else spec
        for ref, value in self._velocities:
            k = node_list[glob(ref)]
            spec = _spectrum(value, nf, "velocity", ref)
            if k in velocity and not np.array_equal(velocity[k], spec):
                raise BoundaryError(
                    f"velocity at {format_ref(*ref)!r}: its joint already has a different "
                    "prescribed velocity"
                )
            velocity[k] = spec
        for k in force:
            if k in velocity:
                g = members[k][0]
                p = int(np.searchsorted(offsets, g, side="right") - 1)
                where = format_ref(parts[p].name, parts[p].dofs[g - offsets[p]])
                raise BoundaryError(
                    f"DOF {where!r} (or its joint) has both a force and a prescribed velocity: "
                    "a prescribed velocity takes whatever force it needs; give one of them"
                )
        nodes = tuple(
            Node(plain[k].dofs, force.get(k), velocity.get(k)) if k in force or k in velocity
            else plain[k] for k in range(len(members))
        )
        owner = np.repeat(np.arange(len(parts)), [p.n_terminals for p in parts])
        return System(omega, tuple(parts), tuple(int(o) for o in offsets[:-1]), nodes,
                      node_of.astype(int), owner)

    def _group(self, glob, n: int) -> tuple[np.ndarray, list[list[int]]]:
        """Each of the ``n`` DOFs' node index and each node's DOFs, from the joins."""
        parent = list(range(n))  # a list: numpy scalar indexing costs ~10x in this loop

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return int(i)

        for joint in self._joins:
            gs = [glob(r) for r in joint]
            for g in gs[1:]:
                a, b = find(gs[0]), find(g)
                if a != b:
                    parent[max(a, b)] = min(a, b)
        roots = np.array([find(i) for i in range(n)], dtype=int)
        uniq, node_of = np.unique(roots, return_inverse=True)
        members: list[list[int]] = [[] for _ in uniq]
        for g, k in enumerate(node_of.tolist()):
            members[k].append(g)
        return node_of, members

    def grid(self) -> np.ndarray:
        """The frequency grid the assembly is evaluated on, rad/s, ``(nf,)``.

        ``omega`` as given, else the grid of its first :class:`~vibropower.Substructure`.
        """
        if self.omega is not None:
            return self.omega
        for item in self._items.values():
            if isinstance(item, Substructure):
                return item.omega
        raise InputError("the assembly holds only models: give Assembly(omega=...)")

    # -- solving ------------------------------------------------------------------------
    def solve(
        self,
        method: Method = "auto",
        backend: str = "auto",
        check: bool = True,
        keep: str = "all",
        chunk_size: int | None = None,
    ):
        """Forces, velocities and power at every DOF of every part.

        Parameters
        ----------
        method : {"auto", "progressive", "direct"}
            ``"progressive"`` reduces each subtree to its equivalent mobility at its
            attachment, from the leaves (trees only: a loop is an error naming its
            parts); ``"direct"`` solves the whole system at once (sparse for large
            systems); ``"auto"`` uses progressive on trees and falls back to direct
            where the recursion does not apply or is in doubt, direct on loops.
        backend : {"auto", "numpy", "numba"} or str
            The tree recursion's small solves: LAPACK (``"numpy"``) or the compiled
            kernel (``"numba"``, ``vibropower[fast]``), or a backend added by
            :func:`vibropower.solvers.backends.register` that provides them
            (``Backend.small``); ``"auto"`` takes numba where it is installed.  A path
            is solved by the chain solvers, which choose their own.
        check : bool
            Audit the result (power balance of every part against what the sources
            deliver, non-finite values, conditioning) and warn
            (:class:`~vibropower.core.errors.NumericalWarning`) when it is in doubt.
        keep : {"all", "power"}
            ``"power"`` solves frequency chunk by chunk and keeps only the powers (per DOF,
            per part, the sources'), as ``Chain.solve(keep="power")``: memory for the
            powers and one chunk's forces and velocities.  Each chunk is solved and
            audited as a whole sweep would be (a fallback under ``"auto"`` is per chunk,
            and said in ``notes``); ``check()`` gives the chunks' audits joined.
        chunk_size : int, optional
            Frequencies per chunk with ``keep="power"``; default
            :data:`vibropower.engine.assembly.POWER_CHUNK_BYTES` of forces and velocities.

        Returns
        -------
        vibropower.systems.assembly_result.AssemblyResult

        Examples
        --------
        A 1 kg mass on two grounded springs (a joint of three), driven by 1 N: its
        velocity is the force over the sum of the impedances,
        ``1 / (j w m + k1 (1 + j eta1) / (j w) + k2 (1 + j eta2) / (j w))``:

        >>> import numpy as np, vibropower as vp
        >>> w = np.array([50.0, 100.0, 200.0])
        >>> asm = vp.Assembly(omega=w)
        >>> for part in (vp.Mass(1.0, name="m"), vp.Spring(1e4, 0.1, ports=1, name="k"),
        ...              vp.Spring(2e4, 0.02, ports=1, name="c")):
        ...     _ = asm.add(part)
        >>> asm.join("m.in1", "k.in1", "c.in1")
        >>> asm.force("m.in1", 1.0)
        >>> res = asm.solve()
        >>> res.method
        'progressive'
        >>> Z = 1j * w + 1e4 * (1 + 0.1j) / (1j * w) + 2e4 * (1 + 0.02j) / (1j * w)
        >>> bool(np.allclose(res.velocity("m.in1"), 1 / Z, rtol=1e-12, atol=0))
        True
        >>> bool(np.allclose(asm.solve(method="direct").forces, res.forces))
        True
        """
        # a string first: an array's `in` compares elementwise and raises ValueError
        if not isinstance(method, str) or method not in ("auto", "progressive", "direct"):
            raise InputError(
                f"method must be one of auto, progressive, direct, got {method!r}"
            )
        if not isinstance(keep, str) or keep not in ("all", "power"):
            raise InputError(f"keep must be 'all' or 'power', got {keep!r}")
        chunk_size = count_argument(chunk_size, "chunk_size")
        with _gc_paused():
            system = self.system()
            if keep == "all":
                return providers.solve_assembly(system, method, check, backend)
            return providers.solve_assembly_power(  # engine.assembly.solve_system_power
                system, method, check, backend, chunk_size)


@contextlib.contextmanager
def _gc_paused():
    """The cyclic garbage collector paused for a block (then restored as it was).

    The set-up of a large tree allocates ~10 small objects per DOF (lists, dicts,
    tuples) and no cycles; each allocation burst triggered full collections that traverse
    everything alive, which made the set-up superlinear in the number of parts (a
    ``[[] for _ in range(n)]`` measured 0.16 s at 10^4 parts, all of it collection).
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _span(w: np.ndarray) -> str:
    return (f"{w.size} points, {w[0]:.6g}..{w[-1]:.6g} rad/s" if w.size else "no points")


class _Label:
    """``"force at 'p.in1'"``, formatted when shown (a tree has a source per leaf DOF)."""

    __slots__ = ("kind", "ref")

    def __init__(self, kind: str, ref: tuple[str, str]) -> None:
        self.kind, self.ref = kind, ref

    def __str__(self) -> str:
        return f"{self.kind} at {format_ref(*self.ref)!r}"


def _spectrum(value, nf: int, kind: str, ref: tuple[str, str]) -> np.ndarray:
    """``value`` (a ``kind`` at DOF ``ref``) as an ``(nf,)`` complex spectrum."""
    what = _Label(kind, ref)  # formatted only in an error message
    if type(value) in (int, float, complex):  # the common case (a tree grounds and
        # drives its DOFs by scalars), without the array checks below: ~4x faster each
        z = complex(value)
        if not cmath.isfinite(z):
            raise BoundaryError(f"{what} has non-finite values")
        return np.full(nf, z)
    try:
        boolean = np.asarray(value).dtype.kind == "b"
    except (TypeError, ValueError):
        boolean = False
    if boolean:
        raise BoundaryError(f"{what} must be a number or an (nf,) spectrum, got {value!r} "
                            "(a boolean is no force or velocity)")
    try:
        v = np.asarray(value, dtype=complex)
    except (TypeError, ValueError):
        raise BoundaryError(
            f"{what} must be a number or an (nf,) spectrum, got {value!r}"
        ) from None
    if v.ndim == 0:
        v = np.full(nf, complex(v))
    elif v.shape != (nf,):
        raise BoundaryError(f"{what} must be a scalar or have shape ({nf},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise BoundaryError(f"{what} has non-finite values")
    return np.ascontiguousarray(v)


def chain_assembly(
    chain, boundary: tuple[str, np.ndarray, str, np.ndarray]
) -> Assembly:
    """The :class:`Assembly` of a :class:`~vibropower.Chain` with its end values.

    Parts are named as in the chain (repeats get ``#2``, ``#3``; a ``"."`` becomes
    ``"_"``); ``S_k``'s outputs are joined to ``S_(k+1)``'s inputs in order.
    """
    start_kind, start, end_kind, end = boundary
    asm = Assembly(chain.omega)
    names = [asm.add(s, name) for s, name in zip(chain.substructures,
                                                 part_names(chain.substructures),
                                                 strict=True)]
    subs = chain.substructures
    for a, b, na, nb in zip(subs, subs[1:], names, names[1:], strict=False):
        asm.join([(na, d) for d in a.dofs[a.n_in :]], [(nb, d) for d in b.dofs[: b.n_in]])
    first, last = subs[0], subs[-1]
    ends = (
        (start_kind, start, [(names[0], d) for d in first.dofs[: first.n_in]], 1.0),
        # F_(n+1) is the force S_n exerts beyond it: the force applied to S_n is -F_(n+1)
        (end_kind, end, [(names[-1], d) for d in last.dofs[last.n_in :]], -1.0),
    )
    for kind, values, refs, sign in ends:
        for j, ref in enumerate(refs):
            col = values[:, j]
            if kind == "force":
                if np.any(col != 0):
                    asm.force(ref, sign * col)
            else:
                asm.velocity(ref, col)
    return asm

