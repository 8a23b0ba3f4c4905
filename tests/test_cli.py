"""The ``vibropower`` command: raft demo, model-file runs, exit codes and error lines."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from chains import boundary, random_chain, spring_power, tiny_mass_chain
from model_runs import DAMPED_MODEL, MASS_MODEL, one_error_line, write_model

import vibropower as vp
from vibropower.app.cli import main
from vibropower.io.output import read_power_csv
from vibropower.studies.raft import solve_raft

ROOT = Path(__file__).resolve().parents[1]
RAFT_TOML = ROOT / "examples" / "raft.toml"
RAFT_HEADER = ["omega_rad_s", "P1_W", "P2_W", "P3_W", "P4_W", "P5_W"]


# -- vibropower raft -----------------------------------------------------------------------
def test_raft_command_writes_files_with_exact_headers(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["raft", "--out", str(out), "--points", "40"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(
        [
            "raft-70.csv",
            "raft-169.csv",
            "raft-1200.csv",
            "figure5.png",
            "figure6.png",
            "figure7.png",
        ]
    )
    for w1 in (70.0, 169.0, 1200.0):
        path = out / f"raft-{w1:g}.csv"
        assert path.read_text().splitlines()[0] == ",".join(RAFT_HEADER)
        header, table = read_power_csv(path)
        assert table.shape == (40, 6)
        ref = solve_raft(raft_omega1=w1, points=40)
        # %.17g round-trips float64 exactly.
        assert np.array_equal(table[:, 0], ref.omega)
        assert np.array_equal(table[:, 1:], ref.interface_powers()[:, :5])
    for n in (5, 6, 7):
        assert (out / f"figure{n}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "input power P1 peak" in text and "transmitted power P5 peak" in text
    assert "share of input power dissipated" in text and "raft " in text
    assert text.count("P1 >= P3 >= P5 at every frequency: yes") == 3
    assert not list(out.glob(".*tmp"))  # no temporary file left behind


def test_no_command_runs_the_raft_demo(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["--points", "12"]) == 0  # as `vibropower raft --points 12`
    assert "Omega1 = 1200 rad/s" in capsys.readouterr().out
    _, table = read_power_csv(tmp_path / "raft-results" / "raft-70.csv")
    assert table.shape == (12, 6)
    assert (tmp_path / "raft-results" / "figure7.png").exists()


def test_raft_options(tmp_path, capsys):
    out = tmp_path / "o"
    assert (
        main(
            [
                "raft",
                "--out",
                str(out),
                "--points",
                "25",
                "--raft-omega1",
                "70",
                "--set",
                "lower_stiffness=2e6",
                "--no-plots",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in out.iterdir()) == ["raft-70.csv"]
    _, table = read_power_csv(out / "raft-70.csv")
    ref = solve_raft(raft_omega1=70.0, points=25, lower_stiffness=2e6)
    assert np.array_equal(table[:, 1:], ref.interface_powers()[:, :5])
    capsys.readouterr()
    assert main(["raft", "--out", str(out), "--set", "lower_stifness=2e6"]) == 2
    assert "did you mean 'lower_stiffness'" in one_error_line(capsys)
    assert main(["raft", "--out", str(tmp_path / "p"), "--points", "0"]) == 2
    assert "--points" in one_error_line(capsys)
    assert not (tmp_path / "p").exists()


def test_usage_errors_help_and_version(capsys):
    assert main(["frobnicate"]) == 2
    assert "frobnicate" in one_error_line(capsys)
    assert main(["raft", "--points", "many"]) == 2
    one_error_line(capsys)
    assert main(["--help"]) == 0
    assert "raft" in capsys.readouterr().out
    assert main(["--version"]) == 0
    assert vp.__version__ in capsys.readouterr().out


# -- vibropower run ------------------------------------------------------------------------
def test_run_raft_model_file_equals_raft_command(tmp_path, capsys):
    assert main(["raft", "--out", str(tmp_path / "raft"), "--raft-omega1", "70", "--no-plots"]) == 0
    assert main(["run", str(RAFT_TOML), "--out", str(tmp_path / "run")]) == 0
    header, run = read_power_csv(tmp_path / "run" / "power.csv")
    assert header == [*RAFT_HEADER, "P6_W"]
    _, raft = read_power_csv(tmp_path / "raft" / "raft-70.csv")
    assert run.shape == (2000, 7)
    assert np.array_equal(run[:, :6], raft)
    assert np.all(run[:, 6] == 0)
    assert (tmp_path / "run" / "power.png").exists()
    with np.load(tmp_path / "run" / "interfaces.npz", allow_pickle=False) as z:
        assert list(z["names"])[2] == "raft"
        assert z["F1"].shape == (2000, 2) and z["V5"].shape == (2000, 4)
        assert z["F6"].shape == (2000, 0)
        assert int(z["case"]) == 1


def _complex_str(z: complex) -> str:
    return repr(complex(z))  # Python's shortest round-trip repr, read back by complex()


def _write_data_model(tmp_path: Path, case: int, seed: int, with_sweep: bool) -> tuple:
    rng = np.random.default_rng(seed)
    omega = vp.log_sweep(1.0, 300.0, 30)
    chain = random_chain(rng, omega, [2, 3, 3, 2], ["mobility", "series", "impedance"])
    kw = boundary(rng, chain, case)
    lines = ['title = "data chain"']
    if with_sweep:
        lines += ["[sweep]", "omega_min = 1.0", "omega_max = 300.0", "points = 30"]
    for k, s in enumerate(chain, start=1):
        np.savez(tmp_path / f"s{k}.npz", omega=omega, matrix=s.matrix)
        lines += [
            "[[substructure]]",
            f'name = "{s.name}"',
            f'type = "{s.form}"',
            f'file = "s{k}.npz"',
        ]
        if s.form != "series":
            lines.append(f"n_in = {s.n_in}")
    lines.append("[boundary]")
    for key, val in kw.items():
        lines.append(f"{key} = [{', '.join(repr(_complex_str(z)) for z in val)}]")
    path = tmp_path / "model.toml"
    path.write_text("\n".join(lines) + "\n")
    return path, chain, kw


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_run_data_chains_equal_core_solver(tmp_path, case, capsys):
    path, chain, kw = _write_data_model(tmp_path, case, seed=10 + case, with_sweep=case % 2 == 0)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert f"case {case}" in capsys.readouterr().out
    header, table = read_power_csv(out / "power.csv")
    assert header == ["omega_rad_s", "P1_W", "P2_W", "P3_W", "P4_W"]
    ref = chain.solve(**kw)
    direct = chain.solve(**kw, method="direct")
    assert np.array_equal(table[:, 0], chain.omega)
    assert np.array_equal(table[:, 1:], ref.interface_powers())
    scale = np.abs(ref.interface_powers()).max()
    assert np.max(np.abs(table[:, 1:] - direct.interface_powers())) < 1e-9 * scale
    with np.load(out / "interfaces.npz", allow_pickle=False) as z:
        for k in range(1, 5):
            assert np.array_equal(z[f"F{k}"], ref.force(k))
            assert np.array_equal(z[f"V{k}"], ref.velocity(k))
        assert np.array_equal(z["P"], ref.interface_powers())


# -- bad models: exit 2, one line, nothing written -----------------------------------------
RAFT_TEXT = RAFT_TOML.read_text()

BAD_MODELS = {
    "toml syntax": (RAFT_TEXT.replace("points = 2000", "points = = 2000"), "line 9"),
    "unknown key": (
        RAFT_TEXT.replace("stiffness = 4.12e6", "stifness = 4.12e6"),
        "did you mean 'stiffness'",
    ),
    "unknown type": (
        RAFT_TEXT.replace('type = "beam"\nbc = "free-free"', 'type = "bean"\nbc = "free-free"'),
        "'bean'",
    ),
    "wrong type": (RAFT_TEXT.replace("length = 6.0", 'length = "six"'), "length must be a number"),
    "zero mass": (RAFT_TEXT.replace("mass = 1000.0", "mass = 0.0"), "mass must be finite and > 0"),
    "negative stiffness": (
        RAFT_TEXT.replace("stiffness = 1.67e6", "stiffness = -1.67e6"),
        "'upper isolators'",
    ),
    "loss factor": (
        RAFT_TEXT.replace("loss_factor = 0.2", "loss_factor = 12.0"),
        "loss_factor must be in [0, 10)",
    ),
    "off the beam": (RAFT_TEXT.replace("6.7]", "8.7]"), "off the beam"),
    "missing key": (RAFT_TEXT.replace("omega1 = 120.0\n", ""), "foundation"),
    "boundary length": (
        RAFT_TEXT.replace("force_in = [1.0, 2.0]", "force_in = [1.0, 2.0, 3.0]"),
        "force_in has 3 values",
    ),
    "bad complex": (
        RAFT_TEXT.replace("force_in = [1.0, 2.0]", 'force_in = [1.0, "2+j3"]'),
        "force_in[1]",
    ),
    "two starts": (
        RAFT_TEXT.replace("force_in = [1.0, 2.0]", "force_in = [1.0, 2.0]\nvelocity_in = [0, 0]"),
        "both",
    ),
    "interfaces": (RAFT_TEXT.replace("count = 4\n\n# S3", "count = 3\n\n# S3"), "outputs"),
    "no boundary": (RAFT_TEXT.split("[boundary]")[0], "missing [boundary]"),
    "bad sweep": (RAFT_TEXT.replace("omega_min = 1.0", "omega_min = -1.0"), "omega_min"),
}


@pytest.mark.parametrize("kind", sorted(BAD_MODELS))
def test_bad_model_exits_2_with_one_line_and_no_files(tmp_path, capsys, kind):
    text, needle = BAD_MODELS[kind]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "bad.toml" in line
    assert needle in line
    assert not out.exists()


def test_bad_data_files(tmp_path, capsys):
    path, chain, kw = _write_data_model(tmp_path, 1, seed=3, with_sweep=True)
    out = tmp_path / "out"
    cases = []
    (tmp_path / "s2.npz").unlink()
    cases.append("not found")
    for needle in cases:
        assert main(["run", str(path), "--out", str(out)]) == 2
        assert needle in one_error_line(capsys)
    (tmp_path / "s2.npz").write_bytes(b"garbage, not a zip archive")
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "'s2.npz' is not an .npz archive" in one_error_line(capsys)
    np.savez(tmp_path / "s2.npz", omega=chain.omega, mobility=chain[1].matrix)
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "lacks array 'matrix'" in one_error_line(capsys)
    np.savez(tmp_path / "s2.npz", omega=chain.omega, matrix=chain[1].matrix[:, :, :2])
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "'matrix' must be a numeric (nf, n, n)" in one_error_line(capsys)
    np.savez(tmp_path / "s2.npz", omega=chain.omega * 1.01, matrix=chain[1].matrix)
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "differs from the chain" in one_error_line(capsys)
    np.savez(tmp_path / "s2.npz", omega=chain.omega, matrix=np.array([None] * 3, dtype=object))
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "s2.npz" in one_error_line(capsys)
    assert not out.exists()


def test_failed_run_keeps_previous_results(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(RAFT_TOML), "--out", str(out), "--no-plot"]) == 0
    before = (out / "power.csv").read_bytes()
    bad = tmp_path / "bad.toml"
    bad.write_text(RAFT_TEXT.replace("mass = 1250.0", "mass = -1.0"))
    assert main(["run", str(bad), "--out", str(out)]) == 2
    capsys.readouterr()
    assert (out / "power.csv").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["interfaces.npz", "power.csv"]


def test_missing_model_file_and_internal_error(tmp_path, capsys, monkeypatch):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    assert "model file not found" in one_error_line(capsys)

    def boom(*a, **k):
        raise RuntimeError("kaboom")

    monkeypatch.setattr("vibropower.io.model_file.ModelSpec.solve", boom)
    model = tmp_path / "raft.toml"
    shutil.copy(RAFT_TOML, model)
    assert main(["run", str(model), "--out", str(tmp_path / "o")]) == 1
    line = one_error_line(capsys)
    assert "internal error" in line and "kaboom" in line
    with pytest.raises(RuntimeError, match="kaboom"):
        main(["run", str(model), "--out", str(tmp_path / "o"), "--debug"])
    assert not (tmp_path / "o").exists()


def test_unwritable_output_is_a_clean_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert main(["run", str(RAFT_TOML), "--out", str(blocker / "sub"), "--no-plot"]) == 2
    assert "cannot write" in one_error_line(capsys)
    assert blocker.read_text() == "not a directory"


def test_numerical_warnings_become_one_line_each(tmp_path, capsys, monkeypatch):
    import warnings

    from vibropower.io.model_file import ModelSpec

    real = ModelSpec.solve

    def noisy(self, method=None):
        warnings.warn("accuracy in doubt\nat 3 frequencies", vp.NumericalWarning, stacklevel=2)
        return real(self, method)

    monkeypatch.setattr(ModelSpec, "solve", noisy)
    assert main(["run", str(RAFT_TOML), "--out", str(tmp_path), "--no-plot"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["vibropower: warning: accuracy in doubt at 3 frequencies"]
    assert (tmp_path / "power.csv").exists()


# -- no silent wrong answer, no exit 1, no litter (issue 10) -------------------------------
def test_run_of_a_negligible_mass_gives_the_spring_power(tmp_path, capsys):
    """A 1e-200 kg mass beside a spring, from a model file: no zero power, no warning
    (reliability round 2, item 1)."""
    model = write_model(tmp_path, """
