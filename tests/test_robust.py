"""Robust design: mean plus k sigma and the worst case of a tolerance box as objectives;
relative and uniform tolerances against Monte Carlo.

The robust raft: the mean power into the foundation over 100-500 rad/s (dB), varying the
raft's first elastic frequency, both isolator sets' stiffness uniform within +-20 %.
"""

import warnings

import numpy as np
import pytest

import vibropower as vp
from vibropower import design
from vibropower import uncertainty as vu

W = vp.log_sweep(10.0, 400.0, 40)


def spring_mass(x):
    """A 2 kg mass on a spring of stiffness x["k"] and loss factor x["eta"], driven."""
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(x["k"], x["eta"], ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", 5.0)
    return a


OBJ = design.MeanPower("s", band=(20.0, 200.0), db=True)


def test_a_uniform_tolerance_has_the_half_width_over_root_3():
    t = design.tolerance(("uniform relative", 0.2))
    assert t.std(-5.0) == pytest.approx(0.2 * 5.0 / np.sqrt(3.0), rel=1e-15)
    assert t.half_width(5.0) == pytest.approx(1.0)
    assert design.tolerance(("relative", 0.1)).std(3.0) == pytest.approx(0.3)
    assert design.tolerance(0.5).dstd(3.0) == 0.0
    draws = t.draw(10.0, np.random.default_rng(0), 20000)
    assert draws.min() >= 8.0 and draws.max() <= 12.0
    assert draws.std() == pytest.approx(t.std(10.0), rel=0.02)


def test_robust_is_the_objective_plus_k_first_order_standard_deviations():
    x = {"k": 2e4, "eta": 0.05}
    rob = design.Robust(OBJ, {"k": ("relative", 0.1), "eta": 0.01}, k=2.0)
    ev = design.evaluate(spring_mass, x, rob)
    value, std = vu.objective_std(spring_mass, x, OBJ, sigma={"k": 2e3, "eta": 0.01},
                                  frf=False)
    assert std > 0.1
    assert ev.value == pytest.approx(value + 2.0 * std, rel=1e-12)
    assert rob.std(spring_mass, x) == pytest.approx((value, std), rel=1e-12)


@pytest.mark.parametrize("sigma", [{"k": ("relative", 0.1), "eta": 0.01},
                                   {"k": ("uniform", 3e3)}])
def test_the_robust_gradient_is_a_central_difference_of_its_value(sigma):
    x = {"k": 2e4, "eta": 0.05}
    rob = design.Robust(OBJ, sigma, k=2.0)
    g = design.evaluate(spring_mass, x, rob).grad
    for n in x:
        h = 1e-5 * x[n]
        up = design.evaluate(spring_mass, {**x, n: x[n] + h}, rob).value
        dn = design.evaluate(spring_mass, {**x, n: x[n] - h}, rob).value
        assert g[n] == pytest.approx((up - dn) / (2 * h), rel=1e-5)


def test_the_worst_case_of_a_box_is_its_sampled_maximum_with_its_gradient():
    x = {"k": 2e4, "eta": 0.05}
    wc = design.WorstCase(OBJ, {"k": ("uniform relative", 0.2)}, samples=9, seed=1)
    pts = wc.points(1)[:, 0]
    assert pts[0] == 0.0 and set(pts[1:3]) == {-1.0, 1.0}   # centre and corners first
    values = [OBJ.value(spring_mass({**x, "k": 2e4 * (1 + 0.2 * u)}).solve()) for u in pts]
    value, at = wc.worst(spring_mass, x)
    assert value == pytest.approx(max(values), rel=1e-12)
    ev = design.evaluate(spring_mass, x, wc)
    h = 1e-5 * 2e4
    fd = (design.evaluate(spring_mass, {**x, "k": 2e4 + h}, wc).value
          - design.evaluate(spring_mass, {**x, "k": 2e4 - h}, wc).value) / (2 * h)
    assert ev.grad["k"] == pytest.approx(fd, rel=1e-5)


def test_relative_and_uniform_tolerances_agree_with_monte_carlo():
    a = spring_mass({"k": 2e4, "eta": 0.05})
    tol = {"s.stiffness": ("uniform relative", 0.01), "s.loss_factor": ("relative", 0.01)}
    sP = vu.power_into_std(a, "s", tolerances=tol)
    mc = vu.monte_carlo(a, 2000, seed=4, refs=["s"], tolerances=tol)
    ratio = sP / mc.std("s")
    assert np.all(np.abs(ratio - 1) < 0.04), ratio     # measured: 1.9 %, median 0.2 %
    assert np.median(np.abs(ratio - 1)) < 0.01


def test_bad_tolerances_are_refused_in_one_line():
    with pytest.raises(vp.UncertaintyError, match="kind"):
        design.tolerance(("gaussian", 0.1))
    with pytest.raises(vp.UncertaintyError, match="spread"):
        design.tolerance(("relative", -0.1))
    with pytest.raises(vp.UncertaintyError, match="samples"):
        design.WorstCase(OBJ, {"k": 1.0}, samples=0)
    with pytest.raises(vp.ParameterError, match="did you mean 'k'"):
        design.evaluate(spring_mass, {"k": 2e4, "eta": 0.05}, design.Robust(OBJ, {"kk": 1.0}))
    with pytest.raises(vp.InputError, match="Robust.k"):
        design.Robust(OBJ, {"k": 1.0}, k=-1)
    with pytest.raises(vp.InputError, match="Robust.k"):
        design.Robust(OBJ, {"k": 1.0}, k="two")
    with pytest.raises(vp.InputError, match="Robust.step"):
        design.Robust(OBJ, {"k": 1.0}, step=0.5)


# -- the robust raft ----------------------------------------------------------------------
RAFT = design.RaftBuild(omega=vp.log_sweep(100.0, 500.0, 120))
RAFT_OBJ = design.MeanPower("foundation", band=(100.0, 500.0), db=True)
FIXED = {"lower_stiffness": 4.12e6, "upper_stiffness": 1.67e6}
BOX = {k: ("uniform relative", 0.2) for k in FIXED}


def test_the_robust_raft_trades_a_little_mean_for_a_third_less_spread():
    rob = design.Robust(RAFT_OBJ, BOX, k=2.0, fixed=FIXED)
    x0, bounds = {"raft_omega1": 70.0}, {"raft_omega1": (40.0, 400.0)}
    # FIXED are the benchmark's stiffnesses, what RAFT builds by default
    nom = design.minimize(RAFT, x0, RAFT_OBJ, bounds=bounds, **RAFT.solve_kw)
    robust = design.minimize(RAFT, x0, rob, bounds=bounds, **RAFT.solve_kw)
    # nominally, the softer the raft the better: the lower bound; robustly, about 90 rad/s
    assert nom.x["raft_omega1"] == pytest.approx(40.0, rel=1e-6)
    assert 80.0 < robust.x["raft_omega1"] < 100.0
    j_n, s_n = rob.std(RAFT, nom.x, **RAFT.solve_kw)
    j_r, s_r = rob.std(RAFT, robust.x, **RAFT.solve_kw)
    assert j_r > j_n                        # the robust design is worse at the nominal point
    assert s_r < 0.75 * s_n                 # ... and a third less spread
    assert j_r + 2 * s_r < j_n + 2 * s_n - 0.3
    wc = design.WorstCase(RAFT_OBJ, BOX, samples=8, fixed=FIXED)
    assert wc.worst(RAFT, robust.x, **RAFT.solve_kw)[0] < \
        wc.worst(RAFT, nom.x, **RAFT.solve_kw)[0]
    # Monte Carlo over the +-20 % box: the spreads first order gave, within its sampling
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = {n: vu.monte_carlo(RAFT, 120, seed=7, x={**FIXED, **o.x}, sigma=BOX,
                                objective=RAFT_OBJ, **RAFT.solve_kw).values
              for n, o in (("nominal", nom), ("robust", robust))}
    for (name, s) in (("nominal", s_n), ("robust", s_r)):
        assert mc[name].std(ddof=1) == pytest.approx(s, rel=0.2), name
    assert mc["robust"].std(ddof=1) < 0.8 * mc["nominal"].std(ddof=1)

