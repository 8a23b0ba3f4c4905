"""Progressive EMM/EIM against the direct solve on random passive chains; physics checks."""

import warnings

import numpy as np
import pytest
from chains import (
    boundary,
    max_rel_diff,
    random_chain,
    random_model_chain,
    spring_power,
    stiff_chain,
    tiny_mass_chain,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vibropower as vp
from vibropower.engine.chain import progressive_order

W = vp.log_sweep(0.5, 2000.0, 9)
TOL = 1e-9


@st.composite
def chains(draw):
    n = draw(st.integers(2, 20))
    sizes = draw(st.lists(st.integers(1, 6), min_size=n + 1, max_size=n + 1))
    kinds = draw(st.lists(st.sampled_from(["mobility", "impedance", "series"]),
                          min_size=n, max_size=n))
    blocked = draw(st.booleans())
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    return random_chain(rng, W, sizes, kinds, blocked), rng


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(chains(), st.sampled_from([1, 2, 3, 4]))
def test_progressive_equals_direct(chain_rng, case):
    chain, rng = chain_rng
    bc = boundary(rng, chain, case)
    try:
        ref = chain.solve(**bc, method="direct")
    except vp.SingularSystemError:
        # ill-posed: e.g. two series elements with forces prescribed at both ends
        assert case in (3, 4) and sum(s.form == "series" for s in chain) >= 1
        return
    for method in ("emm", "eim"):
        try:
            res = chain.solve(**bc, method=method)
        except vp.NotApplicableError:
            # only a series element at the end that the recursion cannot start from
            last = chain[-1]
            assert last.form == "series"
            continue
        err = max_rel_diff(res, ref)
        assert max(err.values()) < TOL, (method, err)  # includes P_k relative to itself
    auto = chain.solve(**bc)
    order = progressive_order(chain.substructures, case)
    # auto takes the first applicable recursion of that order, and says why it skipped one
    assert auto.method == order[0] if not auto.notes else auto.method == order[1]
    assert max(max_rel_diff(auto, ref).values()) < TOL


W_MODELS = vp.log_sweep(10.0, 2000.0, 7)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1), st.integers(2, 10), st.booleans(), st.sampled_from([1, 2, 3, 4]))
def test_progressive_equals_direct_on_model_chains(seed, n, blocked, case):
    """Beams (with rigid modes), 3-D rigid bodies, isolators with and without mass.

    These are conditioned as the physics makes them (rigid-body modes, isolator mid
    masses whose ``1/(j w M)`` terms nearly cancel), so agreement is held to 1e-9 or to
    the forward-error bound ``1e-13 / rcond`` of the global system, whichever is looser
    (checked against 40-digit solves: there the direct solve is the more accurate)."""
    rng = np.random.default_rng(seed)
    chain = random_model_chain(rng, W_MODELS, n, blocked)
    bc = boundary(rng, chain, case)
    try:
        ref = chain.solve(**bc, method="direct", check=False)
    except vp.SingularSystemError:
        return  # e.g. a free rigid body with prescribed velocities at collinear points
    rcond = float(ref.matrices["rcond"].min())
    res = chain.solve(**bc)
    err = max_rel_diff(res, ref)
    assert err["force"] < max(TOL, 1e-13 / rcond), (err, rcond)
    # Velocities are recovered as V_k = m11 F_k - m12 F_(k+1); next to an isolator with a
    # small mid mass both terms are ~1/(j w M) and cancel, amplifying the (accurate)
    # forces' round-off.  Measured: up to ~1e-7 at rcond ~ 2e-6 (known, see issue notes).
    # Interface powers are 1/2 Re(F^H V), so they carry the velocities' error (seed=77235,
    # n = 7, case 3: velocity 1.0e-8, power 2.4e-9 at rcond 1.1e-4, forces 6e-14).
    assert max(err["velocity"], err["power"], err["power_own"]) < max(TOL, 1e-11 / rcond), \
        (err, rcond)


