"""Second order in parameter tolerances (``vp.uncertainty.second_order``) against exact
curvatures and Monte Carlo; first order left as it was."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower import uncertainty as vu

W = vp.log_sweep(10.0, 400.0, 40)


def spring_mass(k: float = 2e4, eta: float = 0.05) -> vp.Assembly:
    """A 2 kg mass on a grounded spring, driven: resonance at 100 rad/s."""
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(k, eta, ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", 5.0)
    return a


def damper(c: float = 40.0, drive: str = "force") -> vp.Assembly:
    """A grounded damper under a 3 N force (P = |F|^2 / 2c) or a 0.2 m/s velocity (P =
    c |v|^2 / 2)."""
    a = vp.Assembly(omega=W[:5])
    a.add(vp.Damper(c, ports=1, name="d"))
    if drive == "force":
        a.force("d.in1", 3.0)
    else:
        a.velocity("d.in1", 0.2)
    return a


TOL = {"s.stiffness": ("relative", 0.02), "s.loss_factor": ("uniform relative", 0.2),
       "m.mass": ("relative", 0.01)}


def test_first_order_is_left_as_it_was():
    a = spring_mass()
    so = vu.second_order(a, "s", tolerances=TOL, bands="octave")
    bp, std1 = vu.band_power_std(a, "s", "octave", tolerances=TOL)
    np.testing.assert_array_equal(so.std1, std1)
    np.testing.assert_allclose(so.nominal, bp.values, rtol=1e-12)
    lines = vu.second_order(a, "input", tolerances=TOL)
    np.testing.assert_array_equal(lines.std1, vu.input_power_std(a, tolerances=TOL))
    assert lines.hessian.shape == (40, 3, 3) and lines.parameters == tuple(TOL)
    np.testing.assert_allclose(lines.hessian, lines.hessian.transpose(0, 2, 1), rtol=0)


def test_a_power_linear_in_its_parameter_has_no_second_order_term():
    a = damper(drive="velocity")          # P = c |v|^2 / 2: linear in c
    so = vu.second_order(a, "d", tolerances={"d.damping": ("relative", 0.1)})
    P = 0.5 * 40.0 * 0.2**2
    assert np.all(np.abs(so.hessian) < 1e-9 * P / 40.0**2)
    np.testing.assert_allclose(so.mean, P, rtol=1e-12)
    np.testing.assert_allclose(so.std, so.std1, rtol=1e-9)
    np.testing.assert_allclose(so.std1, 0.1 * P, rtol=1e-9)


def test_the_curvature_of_a_force_driven_damper_and_its_gauss_hermite_mean():
    c, s = 40.0, 0.4                      # 1 % (one sigma) on the damping
    a = damper(c)
    so = vu.second_order(a, "d", tolerances={"d.damping": s})
    P = lambda cc: 0.5 * 3.0**2 / cc      # noqa: E731
    # d2P/dc2 = |F|^2 / c^3; the +-sqrt(3) sigma difference is off by 3 sigma^2 / c^2
    np.testing.assert_allclose(so.hessian[:, 0, 0], 3.0**2 / c**3, rtol=4e-4)
    h = np.sqrt(3.0) * s                  # three-point Gauss-Hermite: 2/3, 1/6, 1/6
    np.testing.assert_allclose(so.mean, 2 / 3 * P(c) + (P(c + h) + P(c - h)) / 6, rtol=1e-10)
    g = (P(c + h) - P(c - h)) / (2 * h)  # the slope of the quadratic through the nodes
    H = 3.0**2 / c**3
    np.testing.assert_allclose(so.std, np.sqrt((g * s) ** 2 + 0.5 * (H * s * s) ** 2),
                               rtol=1e-6)
    lo, hi = so.interval()
    np.testing.assert_allclose(hi - lo, 2 * 1.96 * so.std, rtol=1e-12)


def test_second_order_closes_the_gap_where_a_resonance_moves_through_a_band():
    """The octave band of the 100 rad/s resonance: 2 % on the stiffness moves it by 1 %
    against a half-power bandwidth of 5 %; first order misses 16 % of the spread and 7 % of
    the mean there, second order neither (2000 draws: about 1.6 % on a spread; in that
    band 1.015-1.083 times the spread of each of eight sets of 2000 draws, 1.035 of all
    16 000: the three-point rule's variance, where the local Taylor series gives 0.999)."""
    a = spring_mass()
    so = vu.second_order(a, "s", tolerances=TOL, bands="octave")
    mc = vu.monte_carlo(a, 2000, seed=3, refs=["s"], tolerances=TOL)
    drawn = vp.band_power(W, mc.powers["s"].T, "octave").values
    mc_std, mc_mean = drawn.std(axis=1, ddof=1), drawn.mean(axis=1)
    band = int(np.argmin(np.abs(so.bands.centres_hz - 100.0 / (2 * np.pi))))
    r1, r2 = so.std1 / mc_std, so.std / mc_std
    assert abs(r1[band] - 1) > 0.1 and abs(so.nominal[band] / mc_mean[band] - 1) > 0.05
    assert abs(r2[band] - 1) < 0.09, r2             # measured: 1.036
    assert np.all(np.abs(r2 - 1) < 0.09), r2        # measured: 0.964-1.036
    assert np.all(np.abs(so.mean / mc_mean - 1) < 0.01)
    assert np.all(so.bands.std == so.std)


def test_bad_second_order_inputs_are_one_line():
    a = spring_mass()
    with pytest.raises(vp.UncertaintyError, match="step"):
        vu.second_order(a, "s", tolerances=TOL, step=0.0)
    with pytest.raises(vp.UncertaintyError, match="needs tolerances"):
        vu.second_order(a, "s", tolerances={})
    with pytest.raises(vp.InputError, match="Assembly or the Chain"):
        vu.second_order(a.solve(), "s", tolerances=TOL)
    with pytest.raises(vp.ParameterError, match="did you mean 'stiffness'"):
        vu.second_order(a, "s", tolerances={"s.stifness": 1.0})


def test_a_step_outside_the_models_range_and_keep_power_are_one_line_errors():
    """The Gauss node sqrt(3) x 0.03 below a loss factor of 0.05 is negative: the error
    names the tolerance that stepped there (it named only the model's bad value); and
    keep="power" drops what the adjoint reads."""
    a = vp.Assembly(omega=vp.log_sweep(10.0, 400.0, 20))
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(2e4, 0.05, ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", 5.0)
    with pytest.raises(vp.UncertaintyError, match=r"the step of 's\.loss_factor' leaves "
                       r"the model's range \(spring 's': loss_factor must be"):
        vu.second_order(a, "s", tolerances={"s.loss_factor": 0.03})
    so = vu.second_order(a, "s", tolerances={"s.loss_factor": 0.03}, step=0.5)
    assert np.all(np.isfinite(so.std))
    with pytest.raises(vp.InputError, match="keep='power': first-order spreads need"):
        vu.power_into_std(a, "s", tolerances={"s.stiffness": 1e3}, keep="power")


def test_first_order_second_order_and_monte_carlo_read_a_tolerance_key_alike():
    """One reading of "part.parameter" for the three: a part the system does not have is
    named as a part (it read "tolerances: part: no parameter 'q'")."""
    a = vp.Assembly(omega=vp.log_sweep(10.0, 400.0, 12))
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(2e4, 0.05, ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", 5.0)
    tol = {"ss.stiffness": 1e3}
    for call in (lambda: vu.power_into_std(a, "s", tolerances=tol),
                 lambda: vu.second_order(a, "s", tolerances=tol),
                 lambda: vu.monte_carlo(a, 4, seed=1, tolerances=tol)):
        with pytest.raises(vp.ParameterError, match=r"tolerances: 'ss\.stiffness': no part "
                           r"named 'ss' \(did you mean 's'\?\); the parts are 'm', 's'"):
            call()
    with pytest.raises(vp.InputError, match="refs: an assembly's powers are named"):
        vu.monte_carlo(a, 4, seed=1, refs=[1], tolerances={"s.stiffness": 1e3})
