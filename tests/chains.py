"""Random passive chains for the solver tests (importable by several test modules)."""

from __future__ import annotations

import numpy as np

import vibropower as vp


def spd(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """A random symmetric positive definite matrix with eigenvalues about ``scale``."""
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.5 * np.eye(n))


def passive_impedance(rng, omega, n, mass=1.0, stiff=1e4, damp=20.0) -> np.ndarray:
    """``Z = j w M + C + K / (j w)`` with SPD M, C, K: passive, invertible, reciprocal."""
    M, C, K = spd(rng, n, mass), spd(rng, n, damp), spd(rng, n, stiff)
    w = omega[:, None, None]
    return 1j * w * M + C + K / (1j * w)


def random_substructure(rng, omega, n_in, n_out, kind, name) -> vp.Substructure:
    """A passive substructure given as ``kind``: "mobility", "impedance" or "series"."""
    if kind == "series":
        K = spd(rng, n_in, 1e4)
        eta = rng.uniform(0.05, 0.5)
        C = 1j * omega[:, None, None] * np.linalg.inv(K)[None] / (1 + 1j * eta)
        return vp.Substructure.series(omega, C, name=name)
    Z = passive_impedance(rng, omega, n_in + n_out)
    if kind == "impedance":
        return vp.Substructure.from_impedance(omega, Z, n_in, name=name)
    return vp.Substructure.from_mobility(omega, np.linalg.inv(Z), n_in, name=name)


def random_chain(rng, omega, sizes, kinds, blocked=False) -> vp.Chain:
    """Chain with interface sizes ``sizes`` (length n+1) and substructure forms ``kinds``.

    A series element needs equal sizes on both sides; where they differ the form falls
    back to mobility.  With ``blocked`` the last interface has no DOFs.
    """
    sizes = list(sizes)
    if blocked:
        sizes[-1] = 0
    subs = []
    for k, kind in enumerate(kinds):
        ri, ro = sizes[k], sizes[k + 1]
        if kind == "series" and ri != ro:
            kind = "mobility"
        subs.append(random_substructure(rng, omega, ri, ro, kind, f"S{k + 1}"))
    return vp.Chain(subs)


def boundary(rng, chain, case):
    """Random complex boundary values for seed case 1-4, as ``solve`` keyword arguments."""
    r = chain.interface_sizes
    c = lambda m: rng.normal(size=m) + 1j * rng.normal(size=m)  # noqa: E731
    start = {"force_in": c(r[0])} if case in (1, 3) else {"velocity_in": 1e-3 * c(r[0])}
    end = {"velocity_out": 1e-3 * c(r[-1])} if case in (1, 2) else {"force_out": c(r[-1])}
    return {**start, **end}


def max_rel_diff(a: vp.Result, b: vp.Result) -> dict[str, float]:
    """Largest relative difference between two results in F_k, V_k and P_k.

    Vectors: ``|a - b| / |b|`` per frequency (norm over DOFs).  Powers: ``|dP| / (|F||V|/2)``,
    the scale on which ``P`` is computed, so that a power that is small by cancellation
    between F and V is not counted as a large relative error.
    """
    out = {"force": 0.0, "velocity": 0.0, "power": 0.0}
    for k in range(1, a.n + 2):
        for key, get in (("force", "force"), ("velocity", "velocity")):
            x, y = getattr(a, get)(k), getattr(b, get)(k)
            if y.shape[1] == 0:
                continue
            den = np.maximum(np.linalg.norm(y, axis=1), 1e-300)
            out[key] = max(out[key], float(np.max(np.linalg.norm(x - y, axis=1) / den)))
        F, V = b.force(k), b.velocity(k)
        if F.shape[1]:
            scale = 0.5 * np.linalg.norm(F, axis=1) * np.linalg.norm(V, axis=1)
            dp = np.abs(a.power(k) - b.power(k)) / np.maximum(scale, 1e-300)
            out["power"] = max(out["power"], float(np.max(dp)))
    return out
