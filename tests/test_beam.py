"""Beams: frequency parameters, orthonormal modes to mode 100, point mobilities."""

import numpy as np
import pytest

import vibropower as vp
from vibropower.models import beam_frequency_parameters, beam_mode_shapes

BCS = ["free-free", "clamped-clamped", "pinned-pinned", "clamped-free"]
# REFERENCES.md 2.1 (40-digit values)
B_FF = [4.730040745, 7.853204624, 10.99560784, 14.13716549, 17.27875966, 20.42035225]
B_CF = [1.875104069, 4.694091133, 7.854757438, 10.99554073, 14.13716839]


def test_frequency_parameters():
    np.testing.assert_allclose(beam_frequency_parameters("free-free", 6), B_FF, rtol=1e-9)
    np.testing.assert_allclose(beam_frequency_parameters("clamped-clamped", 6), B_FF, rtol=1e-9)
    np.testing.assert_allclose(beam_frequency_parameters("clamped-free", 5), B_CF, rtol=1e-9)
    pp = beam_frequency_parameters("pinned-pinned", 3)
    np.testing.assert_allclose(pp, np.pi * np.arange(1, 4))
    b = beam_frequency_parameters("free-free", 100)
    # cos b cosh b = 1 as cos b = sech b, which stays well conditioned at b ~ 315
    np.testing.assert_allclose(np.cos(b), 2 * np.exp(-b) / (1 + np.exp(-2 * b)), atol=2e-13)
    np.testing.assert_allclose(b[20:], (np.arange(21, 101) + 0.5) * np.pi, rtol=1e-15)


@pytest.mark.parametrize("bc", BCS)
def test_modes_orthonormal_to_mode_100(bc):
    x, wts = np.polynomial.legendre.leggauss(3000)
    x, wts = (x + 1) / 2, wts / 2
    phi = beam_mode_shapes(bc, 100, x)
    gram = (phi * wts[:, None]).T @ phi
    assert np.abs(gram - np.eye(100)).max() < 1e-10


def test_end_values_to_mode_100():
    n = np.arange(1, 101)
    ff = beam_mode_shapes("free-free", 100, [0.0, 1.0])
    np.testing.assert_allclose(ff[0], 2.0, rtol=1e-10)
    np.testing.assert_allclose(ff[1], 2.0 * (-1.0) ** (n + 1), rtol=1e-10)
    cf = beam_mode_shapes("clamped-free", 100, [0.0, 1.0])
    np.testing.assert_allclose(cf[1], 2.0 * (-1.0) ** (n + 1), rtol=1e-10)
    assert np.abs(cf[0]).max() < 1e-12
    cc = beam_mode_shapes("clamped-clamped", 100, [0.0, 1.0], derivative=1)
    assert np.abs(cc).max() < 1e-9 * 315  # zero slope at clamps


def test_textbook_form_agrees_at_low_modes():
    x = np.linspace(0, 1, 11)
    b = beam_frequency_parameters("free-free", 4)
    s = (np.cosh(b) - np.cos(b)) / (np.sinh(b) - np.sin(b))
    bx = b * x[:, None]
    book = np.cosh(bx) + np.cos(bx) - s * (np.sinh(bx) + np.sin(bx))
    np.testing.assert_allclose(beam_mode_shapes("free-free", 4, x), book, atol=1e-9)


def test_slope_is_derivative():
    x = np.linspace(0.05, 0.95, 7)
    h = 1e-6
    for bc in BCS:
        num = (beam_mode_shapes(bc, 5, x + h) - beam_mode_shapes(bc, 5, x - h)) / (2 * h)
        np.testing.assert_allclose(beam_mode_shapes(bc, 5, x, derivative=1), num, atol=1e-5)


def _beam(bc, xs, xr, n_modes=100, eta=0.02):
    outputs = [] if xr == xs else [xr]
    return vp.Beam(bc, 2.0, inputs=[xs], outputs=outputs, n_modes=n_modes, youngs_modulus=1e5,
                   density=20.0, area=1.0, second_moment=1.0, loss_factor=eta)


