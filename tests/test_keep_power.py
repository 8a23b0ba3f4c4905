"""Chain.solve(keep="power"): the interface powers only, streamed, audited per chunk."""

import warnings

import numpy as np
import pytest
from chains import boundary, random_chain, random_model_chain

import vibropower as vp
from vibropower.solvers import OPTIONS


def _pair(chain, bc, **kw):
    full = chain.solve(**bc, **kw)
    power = chain.solve(**bc, keep="power", **kw)
    return full, power


def _same_report(a, b):
    """Same findings; the numbers to round-off (the whole-sweep audit sums each interface
    array apart, a chunk's over the kernel's stacked outputs: another summation order)."""
    assert a.ok == b.ok and a.messages == b.messages
    np.testing.assert_allclose(a.balance_residual, b.balance_residual, rtol=0,
                               atol=1e-6 * vp.checks.BALANCE_TOL)
    np.testing.assert_allclose(a.absorbed, b.absorbed, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(b.absorbed)))
    np.testing.assert_allclose(a.power_error, b.power_error, rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize("numba", [True, False])
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_powers_and_audit_equal_the_full_solve(case, numba):
    rng = np.random.default_rng(10 + case)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 77), [3, 4, 2, 4, 3, 2],
                         ["mobility", "series", "impedance", "mobility", "mobility"])
    bc = boundary(rng, chain, case)
    with vp.options(numba=numba, chunk_size=20):  # several chunks
        full, power = _pair(chain, bc)
    assert power.kept == "power" and power.method == full.method
    np.testing.assert_allclose(power.powers(), full.powers(), rtol=1e-13, atol=0)
    for k in range(1, chain.interface_sizes.__len__() + 1):
        np.testing.assert_array_equal(power.power(k), power.powers()[:, k - 1])
    np.testing.assert_allclose(power.dissipated(2), full.dissipated(2), rtol=1e-12,
                               atol=1e-14 * np.max(np.abs(full.powers())))
    np.testing.assert_array_equal(power.matrices["rcond"], full.matrices["rcond"])
    _same_report(power.check(), full.check())


def test_audit_findings_are_per_frequency_so_chunks_join_exactly():
    """Beams, rigid bodies and isolators (the robust velocity, doubtful frequencies):
    the chunked audit of a power-only solve is the audit of the whole sweep."""
    rng = np.random.default_rng(5)
    chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 40), 6, blocked=True)
    bc = boundary(rng, chain, 1)
    if chain.interface_sizes[-1] == 0:
        bc["velocity_out"] = 0
    full = chain.solve(**bc, check=False)
    power = chain.solve(**bc, keep="power", chunk_size=7, check=True)
    _same_report(power.check(), full.check())


def test_forces_and_velocities_say_they_were_not_kept():
    rng = np.random.default_rng(0)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2, 2], ["mobility"] * 2)
    res = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power")
    with pytest.raises(vp.InputError, match="forces were not kept.*keep='power'"):
        res.force(1)
    with pytest.raises(vp.InputError, match="velocities were not kept"):
        res.velocity(3)
    with pytest.raises(vp.InputError, match="interface must be in 1..3"):
        res.power(4)
    unchecked = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power", check=False)
    with pytest.raises(vp.InputError, match="check=False"):
        unchecked.check()
    with pytest.raises(vp.InputError, match="keep must be one of"):
        chain.solve(force_in=np.ones(2), velocity_out=0, keep="forces")
    with pytest.raises(vp.InputError, match="keep_matrices"):
        chain.solve(force_in=np.ones(2), velocity_out=0, keep="power", keep_matrices=True)


def test_power_only_warns_as_the_full_solve_and_falls_back_alike():
    """A non-passive substructure: the same warnings from both; and direct (method)."""
    omega = vp.log_sweep(1.0, 100.0, 30)
    Y = np.tile(np.array([[1.0, 0.5], [0.5, 1.0]], complex), (30, 1, 1))
    Y = Y * (-1.0 + 0.1j)  # negative real part: generates power
    chain = vp.Chain([vp.Substructure.from_mobility(omega, Y, 1, name="gen"),
                      vp.Substructure.from_mobility(omega, np.tile(np.eye(2, dtype=complex),
                                                                   (30, 1, 1)), 1, name="ok")])
    bc = {"force_in": 1.0, "velocity_out": 0}
    for method in ("auto", "direct"):
        with warnings.catch_warnings(record=True) as w_full:
            warnings.simplefilter("always")
            full = chain.solve(**bc, method=method)
        with warnings.catch_warnings(record=True) as w_pow:
            warnings.simplefilter("always")
            power = chain.solve(**bc, method=method, keep="power")
        assert [str(x.message) for x in w_full] == [str(x.message) for x in w_pow]
        assert any("non-passive" in str(x.message) for x in w_pow)
        assert power.method == full.method
        np.testing.assert_allclose(power.powers(), full.powers(), rtol=1e-12, atol=1e-300)


def test_workers_and_power_only_agree_bit_for_bit():
    pytest.importorskip("numba")
    rng = np.random.default_rng(2)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 300), [3, 3, 3, 3],
                         ["mobility"] * 3)
    bc = boundary(rng, chain, 1)
    with vp.options(numba=True):
        a = chain.solve(**bc, keep="power", workers=1)
        b = chain.solve(**bc, keep="power", workers=2)
    np.testing.assert_array_equal(a.powers(), b.powers())
    assert OPTIONS["numba"] == "auto"


def test_a_power_only_result_cannot_be_changed_through_its_accessors():
    rng = np.random.default_rng(1)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2, 2], ["mobility"] * 2)
    res = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power")
    before = res.powers().copy()
    p = res.power(2)
    p[:] = 1e9  # the caller's copy
    assert np.array_equal(res.powers(), before)
    with pytest.raises(ValueError, match="read-only"):
        res.powers()[0, 0] = 1.0
