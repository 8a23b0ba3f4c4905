"""The backward velocity sweep shared by the EMM recursions (both array layouts)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["velocity_sweep"]


def velocity_sweep(blocks: list, forces: list, w, end_kind: str, matvec: Callable,
                   velocity: Callable) -> list:
    """``V_1 .. V_(n+1)`` from the interface forces, last interface first.

    Parameters
    ----------
    blocks : list
        Per substructure ``("series", C)`` or ``("mobility", m11, m12, m21, m22, ...)``.
    forces : list
        ``F_1 .. F_(n+1)``.
    w : numpy.ndarray
        The prescribed end vector (velocity or force).
    end_kind : {"velocity", "force"}
        What ``w`` is.
    matvec, velocity : callable
        The layout's matrix-vector product, and its guarded ``V_k`` of a mobility
        substructure ``velocity(block, previous_block_or_None, forces, k)``.

    Returns
    -------
    list
        ``V_k`` for k = 1..n+1, in the layout of ``forces``.
    """
    n = len(blocks)
    velocities: list = [None] * (n + 1)
    if end_kind == "velocity":
        velocities[n] = w
    else:
        m21, m22 = blocks[n - 1][3:5]
        velocities[n] = matvec(m21, forces[n - 1]) - matvec(m22, w)
    for k in range(n - 1, -1, -1):
        b = blocks[k]
        if b[0] == "series":
            velocities[k] = velocities[k + 1] + matvec(b[1], forces[k])
        else:
            velocities[k] = velocity(b, blocks[k - 1] if k else None, forces, k)
    return velocities