# REFERENCES.md 2.2: exact boundary-value solutions
TABLE = [
    ("pinned-pinned", 0.5, 0.5, 30, 5.929661e-07 + 2.886929e-05j),
    ("pinned-pinned", 0.5, 0.5, 400, 2.302869e-06 - 1.037299e-05j),
    ("pinned-pinned", 0.5, 1.3, 400, -1.025514e-06 - 1.471376e-04j),
    ("clamped-clamped", 0.7, 0.7, 400, 2.339531e-03 - 2.651754e-03j),
    ("free-free", 0.0, 0.0, 30, 4.614911e-07 - 3.310372e-03j),
    ("free-free", 0.0, 0.0, 400, 5.548355e-03 - 6.531982e-03j),
    ("free-free", 0.3, 1.6, 400, 1.691269e-04 - 1.771319e-04j),
    ("clamped-free", 2.0, 2.0, 30, 2.685359e-05 + 1.035278e-03j),
]


@pytest.mark.parametrize("bc, xs, xr, w, exact", TABLE)
def test_mobility_against_exact_solutions(bc, xs, xr, w, exact):
    y = _beam(bc, xs, xr).substructure(np.array([float(w)])).matrix[0, -1, 0]
    assert abs(y - exact) < 2e-5 * abs(exact) + 1e-12  # table printed to 7 digits


def _receptance_ff_end(lam, L, EI):
    c, ch, s, sh = np.cos(lam * L), np.cosh(lam * L), np.sin(lam * L), np.sinh(lam * L)
    return (s * ch - c * sh) / (EI * lam**3 * (c * ch - 1))


def _receptance_cf_tip(lam, L, EI):
    c, ch, s, sh = np.cos(lam * L), np.cosh(lam * L), np.sin(lam * L), np.sinh(lam * L)
    return (s * ch - c * sh) / (EI * lam**3 * (1 + c * ch))


@pytest.mark.parametrize("bc, x, closed", [("free-free", 0.0, _receptance_ff_end),
                                           ("clamped-free", 2.0, _receptance_cf_tip)])
def test_point_mobility_closed_form_over_a_sweep(bc, x, closed):
    w = vp.log_sweep(5.0, 3000.0, 60)
    EI = 1e5 * (1 + 0.02j)
    lam = (20.0 * w**2 / EI) ** 0.25
    exact = 1j * w * closed(lam, 2.0, EI)
    y = _beam(bc, x, x, n_modes=200).substructure(w).matrix[:, 0, 0]
    np.testing.assert_allclose(y, exact, rtol=3e-5)  # modal truncation, worst at antiresonances
    y50 = _beam(bc, x, x, n_modes=50).substructure(w).matrix[:, 0, 0]
    assert np.max(np.abs(y - exact)) < np.max(np.abs(y50 - exact)) / 10  # and it converges


def test_undamped_receptances_at_400():
    for bc, x, ref in (("free-free", 0.0, -2.846993e-05), ("clamped-free", 2.0, -1.258797e-05)):
        y = _beam(bc, x, x, n_modes=200, eta=0.0).substructure(np.array([400.0])).matrix[0, 0, 0]
        np.testing.assert_allclose((y / (1j * 400.0)).real, ref, rtol=1e-6)


def test_mass_and_omega1_equal_the_section():
    sec = vp.Beam("free-free", 6.0, inputs=[1.0], youngs_modulus=2.07e11, density=7850.0,
                  area=0.01, second_moment=2e-6)
    m, om1 = sec.mass_and_omega1()
    alt = vp.Beam("free-free", 6.0, inputs=[1.0], mass=m, omega1=om1)
    w = vp.log_sweep(1, 2000, 20)
    np.testing.assert_allclose(sec.substructure(w).matrix, alt.substructure(w).matrix, rtol=1e-12)
    np.testing.assert_allclose(m, 7850 * 0.01 * 6)


def test_terminal_off_beam_is_named():
    with pytest.raises(vp.InputError, match=r"raft.*x = 6.5 m is off the beam"):
        vp.Beam("free-free", 6.0, inputs=[6.5], mass=1, omega1=1, name="raft").substructure(
            np.array([1.0])
        )
