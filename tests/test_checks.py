"""Numerical honesty: imbalance, non-passive data and near-singular solves are flagged."""

import warnings

import numpy as np
import pytest
from chains import boundary, random_chain, stiff_chain, tiny_mass_chain

import vibropower as vp

W = vp.log_sweep(1.0, 1000.0, 12)


def test_passive_chain_checks_clean():
    rng = np.random.default_rng(4)
    chain = random_chain(rng, W, [2, 3, 3, 1], ["mobility", "series", "impedance"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = chain.solve(**boundary(rng, chain, 1))
    report = res.check()
    assert report.ok, report.messages
    assert report.balance_residual.max() < 1e-12
    np.testing.assert_allclose(report.absorbed.sum(axis=1), res.power(1) - res.power(4),
                               rtol=1e-9)


def test_non_passive_data_is_flagged_by_name():
    w = W[:, None, None]
    z_gain = 1j * w * 1.0 - 3.0 + 1e4 / (1j * w)  # negative damping: an active element
    bad = vp.Substructure.from_impedance(W, z_gain, 1, name="amplifier")
    with pytest.warns(vp.NumericalWarning, match="'amplifier' is non-passive"):
        res = vp.Chain([bad]).solve(force_in=[1.0], velocity_out=0)
    assert not res.check().ok
    assert np.all(res.power(1) < 0)  # computed, not hidden


def test_near_singular_solve_is_flagged():
    """Three collinear forces on a rigid body with prescribed velocity: indeterminate.
    The direct solve's reduced matrix is the body's mobility itself, rank 2 in floating
    point: exactly singular, refused; 1e-7 m off the line, near-singular, flagged."""
    body = vp.RigidBody(10.0, vp.inertia_tensor(1, 1, 1),
                        inputs=[((x, 0, 0), "z") for x in (-1.0, 0.0, 1.0)], outputs=[])
    chain = vp.Chain([body], omega=W)
    with pytest.raises(vp.SingularSystemError, match="direct: a matrix to invert is exactly"):
        chain.solve(velocity_in=[1, 1, 1], velocity_out=0, method="direct")
    near = vp.RigidBody(10.0, vp.inertia_tensor(1, 1, 1),
                        inputs=[((-1.0, 0, 0), "z"), ((0, 1e-7, 0), "z"), ((1.0, 0, 0), "z")],
                        outputs=[])
    with pytest.warns(vp.NumericalWarning, match="near-singular"):
        res = vp.Chain([near], omega=W).solve(velocity_in=[1, 1, 1], velocity_out=0,
                                               method="direct")
    assert np.all(res.matrices["rcond"] < 1e-12)
    # case 2: the EMM at interface 1 (three collinear points on a rigid body) is singular
    with pytest.raises(vp.SingularSystemError, match="case 2"):
        chain.solve(velocity_in=[1, 1, 1], velocity_out=0, method="emm")


def test_imbalance_is_flagged():
    rng = np.random.default_rng(8)
    chain = random_chain(rng, W, [2, 2, 2], ["mobility", "impedance"])
    res = chain.solve(**boundary(rng, chain, 1), check=False)
    forged = vp.Result(res.omega, res.interface_forces,
                       (res.interface_velocities[0] * (1 + 1e-3), *res.interface_velocities[1:]),
                       res.names, res.case, res.method, substructures=res.substructures)
    report = forged.check()
    assert not report.ok
    assert "'S1': power balance does not close" in report.messages[0]


def test_non_reciprocal_impedance_balances():
    """A gyroscopic (skew) term makes Z non-symmetric; the balance must still close."""
    w = W[:, None, None]
    sym = np.array([[2.0, 0.5], [0.5, 1.0]])
    skew = np.array([[0.0, 3.0], [-3.0, 0.0]])
    Z = 1j * w * sym + 4.0 * sym + 1e4 * sym / (1j * w) + 30.0 * skew  # real skew: lossless
    rotor = vp.Substructure.from_impedance(W, Z, 1, name="rotor")
    spring = vp.Substructure.from_mobility(W, 1j * w / 2e4 * np.ones((1, 1, 1)), 1, "mount")
    for method in ("emm", "eim", "direct"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            res = vp.Chain([rotor, spring]).solve(force_in=[1.0], velocity_out=0, method=method)
        assert res.check().ok


@pytest.mark.parametrize("points", [3, 4])
@pytest.mark.parametrize("use_numba", [False, True])
def test_singular_consistent_start_is_flagged_by_every_path(points, use_numba):
    """Collinear points of a rigid body all moving together: V_1 lies in the range of the
    singular M_1e, so a solve returns finite but arbitrary forces.  The norm-based rcond
    ||b|| / (||A|| ||x||) cannot see that; the pivot ratio / probe right-hand side must."""
    from vibropower.solvers import OPTIONS

    if use_numba:
        pytest.importorskip("numba")
    body = vp.RigidBody(10.0, vp.inertia_tensor(1, 1, 1),
                        inputs=[((x, 0, 0), "z") for x in (-1.0, 0.0, 1.0, 2.0)[:points]],
                        outputs=[], name="pump")
    w = vp.log_sweep(1.0, 10.0, 3)  # few frequencies: no exactly zero pivot by luck
    old = OPTIONS["numba"]
    OPTIONS["numba"] = use_numba
    try:
        res = vp.Chain([body], omega=w).solve(velocity_in=np.ones(points), velocity_out=0,
                                              method="emm", check=False)
    except vp.SingularSystemError:
        return  # flagged as exactly singular: fine too
    finally:
        OPTIONS["numba"] = old
    assert np.all(res.matrices["rcond"] < 1e-12)
    assert not res.check().ok


def test_the_direct_solve_is_screened_for_lost_digits_too():
    """A nearly rigid part (mobility [[1, 1], [1, 1 + 1e-14]]): V_1 is two terms of
    size 1 that cancel to 1e-14.  The direct solve's error is small in norm but not in
    V_1 (its power is 1.1 % off the exact answer of the stored data, 4.996e-15 W): it is
    flagged as the recursions are, not taken as the yardstick unflagged."""
    w = np.array([10.0, 20.0, 30.0])
    Y = np.tile(np.array([[2.0, 0.5], [0.5, 1.0]]) * (1 + 0.1j), (3, 1, 1))
    Y[1] = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-14]]) * (1 + 0.1j)
    chain = vp.Chain([vp.Substructure.from_mobility(w, Y, 1, name="rigid")])
    d = (1.0 + 1e-14) - 1.0  # the stored Y22 - 1, exactly
    exact = 0.5 * d / (1.0 + d)  # 1/2 Re((Y11 - Y12 Y21 / Y22) F_1), no cancellation
    with pytest.warns(vp.NumericalWarning, match=r"direct: lost digits.*at 1 frequencies "
                      r"\(20 rad/s\)"):
        res = chain.solve(force_in=1.0, velocity_out=0, method="direct")
    err = res.check().power_error[1, 0]
    true = abs(res.power(1)[1] - exact) / exact
    assert true > 1e-3 and 0.3 * true < err < 3 * true  # the estimate is of the true error
    assert np.all(res.check().power_error[[0, 2]] < 1e-12)


