"""Excitation spectra read from files (core.spectra).

Spectrum files named in model files, interpolated onto the sweep, are tested in
test_random.py.
"""

from __future__ import annotations

import numpy as np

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
