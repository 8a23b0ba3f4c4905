"""Uncertainty to first order against closed forms and Monte Carlo; the FRF noise estimators.

The first-order standard deviations come from one adjoint solve (the kernels
``dP_f/dM_p``); Monte Carlo redraws the inputs and solves every draw.  With small
spreads the two must agree to the Monte Carlo's own sampling error (about 1/sqrt(2 N)
relative), which is what the comparisons allow.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vibropower as vp
from vibropower import uncertainty as vu

W = vp.log_sweep(10.0, 400.0, 40)


def frame(rel=0.01):
    """A measured-style part: a beam's mobility with a relative error ``rel`` (1 sigma)."""
    beam = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0, 1.8], n_modes=8,
                   mass=20.0, omega1=60.0, loss_factor=0.05)
    Y = beam.substructure(W).matrix
    return vp.Substructure.from_mobility(W, Y, 1, name="frame", dofs=["a", "b", "c"],
                                         variance=(rel * np.abs(Y)) ** 2)


def mounted(part):
    a = vp.Assembly(omega=W)
    a.add(part)
    a.add(vp.Spring(2e5, 0.1, ports=1, name="m1"))
    a.add(vp.Spring(3e5, 0.1, ports=1, name="m2"))
    a.join("frame.b", "m1.in1")
    a.join("frame.c", "m2.in1")
    a.force("frame.a", 10.0)
    return a


# -- closed forms --------------------------------------------------------------------------
def test_a_measured_point_mobility_driven_by_a_force_has_var_p_of_f4_v_over_8():
    # P = 1/2 |F|^2 Re(Y): dP = 1/2 |F|^2 Re(dY), and Re(dY) carries half of E|dY|^2
    Y = (0.3 + 1j / W)[:, None, None] * 1e-3
    V = (0.02 * np.abs(Y)) ** 2
    part = vp.Substructure.from_mobility(W, Y, 1, name="y", variance=V)
    a = vp.Assembly(omega=W)
    a.add(part)
    F = 3.0
    a.force("y.in1", F)
    std = vu.power_std(a.solve(), "y.in1")
    np.testing.assert_allclose(std, np.sqrt(F**4 * V[:, 0, 0] / 8), rtol=1e-12)


def test_an_uncertain_mass_on_a_damper_has_the_closed_form_derivative():
    # P = 1/2 F^2 Re(1 / (c + j w m)) = 1/2 F^2 c / (c^2 + w^2 m^2)
    m, c, F, sm = 2.0, 40.0, 5.0, 0.1
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(m, name="m"))
    a.add(vp.Damper(c, ports=1, name="d"))
    a.join("m.in1", "d.in1")
    a.force("m.in1", F)
    std = vu.input_power_std(a, tolerances={"m.mass": sm})
    dP_dm = -0.5 * F**2 * c * 2 * W**2 * m / (c**2 + W**2 * m**2) ** 2
    np.testing.assert_allclose(std, sm * np.abs(dP_dm), rtol=1e-10)
    np.testing.assert_allclose(vu.power_into_std(a, "d", tolerances={"m.mass": sm}), std,
                               rtol=1e-10)


@settings(max_examples=25, deadline=None)
@given(m=st.floats(0.1, 100.0), c=st.floats(1.0, 1e3), F=st.floats(0.01, 100.0),
       rel=st.floats(0.0, 0.2), noise=st.floats(0.0, 0.05))
def test_mass_on_a_measured_damper_first_order_is_the_closed_form(m, c, F, rel, noise):
    # a grounded damper measured with noise V under a mass of tolerance sigma_m:
    # P = 1/2 F^2 Re(Y), Y = 1 / (c + j w m); dP/dm closed form, and the damper's
    # mobility 1/c enters Y = 1 / (1/y_d + j w m) with dY/dy_d = Y^2 / y_d^2
    y_d = np.full((W.size, 1, 1), 1.0 / c, dtype=complex)
    V = (noise / c) ** 2 * np.ones((W.size, 1, 1))
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(m, name="m"))
    a.add(vp.Substructure.from_mobility(W, y_d, 1, name="d", variance=V))
    a.join("m.in1", "d.in1")
    a.force("m.in1", F)
    std = vu.input_power_std(a, tolerances={"m.mass": rel * m})
    Y = 1.0 / (c + 1j * W * m)
    dP_dm = -0.5 * F**2 * c * 2 * W**2 * m / (c**2 + W**2 * m**2) ** 2
    dY_dyd = Y**2 * c**2
    var = (rel * m * dP_dm) ** 2 + (0.5 * F**2) ** 2 * np.abs(dY_dyd) ** 2 * V[:, 0, 0] / 2
    np.testing.assert_allclose(std, np.sqrt(var), rtol=1e-9, atol=1e-300)


