"""Progressive solve of a tree-shaped assembly, from the leaves (docs/theory.md, "Trees").

Topology.  Joints that couple parts (two or more DOFs, no prescribed velocity) are grouped
by the set of parts they touch: one *interface* per set, holding its joints in order (a
chain's r-DOF interface is r joints between the same two parts).  Parts and interfaces
form a bipartite graph; it must be a forest (no cycle) for this solver.  A DOF with a
prescribed velocity is decoupled from everything (the source takes any force), so it is
a load, not a link; an unjoined DOF carries its known external force (0 if free).

Recursion.  Each part ``p`` below the root has one parent interface, at its DOFs ``i``;
its child interfaces and prescribed DOFs are its loaded DOFs ``L``; the rest, ``e``,
carry known forces ``F_e``.  A loaded DOF obeys ``v_L = -Y_c f_L + g``, with ``Y_c`` the
children's combined equivalent mobility (0 at a prescribed DOF) and ``g`` what the
children and the joints' external forces give (``v0`` at a prescribed DOF).  For a
mobility ``Y`` with ``A = Y_LL + Y_c``:

    f_L = A^-1 (g - Y_Le F_e) - A^-1 Y_Li f_i
    M_e = Y_ii - Y_iL A^-1 Y_Li,     u = Y_iL A^-1 (g - Y_Le F_e) + Y_ie F_e

so that ``v_i = M_e f_i + u``: the subtree's equivalent mobility and free velocity at
its attachment (the chain's EMM step with ``m22 -> Y_LL`` and ``M_e -> Y_c``).  Where
several subtrees meet at one interface their equivalents combine pairwise as

    Y_ab = Y_b (Y_a + Y_b)^-1 Y_a,   u_ab = u_b + Y_b (Y_a + Y_b)^-1 (u_a - u_b)

with ``f_b = (Y_a + Y_b)^-1 (Y_a f + u_a - u_b)`` of the total force ``f`` into the
pair kept for the way back.  Only square solves appear.  Impedance parts and series
elements have their own steps (module functions below).  The root solves its loaded
DOFs outright; a forward sweep from the root then gives every force, and each part's
own equation its velocities.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from ..core.errors import BackendError
from . import backends
from ._linalg import OPTIONS, _probe, fro, matvec, schur_step
from .step import StepBlocks, condense

__all__ = ["Topology", "topology", "solve_tree"]

#: Largest block the compiled small solve takes (LAPACK wins beyond).
NUMBA_MAX_R = 16


class _Steps:
    """The two batched solves of the tree step, on numpy/LAPACK or the compiled kernel."""

    def __init__(self, backend: str, sizes: tuple[int, ...] = (), nf: int = 0) -> None:
        self.requested = backend
        self.chosen = backends.choose(backend, backends.Job("assembly", nf, sizes),
                                      OPTIONS.snapshot())
        small = self.chosen.small()
        if small is None and backend not in ("auto", "numpy"):
            raise BackendError(f"backend={backend!r} provides no batched small solves for "
                               "the tree recursion (Backend.small)")
        self.kernel = None if small is None else small.schur_batch
        self.backend = "numpy" if self.kernel is None else self.chosen.name
        self._probes: dict[int, np.ndarray] = {}

    def schur(self, A, B, C, extra):
        """``X = A^-1 B``, ``P = C X``, rcond; LinAlgError if exactly singular."""
        r = A.shape[1]
        if self.kernel is None or r == 0 or r > NUMBA_MAX_R:
            return schur_step(A, B, C, extra)
        nf = A.shape[0]
        ex = np.broadcast_to(np.asarray(extra, dtype=float), (nf,)).copy()
        if r not in self._probes:  # one per block size, not one per step
            self._probes[r] = np.ascontiguousarray(_probe(r)[:, 0])
        X, P, rc, ok = self.kernel(np.ascontiguousarray(A, dtype=complex),
                                   np.ascontiguousarray(B, dtype=complex),
                                   np.ascontiguousarray(C, dtype=complex), ex,
                                   self._probes[r])
        if not ok:
            raise np.linalg.LinAlgError("Singular matrix")
        return X, P, rc

    def solve(self, A, B, extra=0.0):
        """``A^-1 B`` and rcond, ``extra`` added to ``||A||`` in its scale (the norm of
        what was added to form ``A``, so that cancellation is flagged)."""
        if self.kernel is None or A.shape[1] == 0 or A.shape[1] > NUMBA_MAX_R:
            nf = A.shape[0]
            X, _, rc = schur_step(np.ascontiguousarray(A), np.ascontiguousarray(B),
                                  np.zeros((nf, 0, A.shape[1]), complex), extra)
            return X, rc
        C = np.zeros((A.shape[0], 0, A.shape[1]), dtype=complex)
        X, _, rc = self.schur(A, B, C, extra)
        return X, rc


@dataclass
class Interface:
    """Joints coupling one set of parts; ``local[p]``: part p's DOFs in joint order."""

    joints: list[int]
    parts: list[int]
    local: dict[int, list[int]] = field(default_factory=dict)
    parent: int = -1  # the part above it once rooted
    children: list[int] = field(default_factory=list)


