"""The raft of the uncertainty must-show, small: what a chain's numbers mean in the
first-order functions, and second order against Monte Carlo where the isolation resonance
moves through a band (benchmarks/bench_uncertainty.py runs the full size)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import vibropower as vp
from vibropower import design
from vibropower import uncertainty as vu

TOL = {"upper isolators.stiffness": 0.1 * 1.67e6, "lower isolators.stiffness": 0.1 * 4.12e6}


def raft(nf: int = 60):
    """The raft chain, its boundary values, the toleranced isolators as models and the
    other parts evaluated (the draws then rebuild only what they move)."""
    build = design.RaftBuild(omega=vp.log_sweep(5.0, 1000.0, nf))
    chain = build({})
    keep = {k.partition(".")[0] for k in TOL}
    parts = [m if s.name in keep else s
             for m, s in zip(chain.models, chain.substructures, strict=True)]
    return vp.Chain(parts, omega=chain.omega), build.solve_kw


def test_a_chains_number_means_what_the_result_accessor_means():
    """``power_into_std(chain, k)`` is the spread of ``res.power_into(k)`` (the net power
    into substructure k), ``power_std(chain, k)`` and ``band_power_std(chain, k)`` of
    ``res.power(k)`` (the interface power ``P_k``)."""
    chain, kw = raft()
    res = chain.solve(**kw)
    into3 = vu.power_into_std(chain, 3, tolerances=TOL, **kw)
    np.testing.assert_allclose(into3, vu.power_into_std(chain, "raft", tolerances=TOL, **kw),
                               rtol=1e-12)
    at3 = vu.power_std(chain, 3, tolerances=TOL, **kw)
    assert np.all(np.abs(into3 / at3 - 1) > 1e-3)   # not the interface power's
    bp, std = vu.band_power_std(chain, 3, "octave", tolerances=TOL, **kw)
    np.testing.assert_allclose(bp.values, vp.band_power(res.omega, res.power(3),
                                                        "octave").values, rtol=1e-12)
    bp_into, _ = vu.band_power_std(chain, "raft", "octave", tolerances=TOL, **kw)
    np.testing.assert_allclose(bp_into.values, vp.band_power(
        res.omega, res.power_into(3), "octave").values, rtol=1e-9)
    mc = vu.monte_carlo(chain, 3, seed=1, refs=[3, "raft"], tolerances=TOL, **kw)
    assert mc.powers[3].shape == mc.powers["raft"].shape == (3, res.omega.size)
    with pytest.raises(vp.InputError, match="substructure number must be in 1..5"):
        vu.power_into_std(chain, 6, **kw)


@pytest.fixture(scope="module")
def drawn():
    chain, kw = raft(120)
    so = vu.second_order(chain, "foundation", tolerances=TOL, bands="third-octave", **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = vu.monte_carlo(chain, 2000, seed=2, refs=["foundation"], tolerances=TOL, **kw)
    d = vp.band_power(mc.omega, mc.powers["foundation"].T, "third-octave").values
    return so, d.std(axis=1, ddof=1), d.mean(axis=1)


def test_second_order_holds_the_raft_bands_where_first_order_does_not(drawn):
    """10 % on both isolator sets: first order gives about 0.6 of the spread in the 4 Hz
    band (the isolation resonance moves through it); second order, its slope and
    curvature from the same Gauss nodes, is within 7 % of 2000 draws in every band
    (measured 0.954-1.028 over random seeds 1-5), 12.5 and 16 Hz within 6 % (0.995-1.028),
    where the adjoint's local slope beside that curvature gave 1.11 and 1.12 (200
    lines, 3000 draws)."""
    so, mc_std, mc_mean = drawn
    at = {lab: i for i, lab in enumerate(so.bands.labels)}
    assert so.std1[at["4"]] / mc_std[at["4"]] < 0.75
    r2 = so.std / mc_std
    assert np.all(np.abs(r2 - 1) < 0.07), r2
    assert abs(r2[at["12.5"]] - 1) < 0.06 and abs(r2[at["16"]] - 1) < 0.06, r2
    assert np.all(np.abs(so.mean / mc_mean - 1) < 0.03)


def test_the_second_order_slope_is_the_adjoints_for_a_small_step():
    """With a small step the quadratic is the local Taylor series: its slope term is
    first order's variance."""
    chain, kw = raft(40)
    so = vu.second_order(chain, "foundation", tolerances=TOL, step=1e-3, **kw)
    S = np.array([s**2 for s in TOL.values()])
    HS = so.hessian * S[None, None, :]
    slope = so.std**2 - 0.5 * np.einsum("nij,nji->n", HS, HS)
    np.testing.assert_allclose(np.sqrt(slope), so.std1, rtol=1e-4)