def test_zero_variance_and_zero_tolerance_give_zero_std():
    part = frame(0.0)
    assert np.all(part.variance == 0)
    a = mounted(part)
    assert np.all(vu.power_into_std(a, "m1", tolerances={"m1.stiffness": 0.0}) == 0)
    res = mounted(frame()).solve()
    assert np.all(vu.power_std(res, "frame.a", frf=False) == 0)


# -- first order against Monte Carlo -------------------------------------------------------
TOL = {"m1.stiffness": 1.5e3, "m2.loss_factor": 7e-4}
REFS = ["m1", "m2", "frame.a", "input"]


@pytest.fixture(scope="module")
def draws():
    """1500 Monte Carlo draws of the mounted frame: 0.3 % FRF noise, 0.75 % on a mount's
    stiffness, 0.0007 on the other's loss factor.  (At 1 % noise and 2 % stiffness the
    first order is already up to 10 % low in the lowest octave band, 19 % in the highest
    for the tolerances alone: resonances moving through the band, what Monte Carlo is
    for.)"""
    a = mounted(frame(0.003))
    return a, vu.monte_carlo(a, 1500, seed=3, refs=REFS, tolerances=TOL)


def test_first_order_agrees_with_monte_carlo_on_a_small_assembly(draws):
    a, mc = draws
    first = {"m1": vu.power_into_std(a, "m1", tolerances=TOL),
             "m2": vu.power_into_std(a, "m2", tolerances=TOL),
             "frame.a": vu.power_std(a, "frame.a", tolerances=TOL),
             "input": vu.input_power_std(a, tolerances=TOL)}
    nominal = a.solve()
    for r in REFS:
        ratio = first[r] / mc.std(r)
        # sampling error of a std from 1500 draws: 1.8 % (1 sigma)
        assert np.median(np.abs(ratio - 1)) < 0.03, r
        assert np.mean(np.abs(ratio - 1) < 0.06) > 0.9, r
        assert np.all(np.abs(ratio - 1) < 0.15), r
        value = nominal.input_power() if r == "input" else (
            nominal.power(r) if "." in r else nominal.power_into(r))
        # the draws are centred on the nominal power: to the standard error of their
        # mean on most lines (a second-order bias, ~sigma^2, shows at a few)
        z = np.abs(mc.mean(r) - value) / (mc.std(r) / np.sqrt(1500))
        assert np.median(z) < 2, r


def test_band_std_agrees_with_the_spread_of_the_drawn_band_values(draws):
    # FRF noise independent across lines, tolerances the same at every line: the band
    # std is neither the sum nor the root-sum-square of the lines' alone
    a, mc = draws
    for r in ("m1", "input"):
        bp, std = vu.band_power_std(a, r, "octave", tolerances=TOL)
        drawn = vp.band_power(mc.omega, mc.powers[r].T, "octave").values  # (nb, samples)
        np.testing.assert_allclose(bp.values, vp.band_power(mc.omega, a.solve().input_power()
                                                            if r == "input" else
                                                            a.solve().power_into(r),
                                                            "octave").values)
        ratio = std / drawn.std(axis=1, ddof=1)
        assert np.all(np.abs(ratio - 1) < 0.08), (r, ratio)
    _, both = vu.band_power_std(a, "m1", "octave", tolerances=TOL)
    _, frf_only = vu.band_power_std(a, "m1", "octave", tolerances={})
    _, tol_only = vu.band_power_std(a, "m1", "octave", tolerances=TOL, frf=False)
    np.testing.assert_allclose(np.hypot(frf_only, tol_only), both, rtol=1e-12)