@dataclass
class Topology:
    """Interfaces of an assembly, and whether it is a forest.

    Attributes
    ----------
    interfaces : list of Interface
    loop : list of int
        Parts on a cycle (empty for a forest).
    order : list of int
        Parts in pre-order from the roots (rooted forests only).
    parent_if : dict
        Part -> index of its parent interface (absent for a root).
    child_ifs : dict
        Part -> indices of its child interfaces.
    plans : dict
        What solvers derived from it once for every system of its structure (the
        compiled kernel's index arrays).
    """

    interfaces: list[Interface]
    loop: list[int]
    order: list[int] = field(default_factory=list)
    parent_if: dict[int, int] = field(default_factory=dict)
    child_ifs: dict[int, list[int]] = field(default_factory=dict)
    plans: dict = field(default_factory=dict, repr=False, compare=False)


#: Topologies of the last few structures (:func:`_structure`), with their plans: an
#: assembly is evaluated again on every solve, and a structure solved again (a sweep, a
#: Monte Carlo draw, a design iteration) derived the same interfaces and index arrays
#: again (1.1 ms of the 80-part binary tree's default solve, ~12 ms)
_TOPOLOGIES: dict[tuple, Topology] = {}
_KEEP = 8
_LOCK = threading.Lock()  # solves on threads share the cache


def _structure(system) -> tuple:
    """All that :func:`topology` and :func:`_plan` read of a system besides its values:
    each part's name, form and size, each node's DOFs and whether it carries a force or
    a prescribed velocity."""
    return (tuple((p.name, p.form, p.n_terminals) for p in system.parts),
            tuple((nd.dofs, nd.force is None, nd.velocity is None) for nd in system.nodes))


def topology(system) -> Topology:
    """Group the coupling joints into interfaces, find a cycle or root the forest.

    The same object for systems of the same structure (:func:`_structure`): read it,
    never change it.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    """
    key = _structure(system)
    topo = _TOPOLOGIES.get(key)
    if topo is None:
        topo = _topology(system)
        with _LOCK:
            while len(_TOPOLOGIES) >= _KEEP:
                _TOPOLOGIES.pop(next(iter(_TOPOLOGIES)))  # the oldest
            _TOPOLOGIES[key] = topo
    return topo


def _topology(system) -> Topology:
    n_parts = len(system.parts)
    groups: dict[tuple[int, ...], Interface] = {}
    loop: list[int] = []
    owner = system.owner.tolist()  # list indexing: numpy scalars cost ~10x in this loop
    for k, node in enumerate(system.nodes):
        if node.velocity is not None or len(node.dofs) < 2:
            continue
        owners = [owner[g] for g in node.dofs]
        if len(set(owners)) < len(owners):  # two DOFs of one part tied: a loop
            loop = loop or sorted(set(owners))
            continue
        key = tuple(sorted(owners))
        itf = groups.setdefault(key, Interface([], list(key)))
        itf.joints.append(k)
        for g, p in zip(node.dofs, owners, strict=True):
            itf.local.setdefault(p, []).append(g - system.offsets[p])
    interfaces = list(groups.values())
    adj: list[list[int]] = [[] for _ in range(n_parts + len(interfaces))]
    for j, itf in enumerate(interfaces):
        for p in itf.parts:
            adj[p].append(n_parts + j)
            adj[n_parts + j].append(p)
    topo = Topology(interfaces, loop)
    if loop:
        return topo
    seen = [False] * len(adj)
    for start in _roots(system, adj, n_parts):
        if seen[start]:
            continue
        # iterative DFS; the first edge to a seen vertex that is not the parent closes a cycle
        parent = {start: -1}
        stack = [start]
        seen[start] = True
        while stack:
            x = stack.pop()
            if x < n_parts:
                topo.order.append(x)
            for y in adj[x]:
                if y == parent[x]:
                    continue
                if seen[y]:
                    topo.loop = _cycle_parts(parent, x, y, n_parts)
                    return topo
                seen[y] = True
                parent[y] = x
                stack.append(y)
                if y >= n_parts:  # an interface below part x
                    itf = interfaces[y - n_parts]
                    itf.parent = x
                    topo.child_ifs.setdefault(x, []).append(y - n_parts)
                else:
                    topo.parent_if[y] = x - n_parts
                    interfaces[x - n_parts].children.append(y)
    return topo


