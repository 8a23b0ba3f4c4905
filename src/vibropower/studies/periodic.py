"""Periodic chains: ``count`` identical cells condensed by repeated doubling.

A chain of ``count`` copies of one cell is, seen from its two ends, a single substructure.
Condensing a cell with itself gives two cells, that with itself four, and so on; the
binary digits of ``count`` say which of these powers to join.  That takes
``O(log2 count)`` condensations of ``r``-sized blocks instead of ``count`` recursion steps,
so the end quantities (input mobility, input and transmitted power, end forces and
velocities) of a million-cell chain cost about twice those of a thousand-cell one.
Interior interfaces are not computed; solve the plain chain for those.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.errors import InputError
from ..core.substructure import Substructure
from ..solvers.subsystem import combine_pair
from ..systems.chain import Chain, Method
from ..systems.results import Result

__all__ = ["repeat", "periodic_chain", "solve_periodic"]


def repeat(cell: Substructure, count: int) -> Substructure:
    """``count`` copies of ``cell`` joined end to end, as one equivalent substructure.

    Parameters
    ----------
    cell : Substructure
        One period; its number of outputs must equal its number of inputs.
    count : int
        Number of cells, >= 1.

    Returns
    -------
    Substructure
        Same inputs as the first cell and outputs as the last; named
        ``"<cell name> x <count>"``.
    """
    if int(count) != count or count < 1:
        raise InputError(f"count must be a positive integer, got {count!r}")
    if cell.n_in != cell.n_out:
        raise InputError(
            f"cell {cell.name!r} has {cell.n_in} inputs but {cell.n_out} outputs: "
            "identical cells cannot be joined"
        )
    count = total = int(count)
    power = cell  # cell joined 2^j times
    result: Substructure | None = None
    # Fixed names: the default "a+b" labels would double in length with every doubling.
    while True:
        if count & 1:
            # All parts are copies of one cell, so joining order does not matter.
            result = power if result is None else _flush(combine_pair(result, power, "part"))
        count >>= 1
        if not count:
            break
        power = _flush(combine_pair(power, power, "part"))
    assert result is not None  # count >= 1: the lowest set bit assigned it
    return result.renamed(f"{cell.name} x {total}")


def periodic_chain(
    cell: Substructure,
    count: int,
    head: Sequence[Substructure] = (),
    tail: Sequence[Substructure] = (),
) -> Chain:
    """The chain ``head + [cell x count] + tail`` with the periodic part condensed.

    Parameters
    ----------
    cell : Substructure
        One period; outputs as many as inputs.
    count : int
        Number of cells, >= 1.
    head : sequence of Substructure
        Substructures before the periodic part.
    tail : sequence of Substructure
        Substructures after it.
    """
    return Chain([*head, repeat(cell, count), *tail])


def solve_periodic(
    cell: Substructure,
    count: int,
    head: Sequence[Substructure] = (),
    tail: Sequence[Substructure] = (),
    method: Method = "auto",
    keep_matrices: bool = False,
    check: bool = True,
    **boundary,
) -> Result:
    """Solve a chain whose middle is ``count`` identical cells, for its end quantities.

    Parameters
    ----------
    cell : Substructure
        The repeated cell.
    count : int
        Number of cells.
    head, tail : sequence of Substructure
        Substructures before and after the periodic part (e.g. a source and a receiver).
    method, keep_matrices, check
        As :meth:`vibropower.Chain.solve`.
    **boundary
        ``force_in`` / ``velocity_in`` and ``velocity_out`` / ``force_out``.

    Returns
    -------
    vibropower.Result
        A result over the reduced chain: interface 1..len(head)+1 and the last
        len(tail)+1 interfaces are those of the full chain; the periodic part appears as
        one substructure.  ``result.equivalent_mobility(1)`` (with
        ``keep_matrices=True``) is the input mobility.
    """
    chain = periodic_chain(cell, count, head, tail)
    return chain.solve(method=method, keep_matrices=keep_matrices, check=check, **boundary)



#: Entries below this are set to zero after each doubling.
FLUSH = 1e-280


def _flush(sub: Substructure) -> Substructure:
    """Zero the entries that have decayed to (near) subnormal size.

    Transfer terms of a long damped chain shrink geometrically with each doubling; left
    alone they pass through subnormal floats, whose arithmetic is ~100x slower on x86,
    before underflowing to zero anyway.  Relative to the O(1) diagonal terms they are
    already far below round-off.
    """
    m = sub.matrix
    tiny = (np.abs(m.real) < FLUSH) & (np.abs(m.imag) < FLUSH)
    if np.any(tiny):
        m = np.where(tiny, 0.0, m)
        return Substructure(sub.omega, sub.form, m, sub.n_in, sub.n_out, sub.name)
    return sub
