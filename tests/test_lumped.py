"""Closed forms for lumped elements and the two-stage sign test (the paper's eqs. 31-34 slip)."""

import numpy as np
import pytest

import vibropower as vp

W = vp.log_sweep(1.0, 3000.0, 41)


def test_mass_point_mobility():
    res = vp.Chain([vp.Mass(7.0)], omega=W).solve(force_in=[2.0], velocity_out=0)
    np.testing.assert_allclose(res.velocity(1)[:, 0], 2.0 / (1j * W * 7.0), rtol=1e-13)
    np.testing.assert_allclose(res.power(1), 0.0, atol=1e-15)


def test_grounded_spring_power_is_hysteretic_dissipation():
    K, eta, F = 3e4, 0.15, 1.5
    res = vp.Chain([vp.Spring(K, eta, ports=1)], omega=W).solve(force_in=[F], velocity_out=0)
    np.testing.assert_allclose(res.velocity(1)[:, 0], 1j * W * F / (K * (1 + 1j * eta)))
    expected = 0.5 * F**2 * W * eta / (K * (1 + eta**2))
    np.testing.assert_allclose(res.power(1), expected, rtol=1e-12)


def test_damper_power():
    c = 12.0
    res = vp.Chain([vp.Damper(c, ports=1)], omega=W).solve(force_in=[1.0], velocity_out=0)
    np.testing.assert_allclose(res.power(1), 0.5 / c, rtol=1e-13)


@pytest.mark.parametrize("method", ["emm", "eim", "direct"])
def test_mass_on_spring(method):
    m, K, eta = 4.0, 1e4, 0.05
    chain = vp.Chain([vp.Mass(m, ports=2), vp.Spring(K, eta, ports=1)], omega=W)
    if method == "eim":
        # a two-terminal rigid mass has no impedance: EIM must say so, not guess
        with pytest.raises(vp.NotApplicableError, match="mass"):
            chain.solve(force_in=[1.0], velocity_out=0, method=method)
        return
    res = chain.solve(force_in=[1.0], velocity_out=0, method=method)
    z = 1j * W * m + K * (1 + 1j * eta) / (1j * W)
    np.testing.assert_allclose(res.velocity(1)[:, 0], 1 / z, rtol=1e-12)
    # all the input power ends in the spring
    np.testing.assert_allclose(res.dissipated(1), 0.0, atol=1e-12 * res.power(1).max())
    np.testing.assert_allclose(res.dissipated(2), res.power(1), rtol=1e-10)


def test_two_masses_move_as_one():
    res = vp.Chain([vp.Mass(3.0, ports=2), vp.Mass(5.0)], omega=W).solve(
        force_in=[1.0], velocity_out=0
    )
    np.testing.assert_allclose(res.velocity(1)[:, 0], 1 / (1j * W * 8.0), rtol=1e-12)
    np.testing.assert_allclose(res.force(2)[:, 0], 5.0 / 8.0, rtol=1e-12)


def _two_stage(series_last: bool):
    m1, k1, e1, m2, k2, e2 = 10.0, 1e4, 0.1, 5.0, 2e4, 0.05
    last = vp.Spring(k2, e2, ports=2 if series_last else 1)
    chain = vp.Chain([vp.Mass(m1, 2), vp.Spring(k1, e1), vp.Mass(m2, 2), last], omega=W)
    z2 = 1j * W * m2 + k2 * (1 + 1j * e2) / (1j * W)
    z_in = 1j * W * m1 + 1 / (1j * W / (k1 * (1 + 1j * e1)) + 1 / z2)
    return chain, 1 / z_in, (m1, k1, e1, m2, k2, e2)


@pytest.mark.parametrize("series_last", [False, True])
def test_two_stage_sign(series_last):
    """mass - spring - mass - spring - ground: catches [m22 - M_(k+1)e]^-1."""
    chain, y_in, _ = _two_stage(series_last)
    res = chain.solve(force_in=[1.0], velocity_out=0, method="emm", keep_matrices=True)
    np.testing.assert_allclose(res.equivalent_mobility(1)[:, 0, 0], y_in, rtol=1e-11)
    np.testing.assert_allclose(res.velocity(1)[:, 0], y_in, rtol=1e-11)


def test_paper_printed_sign_would_fail_the_two_stage_chain():
    """The paper's eq. (34) as printed gives a different, wrong input mobility."""
    _, y_in, (m1, k1, e1, m2, k2, e2) = _two_stage(False)
    y = lambda m: 1 / (1j * W * m)  # noqa: E731  2-port mass: all blocks equal
    s2 = 1j * W / (k2 * (1 + 1j * e2))
    M3_paper = y(m2) - y(m2) ** 2 / (y(m2) - s2)
    M2_paper = 1j * W / (k1 * (1 + 1j * e1)) + M3_paper
    M1_paper = y(m1) - y(m1) ** 2 / (y(m1) - M2_paper)
    assert np.max(np.abs(M1_paper - y_in) / np.abs(y_in)) > 0.1
    # with one stage only (downstream EMM zero) the two forms agree, as the issue says
    one = y(m1) - y(m1) ** 2 / (y(m1) + 0)
    np.testing.assert_allclose(one, y(m1) - y(m1) ** 2 / (y(m1) - 0))


def test_power_is_half_real_part_of_force_hermitian_velocity():
    """P = 1/2 Re(F^H V), on strided views too: a force in quadrature with the velocity
    carries none, a mass driven at w absorbs none, a damper c absorbs c |V|^2 / 2."""
    power = vp.power
    F = np.array([[1.0, 1j], [2.0, 0.0]])
    V = np.array([[2.0, 3j], [5j, 0.0]])
    np.testing.assert_allclose(power(F, V), [0.5 * (2 + 3), 0.0])
    whole = np.arange(12.0).reshape(3, 4) * (1 + 2j)
    f, v = whole[:, 1:3], whole[:, ::2]
    np.testing.assert_allclose(power(f, v), 0.5 * np.real(np.sum(np.conj(f) * v, axis=1)))
    c, vel = 3.0, np.array([[0.5 + 0.5j]])
    assert power(c * vel, vel)[0] == pytest.approx(0.5 * c * abs(vel[0, 0]) ** 2)