@settings(max_examples=30, deadline=None)
@given(chains())
def test_power_only_decreases_down_a_passive_chain(chain_rng):
    chain, rng = chain_rng
    res = chain.solve(**boundary(rng, chain, 1))
    scale = np.abs(res.interface_powers()).max(axis=1)
    for k in range(1, len(chain) + 1):
        d = res.dissipated(k)
        assert np.all(d >= -1e-10 * scale), k


@settings(max_examples=30, deadline=None)
@given(chains())
def test_equivalent_mobility_reciprocal_and_passive(chain_rng):
    chain, _ = chain_rng
    r = chain.interface_sizes
    res = chain.solve(force_in=np.ones(r[0]), velocity_out=0, method="emm", keep_matrices=True)
    Me = res.equivalent_mobility(1)
    np.testing.assert_allclose(Me, np.swapaxes(Me, 1, 2), rtol=1e-9, atol=1e-12 * np.abs(Me).max())
    herm = 0.5 * (Me + np.conj(np.swapaxes(Me, 1, 2)))
    assert np.all(np.linalg.eigvalsh(herm) >= -1e-10 * np.abs(Me).max())


def test_equivalent_matrices_reproduce_the_solution():
    rng = np.random.default_rng(7)
    chain = random_chain(rng, W, [3, 2, 4, 4, 2], ["mobility", "impedance", "series", "mobility"])
    bc = boundary(rng, chain, 1)
    res = chain.solve(**bc, method="emm", keep_matrices=True)
    w = bc["velocity_out"]
    for k in range(1, 5):
        v = res.equivalent_mobility(k) @ res.force(k)[..., None] + (
            res.velocity_transmissibility(k) @ np.broadcast_to(w, (W.size, w.size))[..., None]
        )
        np.testing.assert_allclose(v[..., 0], res.velocity(k), rtol=1e-10)
    bc = boundary(rng, chain, 3)
    res = chain.solve(**bc, method="eim", keep_matrices=True)
    f_end = bc["force_out"]
    for k in range(1, 6):
        f = res.equivalent_impedance(k) @ res.velocity(k)[..., None] + (
            res.force_transmissibility(k) @ np.broadcast_to(f_end, (W.size, 2))[..., None]
        )
        np.testing.assert_allclose(f[..., 0], res.force(k), rtol=1e-10)


@pytest.mark.parametrize("method", ["emm", "direct"])
def test_model_chain_input_mobility_is_reciprocal(method):
    rng = np.random.default_rng(21)
    chain = random_model_chain(rng, W_MODELS, 6, blocked=True)
    r = chain.interface_sizes[0]
    cols = [chain.solve(force_in=np.eye(r)[i], velocity_out=0, method=method).velocity(1)
            for i in range(r)]
    Y = np.stack(cols, axis=2)  # (nf, r, r): V_1 per unit F_1
    np.testing.assert_allclose(Y, np.swapaxes(Y, 1, 2), rtol=1e-9, atol=1e-12 * np.abs(Y).max())


def test_transfer_reciprocity():
    """Velocity at the far end per unit input force equals, in a reversed chain, ... :
    checked here as symmetry of the whole chain's two-port mobility."""
    rng = np.random.default_rng(11)
    chain = random_chain(rng, W, [2, 3, 3, 2], ["impedance", "series", "mobility"])
    # free far end: V_(n+1) per unit F_1 vs V_1 per unit force applied at the far end
    r = chain.interface_sizes
    a = chain.solve(force_in=[1.0, 0.0], force_out=0, method="direct")
    b = chain.solve(force_in=0, force_out=[0.0, -1.0], method="direct")  # -F_(n+1) is applied
    np.testing.assert_allclose(a.velocity(4)[:, 1], b.velocity(1)[:, 0], rtol=1e-10)
    assert r == (2, 3, 3, 2)


def test_blocked_end_needs_no_velocity_values():
    rng = np.random.default_rng(2)
    chain = random_chain(rng, W, [2, 2, 0], ["mobility", "impedance"], blocked=True)
    res = chain.solve(force_in=[1.0, 2.0], velocity_out=0)
    assert res.force(3).shape == (W.size, 0)
    np.testing.assert_allclose(res.power(3), 0.0)


