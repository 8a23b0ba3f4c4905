"""The CLI's newer words: `vibropower dofs` (issue 21, item 20) and `--band` in the run's unit."""

from __future__ import annotations

from pathlib import Path

from vibropower.app.cli import main
from vibropower.io import load_model

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_dofs_lists_an_assemblys_labels(capsys):
    assert main(["dofs", str(EXAMPLES / "two_rafts.toml")]) == 0
    out = capsys.readouterr().out.splitlines()
    parts = load_model(EXAMPLES / "two_rafts.toml").assembly.system().parts
    assert "assembly of 9 substructures" in out[0]
    for sub, line in zip(parts, out[1:], strict=False):
        assert line.strip().startswith(f"{sub.name}:")
        for dof in sub.dofs:
            assert dof in line
    assert out[-1] == "a DOF is referenced as 'name.dof', e.g. 'pump.drive'"


def test_dofs_names_a_chains_interfaces(capsys):
    assert main(["dofs", str(EXAMPLES / "raft.toml")]) == 0
    out = capsys.readouterr().out
    assert "chain of 5 substructures (interfaces 1..6)" in out
    assert "raft: inputs (interface 3): w@0.5" in out and "outputs (interface 6): -" in out


def test_dofs_of_a_missing_file_is_one_line_and_exit_2(capsys, tmp_path):
    assert main(["dofs", str(tmp_path / "no.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]


def test_run_band_is_in_the_runs_unit(tmp_path, capsys):
    """--band 5 20 on a Hz model means 5-20 Hz (it meant rad/s, 0.8-3.2 Hz, and changed
    which mount carries most; issue 21, item 16)."""
    import csv

    import numpy as np

    from vibropower.design import contributions

    model = EXAMPLES / "machine_on_mounts.toml"
    assert main(["run", str(model), "--out", str(tmp_path), "--no-plot",
                 "--contributions", "mounts", "--band", "5", "20"]) == 0
    assert "contributions: band means over 5-20 Hz" in capsys.readouterr().out
    with open(tmp_path / "contributions-mounts.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    want = contributions(load_model(model).solve(), "mounts",
                         band=(5 * 2 * np.pi, 20 * 2 * np.pi))
    assert [r["path"] for r in rows] == [str(p) for p in want["path"]]
    np.testing.assert_allclose([float(r["mean_W"]) for r in rows], want["mean_W"], rtol=1e-15)
    assert main(["run", str(model), "--out", str(tmp_path / "bad"), "--no-plot",
                 "--contributions", "mounts", "--band", "20", "5"]) == 2
    assert "--band 20 5: give 0 <= LO < HI" in capsys.readouterr().err


def test_assembly_bands_png_leaves_out_parts_that_absorb_only_round_off(tmp_path, monkeypatch):
    """The rigid pump and generator absorb round-off only: bars down to -2900 dB were drawn
    for them (issue 21, item 17); the parts drawn are those power.png draws."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from vibropower.app import plotting

    drawn = {}
    res = load_model(EXAMPLES / "two_rafts.toml").solve()
    parts = plotting.absorbing_parts(res)
    assert "pump" not in parts and "generator" not in parts and "hull" in parts
    import vibropower.studies.bands as bands

    def spy(bp, names=None, **kw):
        drawn["names"] = list(names)
        drawn["values"] = bp.values
        return original(bp, names=names, **kw)

    original = bands.plot_bands
    monkeypatch.setattr(bands, "plot_bands", spy)
    assert main(["run", str(EXAMPLES / "two_rafts.toml"), "--out", str(tmp_path),
                 "--bands", "third-octave"]) == 0
    assert drawn["names"] == parts
    from vibropower.core.conventions import power_db

    assert power_db(drawn["values"]).min() > -100.0
    plt.close("all")
