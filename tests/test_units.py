"""Hz at the edges: CSV columns, plots, summaries and warnings follow the sweep's unit."""

from __future__ import annotations

import numpy as np

import vibropower as vp
from vibropower.app.cli import in_hz, main
from vibropower.io import load_model
from vibropower.io.output import read_power_csv

BODY = """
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
HZ = "[sweep]\nhz_min = 2.0\nhz_max = 400.0\npoints = 50\n"
RAD = "[sweep]\nomega_min = 2.0\nomega_max = 400.0\npoints = 50\n"


def _run(tmp_path, text, *flags):
    model = tmp_path / "m.toml"
    model.write_text(text)
    out = tmp_path / "r"
    assert main(["run", str(model), "--out", str(out), *flags]) == 0
    return out


def test_hz_sweep_writes_frequency_hz_and_plots_in_hz(tmp_path, capsys, monkeypatch):
    captured = {}
    real = vp.Result.plot_power

    def spy(self, *a, **k):
        fig, ax, lines = real(self, *a, **k)
        captured["xlabel"], captured["x"] = ax.get_xlabel(), lines[0].get_xdata()
        return fig, ax, lines

    monkeypatch.setattr(vp.Result, "plot_power", spy)
    out = _run(tmp_path, HZ + BODY)
    header, table = read_power_csv(out / "power.csv")
    assert header == ["omega_rad_s", "frequency_Hz", "P1_W", "P2_W", "P3_W"]
    assert np.allclose(table[:, 1], np.geomspace(2.0, 400.0, 50), rtol=1e-14)
    assert np.array_equal(table[:, 1], table[:, 0] / (2 * np.pi))
    assert "Hz" in captured["xlabel"]
    assert np.allclose(captured["x"], table[:, 1], rtol=1e-15)
    summary = capsys.readouterr().out
    assert "frequencies 2 to 400 Hz" in summary and " Hz\n" in summary


def test_rad_sweep_keeps_the_old_columns_and_unit_flags(tmp_path, capsys):
    out = _run(tmp_path, RAD + BODY, "--no-plot")
    header, _ = read_power_csv(out / "power.csv")
    assert header == ["omega_rad_s", "P1_W", "P2_W", "P3_W"]
    assert "rad/s" in capsys.readouterr().out
    out = _run(tmp_path, RAD + BODY, "--no-plot", "--unit", "hz")
    assert read_power_csv(out / "power.csv")[0][1] == "frequency_Hz"
    out = _run(tmp_path, HZ.replace("points", 'unit = "rad/s"\npoints') + BODY, "--no-plot")
    assert read_power_csv(out / "power.csv")[0][1] == "P1_W"
    spec = load_model(tmp_path / "m.toml")
    assert spec.unit == "rad/s"


def test_result_frequency_hz():
    res = vp.Chain([vp.Mass(2.0)], omega=vp.hz_to_rad([1.0, 50.0])).solve(
        force_in=[1.0], velocity_out=[]
    )
    assert np.allclose(res.frequency_hz, [1.0, 50.0], rtol=1e-15)


def test_warnings_restated_in_hz(tmp_path, capsys):
    import scipy.io

    from vibropower.models.fe import euler_bernoulli_beam

    M, K, labels = euler_bernoulli_beam(10, 2.0, 2e11, 1e-7, 7850.0, 1e-3)
    scipy.io.mmwrite(tmp_path / "M.mtx", M)
    scipy.io.mmwrite(tmp_path / "K.mtx", K)
    text = HZ + """
[[substructure]]
name = "beam"
type = "fe"
mass = "M.mtx"
stiffness = "K.mtx"
loss_factor = 0.05
inputs = [0]
n_modes = 4
[boundary]
force_in = [1.0]
velocity_out = []
"""
    _run(tmp_path, text, "--no-plot")
    err = capsys.readouterr().err
    assert "past the highest kept mode" in err and " Hz)" in err and "rad/s" not in err
    assert in_hz("at 6.28319, 12.5664 rad/s; 1..10 rad/s") == "at 1, 2 Hz; 0.159155..1.59155 Hz"
