"""Tolerances and FRF noise read from model files, and the ``_std`` columns of ``vibropower run``.

A ``tolerance`` table names a model's parameters (``model.parameter_names()``); a measured
part's noise is a variance array of its .npz, or its coherence and number of averages.
The CLI writes first-order standard deviations under both; they are checked against the
functions of ``vibropower.uncertainty`` called on the same system and against Monte Carlo.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from model_runs import one_error_line, write_model

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.app.cli import main
from vibropower.design import Tolerance
from vibropower.io.model_file import load_model
from vibropower.io.output import read_power_csv

ROOT = Path(__file__).resolve().parents[1]
RAFT = (ROOT / "examples" / "raft.toml").read_text().replace("points = 2000", "points = 80")
UPPER = "stiffness = 1.67e6    # N/m\n"
assert UPPER in RAFT


def _raft(tol: str) -> str:
    """The raft file on 80 lines with ``tol`` added to the upper isolators' table."""
    return RAFT.replace(UPPER, UPPER + tol + "\n")


def test_a_tolerance_table_gives_tolerance_records_by_part_and_parameter(tmp_path):
    spec = load_model(write_model(tmp_path, _raft(
        "tolerance.stiffness = { spread = 0.1, relative = true }\n"
        "tolerance.loss_factor = { spread = 0.05, distribution = 'uniform' }")))
    assert spec.tolerances == {
        "upper isolators.stiffness": Tolerance(0.1, relative=True),
        "upper isolators.loss_factor": Tolerance(0.05, distribution="uniform"),
    }
    # the toleranced part is its model in the chain (the others stay evaluated)
    assert isinstance(spec.chain.models[1], vp.IsolatorSet)
    assert isinstance(spec.chain.models[2], vp.Substructure)
    np.testing.assert_array_equal(spec.solve().interface_powers(), load_model(
        write_model(tmp_path, RAFT, "plain.toml")).solve().interface_powers())


def test_an_array_field_and_a_group_part_name_their_elements(tmp_path):
    text = """
[sweep]
omega_min = 10.0
omega_max = 1000.0
points = 20
[[substructure]]
name = "m"
type = "mass"
mass = 2.0
ports = 2
[[substructure]]
name = "split"
type = "rigid_body"
mass = 1.0
inertia = [1.0, 1.0, 1.0]
inputs = [{ position = [0.0, 0.0, 0.0] }]
outputs = [{ position = [-0.5, 0.0, 0.0] }, { position = [0.5, 0.0, 0.0] }]
[[substructure]]
name = "mounts"
type = "isolators"
stiffness = [1e5, 2e5]
loss_factor = 0.1
tolerance.stiffness = 1e4
[[substructure]]
name = "g"
type = "group"
[[substructure.part]]
type = "mass"
mass = 1.0
ports = 1
tolerance.mass = 0.1
[[substructure.part]]
type = "spring"
stiffness = 3e5
loss_factor = 0.05
ports = 1
[substructure.tolerance]
"parts[1].stiffness" = { spread = 0.2, relative = true }
[boundary]
force_in = 1.0
velocity_out = []
"""
    spec = load_model(write_model(tmp_path, text))
    assert spec.tolerances == {
        "mounts.stiffness[0]": Tolerance(1e4), "mounts.stiffness[1]": Tolerance(1e4),
        "g.parts[0].mass": Tolerance(0.1), "g.parts[1].stiffness": Tolerance(0.2, True)}
    s = vu.power_into_std(spec.chain, "g", tolerances=spec.tolerances, **spec.solve_kw())
    assert s.shape == (20,) and np.all(s > 0)


