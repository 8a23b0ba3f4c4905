"""Reliability, second round (issue 10): no silent wrong answer, no exit 1, no litter.

Each test reproduces one item of the issue; the item number is in the test's name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from model_runs import DAMPED_MODEL, one_error_line, write_model

import vibropower as vp
from vibropower.app.cli import main


# -- 1: a negligible mass beside a spring -----------------------------------------------
# -- 2: a stiff spring under a light mass -----------------------------------------------
# -- 3: overflow is never written -----------------------------------------------------------
# -- 4: check() and NaN -------------------------------------------------------------------
# -- 5: a massless element at a free end ----------------------------------------------------
# -- 10: more refusals ----------------------------------------------------------------------
# -- 6: titles are text --------------------------------------------------------------------
# -- 7: deep nesting -----------------------------------------------------------------------
# -- 8: sizes with a limit -------------------------------------------------------------------
# -- 11: not a regular file --------------------------------------------------------------------
# -- 12: SIGTERM and stale temporaries -----------------------------------------------------------
def test_item12_sigterm_is_handled_like_sigint(tmp_path, capsys, monkeypatch):
    import os
    import signal

    from vibropower.io import output

    real = output.csv_writer

    def killed(columns, table):
        write = real(columns, table)

        def w(fh):
            write(fh)
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` half way through the files

        return w

    monkeypatch.setattr(output, "csv_writer", killed)
    out = tmp_path / "o"
    assert main(["raft", "--out", str(out), "--points", "20", "--no-plots"]) == 143
    assert "terminated (SIGTERM); no result file was replaced" in one_error_line(capsys)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no temporary left behind
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is restored


def test_item12_stale_temporaries_are_removed(tmp_path, capsys):
    import os
    import time

    out = tmp_path / "o"
    out.mkdir()
    dead = 2**22 + 12345  # above the default pid_max: no such process
    stale = [out / f".raft-70.csv.vp{dead}-x1y2.tmp", tmp_path / f".o.vp{dead}-abcd.new"]
    stale[0].write_bytes(b"x" * 1000)
    stale[1].mkdir()
    legacy = out / ".raft-169.csv.k3j4h5g6.tmp"  # the old naming, an hour old
    legacy.write_bytes(b"y")
    old = time.time() - 7200
    os.utime(legacy, (old, old))
    fresh = out / ".raft-1200.csv.a1b2c3d4.tmp"  # perhaps another run's, in progress
    fresh.write_bytes(b"z")
    assert main(["raft", "--out", str(out), "--points", "20", "--no-plots"]) == 0
    capsys.readouterr()
    assert not any(p.exists() for p in (*stale, legacy))
    assert fresh.exists()


# -- 13: the result set is replaced whole ----------------------------------------------------------
def _files(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_item13_interrupted_run_leaves_the_old_set_whole(tmp_path, capsys, monkeypatch):
    from vibropower.io import atomic

    out = tmp_path / "o"
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    (out / "notes.txt").write_text("mine")  # a user's file beside the results
    before = _files(out)
    model.write_text(DAMPED_MODEL.replace("mass = 1.0", "mass = 2.0"))

    def interrupted(a, b):
        raise KeyboardInterrupt  # after every new file is complete, before the swap

    monkeypatch.setattr(atomic, "_exchange", interrupted)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 130
    assert "no result file was replaced" in one_error_line(capsys)
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml", "o"]
    monkeypatch.undo()
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    after = _files(out)
    assert after["notes.txt"] == b"mine"
    assert after["power.csv"] != before["power.csv"]
    assert after["interfaces.npz"] != before["interfaces.npz"]


def test_item13_held_interrupt_between_renames_is_reported_truly(tmp_path, capsys, monkeypatch):
    """With a subdirectory in the output, files are renamed one by one: an interrupt then
    waits for the last rename, and the message says the new set was written."""
    import os
    import signal

    out = tmp_path / "o"
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    (out / "sub").mkdir()
    model.write_text(DAMPED_MODEL.replace("mass = 1.0", "mass = 2.0"))
    real = os.replace
    calls = []

    def replace(a, b):
        calls.append(b)
        real(a, b)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # between the two renames

    monkeypatch.setattr(os, "replace", replace)
    # as in a terminal: a shell's background job (CI runners, `cmd &`) inherits SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        status = main(["run", str(model), "--out", str(out), "--no-plot"])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status == 130
    assert "interrupted; after the result files were written" in one_error_line(capsys)
    assert len(calls) == 2
    monkeypatch.undo()
    ref = vp.io.load_model(model).solve()
    _, table = vp.io.read_power_csv(out / "power.csv")
    with np.load(out / "interfaces.npz") as z:
        np.testing.assert_array_equal(z["P"], ref.powers())
    np.testing.assert_array_equal(table[:, 1:], ref.powers())


# -- 14, 15: citations and licence -------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]


def _project_texts():
    import subprocess

    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    for name in names:
        if name.endswith((".py", ".md", ".toml")):
            yield name, (ROOT / name).read_text()


def test_item14_cited_files_exist_and_the_paper_is_cited(capsys):
    import re

    for name, text in _project_texts():
        for ref in re.findall(r"\b(?:docs|benchmarks|examples)/[\w./-]+\.(?:md|toml|py)", text):
            assert (ROOT / ref).exists(), f"{name} cites {ref}, which does not exist"
    for name in ("README.md", "docs/theory.md", "docs/raft.md", "src/vibropower/__init__.py"):
        text = " ".join((ROOT / name).read_text().split())
        assert "Xiong" in text and "Journal of Sound and Vibration" in text and "2001" in text
    assert main(["raft", "--help"]) == 0
    assert "docs/raft.md" in capsys.readouterr().out


def test_item14_seed_means_a_random_seed_only():
    import re

    # the refactored solver files are left to their owners (issue 10 report)
    others = ("src/vibropower/solvers/", "src/vibropower/solvers/incremental.py",
              "src/vibropower/solvers/subsystem.py", "src/vibropower/studies/periodic.py")
    for name, text in _project_texts():
        if name.startswith(others):
            continue
        for line in text.splitlines():
            if re.search(r"\bseed'?s?\b", line, re.IGNORECASE):
                assert re.search(r"rng|random|seed\s*[=%,):]|\(seed\)|\"seed\"|seed = |"
                                 r"for seed|seed in|--seed|\.seed|\{seed\}", line), \
                f"{name}: {line.strip()}"


def test_item15_licence():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text()


# -- 16: the command line's rough edges ----------------------------------------------------------
# -- 17: short reprs ----------------------------------------------------------------------------
def test_item17_reprs_are_short():
    rng = np.random.default_rng(17)
    w = vp.log_sweep(1.0, 1000.0, 300)
    subs = [vp.Mass(float(m), ports=2, name=f"m{i}") for i, m in enumerate(rng.uniform(1, 2, 49))]
    chain = vp.Chain([*subs, vp.Spring(1e4, 0.1, ports=1, name="ground")], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=[])
    text = repr(res)
    assert len(text) < 200, len(text)
    assert "50 in all" in text and "300 frequencies" in text
    assert len(repr(res.check())) < 100 and len(repr(chain)) < 1000


# -- 18: figures -------------------------------------------------------------------------------
# -- 19: band averages say what they average over -------------------------------------------------
def test_item13_output_in_the_working_directory_is_not_swapped(tmp_path, monkeypatch, capsys):
    import os

    monkeypatch.chdir(tmp_path)
    before = os.stat(".").st_ino
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", ".", "--no-plot"]) == 0
    capsys.readouterr()
    assert os.stat(tmp_path).st_ino == before  # the directory we stand in is still ours
    assert sorted(p.name for p in tmp_path.iterdir()) == ["interfaces.npz", "m.toml",
                                                          "power.csv"]


def test_a_spectrum_csv_with_a_bom_reads(tmp_path):
    """Excel's "CSV UTF-8" starts with a BOM: it was refused as "first column must be
    omega_rad_s or frequency_Hz, got '\\ufefffrequency_Hz'"."""
    from vibropower.core.spectra import read_spectrum

    path = tmp_path / "force.csv"
    path.write_bytes("\ufefffrequency_Hz,F1_re,F1_im\n1,2,3\n2,4,5\n".encode())
    omega, value = read_spectrum(path)
    np.testing.assert_allclose(omega, vp.hz_to_rad([1.0, 2.0]))
    np.testing.assert_allclose(value[:, 0], [2 + 3j, 4 + 5j])


