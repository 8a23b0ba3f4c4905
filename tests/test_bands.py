"""Octave and third-octave bands: IEC 61260-1 edges and band integrals of known spectra."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower.app.cli import main
from vibropower.io import load_model
from vibropower.studies.bands import G, band_edges, band_power, nominal_label


def test_edges_follow_the_iec_61260_1_base_10_formula():
    centres, lower, upper = band_edges("third-octave", 20.0, 20000.0)
    x = np.round(10 * np.log10(centres / 1000.0))
    assert np.allclose(centres, 1000.0 * G ** (x / 3), rtol=1e-14)
    assert np.allclose(lower, centres * G ** (-1 / 6), rtol=1e-14)
    assert np.allclose(upper, centres * G ** (1 / 6), rtol=1e-14)
    assert np.allclose(upper[:-1], lower[1:], rtol=1e-14)  # contiguous
    # values of the standard's table (exact mid-band, edges), Hz
    i = int(np.argmin(abs(centres - 31.6)))
    assert centres[i] == pytest.approx(31.6228, rel=1e-5)
    assert lower[i] == pytest.approx(28.1838, rel=1e-5)
    assert upper[i] == pytest.approx(35.4813, rel=1e-5)
    assert nominal_label(centres[i]) == "31.5"
    oc, ol, ou = band_edges("octave", 50.0, 80.0)
    assert np.allclose(oc, [63.0957], rtol=1e-5)
    assert np.allclose([ol[0], ou[0]], [44.6684, 89.1251], rtol=1e-5)
    labels = [nominal_label(c) for c in band_edges("octave", 30, 17000)[0]]
    assert labels == ["31.5", "63", "125", "250", "500", "1000", "2000", "4000", "8000", "16000"]


def test_band_integral_and_mean_of_a_linear_function_by_hand():
    # P(f) = a f + c is piecewise linear on any grid: the band integral is exact.
    a, c = 3e-3, 0.5
    f = np.linspace(100.0, 2000.0, 97)
    bp = band_power(vp.hz_to_rad(f), a * f + c, "octave", how="integral")
    f1, f2 = bp.lower_hz, bp.upper_hz
    hand = a / 2 * (f2**2 - f1**2) + c * (f2 - f1)
    assert np.allclose(bp.values, hand, rtol=1e-13)
    assert bp.labels == ("250", "500", "1000")  # 125 and 2000 Hz bands are partial
    mean = band_power(vp.hz_to_rad(f), a * f + c, "octave", how="mean")
    assert np.allclose(mean.values, a * (f1 + f2) / 2 + c, rtol=1e-13)


def test_quadratic_on_a_log_sweep_and_columns():
    f = np.geomspace(10.0, 10000.0, 20001)
    p = np.column_stack([f**2, 2 * f**2])
    bp = band_power(vp.hz_to_rad(f), p, "third-octave", how="integral")
    hand = (bp.upper_hz**3 - bp.lower_hz**3) / 3
    assert bp.values.shape == (bp.centres_hz.size, 2)
    assert np.allclose(bp.values[:, 0], hand, rtol=1e-6)
    assert np.allclose(bp.values[:, 1], 2 * hand, rtol=1e-6)


def test_partial_bands_kept_cover_only_the_sweep():
    f = np.linspace(100.0, 2000.0, 400)
    bp = band_power(vp.hz_to_rad(f), np.ones_like(f), "octave", how="integral", partial="keep")
    assert bp.labels == ("125", "250", "500", "1000", "2000")
    assert bp.coverage[0] < 1 and bp.coverage[-1] < 1 and np.all(bp.coverage[1:-1] == 1)
    assert bp.values[0] == pytest.approx(bp.upper_hz[0] - 100.0)
    mean = band_power(vp.hz_to_rad(f), np.ones_like(f), "octave", partial="keep")
    assert np.allclose(mean.values, 1.0)


def test_coarse_sweep_warns_and_bad_input():
    f = np.array([100.0, 1000.0, 10000.0])
    with pytest.warns(vp.NumericalWarning, match="fewer than 2 sweep points"):
        band_power(vp.hz_to_rad(f), np.ones(3), "third-octave")
    with pytest.raises(vp.InputError, match="bands must be one of"):
        band_power(vp.hz_to_rad(f), np.ones(3), "sixth")
    with pytest.raises(vp.InputError, match="how must be"):
        band_power(vp.hz_to_rad(f), np.ones(3), "octave", how="sum")
    with pytest.raises(vp.InputError, match="power must have shape"):
        band_power(vp.hz_to_rad(f), np.ones(4), "octave")


MODEL = """
title = "mass on spring"
[sweep]
hz_min = 5.0
hz_max = 500.0
points = 400
[[substructure]]
name = "body"
type = "mass"
mass = 10.0
ports = 2
[[substructure]]
name = "spring"
type = "spring"
stiffness = 1e6
loss_factor = 0.1
[boundary]
force_in = [1.0]
velocity_out = 0
"""


def test_cli_bands(tmp_path):
    model = tmp_path / "m.toml"
    model.write_text(MODEL)
    assert main(["run", str(model), "--out", str(tmp_path / "r"), "--bands", "third-octave"]) == 0
    header = (tmp_path / "r" / "bands.csv").read_text().splitlines()[0]
    # the nominal band last (issue 21, item 20): the columns before it keep their places
    assert header == "band_Hz,lower_Hz,upper_Hz,coverage,P1_W,P2_W,P3_W,nominal_Hz"
    table = np.loadtxt(tmp_path / "r" / "bands.csv", delimiter=",", skiprows=1)
    spec = load_model(model)
    ref = band_power(spec.omega, spec.solve().interface_powers(), "third-octave")
    assert np.array_equal(table[:, 4:-1], ref.values)
    rows = (tmp_path / "r" / "bands.csv").read_text().splitlines()[1:]
    assert [r.rsplit(",", 1)[1] for r in rows] == list(ref.labels)
    assert "31.5" in ref.labels and "315" in ref.labels  # the nominal, not 31.62, 316.2
    assert (tmp_path / "r" / "bands.png").stat().st_size > 1000
