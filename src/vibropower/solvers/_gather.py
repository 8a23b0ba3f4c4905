"""Assemble per-chunk results of a progressive solver into whole-sweep arrays."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from .terms import KernelTerms

__all__ = ["gather"]


def gather(
    chunks: Iterable[tuple[slice, list, list, dict]],
    nf: int,
    sizes: list[int],
    keep: bool,
    want_rc: bool,
    keys: tuple[str, str],
    names: tuple[str, str],
) -> tuple[list, list, dict]:
    """Stack ``(slice, forces, velocities, extra)`` chunks over the frequency axis.

    Parameters
    ----------
    chunks : iterable
        As yielded by :func:`~vibropower.solvers.emm.emm_chunks` (or the EIM one).
    nf : int
        Number of frequencies in the whole sweep.
    sizes : list of int
        Interface sizes ``r_1 .. r_(n+1)``.
    keep, want_rc : bool
        Whether the chunks carry equivalent matrices, and an ``"rcond"`` array.
    keys : (str, str)
        Names of the kept matrices in ``extra`` (``("Me", "N")`` or ``("Ze", "T")``).
    names : (str, str)
        Their names in the returned ``matrices`` dict.

    Returns
    -------
    forces, velocities : list of numpy.ndarray
        Each ``(nf, r_k)``.
    matrices : dict
        The kept matrices (lists indexed by interface) and ``"rcond"`` ``(nf,)``.
    """
    n_if = len(sizes)
    forces: list = [None] * n_if
    velocities: list = [None] * n_if
    rc_all = np.ones(nf) if want_rc else None
    kept: tuple[list, list] = ([None] * n_if, [None] * n_if)
    own: list = []  # the kernel's audit terms, (n, chunk) pairs
    backend = "numpy"
    for sl, F, V, extra in chunks:
        backend = extra.get("backend", backend)
        if "own" in extra:
            own.append(extra["own"])
        if sl.start == 0 and sl.stop == nf:  # one chunk: keep its arrays, no copies
            forces, velocities = list(F), list(V)
        else:
            for k in range(n_if):
                if forces[k] is None:
                    forces[k] = np.empty((nf, sizes[k]), dtype=complex)
                    velocities[k] = np.empty((nf, sizes[k]), dtype=complex)
                forces[k][sl] = F[k]
                velocities[k][sl] = V[k]
        if rc_all is not None:
            rc_all[sl] = extra["rcond"]
        if keep:
            for k, pair in enumerate(zip(extra[keys[0]], extra[keys[1]], strict=True)):
                if pair[0] is None:
                    continue
                for store, mat in zip(kept, pair, strict=True):
                    if store[k] is None:
                        store[k] = np.empty((nf, *mat.shape[1:]), dtype=complex)
                    store[k][sl] = mat
    matrices: dict = {}
    if keep:
        matrices = {names[0]: kept[0], names[1]: kept[1]}
    if want_rc:
        matrices["rcond"] = rc_all
    matrices["backend"] = backend
    if own and sum(o[0].shape[1] for o in own) == nf:  # every chunk on the kernel
        matrices["own"] = own[0] if len(own) == 1 else KernelTerms(*(
            np.concatenate([o[i] for o in own], axis=1) for i in range(len(own[0]))))
    return forces, velocities, matrices


#: Bytes of interface forces and velocities per frequency chunk of a ``keep="power"``
#: solve (the chunk's F and V live only until its powers and audit are taken).
POWER_CHUNK_BYTES = 32e6

#: Bytes of a ``keep="power"`` chunk's audit terms and findings (about 14 arrays of one
#: float per substructure and frequency: the kernel's terms, the norms, the audit's
#: arrays), bounding the chunk too: at n = 10^4 a chunk of 32 frequencies held 31 MB of
#: them, 16 frequencies 16 MB (peak RSS 320 against 300 MB, issue 21, item 21).
POWER_AUDIT_BYTES = 16e6
AUDIT_BYTES_PER_PART = 112.0


def power_chunk(sizes: list[int], chunk_size: int | None, opt) -> int | None:
    """The chunk of a ``keep="power"`` solve on the kernel whose audit holds the chunk's
    F and V (or their norms, ``emm.segment_chunks``): the caller's or the settings', else
    :data:`POWER_CHUNK_BYTES` of outputs, in whole 16-frequency blocks, at least one per
    worker (``opt.workers``: each runs one block of a segment, ``emm.segment_chunks``)
    as far as ``opt.memory_budget`` holds their outputs, and at most
    :data:`POWER_AUDIT_BYTES` of audit terms (at least one block)."""
    if chunk_size is not None or opt.chunk_size is not None:
        return chunk_size if chunk_size is not None else opt.chunk_size
    per = 32.0 * max(sum(sizes), 1)
    blocks = max(1, min(int(opt.workers), int(opt.memory_budget // (16 * per))))
    audit = int(POWER_AUDIT_BYTES // (AUDIT_BYTES_PER_PART * max(len(sizes) - 1, 1)))
    return max(16, min(max(16 * blocks, int(POWER_CHUNK_BYTES // per) // 16 * 16),
                       audit // 16 * 16))


def stacked_blocks(xs) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(base, starts, widths)`` if the ``(nf, r_k)`` arrays ``xs`` are the consecutive
    column blocks of one contiguous ``(nf, sum r_k)`` array (as the compiled kernel
    returns them), else None."""
    base = xs[0].base if xs[0].shape[1] else xs[-1].base
    if (not isinstance(base, np.ndarray) or base.ndim != 2 or base.dtype != complex
            or not base.flags.c_contiguous or base.shape[0] != xs[0].shape[0]):
        return None
    addr = base.__array_interface__["data"][0]
    starts, widths = [], []
    col = 0
    for x in xs:
        if x.shape[0] != base.shape[0]:
            return None
        # a block of no columns (a free end) holds nothing to check
        if x.shape[1] and (x.base is not base or x.strides != base.strides
                           or x.__array_interface__["data"][0] != addr + col * base.itemsize):
            return None
        starts.append(col)
        widths.append(x.shape[1])
        col += x.shape[1]
    if col != base.shape[1]:
        return None
    return base, np.array(starts), np.array(widths)


def segment_sums(a: np.ndarray, starts: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Row sums of ``a``'s column segments, shape ``(len(starts), nf)``; 0 for empty ones."""
    out = np.zeros((starts.size, a.shape[0]))
    nz = widths > 0
    if np.any(nz):
        # reduceat gives an empty segment its first element, not 0: skip those
        out[nz] = np.add.reduceat(a, starts[nz], axis=1).T
    return out