# -- lost digits and non-finite results (issue 10) --------------------------------------
def test_lost_digits_warning_covers_every_frequency_that_is_off():
    """The stiff chain's recursion is off at many frequencies: the audit flags every
    one and says how many (reliability round 2, item 2)."""
    chain, w = stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w
    emm = chain.solve(velocity_in=1.0, velocity_out=[], method="emm", check=False)
    off = np.abs(emm.power(1) - exact) > 1e-3 * exact
    assert off.sum() > 40  # the recursion really is wrong at many frequencies
    report = emm.check()
    flagged = np.any(report.power_error > vp.audit.checks.POWER_TOL, axis=1)
    assert np.all(flagged[off])
    msg = next(m for m in report.messages if "lost digits" in m)
    assert f"at {flagged.sum()} frequencies" in msg
    with pytest.warns(vp.NumericalWarning, match="emm: lost digits"):
        chain.solve(velocity_in=1.0, velocity_out=[], method="emm")


def test_exact_direct_solve_of_a_stiff_chain_does_not_warn():
    """Forces of 1e16 N through a rigid mass whose inertia takes 1 N: the mobility rows
    of the mass made the global matrix near-singular in every scaling (rcond 1e-17)
    although the solve was exact; its constraint rows, solved with the unknowns scaled
    to their size, are well conditioned.  (Reliability round 2, item 2.)"""
    chain, w = stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = chain.solve(velocity_in=1.0, velocity_out=[], method="direct")
    np.testing.assert_allclose(res.power(1), exact, rtol=1e-12)
    np.testing.assert_allclose(res.power(2), exact, rtol=1e-12)
    assert np.all(res.matrices["rcond"] > 1e-3)
    assert res.check().ok
    # a grounded far end, a prescribed zero velocity: the same
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(1e16, 0.01, ports=2),
                      vp.Mass(2.0, ports=2)], omega=w)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = chain.solve(velocity_in=1.0, velocity_out=0, method="direct")
    np.testing.assert_allclose(res.power(1), exact, rtol=1e-12)


def test_sound_chains_are_not_flagged():
    """The lost-digits audit leaves a sound chain, the raft, alone (reliability round 2,
    item 2)."""
    from vibropower.studies.raft import raft_chain

    w = vp.log_sweep(1.0, 2000.0, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = raft_chain(w).solve(force_in=[1.0, 2.0], velocity_out=0)
    assert res.method == "emm"
    assert not np.any(res.check().power_error)


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_check_fails_on_non_finite(value):
    """A NaN or inf velocity fails check(), counted by frequency (reliability round 2,
    item 4)."""
    chain, _ = tiny_mass_chain()
    res = chain.solve(force_in=1.0, velocity_out=[], check=False)
    V = res.interface_velocities[1].copy()
    V[3] = value
    V_k = res.interface_velocities
    bad = vp.Result(res.omega, res.interface_forces, (V_k[0], V, *V_k[2:]),
                    res.names, res.case, res.method, substructures=res.substructures)
    report = bad.check()
    assert not report.ok
    assert "non-finite" in report.messages[0] and "1 frequencies" in report.messages[0]


def test_powers_that_overflow_fail_the_audit_on_chains_and_assemblies():
    """A 1e160 N drive on a damper: F and V finite, 1/2 Re(F^H V) inf; inf - inf is NaN and
    passed every tolerance, so check().ok was True (issue 21, item 1)."""
    w = np.array([10.0, 100.0])
    chain = vp.Chain([vp.Damper(1.0, name="d")], omega=w)
    asm = vp.Assembly(w)
    for part in (vp.Damper(1.0, ports=1, name="d"), vp.Mass(1.0, name="m"),
                 vp.Spring(1.0, 0.1, ports=1, name="s")):
        asm.add(part)
    asm.join("d.in1", "m.in1", "s.in1")
    asm.force("d.in1", 1e160)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        results = [chain.solve(force_in=1e160, velocity_out=0), asm.solve()]
    for res in results:
        report = res.check()
        assert not report.ok
        assert report.messages[0].startswith("the powers overflow")
    with pytest.warns(vp.NumericalWarning, match="the powers overflow"):
        chain.solve(force_in=1e160, velocity_out=0)