def test_a_result_alone_gives_the_frf_part_and_a_chain_the_same_as_its_assembly():
    a = mounted(frame())
    res = a.solve()
    np.testing.assert_allclose(vu.power_into_std(res, "m1"), vu.power_into_std(a, "m1"),
                               rtol=1e-12)
    # a chain of a measured part and a grounded spring, and the same as an assembly
    Y = frame().matrix[:, :2, :2]
    part = vp.Substructure.from_mobility(W, Y, 1, name="p", variance=(0.01 * np.abs(Y)) ** 2)
    spring = vp.Spring(2e5, 0.1, ports=1, name="k")
    chain = vp.Chain([part, spring], omega=W)
    kw = {"force_in": 2.0, "velocity_out": []}
    # chain.to_assembly() holds the evaluated parts (their variances, not their models)
    np.testing.assert_allclose(vu.power_into_std(chain, "k", **kw),
                               vu.power_into_std(chain.to_assembly(**kw), "k"), rtol=1e-8)
    asm = vp.Assembly(omega=W)
    asm.add(part)
    asm.add(spring)
    asm.join("p.out1", "k.in1")
    asm.force("p.in1", 2.0)
    tol = {"k.stiffness": 1e4}
    np.testing.assert_allclose(vu.power_into_std(chain, "k", tolerances=tol, **kw),
                               vu.power_into_std(asm, "k", tolerances=tol), rtol=1e-8)


@pytest.mark.parametrize("end", [{"force_out": [0.7]}, {"velocity_out": [1e-3]}])
def test_a_chain_driven_at_both_ends_has_the_input_power_and_std_of_its_assembly(end):
    """A chain's input_power() is every source's, as an assembly's: with the far end
    driven (a force or a velocity there) it is ``P_1 - P_(n+1)``, and its first-order
    spread (the chain's adjoint) equals the assembly's (its own adjoint), 1e-8."""
    Y = frame().matrix
    part = vp.Substructure.from_mobility(W, Y[:, :2, :2], 1, name="p",
                                         variance=(0.01 * np.abs(Y[:, :2, :2])) ** 2)
    chain = vp.Chain([part, vp.Spring(2e5, 0.1, ports=2, name="k")], omega=W)
    kw = {"force_in": [2.0], **end}
    res, asm = chain.solve(**kw), chain.to_assembly(**kw).solve()
    p_far = res.power(3)
    assert np.max(np.abs(p_far)) > 1e-3 * np.max(np.abs(res.power(1)))  # it is driven
    np.testing.assert_allclose(res.input_power(), res.power(1) - p_far, rtol=1e-15)
    np.testing.assert_allclose(res.input_power(), asm.input_power(), rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(asm.input_power())))
    np.testing.assert_allclose(vu.input_power_std(res), vu.input_power_std(asm), rtol=1e-8)
    # and the draws agree: 400 of them give the spread to ~4 % (1 sigma)
    ratio = vu.monte_carlo(chain, samples=400, seed=4, refs=["input"], **kw).std("input") \
        / vu.input_power_std(res)
    assert np.all(np.abs(ratio - 1.0) < 0.2), ratio


def test_objective_std_agrees_with_monte_carlo_of_the_objective():
    def build(x):
        a = mounted(frame(0.01))
        return a.replaced({"m1": vp.Spring(x["k1"], x["eta1"], ports=1, name="m1")})

    x = {"k1": 2e5, "eta1": 0.1}
    sigma = {"k1": 1e4, "eta1": 0.005}
    obj = vp.design.MeanPower("m1", band=(20.0, 300.0))
    value, std = vu.objective_std(build, x, obj, sigma)
    mc = vu.monte_carlo(build, 1500, seed=5, x=x, sigma=sigma, objective=obj)
    assert abs(value - obj.value(build(x).solve())) < 1e-12 * abs(value)
    assert abs(std / mc.values.std(ddof=1) - 1) < 0.06
    _, std_frf_only = vu.objective_std(build, x, obj, {})
    assert 0 < std_frf_only < std


# -- the estimators -----------------------------------------------------------------------
def test_the_coherence_estimator_matches_simulated_h1_estimates():
    # H1 = G_yx / G_xx from n_d averages of y = H x + n, many times over: the spread of
    # H1 about H against (1 - gamma^2) |H|^2 / (gamma^2 n_d)
    rng = np.random.default_rng(7)
    H, nd, trials = 0.8 - 0.5j, 64, 4000
    noise = 0.4  # output noise amplitude against a unit input
    x = (rng.standard_normal((trials, nd)) + 1j * rng.standard_normal((trials, nd)))
    n = noise * (rng.standard_normal((trials, nd)) + 1j * rng.standard_normal((trials, nd)))
    y = H * x + n
    h1 = (np.conj(x) * y).sum(axis=1) / (np.abs(x) ** 2).sum(axis=1)
    gamma2 = np.abs(H) ** 2 / (np.abs(H) ** 2 + noise**2)  # the true coherence
    V = vu.variance_from_coherence(H, gamma2, nd)
    assert abs(np.mean(np.abs(h1 - H) ** 2) / V - 1) < 0.08
    # the error is circular: real and imaginary parts carry half each
    assert abs(np.var(h1.real) / np.var(h1.imag) - 1) < 0.1