def test_run_writes_the_tolerances_std_columns_and_monte_carlo_agrees(tmp_path, capsys):
    path = write_model(tmp_path, _raft("tolerance.stiffness = { spread = 0.02, relative = "
                                       "true }"))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plot"]) == 0
    assert "1 parameter tolerance" in capsys.readouterr().out
    header, table = read_power_csv(tmp_path / "out" / "power.csv")
    assert header == ["omega_rad_s", *(f"P{k}_W" for k in range(1, 7)),
                      *(f"P{k}_W_std" for k in range(1, 7))]
    spec = load_model(path)
    for k in range(1, 6):
        expected = vu.power_std(spec.chain, k, tolerances=spec.tolerances, **spec.solve_kw())
        np.testing.assert_allclose(table[:, 6 + k], expected, rtol=1e-12)
    assert np.all(table[:, 12] == 0)        # the foundation's blocked end carries nothing
    # 2 % (relative) on 1.67 MN/m, not 0.02 N/m: Monte Carlo sees the same spread
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = vu.monte_carlo(spec.chain, 300, seed=5, refs=["foundation"],
                            tolerances=spec.tolerances, **spec.solve_kw())
    into = vu.power_into_std(spec.chain, "foundation", tolerances=spec.tolerances,
                             **spec.solve_kw())
    ratio = into / mc.std("foundation")
    # 300 draws estimate a standard deviation to about 4 % (one sigma)
    assert abs(np.median(ratio) - 1) < 0.1, ratio
    np.testing.assert_allclose(into, table[:, 11], rtol=1e-12)   # P6 - P5 with P6 = 0


#: A measured frame (``s1.npz``) on a grounded mount; ``{keys}`` are the frame's noise keys.
_FRAME = """
[[substructure]]
name = "frame"
type = "mobility"
file = "s1.npz"
n_in = 1
{keys}
[[substructure]]
name = "mount"
type = "spring"
stiffness = 2e5
loss_factor = 0.1
ports = 1
"""


def _data_model(tmp_path: Path, keys: str, tail: str = "[boundary]\nforce_in = 1.0\n"
                "velocity_out = []\n", name: str = "m.toml", **arrays) -> Path:
    """A chain file (or with ``tail`` an assembly file) of :data:`_FRAME`, its archive
    written with ``arrays`` (each a function of the frame's mobility)."""
    omega = vp.log_sweep(10.0, 500.0, 30)
    Y = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0], n_modes=6, mass=20.0,
                omega1=60.0, loss_factor=0.05).substructure(omega).matrix
    np.savez(tmp_path / "s1.npz", omega=omega, matrix=Y,
             **{k: v(Y) for k, v in arrays.items()})
    return write_model(tmp_path, _FRAME.format(keys=keys) + tail, name)


def test_coherence_and_averages_give_bendat_and_piersols_variance(tmp_path, capsys):
    path = _data_model(tmp_path, "coherence = 0.9\naverages = 20")
    spec = load_model(path)
    Y = spec.chain.substructures[0].matrix
    np.testing.assert_allclose(spec.chain.substructures[0].variance,
                               (1 - 0.9) * np.abs(Y) ** 2 / (0.9 * 20), rtol=1e-14)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plot"]) == 0
    header, table = read_power_csv(tmp_path / "out" / "power.csv")
    assert header[-3:] == ["P1_W_std", "P2_W_std", "P3_W_std"]
    np.testing.assert_allclose(table[:, -2], spec.solve().power_std(2), rtol=1e-12)


def test_a_variance_array_and_a_coherence_array_of_the_archive(tmp_path):
    path = _data_model(tmp_path, 'variance = "var"', var=lambda Y: 0.01 * np.abs(Y) ** 2)
    sub = load_model(path).chain.substructures[0]
    np.testing.assert_allclose(sub.variance, 0.01 * np.abs(sub.matrix) ** 2, rtol=1e-15)
    g2 = np.linspace(0.5, 1.0, 30)[:, None, None]
    path = _data_model(tmp_path, 'coherence = "g2"\naverages = 4',
                       g2=lambda Y: np.broadcast_to(g2, Y.shape))
    sub = load_model(path).chain.substructures[0]
    np.testing.assert_allclose(sub.variance, (1 - g2) * np.abs(sub.matrix) ** 2 / (g2 * 4),
                               rtol=1e-14)
    assert np.all(sub.variance[-1] == 0)     # coherence 1: no noise


