"""Excitation spectra read from files (core.spectra).

Spectrum files named in model files, interpolated onto the sweep, are tested in
test_random.py.
"""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp


def test_a_spectrum_csv_with_a_bom_reads(tmp_path):
    """Excel's "CSV UTF-8" starts with a BOM: it was refused as "first column must be
    omega_rad_s or frequency_Hz, got '\\ufefffrequency_Hz'"."""
    from vibropower.core.spectra import read_spectrum

    path = tmp_path / "force.csv"
    path.write_bytes("\ufefffrequency_Hz,F1_re,F1_im\n1,2,3\n2,4,5\n".encode())
    omega, value = read_spectrum(path)
    np.testing.assert_allclose(omega, vp.hz_to_rad([1.0, 2.0]))
    np.testing.assert_allclose(value[:, 0], [2 + 3j, 4 + 5j])


def test_swapped_im_re_columns_read_as_one_dof(tmp_path):
    """Issue 21, item 15: ``x_im,x_re`` was read as two real DOFs (one of them the
    imaginary part); a pair is one DOF in either order."""
    from vibropower.core.spectra import read_spectrum

    path = tmp_path / "force.csv"
    path.write_text("omega_rad_s,x_im,x_re,y_re,y_im\n1,3,2,4,5\n2,7,6,8,9\n")
    _, value = read_spectrum(path)
    assert value.shape == (2, 2)
    np.testing.assert_allclose(value, [[2 + 3j, 4 + 5j], [6 + 7j, 8 + 9j]])


@pytest.mark.parametrize("header, culprit", [
    ("omega_rad_s,x_re,y_im", "columns 'x_re' and 'y_im' (columns 2 and 3) are not one DOF's pair"),
    ("omega_rad_s,x_re,x_re", "columns 'x_re' and 'x_re' (columns 2 and 3)"),
    ("omega_rad_s,a,x_re,x_im", "column 'a' is real among _re/_im columns"),
    ("omega_rad_s,x_re", "column 'x_re' has no partner"),
    ("omega_rad_s,x_re,x_im,y_im", "column 'y_im' has no partner"),
])
def test_a_half_pair_is_refused_naming_the_column(tmp_path, header, culprit):
    from vibropower.core.spectra import read_spectrum

    path = tmp_path / "force.csv"
    n = header.count(",")
    path.write_text(header + "\n" + "\n".join(
        f"{w}," + ",".join(["1.0"] * n) for w in (1, 2)) + "\n")
    with pytest.raises(vp.InputError) as info:
        read_spectrum(path)
    msg = str(info.value)
    assert msg.startswith("spectrum file 'force.csv': ") and culprit in msg
    assert "either order" in msg and "\n" not in msg
