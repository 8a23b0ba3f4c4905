"""Universal files (dataset 58): measured FRFs in as mobility, results out."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower.io import load_model
from vibropower.io.uff import read_uff, resample, write_uff

pyuff = pytest.importorskip("pyuff")

F_HZ = 1.0 + 0.5 * np.arange(300)  # exact in the ASCII header's %13.5e
W = vp.hz_to_rad(F_HZ)
# three terminal DOFs; the file measures the third in the -x direction
LABELS = ["1:z", "2:z", "7:x"]
FILE_DIRS = [(1, 3), (2, 3), (7, -1)]


def _mobility(w, n=3, eta=0.05):
    """A reciprocal, passive mobility: a modal body with 5 modes at the terminals."""
    rng = np.random.default_rng(3)
    shapes = rng.normal(size=(n, 5))
    m = vp.ModalSubstructure(shapes, [0.0, 60.0, 180.0, 400.0, 900.0], 2.0, n_in=1,
                             loss_factor=eta)
    return m.substructure(w).matrix


def _write(path, y, pairs=None, binary=0):
    """Accelerance datasets (Hz), directions as FILE_DIRS, for each (i, j) in pairs."""
    n = y.shape[1]
    pairs = [(i, j) for i in range(n) for j in range(n)] if pairs is None else pairs
    sets = []
    for i, j in pairs:
        (rn, rd), (fn, fd) = FILE_DIRS[i], FILE_DIRS[j]
        sign = np.sign(rd) * np.sign(fd)
        sets.append(pyuff.prepare_58(
            binary=binary, func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd,
            data=sign * 1j * W * y[:, i, j], x=F_HZ, id1="test", rsp_ent_name="t",
            ref_ent_name="t", abscissa_spacing=1, abscissa_spec_data_type=18,
            ordinate_spec_data_type=12, orddenom_spec_data_type=13,
        ))
    path.unlink(missing_ok=True)
    pyuff.UFF(str(path)).write_sets(sets, mode="add")  # pyuff's "overwrite" garbles 58b


def test_accelerance_file_reads_back_as_the_mobility_it_encodes(tmp_path):
    y = _mobility(W)
    _write(tmp_path / "s.uff", y)
    s = vp.Substructure.from_uff(tmp_path / "s.uff", inputs=["1:z"], outputs=["2:z", "7:x"])
    assert s.dofs == ("1:z", "2:z", "7:x") and s.n_in == 1 and s.name == "s"
    assert np.array_equal(s.omega, W)
    err = np.max(np.abs(s.matrix - y) / np.abs(y))
    print(f"UFF ASCII accelerance -> mobility, max relative error {err:.2e}")
    assert err < 1e-10


def test_one_triangle_is_refused_unless_reciprocity_is_asked(tmp_path):
    y = _mobility(W)
    upper = [(i, j) for i in range(3) for j in range(3) if j >= i]
    _write(tmp_path / "tri.uff", y, upper)
    with pytest.raises(vp.InputError, match="FRFs missing.*reciprocity=True"):
        vp.Substructure.from_uff(tmp_path / "tri.uff", inputs=["1:z"], outputs=["2:z", "7:x"])
    s = vp.Substructure.from_uff(
        tmp_path / "tri.uff", inputs=["1:z"], outputs=["2:z", "7:x"], reciprocity=True
    )
    assert np.max(np.abs(s.matrix - y) / np.abs(y)) < 1e-10


def test_chain_from_uff_substructures_equals_chain_from_arrays(tmp_path):
    y1 = _mobility(W)
    _write(tmp_path / "a.uff", y1, binary=1)
    s1 = vp.Substructure.from_uff(tmp_path / "a.uff", ["1:z"], ["2:z", "7:x"])
    base = vp.Beam("pinned-pinned", length=3.0, mass=50.0, omega1=150.0, inputs=[1.0, 2.0],
                   loss_factor=0.02).substructure(W)
    via_uff = vp.Chain([s1, base]).solve(force_in=[1.0], velocity_out=[])
    direct = vp.Chain([vp.Substructure.from_mobility(W, y1, 1), base]).solve(
        force_in=[1.0], velocity_out=[]
    )
    assert np.allclose(via_uff.interface_powers(), direct.interface_powers(), rtol=1e-12, atol=0)


def test_write_uff_substructure_round_trips_bit_for_bit(tmp_path):
    s = vp.Substructure.from_mobility(W, _mobility(W), 1, name="m", dofs=LABELS)
    for kind in ("mobility", "accelerance", "receptance"):
        write_uff(tmp_path / f"{kind}.uff", s, kind=kind)
        back = vp.Substructure.from_uff(tmp_path / f"{kind}.uff", LABELS[:1], LABELS[1:])
        if kind == "mobility":
            assert np.array_equal(back.matrix, s.matrix) and np.array_equal(back.omega, W)
        else:  # j w and back: one rounding each way
            assert np.allclose(back.matrix, s.matrix, rtol=1e-15, atol=0)


def test_write_uff_of_a_result(tmp_path):
    beam = vp.Beam("free-free", length=2.0, mass=10.0, omega1=300.0, inputs=[0.0],
                   outputs=[2.0], loss_factor=0.05)
    spring = vp.Spring(stiffness=1e5, ports=2)
    res = vp.Chain([beam, spring], omega=W).solve(force_in=[1.0], velocity_out=[0.0])
    write_uff(tmp_path / "r.uff", res)
    sets = pyuff.UFF(str(tmp_path / "r.uff")).read_sets()
    ids = [s["id1"].strip() for s in sets]
    assert ids == ["V1 w@0", "F1 w@0", "V2 in1", "F2 in1", "V3 out1", "F3 out1"]
    assert np.array_equal(sets[2]["data"], res.velocity(2)[:, 0])
    assert np.array_equal(sets[3]["data"], res.force(2)[:, 0])
    assert np.allclose(sets[0]["x"], F_HZ, rtol=1e-15, atol=0)


def test_resampling_polar_and_cartesian_and_extrapolation_warning(tmp_path):
    # well resolved peaks (half-power bandwidth eta f >= 3 samples of 0.5 Hz)
    y = _mobility(W, eta=0.3)
    _write(tmp_path / "s.uff", y, binary=1)
    frf = read_uff(tmp_path / "s.uff")
    fine = vp.hz_to_rad(np.linspace(2.0, 140.0, 777))
    exact = _mobility(fine, eta=0.3)
    for how in ("polar", "cartesian"):
        s = vp.Substructure.from_uff(tmp_path / "s.uff", ["1:z"], ["2:z", "7:x"], omega=fine,
                                     interpolation=how)
        err = np.max(np.abs(s.matrix - exact)) / np.max(np.abs(exact))
        print(f"resampled 0.5 Hz data, {how}: max error {err:.2e} of the peak")
        assert err < 3e-2, (how, err)  # measured 1.5e-2 (polar), linear interpolation
    assert np.allclose(resample(frf.omega, y, frf.omega), y, rtol=1e-14, atol=0)
    # each scheme is exact on what it interpolates linearly
    w2 = np.array([1.0, 3.0])
    polar = (np.array([1.0, 3.0]) * np.exp(1j * np.array([0.0, 3.0])))[:, None, None]
    assert np.allclose(resample(w2, polar, [2.0])[0, 0, 0], 2.0 * np.exp(1.5j), rtol=1e-14)
    cart = np.array([1.0 + 1j, 3.0 - 1j])[:, None, None]
    assert np.allclose(resample(w2, cart, [2.0], "cartesian")[0, 0, 0], 2.0, rtol=1e-14)
    with pytest.warns(vp.NumericalWarning, match="outside the data"):
        vp.Substructure.from_uff(tmp_path / "s.uff", ["1:z"], omega=vp.hz_to_rad([0.5, 10.0]))


def test_bad_files(tmp_path):
    with pytest.raises(vp.InputError, match="not found"):
        read_uff(tmp_path / "none.uff")
    y = _mobility(W)
    _write(tmp_path / "s.uff", y, [(0, 0), (0, 0)])
    with pytest.raises(vp.InputError, match="appears twice"):
        read_uff(tmp_path / "s.uff")
    _write(tmp_path / "s.uff", y, [(0, 0)])
    with pytest.raises(vp.InputError, match="no FRF involves DOF '9:z'"):
        vp.Substructure.from_uff(tmp_path / "s.uff", ["9:z"])


def test_model_file_type_uff(tmp_path):
    y = _mobility(W, eta=0.3)  # resolved peaks: resampled onto the sweep, still passive
    _write(tmp_path / "s.uff", y, binary=1)
    text = """