BAD_TOLERANCES = {
    "unknown parameter": ("tolerance.stifness = 0.1",
                          "substructure 2 ('upper isolators'): tolerance: unknown parameter "
                          "'stifness' (did you mean 'stiffness'?)"),
    "negative spread": ("tolerance.stiffness = { spread = -0.1, relative = true }",
                        "tolerance.stiffness: spread must be a finite number >= 0, got -0.1"),
    "negative sigma": ("tolerance.loss_factor = -0.01",
                       "tolerance.loss_factor: spread must be a finite number >= 0"),
    "unknown tolerance key": ("tolerance.stiffness = { sprad = 0.1 }",
                              "unknown key 'sprad' (did you mean 'spread'?)"),
    "unknown distribution": ("tolerance.stiffness = { spread = 0.1, distribution = 'gauss' }",
                             "distribution must be one of 'normal', 'uniform'"),
    "tolerance not a number": ("tolerance.stiffness = 'ten percent'",
                               "tolerance.stiffness must be a standard deviation"),
}


@pytest.mark.parametrize("kind", sorted(BAD_TOLERANCES))
def test_a_bad_tolerance_is_one_line_naming_the_field(tmp_path, capsys, kind):
    tol, needle = BAD_TOLERANCES[kind]
    path = write_model(tmp_path, _raft(tol), "bad.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert line.startswith("vibropower: error: bad.toml: substructure 2 ('upper isolators')")
    assert needle in line, line
    assert not (tmp_path / "out").exists()


BAD_NOISE = {
    "coherence above 1": ("coherence = 1.2\naverages = 10",
                          "coherence must be in (0, 1], got 1.2"),
    "coherence 0": ("coherence = 0.0\naverages = 10", "coherence must be in (0, 1], got 0.0"),
    "coherence array outside [0, 1]": ('coherence = "g2"\naverages = 10',
                                       "coherence must be in (0, 1], got -0.5"),
    "coherence without averages": ("coherence = 0.9", "missing required key 'averages'"),
    "averages without coherence": ("averages = 10", "averages needs coherence"),
    "zero averages": ("coherence = 0.9\naverages = 0", "averages must be an integer >= 1"),
    "variance and coherence": ('variance = "var"\ncoherence = 0.9\naverages = 3',
                               "give variance or coherence (with averages), not both"),
    "variance array missing": ('variance = "vars"',
                               "variance: data file 's1.npz' holds no array 'vars'"),
    "negative variance": ('variance = "neg"', "'neg' must be finite and >= 0"),
    "variance of another shape": ('variance = "short"',
                                  "must be a real array of the matrix's shape (30, 2, 2)"),
    "tolerance on a measured part": ("tolerance.matrix = 0.1",
                                     "tolerance: a measured part has no model parameters"),
}


@pytest.mark.parametrize("kind", sorted(BAD_NOISE))
def test_bad_frf_noise_is_one_line_naming_the_field(tmp_path, capsys, kind):
    keys, needle = BAD_NOISE[kind]
    path = _data_model(tmp_path, keys, var=lambda Y: np.abs(Y) ** 2,
                       neg=lambda Y: -np.abs(Y) ** 2, short=lambda Y: np.abs(Y[:-1]) ** 2,
                       g2=lambda Y: np.full(Y.shape, -0.5))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert re.match(r"vibropower: error: m\.toml: substructure 1 \('frame'\)", line), line
    assert needle in line, line
    assert not (tmp_path / "out").exists()


def test_the_documented_tolerance_example_reads_and_propagates(tmp_path):
    doc = (ROOT / "docs" / "model-files.md").read_text()
    block = next(b.split("```")[0] for b in doc.split("```toml\n")[1:]
                 if "tolerance.omega1" in b.split("```")[0])
    spec = load_model(write_model(tmp_path, block))
    assert spec.tolerances == {
        "mounts.stiffness[0]": Tolerance(0.1, True), "mounts.stiffness[1]": Tolerance(0.1, True),
        "mounts.loss_factor": Tolerance(0.03),
        "deck.omega1": Tolerance(0.05, True, "uniform")}
    s = vu.input_power_std(spec.chain, tolerances=spec.tolerances, **spec.solve_kw())
    assert np.all(np.isfinite(s)) and np.all(s > 0)


def test_an_assembly_files_tolerances_reach_power_dofs_and_bands_csv(tmp_path, capsys):
    text = (ROOT / "examples" / "two_rafts.toml").read_text().replace("points = 600",
                                                                       "points = 60")
    text = text.replace("stiffness = 5.0e6\n", "stiffness = 5.0e6\ntolerance.stiffness = "
                        "{ spread = 0.2, relative = true, distribution = 'uniform' }\n", 1)
    path = write_model(tmp_path, text, "two.toml")
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-plot", "--bands", "octave"]) == 0
    spec = load_model(path)
    assert spec.tolerances == {"raft1_mounts.stiffness": Tolerance(0.2, True, "uniform")}
    kw = {"tolerances": spec.tolerances, **spec.solve_kw()}
    asm = spec.assembly
    header, table = read_power_csv(out / "power.csv")
    names = list(asm.names)
    assert header[-len(names) - 1:] == ["input_power_W_std", *(f"{n}_W_std" for n in names)]
    np.testing.assert_allclose(table[:, header.index("input_power_W_std")],
                               vu.input_power_std(asm, **kw), rtol=1e-12)
    hull = vu.power_into_std(asm, "hull", **kw)
    assert np.max(hull) > 0
    np.testing.assert_allclose(table[:, header.index("hull_W_std")], hull, rtol=1e-12)
    header, table = read_power_csv(out / "dofs.csv")
    std_cols = [c for c in header if c.endswith("_W_std")]
    assert len(std_cols) == (len(header) - 1) // 2
    ref = std_cols[0][:-len("_W_std")]
    np.testing.assert_allclose(table[:, header.index(std_cols[0])],
                               vu.power_std(asm, ref, **kw), rtol=1e-12)
    bands = (out / "bands.csv").read_text().splitlines()
    cols = bands[0].split(",")
    assert "hull_W_std" in cols
    _, expected = vu.band_power_std(asm, "hull", "octave", "mean", **kw)
    got = [float(r.split(",")[cols.index("hull_W_std")]) for r in bands[1:]]
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_a_uff_parts_coherence_gives_its_noise_on_the_sweep(tmp_path, capsys):
    from vibropower.io.uff import write_uff

    w = vp.log_sweep(10.0, 500.0, 40)
    s = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0], n_modes=6, mass=20.0,
                omega1=60.0, loss_factor=0.3).substructure(w)
    s = vp.Substructure.from_mobility(w, s.matrix, 1, name="m", dofs=["1:z", "2:z"])
    write_uff(tmp_path / "m.uff", s)
    body = """
[sweep]
omega_min = 20.0
omega_max = 400.0
points = 25
[[substructure]]
name = "machine"
type = "uff"
file = "m.uff"
inputs = ["1:z"]
outputs = ["2:z"]
{noise}
[[substructure]]
type = "spring"
stiffness = 1e5
loss_factor = 0.1
ports = 1
[boundary]
force_in = 1.0
velocity_out = []
"""
    spec = load_model(write_model(tmp_path, body.format(noise="coherence = 0.95\naverages = 30")))
    sub = spec.chain.substructures[0]
    assert sub.omega.size == 25                       # resampled onto the sweep
    np.testing.assert_allclose(sub.variance, 0.05 * np.abs(sub.matrix) ** 2 / (0.95 * 30),
                               rtol=1e-14)
    for noise, needle in (("coherence = 1.5\naverages = 30", "coherence must be in (0, 1]"),
                          ("averages = 30", "averages needs coherence"),
                          ("coherence = 0.9\naverages = 0", "averages must be an integer >= 1")):
        path = write_model(tmp_path, body.format(noise=noise), "bad.toml")
        assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
        line = one_error_line(capsys)
        assert "substructure 1 ('machine')" in line and needle in line, line


