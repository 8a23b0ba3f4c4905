"""Adding substructures at the excitation end of a solved chain."""

from __future__ import annotations

import numpy as np
import pytest
from chains import boundary, max_rel_diff, random_chain

import vibropower as vp
from vibropower.solvers.incremental import from_chain, prepare


@pytest.mark.parametrize("blocked", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_extended_state_matches_direct(seed, blocked):
    rng = np.random.default_rng(seed)
    omega = np.linspace(10.0, 500.0, 17)
    sizes = rng.integers(1, 4, size=5)
    kinds = rng.choice(["mobility", "impedance", "series"], size=4)
    chain = random_chain(rng, omega, sizes, kinds, blocked=blocked)
    bc = boundary(rng, chain, 1)
    tail = vp.Chain(chain.substructures[1:])
    state = from_chain(tail, bc["velocity_out"]).extend(chain.substructures[0])
    ref = chain.solve(**bc, method="direct")
    assert max(max_rel_diff(state.solve(force_in=bc["force_in"]), ref).values()) < 1e-9
    F1, V1 = state.input(force_in=bc["force_in"])
    assert np.allclose(V1, ref.velocity(1), rtol=1e-9, atol=0)
    assert np.allclose(state.input_power(force_in=bc["force_in"]), ref.power(1), rtol=1e-9)
    # Prescribing V_1 instead (case 2) gives back the same F_1.
    F1b, _ = state.input(velocity_in=ref.velocity(1))
    assert np.allclose(F1b, ref.force(1), rtol=1e-8)


def test_states_are_persistent():
    rng = np.random.default_rng(3)
    omega = np.linspace(10.0, 500.0, 7)
    chain = random_chain(rng, omega, [2, 2, 2, 2], ["mobility", "mobility", "mobility"])
    s = chain.substructures
    base = prepare(omega, np.zeros(2)).extend(s[2]).extend(s[1])
    a = base.extend(s[0])
    b = base.extend(s[1])  # an alternative front end does not disturb ``a``
    ref = chain.solve(force_in=[1.0, 2.0], velocity_out=0, method="direct")
    assert max(max_rel_diff(a.solve(force_in=[1.0, 2.0]), ref).values()) < 1e-9
    assert len(b.substructures()) == 3
    with pytest.raises(vp.InterfaceError):
        prepare(omega, np.zeros(3)).extend(s[0])


def test_a_state_takes_the_end_velocity_as_solve_does_and_its_result_checks():
    """``Chain.state(velocity_out=1e-3)`` at a 1-DOF end: the scalar is the end's value
    (it was taken as a blocked end, silently); and the state's result carries its
    substructures, so ``check()`` audits it (it raised a raw broadcasting error)."""
    w = np.linspace(20.0, 200.0, 9)
    chain = random_chain(np.random.default_rng(3), w, [2, 3, 2, 1],
                         ["mobility", "impedance", "mobility"])
    got = chain.state(velocity_out=1e-3).solve(force_in=[1, 1j])
    want = chain.solve(force_in=[1, 1j], velocity_out=1e-3, method="emm")
    np.testing.assert_allclose(got.velocity(4), 1e-3)
    np.testing.assert_allclose(got.interface_powers(), want.interface_powers(), rtol=1e-12,
                               atol=1e-18)
    report = got.check()
    assert report.ok and report.balance_residual.shape == (9, 3)
    assert got.substructures == chain.substructures