[[substructure]]
name = "machine (measured)"
type = "uff"
file = "s.uff"
inputs = ["1:z"]
outputs = ["2:z", "7:x"]
[[substructure]]
type = "isolators"
stiffness = 1e5
loss_factor = 0.1
count = 2
[boundary]
force_in = [1.0]
velocity_out = 0
"""
    (tmp_path / "m.toml").write_text(text)
    spec = load_model(tmp_path / "m.toml")
    assert np.array_equal(spec.omega, W)  # the file's grid, no [sweep]
    assert spec.chain[0].dofs == ("1:z", "2:z", "7:x")
    assert np.array_equal(spec.chain[0].matrix, vp.Substructure.from_uff(
        tmp_path / "s.uff", ["1:z"], ["2:z", "7:x"]).matrix)
    sweep = "[sweep]\nhz_min = 2.0\nhz_max = 100.0\npoints = 50\n"
    (tmp_path / "m2.toml").write_text(sweep + text)
    spec2 = load_model(tmp_path / "m2.toml")
    assert spec2.omega.size == 50 and np.all(spec2.solve().input_power > 0)


def test_a_substructure_with_any_labels_reads_back(tmp_path):
    """Labels that are not '<node>:<dir>' (the defaults in1, out1) are written as scalar
    DOFs with the label in the id line, and read back under it (they were refused:
    'UFF direction code 0 is not one of +-1..6', naming neither file nor dataset)."""
    s = vp.Substructure.from_mobility(W, _mobility(W), 1, name="m",
                                      dofs=["in1", "out 1", "3:z"])
    write_uff(tmp_path / "m.uff", s)
    back = vp.Substructure.from_uff(tmp_path / "m.uff", ["in1"], ["out 1", "3:z"])
    assert back.dofs == s.dofs and np.array_equal(back.matrix, s.matrix)


def test_the_dc_line_is_left_out(tmp_path):
    """A file whose grid starts at 0 Hz (an FFT-based measurement's DC line): read from
    its first line above 0 Hz, and resampled onto a grid inside it."""
    f = 0.5 * np.arange(200)
    w = vp.hz_to_rad(f[1:])
    y = _mobility(w)
    sets = [pyuff.prepare_58(
        binary=1, func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd,
        data=np.concatenate([[0.0], y[:, i, j] * np.sign(rd) * np.sign(fd)]), x=f,
        id1="dc", rsp_ent_name="t", ref_ent_name="t", abscissa_spacing=1,
        abscissa_spec_data_type=18, ordinate_spec_data_type=11, orddenom_spec_data_type=13)
        for i, (rn, rd) in enumerate(FILE_DIRS) for j, (fn, fd) in enumerate(FILE_DIRS)]
    path = tmp_path / "dc.uff"
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    frf = read_uff(path)
    np.testing.assert_allclose(frf.omega, w, rtol=1e-15)
    s = vp.Substructure.from_uff(path, LABELS[:1], LABELS[1:])
    np.testing.assert_array_equal(s.matrix, y)
    target = vp.hz_to_rad(np.linspace(5.0, 90.0, 30))
    s = vp.Substructure.from_uff(path, LABELS[:1], LABELS[1:], omega=target)
    assert s.nf == 30


def test_long_names_and_labels_in_the_id_line(tmp_path):
    """The id line is 80 characters: a long part name is shortened so the labels read
    back whole (a cut label read back as another DOF), and labels that cannot fit, or
    hold a '/', are refused at writing."""
    s = vp.Substructure.from_mobility(W, _mobility(W), 1, name="x" * 70,
                                      dofs=["flange_left_bolt", "flange_right", "3:z"])
    write_uff(tmp_path / "m.uff", s)
    back = vp.Substructure.from_uff(tmp_path / "m.uff", ["flange_left_bolt"],
                                    ["flange_right", "3:z"])
    assert back.dofs == s.dofs and np.array_equal(back.matrix, s.matrix)
    bad = vp.Substructure.from_mobility(W, _mobility(W), 1, dofs=["a/b", "c", "3:z"])
    with pytest.raises(vp.InputError, match="do not fit a UFF id line"):
        write_uff(tmp_path / "bad.uff", bad)
    assert not (tmp_path / "bad.uff").exists()


def test_third_party_id_lines_do_not_rename_scalar_dofs(tmp_path):
    """Only vibropower's own files carry labels in the id line: a third-party scalar DOF
    is its node number, whatever its id line says; labels with ': ' are refused."""
    sets = [pyuff.prepare_58(
        binary=1, func_type=4, rsp_node=n, rsp_dir=0, ref_node=1, ref_dir=0,
        data=np.ones(F_HZ.size, complex), x=F_HZ, id1="Test 3: velocity / force",
        rsp_ent_name="rig", ref_ent_name="rig", abscissa_spacing=1,
        abscissa_spec_data_type=18, ordinate_spec_data_type=11, orddenom_spec_data_type=13)
        for n in (1, 2)]
    path = tmp_path / "rig.uff"
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    assert set(read_uff(path).labels) == {"1", "2"}
    bad = vp.Substructure.from_mobility(W, _mobility(W), 1, dofs=["p: 1", "q", "3:z"])
    with pytest.raises(vp.InputError, match="do not fit a UFF id line"):
        write_uff(tmp_path / "bad.uff", bad)


def _frf_set(y, k=0, binary=0, kind=12, **fields):
    """One dataset 58 of DOF pair (k, k) of ``y`` (mobility), as ``kind`` (8, 11, 12)."""
    (rn, rd) = FILE_DIRS[k]
    jw = 1j * W
    data = {8: y[:, k, k] / jw, 11: y[:, k, k], 12: jw * y[:, k, k]}[kind]
    base = dict(binary=binary, func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=rn,
                ref_dir=rd, data=data, x=F_HZ, id1="units", rsp_ent_name="t",
                ref_ent_name="t", abscissa_spacing=1, abscissa_spec_data_type=18,
                ordinate_spec_data_type=kind, orddenom_spec_data_type=13)
    base.update(fields)
    return pyuff.prepare_58(**base)


def _write_sets(path, sets):
    path.unlink(missing_ok=True)
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path


@pytest.mark.parametrize("kind, factor, labels", [
    (12, 1 / 9.80665, {"ordinate_axis_units_lab": "g"}),  # accelerance in g/N
    (12, 1 / 9.80665, {"ordinate_axis_units_lab": "g/N"}),
    (11, 1e3, {"ordinate_axis_units_lab": "mm/s"}),
    (8, 1e3, {"ordinate_axis_units_lab": "mm", "orddenom_axis_units_lab": "N"}),
    (11, 1e3 * 4.4482216152605, {"ordinate_axis_units_lab": "mm/s",
                                 "orddenom_axis_units_lab": "lbf"}),
    (12, 1.0, {"ordinate_axis_units_lab": "m/s^2", "orddenom_axis_units_lab": "N"}),
])
def test_axis_unit_labels_are_applied(tmp_path, kind, factor, labels):
    """Issue 21 item 6: a file in g, mm or mm/s (its dataset 58's unit labels) was read
    as SI, 9.8x or 1000x off.  ``factor``: file value per SI value."""
    y = _mobility(W)
    s = _frf_set(y, kind=kind, **labels)
    s["data"] = s["data"] * factor
    path = _write_sets(tmp_path / "u.uff", [s])
    got = read_uff(path).entries[("1:z", "1:z")]
    err = np.max(np.abs(got - y[:, 0, 0]) / np.abs(y[:, 0, 0]))
    assert err < 1e-10, (labels, err)


def test_dataset_164_units_are_applied(tmp_path):
    """A dataset 164 (mm, milli newton: length and force factors 1000) states the file's
    unit system: mobility in (mm/s)/mN is (m/s)/N as is, mm/s per N 1000x; a later 164
    (SI) applies to the datasets after it."""
    y = _mobility(W)
    mm_mn = pyuff.prepare_164(units_code=5, units_description="mm/mN", temp_mode=1,
                              length=1000.0, force=1000.0, temp=1.0, temp_offset=273.15)
    mm_n = pyuff.prepare_164(units_code=9, units_description="mm/N", temp_mode=1,
                             length=1000.0, force=1.0, temp=1.0, temp_offset=273.15)
    si = pyuff.prepare_164(units_code=1, units_description="SI", temp_mode=1,
                           length=1.0, force=1.0, temp=1.0, temp_offset=273.15)
    a = _frf_set(y, 0, kind=11)  # (mm/s)/mN = (m/s)/N: unchanged
    b = _frf_set(y, 1, kind=11)
    b["data"] = b["data"] * 1e3  # (mm/s)/N
    c = _frf_set(y, 2, kind=12)  # SI again
    path = _write_sets(tmp_path / "u.uff", [mm_mn, a, mm_n, b, si, c])
    frf = read_uff(path)
    for k, lab in enumerate(LABELS):
        got = frf.entries[(lab, lab)]  # the -x direction flips both signs
        assert np.allclose(got, y[:, k, k], rtol=1e-10, atol=0), lab


@pytest.mark.parametrize("labels, message", [
    ({"ordinate_axis_units_lab": "furlong/s"},
     "ordinate unit 'furlong/s' is not one vibropower knows"),
    ({"ordinate_axis_units_lab": "g"},
     "ordinate unit 'g' is a unit of acceleration, but ordinate_spec_data_type 11 says "
     "velocity"),
    ({"orddenom_axis_units_lab": "V"}, "denominator unit 'V' is not a force unit"),
    ({"abscissa_axis_units_lab": "rpm"}, "abscissa unit 'rpm' is not a frequency unit"),
])
def test_unknown_or_mismatched_units_are_refused_naming_them(tmp_path, labels, message):
    y = _mobility(W)
    path = _write_sets(tmp_path / "u.uff", [_frf_set(y, kind=11, **labels)])
    with pytest.raises(vp.InputError, match=f"u.uff: FRF 1: {message}"):
        read_uff(path)


def test_magnitude_only_frfs_are_refused(tmp_path):
    """Real ordinates (ord_data_type 4, a magnitude-only export) were read as zero phase:
    109 % off on this mobility."""
    y = _mobility(W)
    s = _frf_set(y, kind=11)
    s["data"] = np.abs(s["data"])
    path = _write_sets(tmp_path / "u.uff", [s])
    assert pyuff.UFF(str(path)).read_sets()["ord_data_type"] == 4
    with pytest.raises(vp.InputError, match="FRF 1: its ordinates are real .ord_data_type 4.: "
                       "an FRF needs magnitude and phase"):
        read_uff(path)


@pytest.mark.parametrize("binary", [0, 1])
def test_truncated_datasets_are_refused(tmp_path, binary):
    """A dataset cut short (its header says 300 points) was read as the points it held."""
    y = _mobility(W)
    path = _write_sets(tmp_path / "u.uff", [_frf_set(y, binary=binary, kind=11)])
    raw = path.read_bytes()
    if binary:  # drop the last 10 points' 16 bytes each, keep the end marker
        end = raw.rindex(b"    -1")
        cut = raw[:end - 160] + raw[end:]
    else:  # two points per line of four numbers: drop the last 5 lines
        lines = raw.decode().splitlines(keepends=True)
        cut = "".join(lines[:-6] + lines[-1:]).encode()
    path.write_bytes(cut)
    with pytest.raises(vp.InputError, match="FRF 1: the dataset holds 290 points but its "
                       "header says 300: the file is truncated"):
        read_uff(path)


def test_an_abscissa_in_rad_s_is_applied(tmp_path):
    y = _mobility(W)
    s = _frf_set(y, binary=1, kind=11, abscissa_axis_units_lab="rad/s", abscissa_spacing=0)
    s["x"] = W
    frf = read_uff(_write_sets(tmp_path / "u.uff", [s]))
    np.testing.assert_allclose(frf.omega, W, rtol=1e-12)


def test_a_directory_or_fifo_is_named_as_such(tmp_path):
    """Issue 21 item 15: a directory or a FIFO given as the universal file was 'not
    found'; it is named for what it is (a FIFO is not opened: reading it blocks)."""
    import os

    (tmp_path / "d.uff").mkdir()
    with pytest.raises(vp.InputError, match="d.uff' is a directory, not a regular file"):
        read_uff(tmp_path / "d.uff")
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "p.uff")
        with pytest.raises(vp.InputError, match="p.uff' is a FIFO .named pipe., not a "
                           "regular file"):
            read_uff(tmp_path / "p.uff")
    with pytest.raises(vp.InputError, match="universal file 'none.uff' not found"):
        read_uff(tmp_path / "none.uff")


def test_the_extrapolation_warning_comes_before_wrote(tmp_path):
    """Issue 21, item 20: the run said 'wrote ...' and only then that the sweep ran past
    the UFF data; the doubt now comes first."""
    from vibropower.app.cli import main

    _write(tmp_path / "s.uff", _mobility(W, eta=0.3), binary=1)
    (tmp_path / "m.toml").write_text(
        "[sweep]\nhz_min = 0.5\nhz_max = 200.0\npoints = 40\n"
        '[[substructure]]\ntype = "uff"\nfile = "s.uff"\ninputs = ["1:z"]\n'
        'outputs = ["2:z", "7:x"]\n'
        '[[substructure]]\ntype = "isolators"\nstiffness = 1e5\nloss_factor = 0.1\ncount = 2\n'
        "[boundary]\nforce_in = [1.0]\nvelocity_out = 0\n")
    import contextlib
    import io

    both = io.StringIO()  # one stream, in the order written (as a terminal shows it)
    with contextlib.redirect_stdout(both), contextlib.redirect_stderr(both):
        status = main(["run", str(tmp_path / "m.toml"), "--out", str(tmp_path / "o"),
                       "--no-plot"])
    lines = both.getvalue().splitlines()
    assert status == 0
    warn = [i for i, ln in enumerate(lines) if "outside the data" in ln]
    wrote = [i for i, ln in enumerate(lines) if ln.startswith("wrote ")]
    assert len(warn) == 1 and len(wrote) == 1 and warn[0] < wrote[0], lines
    assert lines[warn[0]].startswith("vibropower: warning: ")


def test_a_value_that_overflows_to_inf_is_refused(tmp_path):
    """`4.11e3084...` in an ASCII dataset reads as inf: read_uff returned an FRF holding
    it (found by the fuzz run of issue 21)."""
    _write(tmp_path / "s.uff", _mobility(W))
    lines = (tmp_path / "s.uff").read_text().splitlines()
    i = next(i for i, ln in enumerate(lines) if ln.split()[:2] == ["0", "0"]) + 1
    first = lines[i].split()[0]  # the first FRF's first real part
    lines[i] = lines[i].replace(first, f"{' 4.1e3084':>{len(first)}}", 1)  # same width
    (tmp_path / "s.uff").write_text("\n".join(lines) + "\n")
    with pytest.raises(vp.InputError, match=r"s.uff: FRF 1: 1 of its 300 values are not "
                       r"finite \(inf or NaN\), the first at 1 Hz: the file is damaged"):
        read_uff(tmp_path / "s.uff")
