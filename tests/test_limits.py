"""Size limits: models and data files too big for memory are refused before allocating.

The limit is core.limits.MEMORY_LIMIT (else half the memory); the estimate counts a
model's terminals and modes, and a data file's arrays are sized from their headers and
zip directory, unread.
"""

from __future__ import annotations

import numpy as np
import pytest
from model_runs import MASS_MODEL, data_model, one_error_line, write_model

import vibropower as vp
from vibropower.app.cli import main


def test_huge_models_are_refused_before_allocating(tmp_path, capsys):
    """A million isolators, three thousand parts: refused by their DOF count before
    any matrix is built (reliability round 2, item 8)."""
    text = MASS_MODEL.replace('type = "mass"\nmass = 1.0',
                               'type = "isolators"\nstiffness = 1e5\ncount = 1000000')
    text = text.replace("force_in = 1.0", "force_in = 0").replace("velocity_out = []",
                                                                 "velocity_out = 0")
    assert main(["run", str(write_model(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "2000000 terminal DOFs" in line and "over the limit of" in line
    part = "[[substructure.part]]\ntype = 'mass'\nmass = 1.0\n"
    group = "[[substructure]]\ntype = 'group'\n" + part * 3000
    sweep = MASS_MODEL.split("[[substructure]]")[0].replace("points = 5", "points = 200")
    text = sweep + group + "[boundary]\nforce_in = 0\nvelocity_out = []\n"
    assert main(["run", str(write_model(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    assert "3000 terminal DOFs" in one_error_line(capsys)
    with pytest.raises(vp.core.limits.MemoryLimitError, match="'mounts'"):
        vp.Chain([vp.IsolatorSet(1e5, count=10**6, name="mounts")], omega=[1.0])


def _npz_member(zf, name: str, header: dict, zero_bytes: int) -> None:
    import io
    import zipfile

    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    with zf.open(name + ".npy", "w", force_zip64=True) as fh:
        fh.write(buf.getvalue())
        chunk = bytes(1 << 20)
        for _ in range(zero_bytes >> 20):
            fh.write(chunk)
    assert isinstance(zf, zipfile.ZipFile)


def _npy_bytes(a: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def test_npz_header_claiming_terabytes_is_refused(tmp_path, capsys):
    """A header claiming a (2, 470000, 470000) complex array: refused from the header,
    by the file's name (reliability round 2, item 8)."""
    import zipfile

    with zipfile.ZipFile(tmp_path / "big.npz", "w") as zf:
        zf.writestr("omega.npy", _npy_bytes(np.array([1.0, 2.0])))
        big = {"descr": "<c16", "fortran_order": False, "shape": (2, 470000, 470000)}
        _npz_member(zf, "matrix", big, 0)
    assert main(["run", str(data_model(tmp_path, "big.npz")), "--out", str(tmp_path / "o")]) == 2
    line = one_error_line(capsys)
    assert "big.npz" in line and "over the limit" in line and "TiB" in line


def test_npz_inflating_past_its_header_is_refused_unread(tmp_path, capsys):
    """A zip bomb: 64 MiB of zeros behind a header for one value (reliability round 2,
    item 8)."""
    import time
    import zipfile

    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("omega.npy", _npy_bytes(np.array([1.0, 2.0])))
        small = {"descr": "<c16", "fortran_order": False, "shape": (2, 1, 1)}
        _npz_member(zf, "matrix", small, 64 << 20)  # 64 MiB of zeros behind a 32-byte header
    assert (tmp_path / "bomb.npz").stat().st_size < 1 << 20
    t0 = time.perf_counter()
    assert main(["run", str(data_model(tmp_path, "bomb.npz")), "--out", str(tmp_path / "o")]) == 2
    assert time.perf_counter() - t0 < 0.5  # refused from the zip directory, not inflated
    assert "inflates to" in one_error_line(capsys)


def test_the_memory_estimate_counts_modes(monkeypatch):
    """A beam of two terminals and 10^4 modes built 265 MB under a 10 MB limit: the
    estimate counted terminals only."""
    import vibropower.core.limits as limits

    monkeypatch.setattr(limits, "MEMORY_LIMIT", 10_000_000)
    with pytest.raises(limits.MemoryLimitError, match="2 terminal DOFs and 10000 modes"):
        vp.Chain([vp.Beam("free-free", 2.0, inputs=[0.5], outputs=[1.5], n_modes=10_000,
                          mass=5.0, omega1=50.0)], omega=vp.log_sweep(1.0, 1000.0, 500))


def test_an_mtx_header_claiming_more_than_fits_is_refused_before_reading(tmp_path,
                                                                          monkeypatch):
    """A 3-line .mtx claiming 1e8 DOFs read for minutes at 17 GB (issue 21, item 10)."""
    import scipy.io

    from vibropower.core.limits import MemoryLimitError
    from vibropower.io.fe_files import read_matrix

    big = tmp_path / "k.mtx"
    big.write_text("%%MatrixMarket matrix coordinate real symmetric\n"
                   "100000000 100000000 10000000000\n1 1 1.0\n")
    dense = tmp_path / "m.mtx"
    dense.write_text("%%MatrixMarket matrix array real general\n200000 200000\n1.0\n")
    real = scipy.io.mmread

    def unread(*a, **k):
        raise AssertionError("the body was read")

    monkeypatch.setattr(scipy.io, "mmread", unread)  # refused from the header alone
    for path in (big, dense):
        with pytest.raises(MemoryLimitError, match=rf"stiffness file '{path.name}' \("):
            read_matrix(path, "stiffness")
    monkeypatch.setattr(scipy.io, "mmread", real)
    ok = tmp_path / "ok.mtx"
    ok.write_text("%%MatrixMarket matrix coordinate real symmetric\n2 2 2\n1 1 2.0\n2 2 3.0\n")
    assert read_matrix(ok, "stiffness").toarray().tolist() == [[2.0, 0.0], [0.0, 3.0]]
