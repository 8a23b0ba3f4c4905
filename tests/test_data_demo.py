"""The data demo (examples/data_demo.py) runs end to end: UFF in, FE model, bands, NetCDF."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_data_demo_script(tmp_path):
    pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "data_demo.py"), "--points", "120",
         "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    assert out.returncode == 0, out.stderr
    assert "loudest third-octave band" in out.stdout
    for name in ("machine.uff", "harmonic.nc", "harmonic.uff"):
        assert (tmp_path / name).stat().st_size > 0
