"""Design sweeps: many variants of one chain or assembly, solved in frequency-batched form.

Variants of a design (a stiffer raft, softer mounts, ...) usually share the chain's
topology: the same interface sizes and substructure forms.  Rather than solving them one
by one, :func:`sweep` stacks a batch of variants along the frequency axis, so a batch of
``b`` variants on ``nf`` frequencies is *one* progressive solve on ``b * nf``
"frequencies" (the recursions never couple frequencies).  Batches run one after another
with a tqdm progress bar, or, given a ``dask.distributed.Client``, as tasks on its
cluster (``pip install vibropower[dask]``); every task is a batch of variants times a
chunk of frequencies, so a study with few variants but a huge sweep spreads too.

A ``build`` that returns an :class:`~vibropower.Assembly` (any topology, its own loads)
is batched the same way: the variants' evaluated systems are stacked along frequency
into one system and solved once (:func:`stack_systems`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.errors import InputError
from ..core.limits import count_argument
from ..core.substructure import Model, Substructure
from ..engine.assembly import solve_system
from ..systems.assembly import Assembly, Node, System
from ..systems.assembly_result import AssemblyResult
from ..systems.chain import Chain

__all__ = ["sweep", "SweepResult", "stack_chains", "stack_systems", "chain_powers"]

#: Stacked frequencies per task when ``batch_size`` is not given.
BATCH_FREQUENCIES = 16384


@dataclass(frozen=True)
class SweepResult:
    """Interface powers of every variant.

    Attributes
    ----------
    omega : numpy.ndarray
        ``(nf,)`` rad/s.
    powers : numpy.ndarray
        Chains: ``(n_variants, nf, n + 1)`` W; ``powers[v, :, k - 1]`` is ``P_k`` of
        variant v.  Assemblies: ``(n_variants, nf, 1 + n_parts)`` W, the input power
        (all sources) then the net power into each part in :attr:`names` order.
    values : list or None
        ``reduce(result)`` of every variant when a ``reduce`` function was given.
    names : tuple of str or None
        An assembly sweep's part names (None for a chain sweep).
    """

    omega: np.ndarray
    powers: np.ndarray
    values: list | None = None
    names: tuple[str, ...] | None = None

    @property
    def input_power(self) -> np.ndarray:
        """Power the sources deliver in every variant (a chain's ``P_1``), ``(n_variants, nf)``."""
        return self.powers[:, :, 0]

    def power_into(self, name: str) -> np.ndarray:
        """Net power into a part of an assembly sweep, ``(n_variants, nf)`` W.

        Parameters
        ----------
        name : str
            Part name.
        """
        if self.names is None:
            raise InputError("power_into: a chain sweep is by interface; use "
                             "transmitted_power(k)")
        if name not in self.names:
            raise InputError(f"power_into: no part named {name!r} ({', '.join(self.names)})")
        return self.powers[:, :, 1 + self.names.index(name)]

    def transmitted_power(self, k: int | None = None) -> np.ndarray:
        """``P_k`` (default: the last interface with DOFs), ``(n_variants, nf)``.

        Parameters
        ----------
        k : int, optional
            Interface, 1-based.
        """
        if k is None:
            nonzero = np.nonzero(np.any(self.powers != 0, axis=(0, 1)))[0]
            k = int(nonzero[-1]) + 1 if nonzero.size else self.powers.shape[2]
        return self.powers[:, :, k - 1]


def _evaluate(parts: Sequence, omega: np.ndarray) -> list[Substructure]:
    out = []
    for p in parts:
        if isinstance(p, Substructure):
            out.append(p)
        elif isinstance(p, Model):
            out.append(p.substructure(omega))
        else:
            raise InputError(f"build returned a {type(p).__name__}, not a Substructure/model")
    return out


def stack_chains(chains: Sequence[Sequence[Substructure]]) -> Chain:
    """One chain on the concatenated frequency axes of chains of identical topology.

    Parameters
    ----------
    chains : sequence of sequences of Substructure
        The chains, each on its own frequency grid, with the same topology.

    Raises
    ------
    InputError
        If the chains differ in length, interface sizes or substructure forms.
    """
    first = chains[0]
    sig = [(s.form, s.n_in, s.n_out) for s in first]
    for c in chains[1:]:
        if [(s.form, s.n_in, s.n_out) for s in c] != sig:
            raise InputError("variants differ in topology or forms: they cannot be stacked")
    omega = np.concatenate([c[0].omega for c in chains])
    subs = []
    for k, s in enumerate(first):
        mats = np.concatenate([c[k].matrix for c in chains], axis=0)
        subs.append(Substructure(omega, s.form, mats, s.n_in, s.n_out, s.name))
    return Chain(subs)


def _signature(system: System) -> tuple:
    return (tuple((p.name, p.form, p.n_in, p.n_out, p.dofs) for p in system.parts),
            tuple((n.dofs, n.force is None, n.velocity is None) for n in system.nodes))


def stack_systems(systems: Sequence[System]) -> System:
    """One system on the concatenated frequency axes of systems of identical topology.

    Parameters
    ----------
    systems : sequence of vibropower.systems.assembly.System
        Evaluated assemblies (:meth:`vibropower.Assembly.system`) with the same parts,
        DOFs, joints and kinds of load; the matrices and load values may differ.

    Raises
    ------
    InputError
        If the systems differ in topology, forms or loads.
    """
    first = systems[0]
    sig = _signature(first)
    for k, other in enumerate(systems[1:], start=2):
        if _signature(other) != sig:
            raise InputError(f"variant {k} differs from variant 1 in its parts, DOFs, joints "
                             "or kinds of load: assemblies must share a topology to be stacked")
    omega = np.concatenate([s.omega for s in systems])

    def cat(values):
        return None if values[0] is None else np.concatenate(values)

    parts = tuple(
        Substructure(omega, p.form, np.concatenate([s.parts[i].matrix for s in systems]),
                     p.n_in, p.n_out, p.name, dofs=p.dofs)
        for i, p in enumerate(first.parts))
    nodes = tuple(Node(n.dofs, cat([s.nodes[i].force for s in systems]),
                       cat([s.nodes[i].velocity for s in systems]))
                  for i, n in enumerate(first.nodes))
    return System(omega, parts, first.offsets, nodes, first.node_of, first.owner)


def _assembly_task(models, omega, boundary, method, reduce):
    """Assembly variants on a chunk of frequencies: one stacked solve -> (powers, values)."""
    if boundary:
        raise InputError(f"sweep: an assembly carries its own loads; give no "
                         f"{', '.join(sorted(boundary))}")
    if not isinstance(method, str) or method not in ("auto", "progressive", "direct"):
        raise InputError(f"sweep: method must be auto, progressive or direct for assemblies, "
                         f"got {method!r}")
    systems = []
    for k, asm in enumerate(models, start=1):
        if not isinstance(asm, Assembly):
            raise InputError(f"build returned a {type(asm).__name__} for one variant and an "
                             "Assembly for another")
        full = asm.system()
        i0 = int(np.searchsorted(full.omega, omega[0])) if omega.size else 0
        sl = slice(i0, i0 + omega.size)
        if not np.array_equal(full.omega[sl], omega):
            raise InputError(f"sweep: variant {k}'s assembly is on another frequency grid "
                             f"({full.omega.size} points) than the sweep's omega")
        systems.append(full.frequency_slice(sl))
    stacked = stack_systems(systems)
    res = solve_system(stacked, method, check=True, backend="auto")
    nf, b = omega.size, len(models)
    table = np.concatenate([res.input_power()[:, None], res.part_powers()], axis=1)
    values = None
    if reduce is not None:
        values = []
        for i in range(b):
            sl = slice(i * nf, (i + 1) * nf)
            values.append(reduce(AssemblyResult(
                stacked.frequency_slice(sl), res.forces[sl], res.velocities[sl], res.method,
                None if res.rcond is None else res.rcond[sl], res.notes)))
    return table.reshape(b, nf, -1), values


def _solve_task(build, variants, omega, boundary, method, reduce):
    """One task: a batch of variants on a chunk of frequencies -> (powers, values)."""
    models = [build(v) for v in variants]
    if any(isinstance(m, Assembly) for m in models):
        return _assembly_task(models, omega, boundary, method, reduce)
    chains = [_evaluate(m, omega) for m in models]
    stacked = stack_chains(chains)
    nf = omega.size
    bc = {}
    for key, value in boundary.items():
        v = np.asarray(value)
        # (nf, r) boundary arrays follow the frequency chunk; vectors broadcast.
        bc[key] = np.concatenate([v] * len(variants)) if v.ndim == 2 else value
    res = stacked.solve(method=method, **bc)
    powers = res.interface_powers().reshape(len(variants), nf, -1)
    values = None
    if reduce is not None:
        values = []
        for i in range(len(variants)):
            sl = slice(i * nf, (i + 1) * nf)
            one = Chain([Substructure(omega, s.form, s.matrix[sl], s.n_in, s.n_out, s.name)
                         for s in stacked.substructures])
            values.append(reduce(_slice_result(res, one, sl)))
    return powers, values


def _slice_result(res, chain, sl):
    from ..systems.results import Result

    return Result(omega=chain.omega, forces=tuple(f[sl] for f in res.interface_forces),
                  velocities=tuple(v[sl] for v in res.interface_velocities), names=res.names,
                  case=res.case, method=res.method, substructures=chain.substructures,
                  matrices={"rcond": res.matrices["rcond"][sl]} if "rcond" in res.matrices
                  else {})


def sweep(
    build: Callable[[Any], Sequence[Substructure | Model]],
    variants: Sequence[Any],
    omega: np.ndarray,
    *,
    force_in=None,
    velocity_in=None,
    velocity_out=None,
    force_out=None,
    method: str = "progressive",
    batch_size: int | None = None,
    frequency_chunk: int | None = None,
    progress: bool | None = None,
    client=None,
    reduce: Callable | None = None,
) -> SweepResult:
    """Solve every design variant, batched along the frequency axis.

    Parameters
    ----------
    build : callable
        ``build(variant)`` returns the chain's substructures or models (in order) for one
        variant, models evaluated on each frequency chunk; or an
        :class:`~vibropower.Assembly` on the grid ``omega`` with its own loads (no
        boundary arguments then), the variants sharing its topology.  With a Dask client
        it must be picklable (a module-level function).
    variants : sequence
        Anything ``build`` accepts, e.g. dicts of parameters.
    omega : array_like
        Angular frequencies, rad/s, ``(nf,)``; the same for every variant.
    force_in, velocity_in, velocity_out, force_out
        Boundary values as for :meth:`vibropower.Chain.solve` (vectors, or ``(nf, r)``).
    method : str
        Solver, as :meth:`vibropower.Chain.solve` (or :meth:`vibropower.Assembly.solve`).
    batch_size : int, optional
        Variants per task (default: about ``BATCH_FREQUENCIES`` stacked frequencies).
    frequency_chunk : int, optional
        Frequencies per task (default: all of them).
    progress : bool, optional
        Show a tqdm bar; default: when there are more than 4 tasks.
    client : dask.distributed.Client, optional
        Run the tasks on this cluster instead of in this process.
    reduce : callable, optional
        ``reduce(result)`` per variant (a :class:`~vibropower.Result`, or an
        :class:`~vibropower.AssemblyResult`, on ``omega``), collected in
        ``SweepResult.values``; with frequency chunks it sees one chunk.

    Returns
    -------
    SweepResult
    """
    omega = np.asarray(omega, dtype=float)
    variants = list(variants)
    if not variants:
        raise InputError("sweep needs at least one variant")
    nf = omega.size
    frequency_chunk = count_argument(frequency_chunk, "frequency_chunk")
    batch_size = count_argument(batch_size, "batch_size")
    fchunk = nf if frequency_chunk is None else max(1, min(frequency_chunk, nf))
    if batch_size is None:
        batch_size = max(1, BATCH_FREQUENCIES // fchunk)
    boundary = {k: v for k, v in (("force_in", force_in), ("velocity_in", velocity_in),
                                  ("velocity_out", velocity_out), ("force_out", force_out))
                if v is not None}
    tasks = []  # (variant slice, frequency slice)
    for i in range(0, len(variants), batch_size):
        for j in range(0, nf, fchunk):
            tasks.append((slice(i, min(len(variants), i + batch_size)),
                          slice(j, min(nf, j + fchunk))))

    def task_args(vs, fs):
        bc = {k: (np.asarray(v)[fs] if np.ndim(v) == 2 else v) for k, v in boundary.items()}
        return build, variants[vs], omega[fs], bc, method, reduce

    names = None
    probe = build(variants[0])
    if isinstance(probe, Assembly):
        names = probe.names
        grid = probe.grid()
        if grid.shape != omega.shape or not np.array_equal(grid, omega):
            raise InputError(f"sweep: the assembly is on another frequency grid "
                             f"({grid.size} points) than the sweep's omega ({nf} points)")
    show = len(tasks) > 4 if progress is None else progress
    outputs: list = [None] * len(tasks)
    bar = _bar(len(tasks), show)
    if client is None:
        for t, (vs, fs) in enumerate(tasks):
            outputs[t] = _solve_task(*task_args(vs, fs))
            bar.update(1)
    else:
        from dask.distributed import as_completed

        futures = [client.submit(_solve_task, *task_args(vs, fs), pure=False)
                   for vs, fs in tasks]
        index = {f.key: t for t, f in enumerate(futures)}
        for fut in as_completed(futures):
            outputs[index[fut.key]] = fut.result()
            bar.update(1)
    bar.close()

    n_if = outputs[0][0].shape[2]
    powers = np.empty((len(variants), nf, n_if))
    values: list | None = [] if reduce is not None else None
    chunks_per_batch = len(range(0, nf, fchunk))
    for t, ((vs, fs), (p, vals)) in enumerate(zip(tasks, outputs, strict=True)):
        powers[vs, fs] = p
        if values is not None:
            if t % chunks_per_batch == 0:
                values.extend([[] for _ in range(vs.stop - vs.start)])
            for i, v in enumerate(vals):
                values[vs.start + i].append(v)
    if values is not None and chunks_per_batch == 1:
        values = [v[0] for v in values]
    return SweepResult(omega=omega, powers=powers, values=values, names=names)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _bar(total: int, show: bool):
    if not show:
        return _NoBar()
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is the optional "progress" extra
        return _NoBar()
    return tqdm(total=total, desc="variants", unit="task")


def chain_powers(
    chain: Chain,
    *,
    force_in=None,
    velocity_in=None,
    velocity_out=None,
    force_out=None,
    chunk_size: int | None = None,
) -> np.ndarray:
    """Interface powers of a long chain in bounded memory, ``(nf, n + 1)`` W.

    ``chain.solve(..., keep="power", check=False)``: the solve streamed frequency chunk
    by chunk (and on the compiled kernel the chain in segments), keeping only ``P_k``:
    all ``F_k, V_k`` of a 10^4-substructure chain on 10^3 frequencies would alone take
    ~2 GB.  The solver is chosen as by ``Chain.solve`` (the direct solve where no
    progressive one applies, e.g. a prescribed end force on a chain with no impedance).

    Parameters
    ----------
    chain : Chain
    force_in, velocity_in, velocity_out, force_out
        As :meth:`vibropower.Chain.solve`.
    chunk_size : int, optional
        Frequencies per chunk (default from the solvers' memory budget).
    """
    res = chain.solve(force_in=force_in, velocity_in=velocity_in, velocity_out=velocity_out,
                      force_out=force_out, keep="power", check=False, chunk_size=chunk_size)
    assert res.power_values is not None  # a keep="power" result holds them
    return res.power_values  # the caller's alone (the result is dropped): writeable, no copy
