"""Assembly model files and the CLI: [[join]], [[force]], [[velocity]]; power.csv, dofs.csv."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibropower.app.cli import main
from vibropower.core.errors import ModelFileError
from vibropower.io.model_file import load_model, parse_model
from vibropower.io.output import read_power_csv

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "two_rafts.toml"


def small(extra: str = "") -> dict:
    import tomllib

    text = """
    [sweep]
    omega_min = 10.0
    omega_max = 1000.0
    points = 40
    [[substructure]]
    name = "a"
    type = "mass"
    mass = 1.0
    [[substructure]]
    name = "b"
    type = "mass"
    mass = 2.0
    [[substructure]]
    name = "k"
    type = "spring"
    stiffness = 1e4
    loss_factor = 0.1
    ports = 1
    [[join]]
    dofs = ["a.in1", "b.in1", "k.in1"]
    [[force]]
    dof = "a.in1"
    value = "1+0.5j"
    """ + extra
    return tomllib.loads(text)


def test_small_assembly_file_solves_and_balances():
    spec = parse_model(small())
    assert spec.chain is None and spec.assembly is not None and spec.n_parts == 3
    res = spec.solve()
    assert np.allclose(res.input_power(), res.power_into("k"), rtol=1e-10)
    assert np.all(res.power_into("k") > 0)


@pytest.mark.parametrize("extra, match", [
    ("[boundary]\nforce_in = 1.0\n", "is for a chain"),
    ("[[join]]\ndofs = [\"a.in1\"]\n", "join 2: dofs must be an array of two or more"),
    ("[[join]]\ndofs = [\"a.in1\", \"zz.in1\"]\n", "join 2: .*no substructure named 'zz'"),
    ("[[force]]\ndof = \"b.nope\"\nvalue = 1\n", "'b' has no DOF 'nope'"),
    ("[[velocity]]\ndof = \"a.in1\"\nvalue = 0\n", "both a force and a prescribed velocity"),
    ("[[force]]\ndof = \"b.in1\"\nvalu = 1\n", "unknown key 'valu' .*did you mean 'value'"),
    ("[[force]]\ndof = \"b.in1\"\nvalue = \"abc\"\n", "force 2: value must be a number"),
])
def test_bad_assembly_files_name_the_entry(extra, match):
    with pytest.raises(ModelFileError, match=match):
        parse_model(small(extra), "m.toml")


def test_an_assembly_file_with_no_source_is_refused(tmp_path, capsys):
    """No [[force]] and no [[velocity]]: exit 2 in one line, no files (it wrote all-zero
    results and a summary of 'input power peak 0 W (-2880.0 dB)')."""
    data = small()
    del data["force"]
    with pytest.raises(ModelFileError, match="m.toml: no \\[\\[force\\]\\] or "
                       "\\[\\[velocity\\]\\]: nothing drives the assembly"):
        parse_model(data, "m.toml")
    import re

    model = tmp_path / "quiet.toml"  # the example without its [[force]] tables
    model.write_text(re.sub(r"\[\[force\]\]\n(?:(?!\[).*\n)*", "", EXAMPLE.read_text()))
    status = main(["run", str(model), "--out", str(tmp_path / "out"), "--no-plot"])
    err = capsys.readouterr().err
    assert status == 2 and "nothing drives the assembly" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_dotted_name_refused_in_assembly_file():
    data = small()
    data["substructure"][0]["name"] = "a.1"
    with pytest.raises(ModelFileError, match=r"substructure 1 \('a.1'\): .*contains '.'"):
        parse_model(data, "m.toml")


def test_cli_run_writes_part_and_dof_power(tmp_path, capsys):
    assert main(["run", str(EXAMPLE), "--out", str(tmp_path), "--no-plot"]) == 0
    header, table = read_power_csv(tmp_path / "power.csv")
    spec = load_model(EXAMPLE)
    assert header == ["omega_rad_s", "input_power_W", *(f"{n}_W" for n in spec.assembly.names)]
    res = spec.solve()
    assert np.array_equal(table[:, 0], res.omega)
    assert np.allclose(table[:, 1], res.input_power(), rtol=1e-15, atol=0)
    assert np.allclose(table[:, 2:], res.powers(), rtol=1e-15, atol=0)
    dheader, dtable = read_power_csv(tmp_path / "dofs.csv")
    assert dheader[1] == "pump.drive_W" and "hull.w@6.5_W" in dheader
    col = dheader.index("hull.w@6.5_W")
    assert np.allclose(dtable[:, col], res.power("hull.w@6.5"), rtol=1e-15, atol=0)
    with np.load(tmp_path / "dofs.npz", allow_pickle=False) as z:
        assert z["F"].shape == (res.omega.size, len(res.dofs))
        assert list(z["dofs"]) == list(res.dofs)
    out = capsys.readouterr().out
    assert "assembly of 9 substructures" in out and "power.csv, dofs.csv, dofs.npz" in out


def test_python_example_equals_model_file(tmp_path):
    sys.path.insert(0, str(ROOT / "examples"))
    try:
        import two_rafts
    finally:
        sys.path.pop(0)
    spec = load_model(EXAMPLE)
    res_file = spec.solve()
    res_py = two_rafts.build(res_file.omega).solve()
    for name in res_file.names:
        a, b = res_file.power_into(name), res_py.power_into(name)
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(res_file.input_power())), name
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "two_rafts.py"),
                           "--points", "50", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "two_rafts.png").stat().st_size > 10_000


def test_plot_of_an_assembly_skips_lossless_parts(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    res = load_model(EXAMPLE).solve()
    fig, ax, lines = res.plot_power(title="a $ sign")
    labels = [ln.get_label() for ln in lines]
    assert labels[0] == "input (all sources)"
    assert "into pump" not in labels and "into hull" in labels  # rigid machines: lossless
    ymin = min(np.min(ln.get_ydata()) for ln in lines)
    assert ymin > -200.0
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_cli_bands_and_netcdf_for_an_assembly(tmp_path, capsys):
    from vibropower.studies.bands import band_power

    assert main(["run", str(EXAMPLE), "--out", str(tmp_path), "--no-plot",
                 "--bands", "third-octave"]) == 0
    header, table = read_power_csv(tmp_path / "bands.csv")
    res = load_model(EXAMPLE).solve()
    assert "hull_W" in header and header[-1] == "nominal_Hz"  # last: nothing shifts
    bp = band_power(res.omega, res.powers(), "third-octave", how="mean")
    col = header.index("hull_W")
    assert np.allclose(table[:, col], bp.values[:, res.names.index("hull")], rtol=1e-12)
    pytest.importorskip("h5netcdf")
    from vibropower.io.export import read_netcdf

    assert main(["run", str(EXAMPLE), "--out", str(tmp_path / "nc"), "--no-plot",
                 "--format", "netcdf"]) == 0
    back = read_netcdf(tmp_path / "nc" / "results.nc")
    assert back.attrs["kind"] == "assembly" and list(back["part"].values) == list(res.names)
    assert np.array_equal(back["power_into"].values, res.powers())
    # issue 21, item 20: the summary says which values are peaks over the sweep (it said
    # "highest peak absorbed power", a peak of what?)
    out = capsys.readouterr().out
    assert "  input power at its peak over the sweep: " in out
    assert "  most power absorbed by one part at its peak over the sweep: 'pump_mounts', " in out


def test_an_overflowing_assembly_file_writes_nothing(tmp_path, capsys):
    """value = 1e160 N: F and V overflow to inf/NaN; exit 2 naming it, no file (issue 21,
    item 1: it exited 0 with inf in power.csv and dofs.csv)."""
    text = EXAMPLE.read_text()
    import re

    big, n = re.subn(r"(\[\[force\]\][^\[]*?value\s*=\s*)[-+0-9.eE]+", r"\g<1>1e160", text)
    assert n >= 1
    model = tmp_path / "big.toml"
    model.write_text(big)
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    err = capsys.readouterr().err
    assert "not finite" in err and "nothing written" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_cli_contributions_for_an_assembly_in_a_relative_out_dir(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(EXAMPLE), "--out", "res", "--no-plot",
                 "--contributions", "hull"]) == 0
    assert (tmp_path / "res" / "contributions-hull.csv").is_file()
    assert not (tmp_path / "res" / "res").exists()


def test_a_small_assembly_never_imports_numba():
    code = ("import sys; from vibropower.io.model_file import load_model; "
            f"load_model({str(EXAMPLE)!r}).solve(); print('numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_cli_run_in_hz_gives_assembly_files_a_frequency_column(tmp_path):
    """--unit hz: frequency_Hz after omega_rad_s in power.csv and dofs.csv, and the plot
    drawn in Hz, as for chain files."""
    import matplotlib

    matplotlib.use("Agg")
    assert main(["run", str(EXAMPLE), "--out", str(tmp_path), "--unit", "hz"]) == 0
    for name in ("power.csv", "dofs.csv"):
        header, table = read_power_csv(tmp_path / name)
        assert header[:2] == ["omega_rad_s", "frequency_Hz"], name
        np.testing.assert_allclose(table[:, 1], table[:, 0] / (2 * np.pi), rtol=1e-15)
    assert (tmp_path / "power.png").exists()
    from vibropower.app.plotting import plot_spectra

    _, ax, lines = plot_spectra(np.array([2 * np.pi, 4 * np.pi]), {"a": np.ones(2)},
                                unit="hz")
    np.testing.assert_allclose(lines[0].get_xdata(), [1.0, 2.0])
    assert "Hz" in ax.get_xlabel()


def test_part_names_with_any_text_are_written_and_read_back(tmp_path):
    """Non-ASCII names (they ended the run with 'internal error: UnicodeEncodeError') and
    a comma in a name (quoted in the header; read back by split(',') as two names)."""
    text = EXAMPLE.read_text()
    text = text.replace('"pump"', '"pümp, fwd"').replace('"pump.', '"pümp, fwd.')
    model = tmp_path / "u.toml"
    model.write_text(text, encoding="utf-8")
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot",
                 "--bands", "octave"]) == 0
    header, table = read_power_csv(tmp_path / "o" / "power.csv")
    assert header[2] == "pümp, fwd_W" and len(header) == table.shape[1]
    assert "pümp, fwd_W" in (tmp_path / "o" / "bands.csv").read_text(encoding="utf-8")