def _roots(system, adj, n_parts: int) -> list[int]:
    """Candidate roots, best first: non-series parts with most interfaces (then by name,
    so that the root does not depend on the order parts were added)."""
    return sorted(
        range(n_parts),
        key=lambda p: (system.parts[p].form == "series", -len(adj[p]), system.parts[p].name),
    )


def _cycle_parts(parent: dict, x: int, y: int, n_parts: int) -> list[int]:
    def path(a):
        out = []
        while a != -1:
            out.append(a)
            a = parent[a]
        return out

    px, py = path(x), path(y)
    common = set(px) & set(py)
    cyc = [a for a in px if a not in common] + [a for a in py if a not in common]
    cyc += [a for a in px if a in common][:1]
    return sorted({a for a in cyc if a < n_parts})


@dataclass
class _Step:
    """What the way back needs from one part's condensation."""

    kind: str  # "mobility", "impedance", "series"
    i: list[int]
    L: list[int]
    e: list[int]
    X: np.ndarray | None = None  # mobility: A^-1 [Y_Li | rhs0]; else the local K^-1 [..]
    Me: np.ndarray | None = None
    u: np.ndarray | None = None
    v: np.ndarray | None = None  # impedance, series: local velocities, on the way back


def solve_tree(
    system, topo: Topology, backend: str = "auto"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forces and velocities ``(nf, N)`` at every DOF, and the worst rcond ``(nf,)``.

    Parameters
    ----------
    system : vibropower.systems.assembly.System
        The evaluated assembly (:meth:`vibropower.Assembly.system`).
    topo : Topology
        Its rooted forest (:func:`topology`; no loop).
    backend : {"auto", "numpy", "numba"}
        ``"numpy"`` (LAPACK), ``"numba"`` (the compiled kernel, :mod:`._numba_small`)
        or ``"auto"`` (numba where installed and the chain's cost model says it pays,
        else numpy).

    Raises
    ------
    NotApplicableError
        A part this recursion cannot condense (a series element whose far side is
        free or forced, a singular form conversion).
    numpy.linalg.LinAlgError
        An exactly singular step.
    """
    F, V, rc, _, _ = solve_tree_own(system, topo, backend)
    return F, V, rc


def solve_tree_own(system, topo: Topology, backend: str = "auto"):
    """:func:`solve_tree`, and each part's own-matrix power ``1/2 Re(f^H Y f)`` ``(nf,
    n_parts)`` where the compiled kernel computed it with the velocities (else None), and
    the backend that ran: ``(F, V, rcond, own, backend)``."""
    solver = _Steps(backend, tuple(p.n_terminals for p in system.parts), system.omega.size)
    nf = system.omega.size
    N = system.n_dofs
    F = np.zeros((nf, N), dtype=complex)
    rc = np.ones(nf)
    itfs = topo.interfaces
    # per-DOF sources: prescribed velocities, known forces
    v0 = {}
    for node in system.nodes:
        if node.velocity is not None:
            for g in node.dofs:
                v0[g] = node.velocity
        elif len(node.dofs) == 1 and node.force is not None:
            F[:, node.dofs[0]] = node.force
    # the whole recursion compiled needs the backend's chain library too (its address
    # table and lane blocks); with the small solves alone the steps below run them
    if solver.kernel is not None and solver.chosen.chain() is not None and all(
            p.form == "mobility" for p in system.parts):
        plan = _plan(system, topo, v0)
        if plan is not None:
            chosen = solver.chosen
            errors = getattr(chosen.chain(), "BUILD_ERRORS", ())
            try:
                return (*_solve_compiled(chosen, system, topo, plan, F), chosen.name)
            except errors as exc:  # numba or LLVM cannot build it here: the steps
                if solver.requested != "auto":
                    raise BackendError(f"backend={solver.requested!r}: the compiled tree "
                                       f"kernel failed to build here ({type(exc).__name__}: "
                                       f"{exc})") from exc
                chosen.failed(exc)  # warns once; numpy from now on
                solver = _Steps("numpy")
    V = np.zeros((nf, N), dtype=complex)

    def ext_force(itf: Interface) -> np.ndarray:
        out = np.zeros((nf, len(itf.joints)), dtype=complex)
        for c, k in enumerate(itf.joints):
            if system.nodes[k].force is not None:
                out[:, c] = system.nodes[k].force
        return out

    equiv: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # part -> (M_e, u) at parent itf
    folds: dict[int, list] = {}  # interface -> pairwise split records
    combined: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # interface -> (Y_c, g)
    steps: dict[int, _Step] = {}
    for p in reversed(topo.order):  # leaves first
        for j in topo.child_ifs.get(p, []):
            try:
                Yc, u, rec, rcj = _combine([equiv.pop(c) for c in itfs[j].children], solver)
            except np.linalg.LinAlgError:
                names = ", ".join(repr(system.parts[c].name) for c in itfs[j].children)
                raise np.linalg.LinAlgError(
                    f"the subtrees of {names} joined to {system.parts[p].name!r}: the sum of "
                    "their equivalent mobilities is exactly singular at some frequency") from None
            np.minimum(rc, rcj, out=rc)
            folds[j] = rec
            combined[j] = (Yc, matvec(Yc, ext_force(itfs[j])) + u)
        try:
            step, rcp = _condense(system, p, topo, combined, v0, F, solver)
        except np.linalg.LinAlgError:
            raise np.linalg.LinAlgError(
                f"part {system.parts[p].name!r}: its condensation is exactly singular at some "
                "frequency (no equivalent mobility at its attachment: a series element with a "
                "free far side, say)") from None
        np.minimum(rc, rcp, out=rc)
        steps[p] = step
        if p in topo.parent_if:
            equiv[p] = (step.Me, step.u)

    # forward sweep: forces from the roots down
    for p in topo.order:
        st = steps[p]
        off = system.offsets[p]
        fi = F[:, [off + a for a in st.i]]
        fL = _loaded_forces(st, fi, system.parts[p], F, off)
        F[:, [off + a for a in st.L]] = fL
        for j in topo.child_ifs.get(p, []):
            itf = itfs[j]
            f_here = F[:, [off + a for a in itf.local[p]]]
            _split(ext_force(itf) - f_here, folds[j], itf, system, F)
    # velocities from each part's own equation
    for p in topo.order:
        _velocities(system, p, steps[p], F, V, v0)
    return F, V, rc, None, solver.backend


def _plan(system, topo: Topology, v0: dict):
    """The tree as flat index arrays for :func:`._numba_small.tree_batch` (see there), or
    None where a block is larger than the compiled solve takes: the index arrays derived
    once per topology, the external forces and prescribed velocities read each time."""
    if "kernel" not in topo.plans:
        topo.plans["kernel"] = _plan_indices(system, topo, v0)
    plan = topo.plans["kernel"]
    if plan is None:
        return None
    nf = system.omega.size
    ext_cols = [system.nodes[k].force for k in plan["ext_nodes"]]
    EXT = np.ascontiguousarray(np.array(
        [np.zeros(nf, complex) if f is None else f for f in ext_cols],
        dtype=np.complex128).reshape(-1, nf).T)
    V0 = np.ascontiguousarray(np.array([v0[g] for g in plan["v0_dofs"]],  # (nf,) spectra
                                       dtype=complex).reshape(-1, nf).T)
    return {k: v for k, v in plan.items() if k not in ("ext_nodes", "v0_dofs")} | dict(
        EXT=EXT, V0=V0)


def _plan_indices(system, topo: Topology, v0: dict):
    """:func:`_plan` but for its values: ``ext_nodes``, the nodes whose forces are the
    columns of ``EXT``, and ``v0_dofs``, the DOFs whose velocities are those of ``V0``."""
    n = len(system.parts)
    itfs = topo.interfaces
    i64 = np.int64
    ptr = {k: [0] for k in ("i", "L", "e", "b")}
    idx: dict[str, list[int]] = {k: [] for k in ("i", "L", "e", "bif", "bstart")}
    npres = np.zeros(n, i64)
    sMe, su, sX = (np.zeros(n, i64) for _ in range(3))
    size, rmax = 0, 1
    for p in range(n):
        i, L, e, blocks, prescribed = _partition(system, p, topo, v0)
        if max(len(i), len(L)) > NUMBA_MAX_R:
            return None
        rmax = max(rmax, len(i), len(L))
        for key, vals in (("i", i), ("L", L), ("e", e)):
            idx[key].extend(vals)
            ptr[key].append(len(idx[key]))
        for j, s0 in blocks:
            idx["bif"].append(j)
            idx["bstart"].append(s0)
        ptr["b"].append(len(idx["bif"]))
        npres[p] = len(prescribed)
    m = len(itfs)
    rif, sYc, sg, srec, extoff, hasext, plp = (np.zeros(m, i64) for _ in range(7))
    cptr: list[int] = [0]
    cidx: list[int] = []
    clp: list[int] = []
    clocal: list[int] = []
    plocal: list[int] = []
    ext_nodes: list[int] = []
    for j, itf in enumerate(itfs):
        r = len(itf.joints)
        if r > NUMBA_MAX_R:
            return None
        rmax = max(rmax, r)
        rif[j] = r
        for c in itf.children:
            cidx.append(c)
            clp.append(len(clocal))
            clocal.extend(itf.local[c])
        cptr.append(len(cidx))
        plp[j] = len(plocal)
        plocal.extend(itf.local[itf.parent])
        if any(system.nodes[k].force is not None for k in itf.joints):
            hasext[j], extoff[j] = 1, len(ext_nodes)
            ext_nodes.extend(itf.joints)
    # scratch offsets.  What the forward sweep reads again (each part's X, each
    # interface's fold records) has its own place, in the order the backward sweep writes
    # it (post-order, each interface's folds just before its parent's step), so that both
    # sweeps stream through it.  What lives only until the parent's step (a part's M_e
    # and u, an interface's Y_c and g) is reused: Y_c and g in one region every part's
    # step overwrites, M_e and u on a stack (the post-order keeps each subtree
    # contiguous, so a part's children are the stack's top when it runs, and its own
    # equivalent is written after theirs are read).  That halves the scratch (the
    # 80-part binary tree of benchmarks/bench_assembly.py: 1518 entries per lane, not
    # 2838) and kept it in cache: at 1000 parts 17 % faster, at 80 within the noise
    post = topo.order[::-1]
    for p in post:
        for j in topo.child_ifs.get(p, []):
            r = int(rif[j])
            srec[j] = size
            size += (len(itfs[j].children) - 1) * r * (r + 1)
        ni, nL = ptr["i"][p + 1] - ptr["i"][p], ptr["L"][p + 1] - ptr["L"][p]
        sX[p] = size
        size += nL * (ni + 1)
    tmp = 0
    for p in post:
        t = 0
        for j in topo.child_ifs.get(p, []):
            r = int(rif[j])
            sYc[j], sg[j] = size + t, size + t + r * r
            t += r * r + r
        tmp = max(tmp, t)
    base = size + tmp
    top = high = base
    held: list[int] = []  # parts whose equivalent is live, in stack order
    for p in post:
        kids = {c for j in topo.child_ifs.get(p, []) for c in itfs[j].children}
        while held and held[-1] in kids:
            kids.discard(held[-1])
            top = int(sMe[held.pop()])
        if kids:  # not all on top (not for a post-order): above everything, never reused
            top = high
        ni = ptr["i"][p + 1] - ptr["i"][p]
        sMe[p], su[p] = top, top + ni * ni
        if ni:
            held.append(p)
            top += ni * ni + ni
            high = max(high, top)
    size = high
    v0c = np.full(system.n_dofs, -1, i64)
    v0_dofs = list(v0)
    v0c[v0_dofs] = np.arange(len(v0_dofs))
    probes = np.zeros((rmax + 1, rmax), dtype=complex)
    for r in range(1, rmax + 1):
        probes[r, :r] = _probe(r)[:, 0]
    arr = lambda x: np.asarray(x, dtype=i64)  # noqa: E731
    return dict(
        post=arr(topo.order[::-1]), moff=arr(system.offsets[:n]),
        iptr=arr(ptr["i"]), iidx=arr(idx["i"]), Lptr=arr(ptr["L"]), Lidx=arr(idx["L"]),
        eptr=arr(ptr["e"]), eidx=arr(idx["e"]), npres=npres, bptr=arr(ptr["b"]),
        bif=arr(idx["bif"]), bstart=arr(idx["bstart"]), rif=rif, cptr=arr(cptr),
        cidx=arr(cidx), clp=arr(clp), clocal=arr(clocal), plp=plp, plocal=arr(plocal),
        extoff=extoff, hasext=hasext, ext_nodes=ext_nodes, v0c=v0c, v0_dofs=v0_dofs,
        sMe=sMe, su=su, sX=sX, sYc=sYc, sg=sg, srec=srec, stotal=size, probes=probes,
        rmax=rmax,
    )


def _ranges(chain, nf: int, plan: dict, lanes: int | None = None) -> list[tuple[int, int]]:
    """Frequency ranges for ``OPTIONS["workers"]`` threads (``chain.split``, the chain
    kernel's, on blocks of the tree kernel's ``lanes``, None: numba's
    :data:`._numba_small.TREE_LANES`, and no fewer frequencies per thread than the
    chain's), fewer where each thread's lane scratch (``stotal`` complex entries per
    lane) would exceed ``OPTIONS["memory_budget"]``."""
    if lanes is None:
        from ._numba_small import TREE_LANES  # numba: imported once the kernel ran

        lanes = TREE_LANES
    opt = OPTIONS.snapshot()
    scratch = 16.0 * lanes * max(int(plan["stotal"]), 1)
    workers = max(1, min(opt.workers, int(opt.memory_budget // scratch)))
    return chain.split(nf, workers, max(1, -(-chain.MIN_BLOCKS * chain.LANES // lanes)),
                       lanes)


def _solve_compiled(chosen, system, topo: Topology, plan: dict, F: np.ndarray):
    """The whole recursion in ``chosen``'s compiled kernel (all parts mobilities)."""
    small, chain = chosen.small(), chosen.chain()
    assert small is not None and chain is not None  # chosen: the kernels import
    tree_batch, table = small.tree_batch, small.table
    chosen.announce(small)

    # read through an address table, as the chain kernel's (not a numba typed List: its
    # methods compile in every process, ~0.3 s of a warm start); alive until it returns
    mats: list[np.ndarray] = []
    slot: dict[int, int] = {}
    midx = np.empty(len(system.parts), np.int64)
    for p, sub in enumerate(system.parts):  # repeated parts share one array
        if id(sub.matrix) not in slot:
            slot[id(sub.matrix)] = len(mats)
            mats.append(np.ascontiguousarray(sub.matrix, dtype=np.complex128))
        midx[p] = slot[id(sub.matrix)]
    nf = F.shape[0]
    V = np.empty_like(F)
    rc = np.ones(nf)
    own = np.zeros((nf, len(system.parts)))
    # the first call compiles (or loads) the kernel: on this thread alone
    ranges = (_ranges(chain, nf, plan, small.TREE_LANES)
              if getattr(tree_batch, "signatures", None) else [(0, nf)])
    errs = np.full((len(ranges), 2), -1, np.int64)
    # disjoint ranges of whole lane blocks on threads (the kernel releases the GIL):
    # every frequency is solved in the same lane as serially, so bit for bit the same
    run_all = chain.run_all
    calls = []
    whole = table(mats)
    step = np.array([m.strides[0] for m in mats], np.int64)
    for i, (lo, hi) in enumerate(ranges):
        part = whole.copy()  # the table of [m[lo:hi] for m in mats], from whole's
        part[:, 0] += lo * step  # addresses (each table() reads one via ctypes, ~2 us)
        part[:, 1] = hi - lo
        kw = dict(plan, EXT=plan["EXT"][lo:hi], V0=plan["V0"][lo:hi])
        calls.append(((part, midx), dict(kw, F=F[lo:hi], V=V[lo:hi], rc=rc[lo:hi],
                                         absorbed=own[lo:hi], err=errs[i])))
    run_all(tree_batch, calls)
    bad = errs[errs[:, 0] >= 0]
    err = bad[0] if bad.size else errs[0]  # the first range's error: a serial run's
    if err[0] == 1:
        itf = topo.interfaces[int(err[1])]
        names = ", ".join(repr(system.parts[c].name) for c in itf.children)
        raise np.linalg.LinAlgError(
            f"the subtrees of {names} joined to {system.parts[itf.parent].name!r}: the sum of "
            "their equivalent mobilities is exactly singular at some frequency")
    if err[0] == 2:
        raise np.linalg.LinAlgError(
            f"part {system.parts[int(err[1])].name!r}: its condensation is exactly singular at "
            "some frequency (no equivalent mobility at its attachment: a series element with "
            "a free far side, say)")
    return F, V, rc, own


def _combine(items: list[tuple[np.ndarray, np.ndarray]], steps: _Steps):
    """Subtrees in parallel at one interface: pairwise ``Y_b (Y_a + Y_b)^-1 Y_a``."""
    Ya, ua = items[0]
    nf = Ya.shape[0]
    rc = np.ones(nf)
    records = []
    for Yb, ub in items[1:]:
        S = Ya + Yb
        B = np.concatenate([Ya, (ua - ub)[..., None]], axis=2)
        X, P, rck = steps.schur(np.ascontiguousarray(S), B, Yb, fro(Yb))
        np.minimum(rc, rck, out=rc)
        records.append(X)  # f_b = X[..., :r] f + X[..., r]
        r = Ya.shape[1]
        Ya, ua = P[:, :, :r], P[:, :, r] + ub
    return Ya, ua, records, rc


def _split(total: np.ndarray, records: list, itf: Interface, system, F: np.ndarray) -> None:
    """Distribute the total force into an interface's children (the fold undone)."""
    kids = itf.children
    f = total
    for k in range(len(kids) - 1, 0, -1):
        X = records[k - 1]
        r = X.shape[1]
        fk = matvec(X[:, :, :r], f) + X[:, :, r]
        _scatter(F, system, kids[k], itf.local[kids[k]], fk)
        f = f - fk
    _scatter(F, system, kids[0], itf.local[kids[0]], f)


def _scatter(F, system, p: int, local: list[int], values: np.ndarray) -> None:
    off = system.offsets[p]
    F[:, [off + a for a in local]] = values


def _partition(system, p: int, topo: Topology, v0: dict):
    """Local DOFs of part p: parent-interface ``i``, loaded ``L`` (+ their blocks), ``e``."""
    sub = system.parts[p]
    off = system.offsets[p]
    itfs = topo.interfaces
    i = itfs[topo.parent_if[p]].local[p] if p in topo.parent_if else []
    L: list[int] = []
    blocks: list[tuple[int, int]] = []  # (child interface, start in L)
    for j in topo.child_ifs.get(p, []):
        blocks.append((j, len(L)))
        L.extend(itfs[j].local[p])
    prescribed = [a for a in range(sub.n_terminals) if off + a in v0]
    L.extend(prescribed)
    used = set(i) | set(L)
    e = [a for a in range(sub.n_terminals) if a not in used]
    return i, L, e, blocks, prescribed


def _load(nf, L, blocks, prescribed, combined, v0, off):
    """``Y_c`` (block diagonal over child interfaces, 0 at prescribed DOFs) and ``g``."""
    nL = len(L)
    Yc = np.zeros((nf, nL, nL), dtype=complex)
    g = np.zeros((nf, nL), dtype=complex)
    for j, s in blocks:
        Y, gj = combined[j]
        r = Y.shape[1]
        Yc[:, s : s + r, s : s + r] = Y
        g[:, s : s + r] = gj
    s0 = nL - len(prescribed)
    for c, a in enumerate(prescribed):
        g[:, s0 + c] = v0[off + a]
    return Yc, g


def _condense(system, p: int, topo: Topology, combined, v0, F, steps: _Steps):
    sub = system.parts[p]
    nf = system.omega.size
    off = system.offsets[p]
    i, L, e, blocks, prescribed = _partition(system, p, topo, v0)
    Yc, g = _load(nf, L, blocks, prescribed, combined, v0, off)
    Fe = F[:, [off + a for a in e]]
    if sub.form == "series":
        return _series_step(sub, i, L, e, Yc, g, Fe, steps)
    if sub.form == "impedance":
        return _impedance_step(sub.matrix, i, L, e, Yc, g, Fe, steps)
    return _mobility_step(sub.matrix, i, L, e, Yc, g, Fe, steps)


def _index(idx: list[int]):
    """A slice where ``idx`` is a contiguous ascending range (a view, no copy), else idx."""
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.asarray(idx, dtype=int)


def _block(Y: np.ndarray, rows: list[int], cols: list[int]) -> np.ndarray:
    """``Y[:, rows][:, :, cols]`` with one gather at most (views for ranges)."""
    r, c = _index(rows), _index(cols)
    if isinstance(r, slice) and isinstance(c, slice):
        return Y[:, r, c]
    if isinstance(r, slice):
        return Y[:, r][:, :, c]
    if isinstance(c, slice):
        return Y[:, :, c][:, r]
    return Y[:, r[:, None], c[None, :]]


def _mobility_step(Y, i, L, e, Yc, g, Fe, steps: _Steps):
    nf = Y.shape[0]
    ni = len(i)
    st = _Step("mobility", i, L, e)
    rhs0 = g - matvec(_block(Y, L, e), Fe) if e else g
    Yie_F = matvec(_block(Y, i, e), Fe) if (e and i) else np.zeros((nf, ni), complex)
    if not L:
        st.X = np.zeros((nf, 0, ni + 1), dtype=complex)
        st.Me, st.u = np.ascontiguousarray(_block(Y, i, i)), Yie_F
        return st, np.ones(nf)
    # the chain's EMM step with m22 -> Y_LL and M_e -> Y_c (the root's i is empty: its
    # Y_LL + Y_c, which cancels near a resonance of the whole system, is rated the same)
    b = StepBlocks("mobility", "", m11=_block(Y, i, i), m12=_block(Y, i, L),
                   m21=_block(Y, L, i), m22=_block(Y, L, L))
    res = condense(b, Yc, rhs0[..., None], solve=steps.schur)
    st.X = res.matrix  # A^-1 [Y_Li | rhs0]
    st.Me = res.equivalent_mobility
    st.u = res.tail[:, :, 0] + Yie_F
    return st, res.rcond


def _impedance_step(Z, i, L, e, Yc, g, Fe, steps: _Steps):
    """``f = Z v`` with ``v_L = -Y_c f_L + g``: one square solve for all local velocities.

    Rows ``i``: ``Z_i. v = f_i``; rows ``e``: ``Z_e. v = F_e``; rows ``L``:
    ``v_L + Y_c Z_L. v = g``.  Works for a singular ``Z`` (a spring) once it is loaded.
    """
    nf, n, _ = Z.shape
    ni = len(i)
    st = _Step("impedance", i, L, e)
    K = np.empty((nf, n, n), dtype=complex)
    K[:, : ni + len(e)] = Z[:, [*i, *e]]
    if L:
        K[:, ni + len(e) :] = np.matmul(Yc, Z[:, L])
        K[:, ni + len(e) :, L] += np.eye(len(L))
    R = np.zeros((nf, n, ni + 1), dtype=complex)
    R[:, :ni, :ni] = np.eye(ni)
    if e:
        R[:, ni : ni + len(e), ni] = Fe
    R[:, ni + len(e) :, ni] = g
    W, rck = steps.solve(K, R)
    st.X = W  # local velocities v = W[:, :, :ni] f_i + W[:, :, ni], rows in DOF order
    if ni:
        st.Me = W[:, i][:, :, :ni]
        st.u = W[:, i][:, :, ni]
    return st, rck


def _series_step(sub, i, L, e, Yc, g, Fe, steps: _Steps):
    """A series element, any of its DOFs on the parent interface, loaded or forced.

    Unknowns ``x = [f_in (r), v (2r)]``; the force at DOF ``a`` is ``s_a f_in[a mod r]``
    (``s_a = -1`` on the second side).  Rows: ``v_in - v_out - C f_in = 0``; ``f_a = f_i``
    on the parent interface; ``f_a = F_a`` where forced; ``v_L + Y_c f_L = g`` where
    loaded.  Singular where the element cannot carry a force (a free far side): the
    caller then falls back to the direct solve.
    """
    nf = Yc.shape[0]
    r = sub.n_in
    ni = len(i)
    C = sub.compliance()

    def force_row(a: int) -> np.ndarray:
        row = np.zeros(3 * r)
        row[a % r] = 1.0 if a < r else -1.0
        return row

    K = np.zeros((nf, 3 * r, 3 * r), dtype=complex)
    K[:, :r, r : 2 * r] = np.eye(r)
    K[:, :r, 2 * r :] = -np.eye(r)
    K[:, :r, :r] = -C
    rows = [force_row(a) for a in (*i, *e)]
    if rows:
        K[:, r : r + len(rows)] = np.array(rows)
    s0 = r + len(rows)
    if L:
        SL = np.array([force_row(a)[:r] for a in L])  # f_L = SL f_in
        K[:, s0:, :r] = np.matmul(Yc, SL)
        for m, a in enumerate(L):
            K[:, s0 + m, r + a] += 1.0
    R = np.zeros((nf, 3 * r, ni + 1), dtype=complex)
    R[:, r : r + ni, :ni] = np.eye(ni)
    if e:
        R[:, r + ni : s0, ni] = Fe
    R[:, s0:, ni] = g
    W, rck = steps.solve(K, R)
    st = _Step("series", i, L, e)
    st.X = W
    if ni:
        rows_i = [r + a for a in i]
        st.Me = W[:, rows_i][:, :, :ni]
        st.u = W[:, rows_i][:, :, ni]
    return st, rck


def _loaded_forces(st: _Step, fi: np.ndarray, sub, F, off) -> np.ndarray:
    """Forces on a part's loaded DOFs once its parent-interface force is known."""
    ni = len(st.i)
    X = st.X
    if X is None:  # every step sets it (_mobility_step, _impedance_step, _series_step)
        raise AssertionError(f"a {st.kind} step without its solve")
    if st.kind == "mobility":
        x = X[:, :, ni]
        return x - matvec(X[:, :, :ni], fi) if ni else x
    x = X[:, :, ni] + (matvec(X[:, :, :ni], fi) if ni else 0.0)
    if st.kind == "series":
        r = sub.n_in
        st.v = x[:, r:]
        sign = np.array([1.0 if a < r else -1.0 for a in st.L])
        return x[:, [a % r for a in st.L]] * sign
    st.v = x
    return matvec(sub.matrix[:, st.L], st.v)


def _velocities(system, p, st: _Step, F, V, v0) -> None:
    sub = system.parts[p]
    off = system.offsets[p]
    n = sub.n_terminals
    idx = slice(off, off + n)
    if st.kind == "mobility":
        V[:, idx] = matvec(sub.matrix, F[:, idx])
    else:
        V[:, idx] = st.v
    for a in range(n):
        if off + a in v0:
            V[:, off + a] = v0[off + a]
