"""One refinement for every audit: chains and assemblies refine on the direct solver's
system (issue 20, one audit)."""

from __future__ import annotations

import numpy as np
from chains import boundary, random_chain

from vibropower.audit.refinement import refine
from vibropower.systems.system import dof_fields

W = np.linspace(10.0, 1000.0, 9)


def _exact(chain, bc):
    res = chain.solve(**bc, method="direct", check=False)
    system = chain.system(**bc)
    return system, dof_fields(system, res.interface_forces, res.interface_velocities)


def test_one_step_takes_a_perturbed_solution_back_to_the_exact_one():
    """The system is linear: one step from a perturbed solution lands on the solution, to
    the solve's round-off, whatever the perturbation; from the solution it stays."""
    rng = np.random.default_rng(11)
    chain = random_chain(rng, W, [2, 3, 2, 1], ["mobility", "series", "impedance"])
    bc = boundary(rng, chain, 1)
    system, (f, v) = _exact(chain, bc)
    scale = max(np.abs(f).max(), np.abs(v).max())
    f0, v0 = refine(system, f, v)
    assert max(np.abs(f0 - f).max(), np.abs(v0 - v).max()) < 1e-12 * scale
    # a perturbation that keeps the node rows (a joint's DOFs move together)
    df = 1e-3 * scale * (rng.normal(size=f.shape) + 1j * rng.normal(size=f.shape))
    g = system.node_of
    dv = 1e-3 * scale * rng.normal(size=(f.shape[0], len(system.nodes)))[:, g]
    f1, v1 = refine(system, f + df, v + dv)
    err = max(np.abs(f1 - f).max(), np.abs(v1 - v).max())
    assert err < 1e-9 * scale, err


def test_the_chain_and_its_assembly_refine_alike():
    """The chain's audit and the assembly's read one refinement: at the same values the
    path system of the chain and the system of `chain.to_assembly()` refine to the same
    forces and velocities."""
    rng = np.random.default_rng(12)
    chain = random_chain(rng, W, [1, 2, 2], ["impedance", "mobility"])
    bc = boundary(rng, chain, 2)
    system, (f, v) = _exact(chain, bc)
    noisy = f * (1 + 1e-6 * rng.normal(size=f.shape)), v
    a = refine(system, *noisy)
    b = refine(chain.to_assembly(**bc).system(), *noisy)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14 * np.abs(y).max())