def test_coherence_on_an_impedance_part_is_refused(tmp_path, capsys):
    """A coherence belongs to a matrix measured entry by entry (a mobility): an
    impedance's entries' noise is not ``(1 - g2) |Z|^2 / (g2 n)``."""
    path = _data_model(tmp_path, "coherence = 0.9\naverages = 20")
    path.write_text(path.read_text().replace('type = "mobility"', 'type = "impedance"'))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "coherence is a measured mobility's: give this impedance matrix's noise as " \
        "variance" in line, line
    assert not (tmp_path / "out").exists()


def test_a_parameter_given_twice_is_refused_naming_both_keys(tmp_path, capsys):
    """``tolerance.stiffness`` (every element) with ``tolerance."stiffness[0]"``: the
    later key silently replaced the earlier for element 0, in file order."""
    text = (ROOT / "examples" / "two_rafts.toml").read_text().replace("points = 600",
                                                                       "points = 20")
    text = text.replace("stiffness = 5.0e6\n", "stiffness = [5.0e6, 5.0e6]\n"
                        "tolerance.stiffness = 1e5\n" + "tolerance.\"stiffness[0]\" = 2e5\n", 1)
    path = write_model(tmp_path, text, "two.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "tolerance: 'stiffness[0]' is given twice (by tolerance.stiffness and " \
        "tolerance.stiffness[0])" in line, line


def test_a_spread_that_overflows_is_refused_and_nothing_is_written(tmp_path, capsys):
    """A tolerance of 1e219 kg on a 2 kg mass: the powers are finite, their first-order
    spreads are not; the _std columns wrote inf and NaN (a fuzzed model file found it)."""
    path = write_model(tmp_path, """
[sweep]
omega_min = 2.0
omega_max = 200.0
points = 7
[[substructure]]
name = "m"
type = "mass"
mass = 2.0
ports = 2
tolerance.mass = 1e219
[[substructure]]
type = "isolators"
stiffness = [1e4]
loss_factor = 0.1
[boundary]
force_in = 1.0
velocity_out = [0.0]
""")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys)
    assert "_std, the first-order standard deviation of" in line and "nothing written" in line
    assert not (tmp_path / "out").exists()


