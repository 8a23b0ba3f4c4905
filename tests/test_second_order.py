"""Second order in parameter tolerances (``vp.uncertainty.second_order``) against exact
curvatures and Monte Carlo, and the FRF noise's mean shift (``frf_mean_shift``) against
the Laplacian of the power and a closed form; first order left as it was."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_uncertainty import mounted as frame_on_mounts  # the frame on two mounts

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.uncertainty.monte_carlo import read_power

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


# -- the FRF noise's mean shift ------------------------------------------------------------
def _with_matrix(sub: vp.Substructure, matrix: np.ndarray) -> vp.Substructure:
    return vp.Substructure(sub.omega, sub.form, matrix, sub.n_in, sub.n_out, sub.name,
                           dofs=sub.dofs)


def laplacian_shift(make, part: vp.Substructure, read, h_rel: float = 1e-4) -> np.ndarray:
    """``sum_ij V_ij / 4 (d2/da2 + d2/db2) P`` over each entry ``a + j b`` of ``part``'s
    matrix, by central differences (4 solves per entry, every line at once): the exact
    expectation of the power's second-order term under circular noise of variance V."""
    M, V = part.matrix, part.variance
    P0 = read(make(part))
    total = np.zeros_like(P0)
    for i in range(M.shape[1]):
        for j in range(M.shape[2]):
            h = h_rel * np.abs(M[:, i, j])
            acc = -4.0 * P0
            for d in (1.0, -1.0, 1j, -1j):
                moved = M.copy()
                moved[:, i, j] += d * h
                acc = acc + read(make(_with_matrix(part, moved)))
            total += V[:, i, j] / 4.0 * acc / h**2
    return total


def measured_frame(form: str = "mobility") -> vp.Substructure:
    """The beam frame of tests/test_uncertainty.py at 20 dB SNR, as a mobility or as an
    impedance (then the noise is on its impedance)."""
    beam = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0, 1.8], n_modes=8,
                   mass=20.0, omega1=60.0, loss_factor=0.05)
    Y = beam.substructure(W).matrix
    if form == "mobility":
        return vp.Substructure.from_mobility(W, Y, 1, name="frame", dofs=["a", "b", "c"],
                                             variance=np.abs(Y) ** 2 / 100)
    Z = np.linalg.solve(Y, np.broadcast_to(np.eye(3), Y.shape))
    return vp.Substructure.from_impedance(W, Z, 1, name="frame", dofs=["a", "b", "c"],
                                          variance=np.abs(Z) ** 2 / 100)


@pytest.mark.parametrize("form", ["mobility", "impedance"])
def test_the_frf_mean_shift_is_a_quarter_of_the_variance_times_the_laplacian(form):
    """On an assembly of a measured 3 x 3 part (9 noisy entries), in either form: the
    shift from n extra right-hand sides is the exact expectation of the second-order term
    (36 solves per power here); measured agreement 1e-7..1e-6."""
    part = measured_frame(form)
    a = frame_on_mounts(part)
    for ref in ("m1", "frame", "frame.b"):
        shift = vu.frf_mean_shift(a, ref)
        exact = laplacian_shift(frame_on_mounts, part, lambda s, r=ref: read_power(s.solve(), r))
        assert np.max(np.abs(shift - exact)) < 1e-4 * np.max(np.abs(exact)), ref
        assert np.max(np.abs(exact)) > 1e-3 * np.max(np.abs(read_power(a.solve(), ref)))


