"""Chains for the solver tests (importable by several test modules): random passive chains,
and the two small chains that a recursion alone got wrong (reliability round 2, items 1, 2)."""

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
    """Random complex boundary values for the paper's case 1-4, as ``solve`` keyword arguments."""
    r = chain.interface_sizes
    c = lambda m: rng.normal(size=m) + 1j * rng.normal(size=m)  # noqa: E731
    start = {"force_in": c(r[0])} if case in (1, 3) else {"velocity_in": 1e-3 * c(r[0])}
    end = {"velocity_out": 1e-3 * c(r[-1])} if case in (1, 2) else {"force_out": c(r[-1])}
    return {**start, **end}


def max_rel_diff(a: vp.Result, b: vp.Result) -> dict[str, float]:
    """Largest relative difference between two results in F_k, V_k and P_k.

    Vectors: ``|a - b| / |b|`` per frequency (norm over DOFs).  Powers: ``"power"`` is
    ``|dP| / (|F||V|/2)``, the scale on which ``P`` is computed; ``"power_own"`` is
    ``|dP| / |P|`` wherever ``|P| > 1e-3 |F||V|/2`` (a power factor above 1e-3; below that
    P is a near-cancellation between F and V and its relative error grows as 1/factor).
    """
    out = {"force": 0.0, "velocity": 0.0, "power": 0.0, "power_own": 0.0}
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
            err = np.abs(a.power(k) - b.power(k))
            out["power"] = max(out["power"], float(np.max(err / np.maximum(scale, 1e-300))))
            # relative to P_k itself, where P_k is not a near-cancellation of F and V
            own = np.abs(b.power(k)) > 1e-3 * scale
            if np.any(own):
                rel = err[own] / np.abs(b.power(k))[own]
                out["power_own"] = max(out["power_own"], float(np.max(rel)))
    return out


def random_model(rng, r_in, r_out, kind):
    """A physical model with ``r_in`` inputs and ``r_out`` outputs: "beam", "rigid",
    "isolators" (``r_in == r_out``; massless or not) or "mass" (1 -> 1 or 1 -> 0)."""
    if kind == "beam":
        L = rng.uniform(1, 5)
        # well-spaced distinct terminals, enough modes for a full-rank mobility
        slots = rng.permutation(np.linspace(0.02, 0.98, 2 * (r_in + r_out) + 2))[: r_in + r_out]
        xs = list(L * slots)
        bc = rng.choice(["free-free", "clamped-clamped", "pinned-pinned", "clamped-free"])
        return vp.Beam(str(bc), L, inputs=xs[:r_in], outputs=xs[r_in:],
                       n_modes=int(rng.integers(2 * (r_in + r_out) + 4, 40)),
                       mass=rng.uniform(10, 1000), omega1=rng.uniform(5, 500),
                       loss_factor=rng.uniform(0.01, 0.1))
    if kind == "rigid":
        J = vp.inertia_tensor(*rng.uniform(5, 10, 3), *rng.uniform(-1, 1, 3))

        def term():
            return vp.Terminal(tuple(rng.uniform(-1, 1, 3)), tuple(rng.normal(size=3)))

        return vp.RigidBody(rng.uniform(1, 100), J, inputs=[term() for _ in range(r_in)],
                            outputs=[term() for _ in range(r_out)])
    if kind == "isolators":
        mass = rng.choice([0.0, 1.0]) * rng.uniform(0.1, 5, r_in)
        return vp.IsolatorSet(rng.uniform(1e4, 1e7, r_in), rng.uniform(0.05, 0.5), mass)
    return vp.Mass(rng.uniform(1, 50), ports=1 + (r_out > 0))


def random_model_chain(rng, omega, n, blocked=False) -> vp.Chain:
    """Chain of beams, rigid bodies (<= 6 terminals, never two in a row) and isolators."""
    models, sizes, prev = [], [int(rng.integers(1, 5))], None
    for k in range(n):
        ri = sizes[-1]
        kinds = ["beam", "isolators"] + (["rigid"] if prev != "rigid" and ri <= 3 else [])
        kind = str(rng.choice(kinds))
        if kind == "isolators":
            ro = ri
        elif kind == "rigid":
            ro = int(rng.integers(1, 7 - ri))
        else:
            ro = int(rng.integers(1, 5))
        if blocked and k == n - 1 and kind != "isolators":
            ro = 0
        models.append(random_model(rng, ri, ro, kind))
        sizes.append(ro)
        prev = kind
    return vp.Chain(models, omega=omega)


# -- two chains that lose digits in the recursion (reliability round 2, items 1 and 2) ------
def tiny_mass_chain():
    """A negligible mass (1e-200 kg) beside a grounded spring, and its grid."""
    w = np.geomspace(1, 1000, 200)
    return vp.Chain([vp.Mass(1e-200, ports=2), vp.Spring(1e5, 0.05, ports=1)], omega=w), w


def spring_power(w, K, eta, F=1.0):
    """1/2 Re(C) |F|^2 for a grounded spring, C = j w / (K (1 + j eta))."""
    return 0.5 * np.real(1j * w / (K * (1 + 1j * eta))) * abs(F) ** 2


def stiff_chain():
    """A stiff spring (1e16 N/m) under a light mass (1 kg), and its grid."""
    w = np.geomspace(1, 1000, 108)
    return vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(1e16, 0.01, ports=1)], omega=w), w
