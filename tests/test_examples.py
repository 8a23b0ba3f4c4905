"""The shipped examples run: every model file in examples/ and the Python demo."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibropower.app.cli import main
from vibropower.io.model_file import load_model

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "examples").glob("*.toml"))


@pytest.mark.parametrize("model", MODELS, ids=[m.name for m in MODELS])
def test_model_files_run(model, tmp_path, capsys):
    if load_model(model).assembly is not None:  # assembly files: tests/test_assembly_files.py
        assert main(["run", str(model), "--out", str(tmp_path), "--no-plot"]) == 0
        assert np.all(load_model(model).solve().powers() > -1e-9)
        return
    assert main(["run", str(model), "--out", str(tmp_path), "--no-plot"]) == 0
    assert (tmp_path / "power.csv").exists() and (tmp_path / "interfaces.npz").exists()
    res = load_model(model).solve()
    P = res.interface_powers()
    assert np.all(np.isfinite(P))
    assert np.all(P[:, 0] >= -1e-12 * np.abs(P[:, 0]).max())  # passive: power goes in


def test_raft_demo_script(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "raft_demo.py"),
            "--points",
            "60",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert out.returncode == 0, out.stderr
    assert "P1 >= P3 >= P5 everywhere: True" in out.stdout
    assert (tmp_path / "figure7.png").read_bytes()[:4] == b"\x89PNG"


def _readme_block(lang: str) -> str:
    text = (ROOT / "README.md").read_text()
    return text.split(f"```{lang}\n")[1].split("```")[0]


def test_readme_python_tour_runs():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns: dict = {}
    exec(compile(_readme_block("python"), "README.md", "exec"), ns)  # our own README
    res, check = ns["res"], ns["check"]
    assert res.method == "emm"
    assert np.allclose(res.interface_powers(), check.interface_powers(), rtol=1e-9, atol=1e-20)
    plt.close("all")


def test_readme_study_tour_runs():
    import matplotlib

    matplotlib.use("Agg")
    ns: dict = {}
    exec(compile(_readme_block("python"), "README.md", "exec"), ns)
    ns["omega"] = ns["vp"].log_sweep(1.0, 2000.0, 200)  # the tour's second block, faster
    second = (ROOT / "README.md").read_text().split("```python\n")[2].split("```")[0]
    exec(compile(second, "README.md", "exec"), ns)
    study, raft = ns["study"], ns["raft"]
    assert study.transmitted_power(5).shape == (3, 200)
    direct = raft.solve(force_in=[1.0, 2.0], velocity_out=0, method="direct")
    np.testing.assert_allclose(ns["p_in"], direct.power(1), rtol=1e-9)
    np.testing.assert_allclose(study.transmitted_power(5)[0], direct.power(5), rtol=1e-9)
    assert ns["upper"].n_in == 2 and ns["upper"].n_out == 4


def test_readme_model_file_runs(tmp_path, capsys):
    model = tmp_path / "machine.toml"
    model.write_text(_readme_block("toml"))
    assert main(["run", str(model), "--out", str(tmp_path / "results"), "--no-plot"]) == 0
    header = (tmp_path / "results" / "power.csv").read_text().splitlines()[0]
    assert header == "omega_rad_s,P1_W,P2_W,P3_W,P4_W"


def test_robust_raft_script():
    """examples/robust_raft.py: the robust optimum is stiffer and spreads less over the box."""
    import re

    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "robust_raft.py"), "--samples", "60"],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr

    def row(label: str) -> tuple[float, float]:
        m = re.search(rf"^{re.escape(label)}\s+([-\d.]+)\s+([-\d.]+)$", out.stdout, re.M)
        assert m, (label, out.stdout)
        return float(m.group(1)), float(m.group(2))

    nominal, robust = row("Omega1, rad/s")
    assert nominal == pytest.approx(40.0, rel=1e-4)   # the softest raft allowed
    assert 80.0 < robust < 100.0
    (j_n, j_r), (s_n, s_r) = row("J at the nominal stiffnesses, dB"), row(
        "sigma_J, first order, dB")
    assert j_r > j_n and s_r < 0.75 * s_n      # a little mean for a third less spread
    mc_n, mc_r = row("Monte Carlo standard deviation, dB")
    assert mc_r < 0.85 * mc_n
    # 60 draws estimate a standard deviation to about 9 % (one sigma)
    assert s_n == pytest.approx(mc_n, rel=0.3) and s_r == pytest.approx(mc_r, rel=0.3)
    worst_n, worst_r = row("worst case of 32 box points, dB")
    assert worst_n > j_n + s_n and worst_r > j_r + s_r