def test_the_frf_mean_shift_of_a_measured_series_element_is_the_laplacian():
    """Two masses on a measured two-mount isolator (a series element, its 2 x 2 compliance
    noisy, 10 % one sigma per entry) on a grounded beam: the isolator's rows are
    ``v_in - v_out - C f_in = 0``, the source there sits on ``v_out``."""
    K = np.array([[2e5, 3e4], [3e4, 1.5e5]]) * (1 + 0.1j)
    C = 1j * W[:, None, None] * np.linalg.inv(K)[None]
    iso = vp.Substructure.series(W, C, name="iso", variance=(0.1 * np.abs(C)) ** 2)
    beam = vp.Beam("pinned-pinned", 2.0, inputs=[0.5, 1.3], n_modes=6, mass=30.0,
                   omega1=80.0, loss_factor=0.05).substructure(W)

    def make(part):
        a = vp.Assembly(omega=W)
        a.add(vp.Mass(5.0, name="m1"))
        a.add(vp.Mass(3.0, name="m2"))
        a.add(part)
        a.add(beam, name="b")
        a.join("m1.in1", "iso.in1")
        a.join("m2.in1", "iso.in2")
        a.join("iso.out1", "b.w@0.5")
        a.join("iso.out2", "b.w@1.3")
        a.force("m1.in1", 10.0)
        return a

    for ref in ("b", "iso", "input"):
        shift = vu.frf_mean_shift(make(iso), ref)
        exact = laplacian_shift(make, iso, lambda s, r=ref: read_power(s.solve(), r))
        P = np.abs(read_power(make(iso).solve(), ref))
        if ref == "input":   # harmonic in the isolator's entries: the differences' noise
            assert np.all(np.abs(shift) < 1e-12 * P) and np.all(np.abs(exact) < 1e-6 * P)
            continue
        assert np.max(np.abs(shift - exact)) < 1e-4 * np.max(np.abs(exact)), ref
        assert np.max(np.abs(exact / P)) > 1e-3, ref


def test_the_frf_mean_shift_of_a_chain_is_the_laplacian_too():
    """The raft with its foundation measured at 20 dB (a 4 x 4 mobility, 16 noisy
    entries): the net power into the foundation and the interface power P_3."""
    from vibropower import design

    build = design.RaftBuild(omega=vp.log_sweep(5.0, 1000.0, 40))
    subs = list(build({}).substructures)
    f = subs[-1]
    measured = vp.Substructure.from_mobility(f.omega, f.matrix, f.n_in, name=f.name,
                                             dofs=f.dofs, variance=np.abs(f.matrix) ** 2 / 100)

    def chain(part):
        return vp.Chain([*subs[:-1], part], omega=f.omega)

    kw = build.solve_kw
    for ref, read in (("foundation", lambda c: c.solve(**kw).power_into("foundation")),
                      (3, lambda c: c.solve(**kw).power(3))):
        shift = vu.frf_mean_shift(chain(measured), ref, **kw)
        exact = laplacian_shift(chain, measured, read)
        assert np.max(np.abs(shift - exact)) < 1e-3 * np.max(np.abs(exact)), ref
        np.testing.assert_allclose(
            vu.frf_mean_shift(chain(measured), ref, "octave", **kw),
            vp.band_power(f.omega, shift, "octave").values, rtol=1e-12)


def mass_damper_on_a_measured_spring(snr_db: float = 20.0, c: float = 8.0):
    """A 2 kg mass and a damper ``c`` on a grounded spring measured at ``snr_db``, driven
    by 5 N: ``v = F Y / w``, ``w = 1 + (c + j omega m) Y``."""
    Y = (1j * W / (2e4 * (1 + 0.05j)))[:, None, None]
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Damper(c, ports=1, name="c"))
    a.add(vp.Substructure.from_mobility(W, Y, 1, name="s",
                                        variance=np.abs(Y) ** 2 * 10 ** (-snr_db / 10)))
    a.join("m.in1", "c.in1", "s.in1")
    a.force("m.in1", 5.0)
    return a, Y[:, 0, 0]


