"""Standard deviations in the outputs: ``_std`` columns of the power and band CSVs, band
confidence intervals, shaded bands in the plots; nothing changes without a variance."""

import io
import warnings

import matplotlib
import numpy as np
import pytest

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.io.output import (
    dofs_power_csv_writer,
    parts_power_csv_writer,
    power_csv_writer,
    read_power_csv,
)
from vibropower.studies.bands import band_power, bands_csv_writer

matplotlib.use("Agg")

W = vp.log_sweep(10.0, 400.0, 40)


def frame(variance=True):
    beam = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0, 1.8], n_modes=8,
                   mass=20.0, omega1=60.0, loss_factor=0.05)
    Y = beam.substructure(W).matrix
    return vp.Substructure.from_mobility(W, Y, 1, name="frame", dofs=["a", "b", "c"],
                                         variance=(0.01 * np.abs(Y)) ** 2 if variance
                                         else None)


def mounted(variance=True):
    a = vp.Assembly(omega=W)
    a.add(frame(variance))
    a.add(vp.Spring(2e5, 0.1, ports=1, name="m1"))
    a.add(vp.Spring(3e5, 0.1, ports=1, name="m2"))
    a.join("frame.b", "m1.in1")
    a.join("frame.c", "m2.in1")
    a.force("frame.a", 10.0)
    return a.solve()


def chain(variance=True):
    f = frame(variance)
    return vp.Chain([f, vp.IsolatorSet(2e5, 0.1, 0.0, count=2, name="mounts")],
                    omega=W).solve(
        force_in=10.0, velocity_out=0)


def written(writer, tmp_path, name="out.csv"):
    path = tmp_path / name
    with open(path, "wb") as fh:
        writer(fh)
    return read_power_csv(path)


def test_parts_csv_gains_std_columns_after_the_others_equal_to_the_results(tmp_path):
    res = mounted()
    plain_header, plain = written(parts_power_csv_writer(mounted(False)), tmp_path, "a.csv")
    header, table = written(parts_power_csv_writer(res), tmp_path, "b.csv")
    n = len(plain_header)
    assert header[:n] == plain_header                  # the positional columns stay put
    assert header[n:] == [f"{c}_std" for c in plain_header[1:]]
    np.testing.assert_array_equal(table[:, :n], plain)  # the same powers
    np.testing.assert_allclose(table[:, header.index("m1_W_std")], res.power_into_std("m1"),
                               rtol=1e-15)
    np.testing.assert_allclose(table[:, header.index("input_power_W_std")],
                               res.input_power_std(), rtol=1e-15)
    assert np.all(table[:, header.index("frame_W_std")] > 0)


def test_dofs_csv_std_columns_are_the_dof_powers_std(tmp_path):
    res = mounted()
    header, table = written(dofs_power_csv_writer(res), tmp_path)
    std_cols = [c for c in header if c.endswith("_W_std")]
    assert std_cols and header[-len(std_cols):] == std_cols
    for c in std_cols:
        ref = c[: -len("_W_std")]
        np.testing.assert_allclose(table[:, header.index(c)], res.power_std(ref), rtol=1e-15)
    assert not any(c.endswith("_std") for c in written(
        dofs_power_csv_writer(mounted(False)), tmp_path, "p.csv")[0])


def test_chain_power_csv_std_columns(tmp_path):
    res = chain()
    header, table = written(power_csv_writer(res, unit="hz"), tmp_path)
    assert header == ["omega_rad_s", "frequency_Hz", "P1_W", "P2_W", "P3_W",
                      "P1_W_std", "P2_W_std", "P3_W_std"]
    np.testing.assert_allclose(table[:, 5], res.power_std(1), rtol=1e-15)
    np.testing.assert_allclose(table[:, 6], res.power_std(2), rtol=1e-15)
    assert np.all(table[:, 7] == 0)                    # the blocked end carries no power
    plain = written(power_csv_writer(chain(False), unit="hz"), tmp_path, "p.csv")[0]
    assert plain == header[:5]