def test_the_std_columns_share_one_nominal_solve(tmp_path, capsys, monkeypatch):
    """Every _std column of an assembly run is one adjoint on one nominal solve: the
    two rafts with --bands took 54 solves (one per column) and now take 3 (the run's,
    the columns', the bands'), with the same numbers."""
    text = (ROOT / "examples" / "two_rafts.toml").read_text().replace("points = 600",
                                                                       "points = 40")
    text = text.replace("stiffness = 5.0e6\n", "stiffness = 5.0e6\ntolerance.stiffness = "
                        "{ spread = 0.2, relative = true }\n", 1)
    path = write_model(tmp_path, text, "two.toml")
    solves = []
    real = vp.Assembly.solve
    monkeypatch.setattr(vp.Assembly, "solve", lambda self, *a, **k: (
        solves.append(1), real(self, *a, **k))[1])
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plot",
                 "--bands", "octave"]) == 0
    assert len(solves) == 3
    spec = load_model(path)
    table = np.loadtxt(tmp_path / "out" / "power.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "out" / "power.csv").read_text().splitlines()[0].split(",")
    want = vu.power_into_std(spec.assembly, "hull", tolerances=spec.tolerances,
                             **spec.solve_kw())
    np.testing.assert_allclose(table[:, header.index("hull_W_std")], want, rtol=1e-12)


@pytest.mark.parametrize("lines", ["independent", "correlated", "bound"])
def test_run_lines_sets_the_band_std_columns_correlation(tmp_path, capsys, lines):
    """``vibropower run --bands octave --lines L`` writes the bands.csv ``_std`` columns of
    ``vu.band_power_std(..., lines=L)``; the three differ on a measured frame."""
    path = _data_model(tmp_path, 'variance = "var"', tail="""[[join]]
dofs = ["frame.out1", "mount.in1"]
[[force]]
dof = "frame.in1"
value = 1.0
""", name="asm.toml", var=lambda Y: 0.01 * np.abs(Y) ** 2)
    out = tmp_path / f"out-{lines}"
    assert main(["run", str(path), "--out", str(out), "--no-plot", "--bands", "octave",
                 "--lines", lines]) == 0
    header, table = read_power_csv(out / "bands.csv")
    spec = load_model(path)
    res = spec.solve()
    want = {ln: vu.band_power_std(res, "mount", "octave", "mean", lines=ln)[1]
            for ln in ("independent", "correlated", "bound")}
    np.testing.assert_allclose(table[:, header.index("mount_W_std")], want[lines], rtol=1e-12)
    assert not np.allclose(want["independent"], want["bound"], rtol=1e-3)
    assert np.all(want["bound"] >= want[lines] * (1 - 1e-12))


def test_run_lines_without_bands_is_one_line_and_writes_nothing(tmp_path, capsys):
    path = _data_model(tmp_path, 'variance = "var"', var=lambda Y: 0.01 * np.abs(Y) ** 2)
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--lines", "bound"]) == 2
    assert "give --bands too" in one_error_line(capsys)
    assert not (tmp_path / "o").exists()
