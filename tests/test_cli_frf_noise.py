"""``[inverse] frf_noise`` of ``vibropower blocked-forces``: the errors-in-variables
compensation of ``vp.blocked_forces(..., frf_noise=...)`` from a file, as a variance or
from the coherence, the same numbers as the library's call; bad values one line, exit 2,
nothing written."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from model_runs import one_error_line
from test_cli_sources import INDICATORS, INTERFACE, _setup

import vibropower as vp
from vibropower.app.cli import main
from vibropower.uncertainty import variance_from_coherence

BASE = 'regularisation = "tikhonov"\nparameter = "gcv"\nvalidate = ["10:z"]\n'


def _library(tmp_path, **kw):
    frf = vp.FRF.from_uff(tmp_path / "bench.uff", INDICATORS, INTERFACE)
    ops = vp.Spectrum.from_csv(tmp_path / "running.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        return frf, vp.blocked_forces(frf, ops, "tikhonov", "gcv", validate=["10:z"], **kw)


def _run(tmp_path, capsys, inverse):
    cfg, _ = _setup(tmp_path, inverse=inverse)
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out), "--no-plot"]) == 0
    forces = vp.Spectrum.from_csv(out / "blocked-forces.csv", quantity="force").values
    return forces, capsys.readouterr().out


def test_frf_noise_as_a_variance_is_the_library_compensation(tmp_path, capsys):
    _setup(tmp_path)
    frf, plain = _library(tmp_path)
    v = 1e-3 * float(np.median(np.abs(frf.H) ** 2))  # 3 % of a typical FRF (1 sigma)
    forces, said = _run(tmp_path, capsys, BASE + f"frf_noise = {v!r}")
    _, want = _library(tmp_path, frf_noise=v)
    np.testing.assert_array_equal(forces, want.values)
    # the compensation is there: the forces grow where the noise attenuates them
    change = np.abs(forces - plain.values) / np.abs(plain.values)
    assert np.max(change) > 1e-3, np.max(change)
    assert "compensated for the FRF noise's attenuation" in said
    zero, said0 = _run(tmp_path, capsys, BASE + "frf_noise = 0")
    np.testing.assert_allclose(zero, plain.values, rtol=1e-12, atol=0)
    plain_run, said1 = _run(tmp_path, capsys, BASE)
    assert "FRF noise" not in said1


def test_frf_noise_from_the_coherence_is_bendat_and_piersols_estimate(tmp_path, capsys):
    forces, _ = _run(tmp_path, capsys, BASE + "frf_noise = {coherence = 0.95, averages = 20}")
    frf, _ = _library(tmp_path)
    var = variance_from_coherence(frf.H, 0.95, 20)   # every response, validation's too
    _, want = _library(tmp_path, frf_noise=var)
    np.testing.assert_array_equal(forces, want.values)
    _, weaker = _library(tmp_path, frf_noise=variance_from_coherence(frf.H, 0.99, 20))
    assert np.max(np.abs(forces - weaker.values)) > 1e-6 * np.max(np.abs(forces))


@pytest.mark.parametrize("value, words", [
    ("-1e-9", "[inverse]: frf_noise must be a variance >= 0"),
    ("nan", "[inverse]: frf_noise must be a variance >= 0"),
    ("true", "[inverse]: frf_noise must be a number"),
    ('"high"', "[inverse]: frf_noise must be a number"),
    ("[1e-9, 2e-9]", "[inverse]: frf_noise must be a number"),
    ("{coherence = 1.5, averages = 20}", "[inverse]: frf_noise: coherence must be in (0, 1]"),
    ("{coherence = 0, averages = 20}", "[inverse]: frf_noise: coherence must be in (0, 1]"),
    ("{coherence = 0.9}", "[inverse]: frf_noise: missing required key 'averages'"),
    ("{coherence = 0.9, averages = 0}", "[inverse]: frf_noise: averages must be an integer"),
    ("{coherence = 0.9, averages = 2.5}", "[inverse]: frf_noise: averages must be"),
    ("{coherence = 0.9, average = 20}", "[inverse]: frf_noise: unknown key 'average' (did you "
     "mean 'averages'?)"),
])
def test_a_bad_frf_noise_is_one_line_naming_the_key_exit_2(tmp_path, capsys, value, words):
    cfg, _ = _setup(tmp_path, inverse=BASE + f"frf_noise = {value}")
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert words in line, line
    assert "bench.toml" in line
    assert not out.exists()