def test_constant_and_per_frequency_boundary_values_agree():
    rng = np.random.default_rng(5)
    chain = random_chain(rng, W, [2, 3, 1], ["mobility", "impedance"])
    a = chain.solve(force_in=[1.0, 2.0j], velocity_out=[0.0])
    b = chain.solve(force_in=np.tile([1.0, 2.0j], (W.size, 1)), velocity_out=np.zeros((W.size, 1)))
    np.testing.assert_allclose(a.power(2), b.power(2))


def test_interface_mismatch_names_both():
    s1 = vp.Substructure.from_mobility(W, np.eye(3), 1, name="machine")
    s2 = vp.Substructure.from_mobility(W, np.eye(3), 1, name="raft")
    with pytest.raises(vp.InterfaceError, match="'machine' has 2 outputs.*'raft', has 1 inputs"):
        vp.Chain([s1, s2])


def test_grid_mismatch_names_substructure():
    s1 = vp.Substructure.from_mobility(W, np.eye(2), 1, name="a")
    s2 = vp.Substructure.from_mobility(W * 1.01, np.eye(2), 1, name="b")
    with pytest.raises(vp.InterfaceError, match="'b' has a different frequency grid"):
        vp.Chain([s1, s2])


@pytest.mark.parametrize("kwargs, msg", [
    ({"force_in": [1.0], "velocity_in": [1.0], "velocity_out": 0}, "exactly one of force_in"),
    ({"velocity_out": 0}, "neither"),
    ({"force_in": [1.0, 2.0, 3.0], "velocity_out": 0}, "force_in has 3 values"),
    ({"force_in": [1.0, 2.0], "force_out": [1.0], "velocity_out": [0.0]}, "both"),
])
def test_boundary_errors(kwargs, msg):
    rng = np.random.default_rng(1)
    chain = random_chain(rng, W, [2, 2, 1], ["mobility", "mobility"])
    with pytest.raises(vp.BoundaryError, match=msg):
        chain.solve(**kwargs)


# -- where the recursion loses digits, auto solves directly (issue 10) ---------------------
def test_negligible_mass_beside_a_spring_is_not_zero_power():
    """A 1e-200 kg mass on a spring: the recursion gave zero power (reliability
    round 2, item 1)."""
    chain, w = tiny_mass_chain()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = chain.solve(force_in=1.0, velocity_out=[])
    np.testing.assert_allclose(res.power(1), spring_power(w, 1e5, 0.05), rtol=1e-9)
    assert res.power(1)[0] == pytest.approx(2.4938e-7, rel=1e-4)  # the issue: 2.49e-7 W
    assert res.method == "direct" and "emm" in res.notes[0]
    # the recursion's own zeros are flagged, not passed
    emm = chain.solve(force_in=1.0, velocity_out=[], method="emm", check=False)
    assert not emm.check().ok
    with pytest.warns(vp.NumericalWarning, match="lost digits"):
        chain.solve(force_in=1.0, velocity_out=[], method="emm")


def test_auto_falls_back_to_direct_when_the_recursion_lost_digits():
    """A 1e16 N/m spring under a 1 kg mass (reliability round 2, item 2)."""
    chain, w = stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w  # 1/2 Re(Z) |V|^2, Z = j w m + K* / (j w)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        res = chain.solve(velocity_in=1.0, velocity_out=[])
    assert res.method == "direct"
    assert "emm: lost digits" in res.notes[0]
    np.testing.assert_allclose(res.power(1), exact, rtol=1e-9)


def test_massless_element_at_a_free_end_balances():
    """A spring left free at the far end, by every method (reliability round 2, item 5)."""
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(100.0, loss_factor=0.1, ports=2)],
                     omega=np.logspace(0, 2, 5))
    for method in ("auto", "direct", "emm"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                res = chain.solve(force_in=1.0, force_out=0, method=method)
        except vp.NotApplicableError:
            continue  # emm cannot start from a series element at the end
        report = res.check()
        assert report.ok, report.messages
        assert report.balance_residual.max() < 1e-6
        # a free massless spring carries no force: no power leaves the mass
        assert np.all(np.abs(res.power(2)) < 1e-15)
