"""Batched linear algebra over the frequency axis (leading axis of every array)."""

from __future__ import annotations

import numpy as np

__all__ = ["solve", "matvec", "eye"]


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``a x = b`` for each frequency: ``a`` (nf, n, n), ``b`` (nf, n, m)."""
    if a.shape[-1] == 0 or b.shape[-1] == 0:
        return np.zeros(a.shape[:-1] + b.shape[-1:], dtype=np.result_type(a, b))
    return np.linalg.solve(a, b)


def matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` for each frequency: ``a`` (nf, n, m), ``x`` (nf, m) -> (nf, n)."""
    return np.matmul(a, x[..., None])[..., 0]


def eye(nf: int, n: int) -> np.ndarray:
    """Identity stacked over frequency, shape (nf, n, n), complex."""
    return np.broadcast_to(np.eye(n, dtype=complex), (nf, n, n))