def test_band_std_of_independent_lines_and_its_interval_and_csv_columns(tmp_path):
    w = vp.hz_to_rad(np.linspace(800.0, 1300.0, 501))
    p = np.ones(501)
    s = np.full(501, 0.1)
    bp = band_power(w, p, "third-octave", how="integral", std=s)
    # P_b = sum_f L_f P_f with L the trapezoid weights over the band: sqrt(sum L^2) s
    L = band_power(w, np.eye(501), "third-octave", how="integral").values[0]
    assert bp.std[0] == pytest.approx(0.1 * np.sqrt(np.sum(L**2)), rel=1e-12)
    lo, hi = bp.interval()
    assert hi[0] - lo[0] == pytest.approx(2 * 1.96 * bp.std[0])
    buf = io.BytesIO()
    bands_csv_writer(bp, ["P_W"])(buf)
    rows = buf.getvalue().decode().splitlines()
    assert rows[0] == "band_Hz,lower_Hz,upper_Hz,coverage,P_W,nominal_Hz,P_W_std"
    assert float(rows[1].split(",")[-1]) == bp.std[0]
    plain = io.BytesIO()
    bands_csv_writer(band_power(w, p, "third-octave", how="integral"), ["P_W"])(plain)
    assert plain.getvalue().decode().splitlines()[0].endswith("nominal_Hz")
    with pytest.raises(vp.InputError, match="carry no std"):
        band_power(w, p).interval()
    with pytest.raises(vp.InputError, match="std must be"):
        band_power(w, p, std=-s)


def test_band_power_std_returns_bands_carrying_the_std():
    a = vp.Assembly(omega=W)
    for m in (frame(), vp.Spring(2e5, 0.1, ports=1, name="m1")):
        a.add(m)
    a.join("frame.b", "m1.in1")
    a.force("frame.a", 10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        bp, std = vu.band_power_std(a, "m1", "octave")
    np.testing.assert_array_equal(bp.std, std)
    assert np.all(std > 0)


def test_plots_shade_two_sigma_where_parts_carry_variances():
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    res = mounted()
    fig, ax, lines = res.plot_power()
    shaded = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert len(shaded) == len(lines) >= 2
    # the band's upper edge is the level of P + 2 sigma of the first spectrum
    top = shaded[0].get_paths()[0].vertices[:, 1].max()
    p, s = res.input_power(), res.input_power_std()
    assert top == pytest.approx(vp.power_db(p + 2 * s).max(), rel=1e-12)
    plt.close(fig)
    fig, ax, _ = mounted(False).plot_power()
    assert not ax.collections
    plt.close(fig)
    fig, ax, lines = chain().plot_power(interfaces=[1, 2])
    assert len(ax.collections) == 2
    plt.close(fig)
    fig, ax, lines = chain().plot_power(interfaces=[1, 2, 3])   # the blocked end: no band
    assert len(ax.collections) == 2
    plt.close(fig)
    fig, ax, lines = chain().plot_power(interfaces=[1, 2], std=False)
    assert not ax.collections
    plt.close(fig)


def test_band_bars_carry_two_sigma_error_bars_in_db():
    import matplotlib.pyplot as plt

    from vibropower.studies.bands import plot_bands

    w = vp.hz_to_rad(np.geomspace(20.0, 2000.0, 400))
    p = np.full(400, 1e-6)
    bp = band_power(w, p, "octave", std=np.full(400, 1e-7))
    fig, ax, bars = plot_bands(bp)
    err = bars[0].errorbar
    assert err is not None
    segs = err.lines[2][0].get_segments()
    top = np.array([s[:, 1].max() for s in segs])
    np.testing.assert_allclose(top, vp.power_db(bp.values + 2 * bp.std), rtol=1e-12)
    plt.close(fig)
    fig, ax, bars = plot_bands(band_power(w, p, "octave"))
    assert bars[0].errorbar is None
    plt.close(fig)