def test_the_frf_mean_shift_of_a_mass_and_damper_on_a_measured_spring_is_the_closed_form():
    """``dv/dY = F / w^2``, ``df_s/dY = -F Z / w^2``: the damper gains ``V c |F|^2 / (2
    |w|^4)`` on average, the spring loses as much (``Re(conj(df) dv)`` has ``Re Z = c``),
    and the input power, ``1/2 Re(conj(F) v)`` with ``v`` holomorphic in ``Y``, is
    harmonic in the entry: no shift."""
    c = 8.0
    a, Y = mass_damper_on_a_measured_spring(c=c)
    V = np.abs(Y) ** 2 / 100
    w = 1 + (c + 2j * W) * Y
    exact = V * c * 25.0 / (2 * np.abs(w) ** 4)
    np.testing.assert_allclose(vu.frf_mean_shift(a, "c"), exact, rtol=1e-9)
    np.testing.assert_allclose(vu.frf_mean_shift(a, "s"), -exact, rtol=1e-9)
    P_in = a.solve().input_power()
    assert np.all(np.abs(vu.frf_mean_shift(a, "input")) < 1e-12 * np.abs(P_in))
    assert np.all(vu.frf_mean_shift(spring_mass(), "s") == 0)     # nothing measured


def test_second_order_under_frf_noise_alone_shifts_the_mean_and_keeps_first_orders_spread():
    a, _ = mass_damper_on_a_measured_spring()
    so = vu.second_order(a, "c", bands="octave")
    bp, std1 = vu.band_power_std(a, "c", "octave")
    np.testing.assert_allclose(so.nominal, bp.values, rtol=1e-12)
    np.testing.assert_array_equal(so.std, std1)                  # the variance: first order
    np.testing.assert_allclose(so.frf_shift, vu.frf_mean_shift(a, "c", "octave"), rtol=1e-12)
    np.testing.assert_array_equal(so.mean, so.nominal + so.frf_shift)
    assert np.all(so.frf_shift > 0) and so.hessian.shape == (so.nominal.size, 0, 0)
    assert so.parameters == ()
    # beside tolerances the two shifts add (independent: no cross term in the mean)
    tol = {"m.mass": ("relative", 0.01)}
    both = vu.second_order(a, "c", tolerances=tol)
    alone = vu.second_order(a, "c", tolerances=tol, frf=False)
    assert alone.frf_shift is None
    np.testing.assert_allclose(both.mean - both.nominal,
                               alone.mean - alone.nominal + vu.frf_mean_shift(a, "c"),
                               rtol=1e-12, atol=1e-15 * np.abs(both.nominal).max())
    with pytest.raises(vp.UncertaintyError, match="needs tolerances .* or a measured part"):
        vu.second_order(a, "c", frf=False)
    with pytest.raises(vp.UncertaintyError, match="needs tolerances .* or a measured part"):
        vu.second_order(spring_mass(), "s")
    with pytest.raises(vp.InputError, match="no substructure named 'd'"):
        vu.frf_mean_shift(a, "d")
    with pytest.raises(vp.InputError, match="keep='power': first-order spreads need"):
        vu.frf_mean_shift(a, "c", keep="power")
    # a result already solved so: refused in one line too (an IndexError before)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        power_only = a.solve(keep="power")
    for call in (lambda: vu.frf_mean_shift(power_only, "c"),
                 lambda: vu.power_into_std(power_only, "c")):
        with pytest.raises(vp.InputError, match="solved with keep='power'"):
            call()


def test_the_frf_noise_mean_shift_brings_the_mean_to_monte_carlos():
    """At 30 dB the spring's mean power in the octave band of the resonance is 4.4 %
    below the nominal one (12.7 standard errors of 2000 draws); nominal plus the shift is
    within 0.2 % (0.5 standard errors) there and within 3 standard errors in every band
    of both powers (measured: at most 1.7)."""
    a, _ = mass_damper_on_a_measured_spring(30.0, c=40.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = vu.monte_carlo(a, 2000, seed=5, refs=["c", "s"])
    worst = 0.0
    for ref in ("c", "s"):
        so = vu.second_order(a, ref, bands="octave")
        d = vp.band_power(W, mc.powers[ref].T, "octave").values
        mean, se = d.mean(axis=1), d.std(axis=1, ddof=1) / np.sqrt(d.shape[1])
        assert np.all(np.abs(so.mean - mean) < 3 * se), (ref, (so.mean - mean) / se)
        worst = max(worst, float(np.max(np.abs(so.nominal - mean) / se)))
    assert worst > 8, worst                                      # measured: 12.7