@settings(max_examples=20, deadline=None)
@given(k=st.integers(2, 40), seed=st.integers(0, 2**16))
def test_variance_from_sets_is_unbiased_for_circular_noise(k, seed):
    rng = np.random.default_rng(seed)
    trials = 3000
    true_v = 0.25
    d = np.sqrt(true_v / 2) * (rng.standard_normal((k, trials)) +
                               1j * rng.standard_normal((k, trials)))
    mean, v_one = vu.variance_from_sets(1.0 + d, of_mean=False)
    assert abs(v_one.mean() / true_v - 1) < 0.1
    _, v_mean = vu.variance_from_sets(1.0 + d)
    np.testing.assert_allclose(v_mean, v_one / k)
    assert mean.shape == (trials,)


# -- the variance travels with the part ------------------------------------------------------
def test_the_variance_is_kept_by_renaming_slicing_and_a_group_of_one_form():
    part = frame()
    assert part.renamed("other").variance is part.variance
    a = mounted(part)
    sliced = a.system().frequency_slice(slice(5, 9))
    np.testing.assert_array_equal(sliced.parts[0].variance, part.variance[5:9])
    g = vp.Group([part, vp.Mass(3.0, name="m")]).substructure(W)
    assert g.form == "mobility"
    np.testing.assert_array_equal(g.variance[:, :1, :1], part.variance[:, :1, :1])
    assert np.all(g.variance[:, 1, :] == 0)  # the mass's row: exact
    # a group in impedance form converts the part: its measured entries are gone
    z = vp.Group([part, vp.IsolatorSet([1e5, 2e5], 0.1, [0.0, 2.0])]).substructure(W)
    assert z.form == "impedance" and z.variance is None
    assert part.mobility() is part.matrix and part.with_variance(None).variance is None


def test_from_impedance_and_from_uff_take_a_variance(tmp_path):
    from vibropower.io.uff import write_uff

    z = np.broadcast_to(np.eye(2) * 5.0, (W.size, 2, 2)).astype(complex)
    s = vp.Substructure.from_impedance(W, z, 1, variance=0.01)
    assert s.variance.shape == (W.size, 2, 2) and np.all(s.variance == 0.01)
    pytest.importorskip("pyuff")
    y = 1 / (1j * W * 2.0)
    path = tmp_path / "m.uff"
    write_uff(path, vp.Substructure.from_mobility(W, y[:, None, None], 1, dofs=["1:z"]))
    u = vp.Substructure.from_uff(path, ["1:z"], variance=(0.05 * np.abs(y))[:, None, None] ** 2)
    np.testing.assert_allclose(u.variance[:, 0, 0], (0.05 * np.abs(y)) ** 2)


# -- bad inputs: one line each ---------------------------------------------------------------
def test_bad_uncertainty_inputs_get_one_line_errors():
    Y = np.ones((W.size, 1, 1)) * (1 + 1j)
    with pytest.raises(vp.UncertaintyError, match="variance must be finite and >= 0"):
        vp.Substructure.from_mobility(W, Y, 1, variance=-1.0)
    with pytest.raises(vp.UncertaintyError, match="variance must be real"):
        vp.Substructure.from_mobility(W, Y, 1, variance=np.ones((3, 1, 1)))
    with pytest.raises(vp.UncertaintyError, match=r"coherence must be in \[0, 1\]"):
        vu.variance_from_coherence(1.0, 1.2, 10)
    with pytest.raises(vp.UncertaintyError, match="averages"):
        vu.variance_from_coherence(1.0, 0.9, 0)
    with pytest.raises(vp.UncertaintyError, match="at least 2"):
        vu.variance_from_sets(np.ones((1, 3)))
    a = mounted(frame())
    with pytest.raises(vp.UncertaintyError, match="samples must be an integer >= 1"):
        vu.monte_carlo(a, 0)
    with pytest.raises(vp.ParameterError, match="did you mean 'stiffness'"):
        vu.power_into_std(a, "m1", tolerances={"m1.stifness": 1.0})
    with pytest.raises(vp.ParameterError, match="did you mean 'm1'"):
        vu.power_into_std(a, "m1", tolerances={"m11.stiffness": 1.0})
    with pytest.raises(vp.UncertaintyError, match="standard deviation >= 0"):
        vu.power_into_std(a, "m1", tolerances={"m1.stiffness": -1.0})
    with pytest.raises(vp.ParameterError, match="did you mean 'k1'"):
        vu.objective_std(lambda x: a, {"k1": 1.0}, vp.design.MeanPower("m1"), {"k": 1.0})
    for err in (vp.UncertaintyError, vp.ParameterError):
        assert issubclass(err, vp.InputError)


