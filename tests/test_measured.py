"""Measured data types (issue 22, item 1): FRF, Spectrum, CrossSpectrum with DOF labels."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vibropower as vp

pyuff = pytest.importorskip("pyuff")

F_HZ = 2.0 + 0.5 * np.arange(200)  # exact in an ASCII header
W = vp.hz_to_rad(F_HZ)


def _modal_mobility(w, n, seed=3, eta=0.05):
    """A passive, reciprocal mobility (n, n) at n DOFs of a body with 6 modes."""
    rng = np.random.default_rng(seed)
    shapes = rng.normal(size=(n, 6))
    wr = np.array([40.0, 150.0, 300.0, 520.0, 800.0, 1300.0])
    den = wr**2 - w[:, None] ** 2 + 1j * eta * wr**2
    return 1j * w[:, None, None] * np.einsum("im,fm,jm->fij", shapes, 1 / den, shapes)


def _one_line(exc) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_accelerance_and_receptance_are_held_as_mobility():
    y = _modal_mobility(W, 3)[:, :, :2]
    a = vp.FRF(W, 1j * W[:, None, None] * y, ["a", "b", "c"], ["a", "b"], "accelerance")
    r = vp.FRF(W, y / (1j * W[:, None, None]), ["a", "b", "c"], ["a", "b"], "receptance")
    assert np.max(np.abs(a.H - y)) < 1e-14 * np.max(np.abs(y))
    assert np.max(np.abs(r.H - y)) < 1e-14 * np.max(np.abs(y))
    assert np.allclose(a.as_quantity("receptance"), y / (1j * W[:, None, None]), rtol=1e-13)
    assert a.shape == (W.size, 3, 2)
    sub = a.select(["c", "a"], ["b"])
    assert sub.responses == ("c", "a") and np.array_equal(sub.H[:, :, 0], a.H[:, [2, 0], 1])


def _write_uff(path, y, rsp, ref):
    """Accelerance datasets in g/N (Hz), one per (response, reference)."""
    sets = []
    for i, (rn, rd) in enumerate(rsp):
        for j, (fn, fd) in enumerate(ref):
            sign = np.sign(rd) * np.sign(fd)
            sets.append(pyuff.prepare_58(
                binary=0, func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd,
                data=sign * 1j * W * y[:, i, j] / 9.80665, x=F_HZ, id1="bench",
                rsp_ent_name="t", ref_ent_name="t", abscissa_spacing=1,
                abscissa_spec_data_type=18, ordinate_spec_data_type=12,
                orddenom_spec_data_type=13, ordinate_axis_units_lab="g",
                orddenom_axis_units_lab="N"))
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


def test_a_rectangular_uff_file_reads_as_the_mobility_it_encodes(tmp_path):
    y = _modal_mobility(W, 5)[:, :3, 3:]  # 3 responses x 2 references
    _write_uff(tmp_path / "ind.uff", y, [(1, 3), (2, 3), (3, -2)], [(10, 3), (11, 1)])
    frf = vp.FRF.from_uff(tmp_path / "ind.uff", ["1:z", "2:z", "3:y"], ["10:z", "11:x"])
    assert frf.name == "ind" and frf.references == ("10:z", "11:x")
    assert np.array_equal(frf.omega, W)
    err = np.max(np.abs(frf.H - y)) / np.max(np.abs(y))
    print(f"UFF rectangular accelerance (g/N) -> mobility, max relative error {err:.2e}")
    assert err < 1e-9
    with pytest.raises(vp.InputError) as exc:
        vp.FRF.from_uff(tmp_path / "ind.uff", ["1:z", "9:z"], ["10:z"])
    assert "'9:z'" in _one_line(exc)
    with pytest.raises(vp.InputError) as exc:
        vp.FRF.from_uff(tmp_path / "ind.uff", ["1:z"], ["1:z"])
    assert "reference '1:z'" in _one_line(exc)


def test_spectrum_from_csv_takes_its_labels_from_the_header(tmp_path):
    v = np.exp(1j * W[:, None] / 100.0) * np.array([1.0, 2.0])
    table = np.column_stack([F_HZ, v[:, 0].real, v[:, 0].imag, v[:, 1].real, v[:, 1].imag])
    path = tmp_path / "ops.csv"
    np.savetxt(path, table, delimiter=",", fmt="%.17g",
               header="frequency_Hz,1:z_re,1:z_im,2:z_re,2:z_im", comments="")
    s = vp.Spectrum.from_csv(path, quantity="acceleration")
    assert s.dofs == ("1:z", "2:z") and s.quantity == "velocity" and s.name == "ops"
    assert np.allclose(s.omega, W, rtol=1e-15)
    assert np.allclose(s.values, v / (1j * W[:, None]), rtol=1e-13)  # a / (j w)
    assert np.array_equal(s.select(["2:z"]).values[:, 0], s.values[:, 1])


def test_a_cross_spectrum_is_converted_and_its_rank_one_form_is_the_outer_product():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(W.size, 3)) + 1j * rng.normal(size=(W.size, 3))
    s = vp.Spectrum(W, a, ["a", "b", "c"], quantity="acceleration")
    c = s.cross()
    saa = a[:, :, None] * a[:, None, :].conj()
    direct = vp.CrossSpectrum(W, saa, ["a", "b", "c"], quantity="acceleration")
    assert np.allclose(c.values, saa / W[:, None, None] ** 2, rtol=1e-13)  # S_vv = S_aa / w^2
    assert np.allclose(direct.values, c.values, rtol=1e-13)
    assert np.allclose(c.auto(), np.abs(s.values) ** 2, rtol=1e-13)


@pytest.mark.parametrize("make, culprit", [
    (lambda: vp.Spectrum(W, np.full((W.size, 2), np.nan), ["a", "b"]), "NaN"),
    (lambda: vp.Spectrum(W, np.ones((W.size, 2)), ["a"]), "1 labels for 2"),
    (lambda: vp.Spectrum(W, np.ones((W.size, 2)), ["a", "a"]), "'a' is given twice"),
    (lambda: vp.Spectrum(W[:-1], np.ones((W.size, 2)), ["a", "b"]), "frequencies"),
    (lambda: vp.Spectrum(W, np.ones((W.size, 1)), ["a"], quantity="pressure"), "quantity"),
    (lambda: vp.CrossSpectrum(W, np.ones((W.size, 2, 2)) + 1j * np.eye(2), ["a", "b"]),
     "not Hermitian"),
    (lambda: vp.FRF(W, np.ones((W.size, 2, 1)), ["a", "b"], ["c"], "inertance"), "quantity"),
    (lambda: vp.FRF(W, np.ones((W.size, 2)), ["a", "b"], ["c"]), "3 dimensions"),
    (lambda: vp.FRF(W, np.ones((W.size, 2, 1)), ["a", "b"], "c"), "references"),
])
def test_bad_measured_data_is_refused_in_one_line(make, culprit):
    with pytest.raises(vp.InputError) as exc:
        make()
    assert culprit in _one_line(exc)


def test_a_non_passive_driving_point_is_named_with_its_band():
    y = _modal_mobility(W, 2)
    bad = (F_HZ > 30.0) & (F_HZ < 40.0)
    y[bad, 1, 1] = -np.conj(y[bad, 1, 1])  # Re Y < 0 there: a sign error in the data
    with pytest.warns(vp.NumericalWarning) as rec:
        vp.FRF(W, y, ["p", "q"], ["p", "q"], name="bench")
    msg = str(rec[0].message)
    assert "'q'" in msg and "'p'" not in msg and "30.5..39.5 Hz (19 of 200" in msg
    assert "\n" not in msg


def test_a_passive_measured_mobility_passes_silently():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        frf = vp.FRF(W, _modal_mobility(W, 4), list("abcd"), list("abcd"))
    assert np.all(np.diagonal(frf.H, axis1=1, axis2=2).real >= 0)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 5), seed=st.integers(0, 2**32 - 1))
def test_the_cross_spectrum_of_any_spectrum_is_hermitian_positive_semidefinite(n, seed):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(4, n)) + 1j * rng.normal(size=(4, n))
    c = vp.Spectrum(W[:4], v, [str(i) for i in range(n)]).cross()
    assert np.array_equal(c.values, c.values.conj().transpose(0, 2, 1))
    ev = np.linalg.eigvalsh(c.values)
    assert np.all(ev >= -1e-12 * np.max(np.abs(ev)))


def _write_spectra(path, data, dirs, func_type, label="g", ordinate=12, refs=None):
    """Datasets 58 of ``func_type`` (12 spectrum, 2 auto, 3 cross), ordinate in ``label``.
    (pyuff writes no type 12: written as type 0, whose first field in record 6 is then
    changed.)"""
    sets = []
    written = 0 if func_type == 12 else func_type
    for k, ((rn, rd), d) in enumerate(zip(dirs, data, strict=True)):
        fn, fd = (rn, rd) if refs is None else refs[k]
        sets.append(pyuff.prepare_58(
            binary=0, func_type=written, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd,
            data=d, x=F_HZ, id1="operational", rsp_ent_name="t", ref_ent_name="t",
            abscissa_spacing=1, abscissa_spec_data_type=18, ordinate_spec_data_type=ordinate,
            orddenom_spec_data_type=0, ordinate_axis_units_lab=label))
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    if func_type == 12:
        text = path.read_text()
        path.write_text(text.replace("\n    0         0    0         0          t",
                                     "\n   12         0    0         0          t"))


def test_uff_spectra_read_as_velocity_with_signs_and_units(tmp_path):
    rng = np.random.default_rng(4)
    a = rng.normal(size=(2, W.size)) + 1j * rng.normal(size=(2, W.size))  # in g
    _write_spectra(tmp_path / "run.uff", a, [(5, 3), (6, -1)], 12)
    s = vp.Spectrum.from_uff(tmp_path / "run.uff")
    assert s.dofs == ("5:z", "6:x") and s.quantity == "velocity" and s.name == "run"
    want = 9.80665 * a.T * np.array([1.0, -1.0]) / (1j * W[:, None])
    assert np.allclose(s.values, want, rtol=1e-9)
    rms = vp.Spectrum.from_uff(tmp_path / "run.uff", dofs=["6:x"], amplitude="rms")
    assert np.allclose(rms.values[:, 0], np.sqrt(2) * want[:, 1], rtol=1e-9)
    with pytest.raises(vp.InputError) as exc:
        vp.Spectrum.from_uff(tmp_path / "run.uff", dofs=["7:z"])
    assert "'7:z'" in _one_line(exc)
    with pytest.raises(vp.InputError) as exc:
        vp.CrossSpectrum.from_uff(tmp_path / "run.uff")
    assert "no dataset 58 cross-spectra" in _one_line(exc)


def test_uff_auto_and_cross_spectra_make_one_hermitian_matrix(tmp_path):
    rng = np.random.default_rng(5)
    x = rng.normal(size=(W.size, 2, 3)) + 1j * rng.normal(size=(W.size, 2, 3))
    G = x @ x.conj().transpose(0, 2, 1)  # g^2 per Hz, one-sided mean square
    auto = [G[:, 0, 0].real + 0j, G[:, 1, 1].real + 0j]
    _write_spectra(tmp_path / "csd.uff", [*auto, G[:, 0, 1]], [(1, 3), (2, 3), (1, 3)],
                   3, refs=[(1, 3), (2, 3), (2, 3)])
    c = vp.CrossSpectrum.from_uff(tmp_path / "csd.uff")
    assert c.dofs == ("1:z", "2:z")
    want = 2 * 9.80665**2 * G / W[:, None, None] ** 2  # S = 2 G, S_vv = S_aa / w^2
    assert np.allclose(c.values, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    peak = vp.CrossSpectrum.from_uff(tmp_path / "csd.uff", dofs=["2:z", "1:z"],
                                     convention="peak")
    assert np.allclose(peak.values[:, 0, 1], want[:, 1, 0] / 2, rtol=1e-9)


def test_a_csv_cross_spectrum_is_filled_by_conjugation(tmp_path):
    rng = np.random.default_rng(6)
    x = rng.normal(size=(W.size, 2, 2)) + 1j * rng.normal(size=(W.size, 2, 2))
    S = x @ x.conj().transpose(0, 2, 1)
    cols = [S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]]
    table = np.column_stack([W, *[p for c in cols for p in (c.real, c.imag)]])
    np.savetxt(tmp_path / "suu.csv", table, delimiter=",", fmt="%.17g", comments="",
               header="omega_rad_s,a|a_re,a|a_im,a|b_re,a|b_im,b|b_re,b|b_im")
    c = vp.CrossSpectrum.from_csv(tmp_path / "suu.csv", quantity="acceleration")
    assert c.dofs == ("a", "b")
    assert np.allclose(c.values, S / W[:, None, None] ** 2, rtol=1e-12)
    np.savez(tmp_path / "suu.npz", omega=W, S=S, dofs=np.array(["a", "b"]))
    assert np.allclose(vp.CrossSpectrum.from_csv(tmp_path / "suu.npz").values, S, rtol=1e-15)
    np.savetxt(tmp_path / "gap.csv", table[:, :5], delimiter=",", fmt="%.17g", comments="",
               header="omega_rad_s,a|a_re,a|a_im,a|b_re,a|b_im")
    with pytest.raises(vp.InputError) as exc:
        vp.CrossSpectrum.from_csv(tmp_path / "gap.csv")
    assert "1 entries missing, first b|b" in _one_line(exc)


def test_a_uff_ratio_without_a_force_denominator_is_no_frf(tmp_path):
    # a transmissibility-like export (response over response) is not an FRF to a force
    y = _modal_mobility(W, 2)
    sets = [pyuff.prepare_58(
        binary=0, func_type=4, rsp_node=1, rsp_dir=3, ref_node=2, ref_dir=3,
        data=y[:, 0, 1], x=F_HZ, id1="ratio", rsp_ent_name="t", ref_ent_name="t",
        abscissa_spacing=1, abscissa_spec_data_type=18, ordinate_spec_data_type=11,
        orddenom_spec_data_type=11)]
    pyuff.UFF(str(tmp_path / "ratio.uff")).write_sets(sets, mode="add")
    with pytest.raises(vp.InputError) as exc:
        vp.FRF.from_uff(tmp_path / "ratio.uff", ["1:z"], ["2:z"])
    assert "orddenom_spec_data_type is 11, not 13 (excitation force)" in _one_line(exc)
