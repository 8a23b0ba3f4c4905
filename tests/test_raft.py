"""The floating raft benchmark of the paper's section 6 (docs/raft.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from chains import max_rel_diff

import vibropower as vp
from vibropower.studies.raft import (
    RAFT_OMEGA1_VALUES,
    Group,
    RaftParameters,
    band_average_db,
    dissipation_shares,
    raft_chain,
    raft_force,
    raft_models,
    raft_parameters,
    solve_raft,
)

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def results():
    """The full benchmark sweep (2000 points) for the three raft stiffnesses."""
    return {w1: solve_raft(raft_omega1=w1) for w1 in RAFT_OMEGA1_VALUES}


@pytest.fixture(scope="module")
def direct():
    return {w1: solve_raft(raft_omega1=w1, method="direct") for w1 in RAFT_OMEGA1_VALUES}


def _band(result, k, lo, hi):
    w = result.omega
    sel = (w >= lo) & (w <= hi)
    return result.power(k)[sel]


def test_defaults_are_raft_md():
    p = RaftParameters()
    assert p.machine_masses == (2500.0, 2500.0)
    assert p.machine_pitch_inertia == (414.6, 414.6)
    assert np.allclose(p.upper_positions, [0.5, 2.5, 3.2, 5.2])
    assert np.allclose(p.foundation_positions, [1.3, 3.1, 4.9, 6.7])
    assert (p.upper_stiffness, p.upper_loss_factor, p.upper_mass) == (1.67e6, 0.3, 0.0)
    assert (p.lower_stiffness, p.lower_loss_factor, p.lower_mass) == (4.12e6, 0.2, 0.0)
    assert (p.raft_length, p.raft_mass, p.raft_omega1, p.raft_modes) == (6.0, 1000.0, 70.0, 30)
    assert (p.foundation_length, p.foundation_mass, p.foundation_omega1) == (8.0, 1250.0, 120.0)
    assert p.raft_loss_factor == p.foundation_loss_factor == 0.05
    assert (p.omega_min, p.omega_max, p.points) == (1.0, 2000.0, 2000)
    assert np.array_equal(raft_force(), [1.0, 2.0])


def test_chain_shape_and_forms():
    chain = raft_chain(np.array([10.0, 100.0]))
    assert chain.interface_sizes == (2, 4, 4, 4, 4, 0)
    assert [s.form for s in chain] == ["mobility", "series", "mobility", "series", "mobility"]
    assert chain.names == ("machines", "upper isolators", "raft", "lower isolators", "foundation")
    raft = raft_models()[2]
    shapes, freqs = raft.modes()
    assert shapes.shape == (8, 30)  # 2 rigid + 28 elastic modes at 8 terminals
    assert np.allclose(freqs[:3], [0.0, 0.0, 70.0])


def test_machine_mobility_is_paper_eq_40():
    w = np.array([3.0, 50.0])
    y = raft_models()[0].substructure(w).mobility() * (1j * w)[:, None, None]
    m, J, b = 2500.0, 414.6, 1.0
    blk = np.array([[1 / m + b * b / J, 1 / m - b * b / J], [1 / m - b * b / J, 1 / m + b * b / J]])
    m22 = np.zeros((4, 4))
    m22[:2, :2] = m22[2:, 2:] = blk
    m12 = np.array([[1, 1, 0, 0], [0, 0, 1, 1]]) / m
    assert np.allclose(y[:, :2, :2], np.eye(2) / m, rtol=1e-13, atol=0)
    assert np.allclose(y[:, :2, 2:], m12, rtol=1e-13, atol=0)
    assert np.allclose(y[:, 2:, :2], m12.T, rtol=1e-13, atol=0)
    assert np.allclose(y[:, 2:, 2:], m22, rtol=1e-13, atol=1e-18)


@pytest.mark.parametrize("w1", RAFT_OMEGA1_VALUES)
def test_power_only_dissipates_down_the_chain(results, w1):
    P = results[w1].interface_powers()
    assert results[w1].method == "emm" and results[w1].case == 1
    assert np.all(P[:, 0] > 0)
    assert np.all(P[:, 0] >= P[:, 2])
    assert np.all(P[:, 2] >= P[:, 4])
    assert np.all(P[:, 4] > 0)
    assert np.all(P[:, 5] == 0)  # the foundation has no outputs


@pytest.mark.parametrize("w1", RAFT_OMEGA1_VALUES)
def test_progressive_equals_direct(results, direct, w1):
    d = max_rel_diff(results[w1], direct[w1])
    assert d["force"] < 1e-9 and d["velocity"] < 1e-9 and d["power"] < 1e-9
    Pa, Pb = results[w1].interface_powers()[:, :5], direct[w1].interface_powers()[:, :5]
    assert np.max(np.abs(Pa - Pb) / Pb) < 1e-9


@pytest.mark.parametrize("w1", RAFT_OMEGA1_VALUES)
def test_dissipation_shares_balance(results, w1):
    s = dissipation_shares(results[w1])
    assert s.shape == (5,)
    assert np.isclose(s.sum(), 1.0, rtol=1e-12)
    assert abs(s[0]) < 1e-9  # rigid, undamped machines dissipate nothing
    assert np.all(s[1:] > 0)


def test_stiffer_raft_transmits_less_at_high_frequency(results):
    """The paper's figures 5-6: raising the raft's Omega1 lowers P5 at high frequency."""
    hi = {w1: _band(results[w1], 5, 300.0, 2000.0) for w1 in RAFT_OMEGA1_VALUES}
    mean_db = {w1: vp.power_db(np.mean(p)) for w1, p in hi.items()}
    assert mean_db[169.0] < mean_db[70.0]
    assert mean_db[1200.0] < mean_db[70.0] - 3.0
    # Per frequency, Omega1 = 1200 is below 70 over most of the band.
    assert np.mean(hi[1200.0] < hi[70.0]) > 0.8


def test_input_power_has_one_pronounced_peak_and_p5_varies_more(results):
    """The paper's figure 7: P1 is simple with one pronounced peak, P5 varies strongly."""
    res = results[70.0]
    L1, L5 = vp.power_db(res.power(1)), vp.power_db(res.power(5))
    i = int(np.argmax(L1))
    peaks = [j for j in range(1, L1.size - 1) if L1[j - 1] < L1[j] > L1[j + 1] and j != i]
    assert max(L1[j] for j in peaks) < L1[i] - 10.0
    assert np.ptp(L5) > 1.5 * np.ptp(L1)
    # The transmitted level swings up and down far more (total variation in dB).
    assert np.abs(np.diff(L5)).sum() > 1.8 * np.abs(np.diff(L1)).sum()


