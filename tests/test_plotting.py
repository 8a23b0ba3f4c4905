"""Plots: power levels in dB re 1e-12 W on a log omega axis, returning matplotlib objects."""

from __future__ import annotations

import numpy as np
import pytest
from model_runs import MASS_MODEL, write_model

import vibropower as vp
from vibropower.app.cli import main
from vibropower.app.plotting import plot_power, plot_spectra, raft_figure
from vibropower.studies.raft import solve_raft

mpl = pytest.importorskip("matplotlib")
mpl.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


@pytest.fixture(scope="module")
def raft():
    return {w1: solve_raft(raft_omega1=w1, points=80) for w1 in (70.0, 169.0, 1200.0)}


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def test_plot_power_defaults(raft):
    res = raft[70.0]
    fig, ax, lines = res.plot_power()
    # Interface 6 (blocked end, P = 0) is left out by default.
    assert len(lines) == 5
    assert ax.get_xscale() == "log"
    assert "rad/s" in ax.get_xlabel() and "dB re 1e-12 W" in ax.get_ylabel()
    assert ax.get_legend() is not None
    assert np.array_equal(lines[0].get_xdata(), res.omega)
    assert np.allclose(lines[0].get_ydata(), vp.power_db(res.power(1)))
    assert "raft" in lines[2].get_label()
    assert fig is ax.figure


def test_plot_power_into_given_axes(raft):
    fig, ax = plt.subplots()
    f2, a2, lines = plot_power(
        raft[70.0], interfaces=[1, 5], ax=ax, labels=["in", "out"], title="t", color="k"
    )
    assert (f2, a2) == (fig, ax)
    assert [ln.get_label() for ln in lines] == ["in", "out"]
    assert ax.get_title() == "t" and lines[1].get_color() == "k"
    with pytest.raises(vp.InputError):
        plot_power(raft[70.0], interfaces=[1, 5], labels=["only one"])


def test_plot_spectra_levels():
    w = np.array([1.0, 10.0, 100.0])
    with pytest.warns(vp.NumericalWarning, match="zero or negative power at 1 of 3"):
        _, ax, lines = plot_spectra(w, {"a": np.array([1e-12, 1e-6, 0.0])}, styles=["--"])
    assert np.allclose(lines[0].get_ydata()[:2], [0.0, 60.0])
    assert np.isfinite(lines[0].get_ydata()[2])  # zero power is floored, not -inf
    assert lines[0].get_linestyle() == "--"


@pytest.mark.parametrize("number, n_lines", [(5, 2), (6, 2), (7, 2)])
def test_raft_figures(raft, number, n_lines):
    fig, ax, lines = raft_figure(number, raft)
    assert len(lines) == n_lines
    assert f"Figure {number}" in ax.get_title()
    labels = " ".join(ln.get_label() for ln in lines)
    if number == 7:
        assert "P_1" in labels and "P_5" in labels
    else:
        assert "70" in labels and ("169" if number == 5 else "1200") in labels


def test_raft_figure_needs_its_solves(raft):
    with pytest.raises(vp.InputError, match="1200"):
        raft_figure(6, {70.0: raft[70.0]})
    with pytest.raises(vp.InputError):
        raft_figure(8, raft)


# -- titles, figures 5 and 6, zero power (issue 10) ----------------------------------------
def test_mathtext_in_a_title_is_text(tmp_path, capsys):
    """A '$' in a model's title or a part's name is drawn as text, not parsed as
    mathtext (reliability round 2, item 6)."""
    named = MASS_MODEL.replace("mass = 1.0", "mass = 1.0\nname = '$a$^'")
    text = 'title = "bad $x^$ math"\n' + named
    out = tmp_path / "o"
    assert main(["run", str(write_model(tmp_path, text)), "--out", str(out)]) == 0
    assert (out / "power.png").read_bytes()[:4] == b"\x89PNG"
    assert "bad $x^$ math" in capsys.readouterr().out


def test_raft_figures_differ_and_explain_omega1():
    """Figures 5 and 6 have their own titles, the same line styles, and say what Omega1 is
    (reliability round 2, item 18)."""
    results = {w1: solve_raft(raft_omega1=w1, points=30) for w1 in (70.0, 169.0, 1200.0)}
    titles, styles70 = [], []
    for number in (5, 6):
        fig, ax, lines = raft_figure(number, results)
        titles.append(ax.get_title())
        styles70 += [ln.get_linestyle() for ln in lines if "= 70 rad/s" in ln.get_label()]
        assert any("first elastic natural frequency" in t.get_text() for t in ax.texts)
        plt.close(fig)
    assert titles[0] != titles[1]
    assert styles70 == ["-", "-"]


def test_zero_power_is_warned_and_keeps_a_sane_axis():
    """An interface with no power is warned about and does not stretch the dB axis
    (reliability round 2, item 18)."""
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Damper(3.0, ports=1)], omega=[1.0, 10.0, 100.0])
    res = chain.solve(force_in=1.0, velocity_out=[])
    with pytest.warns(vp.NumericalWarning, match="P_3 carries no power") as said:
        fig, ax, lines = res.plot_power(interfaces=[1, 3])
    assert said[0].filename == __file__  # the caller's line, through the provider's slot
    plt.close(fig)
    with pytest.warns(vp.NumericalWarning, match="P_3 carries no power") as said:
        fig, ax, lines = plot_power(res, interfaces=[1, 3])
    assert said[0].filename == __file__  # and called directly
    assert np.min(lines[1].get_ydata()) >= np.min(lines[0].get_ydata()) - 20.0 - 1e-9
    assert ax.get_ylim()[0] > -1000
    plt.close(fig)
