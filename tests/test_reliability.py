"""Reliability, second round (issue 10): no silent wrong answer, no exit 1, no litter.

Each test reproduces one item of the issue; the item number is in the test's name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import vibropower as vp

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
# -- 13: the result set is replaced whole ----------------------------------------------------------
# -- 14, 15: citations and licence -------------------------------------------------------------
ROOT = Path(__file__).resolve().parents[1]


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
def test_a_spectrum_csv_with_a_bom_reads(tmp_path):
    """Excel's "CSV UTF-8" starts with a BOM: it was refused as "first column must be
    omega_rad_s or frequency_Hz, got '\\ufefffrequency_Hz'"."""
    from vibropower.core.spectra import read_spectrum

    path = tmp_path / "force.csv"
    path.write_bytes("\ufefffrequency_Hz,F1_re,F1_im\n1,2,3\n2,4,5\n".encode())
    omega, value = read_spectrum(path)
    np.testing.assert_allclose(omega, vp.hz_to_rad([1.0, 2.0]))
    np.testing.assert_allclose(value[:, 0], [2 + 3j, 4 + 5j])