def test_overrides_change_the_answer_and_are_checked():
    w = np.geomspace(5, 500, 40)
    base = solve_raft(w)
    soft = solve_raft(w, lower_stiffness=1e6)
    assert not np.allclose(base.power(5), soft.power(5))
    assert raft_parameters(points=10).points == 10
    with pytest.raises(vp.InputError, match="did you mean 'lower_stiffness'"):
        raft_parameters(lower_stifness=1e6)
    with pytest.raises(vp.InputError, match="off the beam"):
        solve_raft(w, lower_positions=(0.3, 2.1, 3.9, 6.5))


def test_massive_isolators_and_points_override():
    res = solve_raft(raft_omega1=169.0, upper_mass=5.0, lower_mass=8.0, points=60)
    assert res.omega.size == 60
    chain = raft_chain(res.omega, raft_omega1=169.0, upper_mass=5.0, lower_mass=8.0)
    assert chain[1].form == "mobility"
    ref = chain.solve(force_in=[1, 2], velocity_out=0, method="direct")
    assert max_rel_diff(res, ref)["power"] < 1e-9
    P = res.interface_powers()
    assert np.all(P[:, 0] >= P[:, 2]) and np.all(P[:, 2] >= P[:, 4])


def test_group_forms():
    w = np.array([2.0, 20.0])
    sp = vp.Spring(1e4, loss_factor=0.1, ports=2)
    both_series = Group([sp, sp]).substructure(w)
    assert both_series.form == "series" and both_series.n_in == 2
    assert np.allclose(both_series.compliance()[:, 1, 1], sp.compliance(w))
    iso = vp.IsolatorSet(1e4, 0.1, mass=2.0, count=1)
    mixed = Group([sp, iso], name="mixed").substructure(w)
    assert mixed.form == "impedance"
    assert (mixed.n_in, mixed.n_out) == (2, 2)
    # inputs first: terminal order [spring in, isolator in, spring out, isolator out]
    z = mixed.impedance()
    ks = 1 / sp.compliance(w)
    assert np.allclose(z[:, 0, 2], -ks)
    assert np.allclose(z[:, 0, 3], 0) and np.allclose(z[:, 1, 2], 0)
    assert np.allclose(z[:, 1:4:2, 1:4:2], iso.substructure(w).impedance())
    with pytest.raises(vp.NotApplicableError):
        Group([sp, vp.Mass(3.0, ports=2)]).substructure(w)
    with pytest.raises(vp.InputError):
        Group([]).substructure(w)


def test_band_averages_in_the_docs_are_both_given():
    """docs/raft.md quotes the band averages over log omega and over omega, and the
    quoted numbers are the solver's (reliability round 2, item 19)."""
    text = " ".join((ROOT / "docs" / "raft.md").read_text().split())
    assert "averaged over log omega" in text and "averaged over omega itself" in text
    got = {w1: solve_raft(raft_omega1=w1) for w1 in (70.0, 169.0, 1200.0)}
    log = [band_average_db(got[w1], 5, 300.0, 2000.0, over="log") for w1 in got]
    lin = [band_average_db(got[w1], 5, 300.0, 2000.0, over="linear") for w1 in got]
    assert [f"{x:.1f}" for x in log] == ["4.2", "-0.9", "-1.4"]
    assert [f"{x:.1f}" for x in lin] == ["0.3", "-5.1", "-5.5"]
    assert "4.2 dB (Omega1 = 70), -0.9 dB (169) and -1.4 dB" in text
    assert "0.3, -5.1 and -5.5 dB" in text
