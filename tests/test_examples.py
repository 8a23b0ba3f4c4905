"""The shipped examples run: every model file in examples/ and the Python demo."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibropower.cli import main
from vibropower.io.model_file import load_model

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "examples").glob("*.toml"))


@pytest.mark.parametrize("model", MODELS, ids=[m.name for m in MODELS])
def test_model_files_run(model, tmp_path, capsys):
    assert main(["run", str(model), "--out", str(tmp_path), "--no-plot"]) == 0
    assert (tmp_path / "power.csv").exists() and (tmp_path / "interfaces.npz").exists()
    res = load_model(model).solve()
    P = res.powers()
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