def test_a_chain_monte_carlo_and_band_std_take_dof_references():
    Y = frame().matrix[:, :2, :2]
    part = vp.Substructure.from_mobility(W, Y, 1, name="p", dofs=["a", "b"],
                                         variance=(0.003 * np.abs(Y)) ** 2)
    chain = vp.Chain([part, vp.Spring(2e5, 0.1, ports=1, name="k")], omega=W)
    kw = {"force_in": 2.0, "velocity_out": []}
    mc = vu.monte_carlo(chain, 800, seed=2, refs=["p.b", "k", "input"], **kw)
    res = chain.solve(**kw)
    # the power into the spring is what leaves the part through its output DOF
    np.testing.assert_allclose(mc.powers["k"], -mc.powers["p.b"], rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(vu.power_std(chain, "p.b", **kw),
                               vu.power_into_std(res, "k"), rtol=1e-9)
    ratio = vu.power_std(res, "p.b") / mc.std("p.b")
    assert np.median(np.abs(ratio - 1)) < 0.05
    bp, std = vu.band_power_std(res, "p.b", "octave")
    np.testing.assert_allclose(bp.values, -vp.band_power(W, res.power_into("k"),
                                                         "octave").values, rtol=1e-9)


def test_the_results_own_std_accessors_are_the_first_order_functions():
    """res.power_std(ref), res.power_into_std(name), res.input_power_std() (issue 23's
    names) on both result types: the functions of vp.uncertainty, and not zero where a
    part is measured."""
    a = mounted(frame())
    res = a.solve()
    got = res.power_into_std("m1")
    np.testing.assert_array_equal(got, vu.power_into_std(res, "m1"))
    assert np.all(got > 0)
    np.testing.assert_array_equal(res.input_power_std(), vu.input_power_std(res))
    Y = frame().matrix[:, :2, :2]
    part = vp.Substructure.from_mobility(W, Y, 1, name="p", variance=(0.01 * np.abs(Y)) ** 2)
    chain = vp.Chain([part, vp.Spring(2e5, 0.1, ports=1, name="k")], omega=W)
    cres = chain.solve(force_in=2.0, velocity_out=[])
    np.testing.assert_array_equal(cres.power_std(1), vu.power_std(cres, 1))
    np.testing.assert_array_equal(cres.power_into_std("k"), vu.power_into_std(cres, "k"))


def test_monte_carlo_on_a_dask_cluster_is_reproducible_however_batched():
    """``client=``: draw i has its own stream, so two clusters of different sizes (other
    batches) give the same draws, and their spread is first order's within sampling."""
    distributed = pytest.importorskip("dask.distributed")
    a = vp.Assembly(omega=vp.log_sweep(10.0, 400.0, 15))
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(2e4, 0.05, ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", 5.0)
    tol = {"s.stiffness": 2e2}
    got = []
    for workers in (1, 2):
        with distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                      processes=False, dashboard_address=None) as cluster:
            with distributed.Client(cluster) as client:
                got.append(vu.monte_carlo(a, 300, seed=3, refs=["s"], tolerances=tol,
                                          client=client))
    np.testing.assert_array_equal(got[0].powers["s"], got[1].powers["s"])
    assert got[0].powers["s"].shape == (300, 15)
    ratio = vu.power_into_std(a, "s", tolerances=tol) / got[0].std("s")
    assert np.all(np.abs(ratio - 1) < 0.25), ratio  # 300 draws: ~4 % per line, 1 sigma
