"""Ill-conditioned but legal systems (issue 4, item 5), against extended precision.

Run with ``pytest -s tests/test_accuracy.py`` to print the measured figures that
``docs/theory.md`` quotes.
"""

import mpmath
import numpy as np
import pytest
import scipy.linalg
from chains import max_rel_diff, random_chain

import vibropower as vp

mpmath.mp.dps = 40


def lumped_chain(masses, springs, eta):
    """mass - spring - mass - ... - spring - ground, every spring with loss factor eta."""
    subs = []
    for k, (m, K) in enumerate(zip(masses, springs, strict=True)):
        subs.append(vp.Mass(m, ports=2, name=f"m{k + 1}"))
        last = k == len(masses) - 1
        subs.append(vp.Spring(K, eta, ports=1 if last else 2, name=f"k{k + 1}"))
    return subs


def reference_powers(masses, springs, eta, omega):
    """Interface powers P_1..P_(2n) for F_1 = 1 N, in 40-digit arithmetic."""
    out = []
    for w in omega:
        jw = mpmath.mpc(0, w)
        ks = [mpmath.mpf(K) * (1 + mpmath.mpc(0, eta)) for K in springs]
        # impedance seen below each interface, from the ground up
        z_below = [None] * (2 * len(masses))
        z = ks[-1] / jw
        z_below[-1] = z
        for k in range(len(masses) - 1, -1, -1):
            if k < len(masses) - 1:
                z = 1 / (jw / ks[k] + 1 / z)
                z_below[2 * k + 1] = z
            z = jw * mpmath.mpf(masses[k]) + z
            z_below[2 * k] = z
        F = mpmath.mpf(1)
        p = []
        for i, zb in enumerate(z_below):
            v = F / zb
            p.append(0.5 * mpmath.re(mpmath.conj(F) * v))
            if i % 2 == 0:  # through a mass: the force below is what the rest takes
                F = z_below[i + 1] * v if i + 1 < len(z_below) else F
        out.append([float(x) for x in p])
    return np.array(out)


def natural_frequencies(masses, springs):
    n = len(masses)
    # spring k joins mass k to mass k+1 (the last to ground)
    K = np.zeros((n, n))
    for k, s in enumerate(springs):
        K[k, k] += s
        if k + 1 < n:
            K[k + 1, k + 1] += s
            K[k, k + 1] -= s
            K[k + 1, k] -= s
    return np.sqrt(scipy.linalg.eigh(K, np.diag(masses), eigvals_only=True))


# (masses, stiffnesses, loss factor, bound on |dP_k|/P_k where P_k > 1e-8 P_1).  With a
# 1e8 stiffness contrast the stiff spring's dissipation is ~1e-10 of the mobility it is
# added to, so about 8 of 16 digits of the smallest powers are lost in any double
# precision form (the direct solver loses as many); see docs/theory.md.
CASES = {
    "contrast 1e8": ([1.0, 1e-2, 30.0, 0.5], [1e12, 1e4, 1e12, 1e4], 1e-2, 1e-7),
    "loss 1e-4 at resonance": ([2.0, 1.0, 5.0], [1e5, 3e5, 2e5], 1e-4, 1e-12),
    "contrast 1e8, loss 1e-4": ([1.0, 1e-2, 30.0], [1e12, 1e4, 1e12], 1e-4, 1e-7),
}


@pytest.mark.parametrize("name", list(CASES))
def test_against_extended_precision(name):
    masses, springs, eta, bound = CASES[name]
    wn = natural_frequencies(masses, springs)
    omega = np.sort(np.concatenate([vp.log_sweep(1.0, 3 * wn.max(), 25), wn]))
    chain = vp.Chain(lumped_chain(masses, springs, eta), omega=omega)
    ref = reference_powers(masses, springs, eta, omega)
    own, vs_input, strong = {}, {}, {}
    for method in ("emm", "direct"):
        res = chain.solve(force_in=[1.0], velocity_out=0, method=method, check=False)
        P = res.interface_powers()[:, : ref.shape[1]]
        err = np.abs(P - ref)
        own[method] = float(np.max(err / np.abs(ref)))
        vs_input[method] = float(np.max(err / np.abs(ref[:, :1])))
        # powers within 8 decades of the input power
        big = np.abs(ref) > 1e-8 * np.abs(ref[:, :1])
        strong[method] = float(np.max(err[big] / np.abs(ref[big])))
    print(f"\n{name}: max |dP_k|/P_k {own}; max |dP_k|/P_1 {vs_input}; "
          f"max |dP_k|/P_k where P_k > 1e-8 P_1: {strong}")
    assert vs_input["emm"] < 1e-11 and vs_input["direct"] < 1e-11
    assert strong["emm"] < bound and strong["direct"] < bound


def test_chain_of_1000_substructures():
    rng = np.random.default_rng(1000)
    n = 1000
    w = vp.log_sweep(1.0, 1000.0, 4)
    chain = random_chain(rng, w, rng.integers(1, 4, size=n + 1),
                         rng.choice(["mobility", "impedance", "series"], size=n))
    F = np.ones(chain.interface_sizes[0])
    ref = chain.solve(force_in=F, velocity_out=0, method="direct", check=False)
    res = chain.solve(force_in=F, velocity_out=0, method="emm")
    err = max_rel_diff(res, ref)
    print(f"\nchain of {n}: emm vs sparse direct: {err}")
    assert max(err.values()) < 1e-9