[sweep]
omega_min = 1.0
omega_max = 1000.0
points = 200
[[substructure]]
type = "mass"
mass = 1e-200
ports = 2
[[substructure]]
type = "spring"
stiffness = 1e5
loss_factor = 0.05
ports = 1
[boundary]
force_in = 1.0
velocity_out = []
""")
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    _, table = vp.io.read_power_csv(tmp_path / "o" / "power.csv")
    np.testing.assert_allclose(table[:, 1], spring_power(table[:, 0], 1e5, 0.05), rtol=1e-9)
    assert "warning" not in capsys.readouterr().err


def test_non_finite_results_are_not_written(tmp_path, capsys):
    """An overflowing force: exit 2 and no file, not a CSV of inf (reliability round 2,
    item 3)."""
    model = write_model(tmp_path, """
[sweep]
omega_min = 1.0
omega_max = 100.0
points = 5
[[substructure]]
type = "mass"
mass = 1.0
ports = 2
[[substructure]]
type = "damper"
damping = 1e-3
ports = 1
[boundary]
force_in = [1e308]
velocity_out = []
""")
    out = tmp_path / "o"
    assert main(["run", str(model), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "not finite" in line and "nothing written" in line
    assert not out.exists() or not any(out.iterdir())


def test_writers_refuse_inf():
    """The result writers themselves refuse a non-finite result (reliability round 2,
    item 3)."""
    from vibropower.io.output import interfaces_npz_writer, power_csv_writer

    chain, _ = tiny_mass_chain()
    res = chain.solve(force_in=1.0, velocity_out=[], check=False)
    V1 = np.full_like(res.interface_velocities[0], np.inf)
    bad = vp.Result(res.omega, res.interface_forces, (V1, *res.interface_velocities[1:]),
                    res.names, res.case, res.method, substructures=res.substructures)
    for writer in (power_csv_writer, interfaces_npz_writer):
        with pytest.raises(vp.NonFiniteResultError, match="V1 is not finite"):
            writer(bad)


def test_numpy_warnings_do_not_leak(tmp_path, capsys):
    """An overflow inside the solve is one error line, not numpy's RuntimeWarnings
    (reliability round 2, item 10)."""
    text = MASS_MODEL.replace("mass = 1.0", "mass = 1e-300").replace(
        "force_in = 1.0", "force_in = 1e300")
    status = main(["run", str(write_model(tmp_path, text)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "not finite" in err
    assert "RuntimeWarning" not in err and "overflow encountered" not in err


def test_no_plot_flag_spellings_are_aliases(tmp_path, capsys):
    """--no-plot and --no-plots both work for run and raft (reliability round 2, item 16)."""
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(tmp_path / "a"), "--no-plots"]) == 0
    assert main(["run", str(model), "--out", str(tmp_path / "b"), "--no-plot"]) == 0
    assert main(["raft", "--out", str(tmp_path / "c"), "--points", "8", "--no-plot"]) == 0
    assert main(["raft", "--out", str(tmp_path / "d"), "--points", "8", "--no-plots"]) == 0
    for d in "abcd":
        assert not list((tmp_path / d).glob("*.png"))
    capsys.readouterr()


def test_mistyped_command_suggests(tmp_path, capsys):
    """A near miss of a command name is named, with the command meant (reliability
    round 2, item 16)."""
    assert main(["rn", str(tmp_path / "x.toml")]) == 2
    assert "unknown command 'rn' (did you mean 'run'?)" in one_error_line(capsys)
    assert main(["--points", "8", "--out", str(tmp_path / "o"), "--no-plots"]) == 0  # still raft


def test_closed_stdout_is_not_an_error(tmp_path):
    """As `vibropower raft | head -2` once head has gone: writes to stdout fail (EPIPE).
    (Reliability round 2, item 16.)"""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)  # the reader is gone before the summary is written
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "vibropower", "raft", "--points", "30", "--no-plots",
             "--out", str(tmp_path / "o")],
            stdout=w, stderr=subprocess.PIPE, text=True, timeout=120,
        )
    finally:
        os.close(w)
    assert proc.stderr == "" and proc.returncode == 0
    assert (tmp_path / "o" / "raft-70.csv").exists()


def test_run_prints_a_summary_of_the_model(tmp_path, capsys):
    """The model's size and what P_k the files hold (reliability round 2, item 16)."""
    model = write_model(tmp_path, MASS_MODEL)
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    assert "m.toml: 1 substructure, 5 frequencies" in capsys.readouterr().out
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "2 substructures" in out and "power into the last substructure, P2 into 'S2'" in out
