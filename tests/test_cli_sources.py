"""Sources from files (issue 22, item 4): ``vibropower blocked-forces CONFIG.toml`` and the
``[[source]]`` section of assembly model files, their results against the library's, and
every bad input a one-line error with exit 2 and nothing written."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from model_runs import one_error_line

import vibropower as vp
from vibropower.app.cli import main
from vibropower.io.output import read_power_csv

W = vp.hz_to_rad(np.geomspace(20.0, 400.0, 60))
LABELS = [f"{k}:z" for k in range(1, 11)]
INTERFACE, INDICATORS = LABELS[:4], LABELS[4:]  # 4 forces, 6 indicators (one held out)


def _bench():
    rng = np.random.default_rng(3)
    return vp.ModalSubstructure(rng.normal(size=(10, 16)),
                                vp.hz_to_rad(np.geomspace(15.0, 1500.0, 16)), 1.0, n_in=10,
                                loss_factor=0.05, dofs=LABELS, name="bench")


def _forces(n=4, seed=4):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(W.size, n)) + 1j * rng.normal(size=(W.size, n))


def _spectrum_csv(path: Path, omega, values, labels, first="omega_rad_s") -> Path:
    cols = [first] + [f"{d}_{p}" for d in labels for p in ("re", "im")]
    x = omega if first == "omega_rad_s" else omega / (2 * np.pi)
    data = np.column_stack([x] + [c for j in range(len(labels))
                                  for c in (values[:, j].real, values[:, j].imag)])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")
    return path


def _cross_csv(path: Path, omega, S, labels) -> Path:
    """Every entry of ``S`` (both triangles), columns ``<a>|<b>_re,<a>|<b>_im``."""
    cols, data = ["omega_rad_s"], [omega]
    for i, a in enumerate(labels):
        for j, b in enumerate(labels):
            cols += [f"{a}|{b}_re", f"{a}|{b}_im"]
            data += [S[:, i, j].real, S[:, i, j].imag]
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(cols), comments="",
               fmt="%.17g")
    return path


def _frf_csv(path: Path, omega, H, responses, references) -> Path:
    cols, data = ["omega_rad_s"], [omega]
    for i, a in enumerate(responses):
        for j, b in enumerate(references):
            cols += [f"{a}|{b}_re", f"{a}|{b}_im"]
            data += [H[:, i, j].real, H[:, i, j].imag]
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(cols), comments="",
               fmt="%.17g")
    return path


CONFIG = """title = "pump on the bench"
[frf]
file = "{frf}"
responses = {responses}
references = {references}
[operational]
{operational}
[inverse]
{inverse}
"""


def _setup(tmp_path: Path, frf="bench.uff", operational='spectrum = "running.csv"',
           inverse='regularisation = "tikhonov"\nparameter = "gcv"\nvalidate = ["10:z"]',
           responses=INDICATORS, references=INTERFACE):
    """The bench's FRFs (UFF and CSV), the running responses (spectrum and cross-spectrum)
    and a configuration; returns ``(config path, true forces)``."""
    sub = _bench().substructure(W)
    vp.io.write_uff(tmp_path / "bench.uff", sub)
    H = vp.FRF.from_uff(tmp_path / "bench.uff", INDICATORS, INTERFACE).H
    _frf_csv(tmp_path / "bench.csv", W, H, INDICATORS, INTERFACE)
    f = _forces()
    u = np.einsum("fij,fj->fi", H, f)
    _spectrum_csv(tmp_path / "running.csv", W, u, INDICATORS)
    _cross_csv(tmp_path / "running-csd.csv", W, u[:, :, None] * u[:, None, :].conj(),
               INDICATORS)
    cfg = tmp_path / "bench.toml"
    cfg.write_text(CONFIG.format(frf=frf,
                                 responses=list(responses), references=list(references),
                                 operational=operational, inverse=inverse).replace("'", '"'))
    return cfg, f


# -- vibropower blocked-forces ----------------------------------------------------------------
@pytest.mark.parametrize("frf", ["bench.uff", "bench.csv"])
def test_blocked_forces_command_recovers_the_forces_and_writes_the_set(tmp_path, capsys, frf):
    """Noiseless data: the forces written equal the true ones; the set is the four files,
    the forces CSV reads back as a force spectrum (the ``[[source]]`` input)."""
    cfg, f = _setup(tmp_path, frf=frf)
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "blocked-forces.csv", "blocked-forces.png", "inverse.csv", "validation.csv"]
    got = vp.Spectrum.from_csv(out / "blocked-forces.csv", quantity="force")
    assert got.dofs == tuple(INTERFACE)
    assert np.array_equal(got.omega, W)
    assert np.max(np.abs(got.values - f)) < 1e-6 * np.max(np.abs(f))
    head = (out / "blocked-forces.csv").read_text().splitlines()[0]
    assert head == "omega_rad_s," + ",".join(f"{d}_re,{d}_im" for d in INTERFACE)
    inv = np.loadtxt(out / "inverse.csv", delimiter=",", skiprows=1)
    assert inv.shape == (W.size, 5) and np.all(inv[:, 2] >= 1) and np.all(inv[:, 4] == 4)
    table = (out / "validation.csv").read_text().splitlines()
    assert table[0] == "band_Hz,10:z error_dB,10:z level_dB"
    assert len(table) - 1 == 14  # the third-octave bands 20..400 Hz
    errors = np.array([float(r.split(",")[1]) for r in table[1:]])
    assert np.all(errors < -100)  # noiseless: the held-out response is predicted exactly
    assert (out / "blocked-forces.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "4 blocked forces (1:z, 2:z, 3:z, 4:z) from 5 indicators" in text
    assert "condition number of the indicator FRF matrix: " in text
    assert "tikhonov, lambda by gcv: lambda / s_max " in text
    assert "validation at 10:z: error " in text and "over 14 third-octave bands" in text


def test_blocked_forces_command_equals_the_library_call(tmp_path, capsys):
    """The command is ``vp.blocked_forces`` with the file's options: the same numbers."""
    cfg, _ = _setup(tmp_path, inverse='regularisation = "tsvd"\nparameter = "lcurve"\n'
                    'choose_per = "third-octave"\nvalidate = ["9:z", "10:z"]')
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out), "--no-plot"]) == 0
    frf = vp.FRF.from_uff(tmp_path / "bench.uff", INDICATORS, INTERFACE)
    ops = vp.Spectrum.from_csv(tmp_path / "running.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        bf = vp.blocked_forces(frf, ops, "tsvd", "lcurve", validate=["9:z", "10:z"],
                               choose_per="third-octave")
    got = vp.Spectrum.from_csv(out / "blocked-forces.csv", quantity="force")
    assert np.array_equal(got.values, bf.values)
    assert (out / "validation.csv").read_text().strip() == bf.validation.table()
    assert not (out / "blocked-forces.png").exists()
    assert "tsvd, singular values kept by lcurve per third-octave band" in capsys.readouterr().out


def test_a_cross_spectrum_gives_the_force_cross_spectrum(tmp_path, capsys):
    """Operational cross-spectra in, the force cross-spectrum out (upper triangle, read
    back by ``CrossSpectrum.from_csv``): ``f f^H`` for a rank-one CSD."""
    cfg, f = _setup(tmp_path, operational='cross_spectrum = "running-csd.csv"')
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out), "--no-plot"]) == 0
    got = vp.CrossSpectrum.from_csv(out / "blocked-forces.csv", quantity="force")
    want = f[:, :, None] * f[:, None, :].conj()
    assert got.dofs == tuple(INTERFACE)
    assert np.max(np.abs(got.values - want)) < 1e-6 * np.max(np.abs(want))
    assert "4 force cross-spectra" in capsys.readouterr().out


# -- the must-show bad inputs (issue 22): one line, exit 2, nothing written ------------------
def _no_denominator_uff(path: Path) -> str:
    """A UFF FRF whose denominator is a displacement (8), not a force (13)."""
    import pyuff

    sets = [pyuff.prepare_58(func_type=4, rsp_node=5, rsp_dir=3, ref_node=1, ref_dir=3,
                             data=np.ones(W.size, complex), x=vp.rad_to_hz(W), binary=1,
                             abscissa_spacing=0, abscissa_spec_data_type=18,
                             ordinate_spec_data_type=11, orddenom_spec_data_type=8,
                             id1="no force")]
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path.name


def _nan_spectrum(tmp_path: Path) -> str:
    text = (tmp_path / "running.csv").read_text().splitlines()
    row = text[7].split(",")
    row[3] = "nan"
    text[7] = ",".join(row)
    (tmp_path / "running-nan.csv").write_text("\n".join(text) + "\n")
    return 'spectrum = "running-nan.csv"'


def _shifted_grid(tmp_path: Path) -> str:
    sp = vp.Spectrum.from_csv(tmp_path / "running.csv")
    _spectrum_csv(tmp_path / "running-shifted.csv", 1.01 * W, sp.values, INDICATORS)
    return 'spectrum = "running-shifted.csv"'


def _non_hermitian(tmp_path: Path) -> str:
    S = vp.CrossSpectrum.from_csv(tmp_path / "running-csd.csv").values.copy()
    S[10, 0, 1] *= 1.5  # S_12 != conj(S_21) at one frequency
    _cross_csv(tmp_path / "running-bad.csv", W, S, INDICATORS)
    return 'cross_spectrum = "running-bad.csv"'


def _singular_frf(tmp_path: Path) -> str:
    H = vp.FRF.from_uff(tmp_path / "bench.uff", INDICATORS, INTERFACE).H.copy()
    H[20, :, 3] = H[20, :, 2]  # two references alike at one frequency: rank 3
    _frf_csv(tmp_path / "bench-singular.csv", W, H, INDICATORS, INTERFACE)
    return "bench-singular.csv"


# each: (what the config changes, the words of the one line)
BAD = {
    "an FRF without a force denominator": (
        lambda p: {"frf": _no_denominator_uff(p / "noforce.uff"), "responses": ["5:z"],
                   "references": ["1:z"]},
        "bench.toml: [frf]: file: noforce.uff: FRF 1: orddenom_spec_data_type is 8, not 13 "
        "(excitation force)"),
    "mismatched labels (a response the operational data lack)": (
        lambda p: {"responses": [*INDICATORS, "1:z"], "inverse": ""},
        "bench.toml: [operational] spectrum 'running' has no response at '1:z', which [frf] "
        "responses names (it has 5:z, 6:z, 7:z, 8:z, 9:z, 10:z)"),
    "mismatched labels (validate names no FRF response)": (
        lambda p: {"inverse": 'validate = ["3:z"]'},
        "bench.toml: [inverse]: validate names '3:z', not one of [frf] responses (5:z, 6:z, "
        "7:z, 8:z, 9:z, 10:z)"),
    "mismatched grids": (
        lambda p: {"operational": _shifted_grid(p)},
        "bench.toml: the frequency grids of [frf] file 'bench' (125.664..2513.27 rad/s) and "
        "[operational] spectrum 'running-shifted' (126.92..2538.41 rad/s) differ: first "
        "difference at index 0"),
    "a singular FRF at some frequency": (
        lambda p: {"frf": _singular_frf(p), "inverse": 'regularisation = "none"'},
        "bench.toml: blocked_forces: FRF 'bench-singular' has rank < 4 over 55.22..55.22 Hz "
        "(1 of 60 frequencies): the forces are not determined there"),
    "NaN in a spectrum": (
        lambda p: {"operational": _nan_spectrum(p)},
        "bench.toml: [operational]: spectrum: spectrum file 'running-nan.csv': values must be "
        "finite"),
    "a non-Hermitian cross-spectrum": (
        lambda p: {"operational": _non_hermitian(p)},
        "bench.toml: [operational]: cross_spectrum: running-bad: S is not Hermitian (S != S^H) "
        "over"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_measured_input_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, case):
    change, words = BAD[case]
    _setup(tmp_path)  # the files the changes start from
    cfg, _ = _setup(tmp_path, **change(tmp_path))
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning would be a second line
        assert main(["blocked-forces", str(cfg), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert words in line, line
    assert not out.exists()


@pytest.mark.parametrize("inverse, words", [
    ('regularization = "tikhonov"', "[inverse]: unknown key 'regularization' (did you mean "
     "'regularisation'?)"),
    ('regularisation = "none"\nparameter = "gcv"', "[inverse]: parameter 'gcv' is given with "
     "regularisation = 'none'"),
    ('parameter = "gvc"', "[inverse]: parameter must be one of 'gcv-lcurve', 'gcv', 'rgcv', "
     "'lcurve', 'kfold', 'risk', 'discrepancy', got 'gvc' (did you mean 'gcv'?)"),
    ('parameter = true', "[inverse]: parameter must be one of gcv-lcurve, gcv, rgcv, lcurve, "
     "kfold, risk, "
     "discrepancy or a number, got a boolean True"),
    ('regularisation = "tsvd"\nparameter = 2.5', "blocked_forces: with tsvd, a number parameter "
     "is the count of singular values kept, an integer >= 1, got 2.5"),
    ('validate = "10:z"', "[inverse]: validate must be an array of DOF labels (strings)"),
])
def test_bad_inverse_options_name_the_key(tmp_path, capsys, inverse, words):
    cfg, _ = _setup(tmp_path, inverse=inverse)
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out)]) == 2
    assert words in one_error_line(capsys)
    assert not out.exists()


def test_a_missing_table_or_file_names_it(tmp_path, capsys):
    cfg, _ = _setup(tmp_path, frf="nowhere.uff")
    assert main(["blocked-forces", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "bench.toml: [frf]: file: file 'nowhere.uff' not found" in one_error_line(capsys)
    cfg.write_text('[frf]\nfile = "bench.uff"\n')
    assert main(["blocked-forces", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert one_error_line(capsys).endswith("bench.toml: missing [operational] table")
    assert main(["blocked-forces", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: configuration file not found" in one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_a_failed_inverse_leaves_the_old_set_whole(tmp_path, capsys):
    """A second run that fails replaces nothing of the first run's files."""
    cfg, _ = _setup(tmp_path)
    out = tmp_path / "out"
    assert main(["blocked-forces", str(cfg), "--out", str(out), "--no-plot"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    cfg.write_text(cfg.read_text().replace('"running.csv"', f'"{_nan_spectrum(tmp_path)[12:-1]}"'))
    assert main(["blocked-forces", str(cfg), "--out", str(out)]) == 2
    one_error_line(capsys)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


# -- [[source]] in assembly model files -------------------------------------------------------
RECEIVER = """title = "pump on the floor"
{sweep}
[[substructure]]
name = "floor"
type = "modal"
shapes = [[1.0, 0.5], [0.8, -0.6], [0.3, 1.0], [-0.4, 0.9]]
natural_frequencies = [300.0, 900.0]
modal_masses = [40.0, 25.0]
n_in = 4
loss_factor = 0.05
{springs}
[[source]]
name = "pump"
{forces}
{source_extra}
[source.mobility]
{mobility}
{joins}
"""


def _receiver_text(sweep="", forces='blocked_forces = "forces.csv"', source_extra="",
                   mobility='type = "uff"\nfile = "pump.uff"\ninputs = ["1:z", "2:z", '
                   '"3:z", "4:z"]', labels=INTERFACE):
    springs = "".join(f'[[substructure]]\nname = "mount{k}"\ntype = "spring"\n'
                      f"stiffness = 2e6\nloss_factor = 0.1\n" for k in range(4))
    joins = "".join(f'[[join]]\ndofs = ["pump.{d}", "mount{k}.in1"]\n[[join]]\n'
                    f'dofs = ["mount{k}.out1", "floor.in{k + 1}"]\n'
                    for k, d in enumerate(labels))
    return RECEIVER.format(sweep=sweep, springs=springs, forces=forces,
                           source_extra=source_extra, mobility=mobility, joins=joins)


def _pump():
    """The source's free mobility at its four feet: a rigid plate-like body."""
    return vp.RigidBody(mass=60.0, inertia=vp.inertia_tensor(2.0, 3.0, 4.0), name="pump",
                        inputs=[vp.Terminal((x, y, 0.0), "z", lab) for (x, y), lab in
                                zip([(-0.3, -0.2), (0.3, -0.2), (-0.3, 0.2), (0.3, 0.25)],
                                    INTERFACE, strict=True)])


def _library_solve(forces):
    """The same assembly through ``vp.Source``: the reference."""
    src = vp.Source("pump", _pump().substructure(W), forces)
    asm = vp.Assembly(W)
    asm.add(src)
    for k in range(4):
        asm.add(vp.Spring(2e6, 0.1, ports=2, name=f"mount{k}"))
    asm.add(vp.ModalSubstructure([[1.0, 0.5], [0.8, -0.6], [0.3, 1.0], [-0.4, 0.9]],
                                 [300.0, 900.0], [40.0, 25.0], 4, loss_factor=0.05,
                                 name="floor"))
    for k, d in enumerate(INTERFACE):
        asm.join(f"pump.{d}", f"mount{k}.in1")
        asm.join(f"mount{k}.out1", f"floor.in{k + 1}")
    return asm


def _source_files(tmp_path: Path):
    free = _pump().substructure(W)
    vp.io.write_uff(tmp_path / "pump.uff", free)
    np.savez(tmp_path / "pump.npz", omega=W, matrix=free.mobility())
    f = _forces(seed=7)
    _spectrum_csv(tmp_path / "forces.csv", W, f, INTERFACE)
    S = f[:, :, None] * f[:, None, :].conj() + np.eye(4) * 0.5  # partly coherent
    _cross_csv(tmp_path / "csd.csv", W, S, INTERFACE)
    return f, S


@pytest.mark.parametrize("mobility, extra", [
    ('type = "uff"\nfile = "pump.uff"\ninputs = ["1:z", "2:z", "3:z", "4:z"]', ""),
    ('type = "mobility"\nfile = "pump.npz"\nn_in = 4', 'dofs = ["1:z", "2:z", "3:z", "4:z"]'),
    ('type = "rigid_body"\nmass = 60.0\ninertia = [2.0, 3.0, 4.0]\ninputs = ['
     '{ position = [-0.3, -0.2, 0.0], label = "1:z" }, '
     '{ position = [0.3, -0.2, 0.0], label = "2:z" }, '
     '{ position = [-0.3, 0.2, 0.0], label = "3:z" }, '
     '{ position = [0.3, 0.25, 0.0], label = "4:z" }]', ""),
], ids=["uff", "npz", "model"])
def test_a_source_section_gives_the_power_of_vp_source(tmp_path, capsys, mobility, extra):
    """``vibropower run`` on a ``[[source]]`` file: the power into every part equals the
    library's assembly with ``vp.Source`` (the grid from the forces' file: no [sweep])."""
    f, _ = _source_files(tmp_path)
    model = tmp_path / "floor.toml"
    model.write_text(_receiver_text(mobility=mobility, source_extra=extra))
    out = tmp_path / "out"
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    header, table = read_power_csv(out / "power.csv")
    res = _library_solve(vp.Spectrum(W, f, INTERFACE, "force")).solve()
    for name in ("floor", "mount0", "mount3"):
        got = table[:, header.index(f"{name}_W")]
        assert np.allclose(got, res.power_into(name), rtol=1e-9, atol=0)
    assert "assembly of 6 substructures" in capsys.readouterr().out


def test_the_forces_file_may_list_the_dofs_in_any_order(tmp_path):
    """Forces are matched to the mobility by label, not by column position."""
    f, _ = _source_files(tmp_path)
    _spectrum_csv(tmp_path / "reversed.csv", W, f[:, ::-1], INTERFACE[::-1])
    powers = []
    for file in ("forces.csv", "reversed.csv"):
        model = tmp_path / "floor.toml"
        model.write_text(_receiver_text(forces=f'blocked_forces = "{file}"'))
        out = tmp_path / f"out-{file}"
        assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
        powers.append(read_power_csv(out / "power.csv")[1])
    assert np.array_equal(powers[0], powers[1])


def test_blocked_forces_output_runs_as_a_source_on_a_receiver(tmp_path, capsys):
    """The ISO 20270 route by files: forces from the bench, then the source on a floor."""
    cfg, f = _setup(tmp_path)
    assert main(["blocked-forces", str(cfg), "--out", str(tmp_path / "bench"),
                 "--no-plot"]) == 0
    _source_files(tmp_path)
    model = tmp_path / "floor.toml"
    model.write_text(_receiver_text(forces='blocked_forces = "bench/blocked-forces.csv"'))
    assert main(["run", str(model), "--out", str(tmp_path / "floor")]) == 0
    header, table = read_power_csv(tmp_path / "floor" / "power.csv")
    truth = _library_solve(vp.Spectrum(W, f, INTERFACE, "force")).solve().power_into("floor")
    assert np.allclose(table[:, header.index("floor_W")], truth, rtol=1e-6, atol=0)
    assert (tmp_path / "floor" / "power.png").exists()


def test_a_random_source_section_gives_mean_power_densities(tmp_path, capsys):
    """``cross_spectrum``: power.csv of mean power densities, as ``vp.random_power``."""
    _, S = _source_files(tmp_path)
    model = tmp_path / "floor.toml"
    model.write_text(_receiver_text(forces='cross_spectrum = "csd.csv"',
                                    sweep="[sweep]\nomega_min = 130.0\nomega_max = 2400.0\n"
                                          "points = 40"))
    out = tmp_path / "out"
    assert main(["run", str(model), "--out", str(out), "--unit", "hz"]) == 0
    header, table = read_power_csv(out / "power.csv")
    assert header[:3] == ["omega_rad_s", "frequency_Hz", "input_psd"]
    w = vp.log_sweep(130.0, 2400.0, 40)
    csd = vp.CrossSpectrum.from_csv(tmp_path / "csd.csv", quantity="force").values
    S_on = np.empty((w.size, 4, 4), complex)  # the file's entries interpolated onto the sweep
    for i in range(4):
        for j in range(4):
            S_on[:, i, j] = np.interp(w, W, csd[:, i, j].real) + 1j * np.interp(
                w, W, csd[:, i, j].imag)
    free = vp.Substructure.from_uff(tmp_path / "pump.uff", INTERFACE, omega=w)  # resampled
    src = vp.Source("pump", free, vp.CrossSpectrum(w, S_on, INTERFACE, "force"))
    asm = vp.Assembly(w)
    asm.add(src)
    for k in range(4):
        asm.add(vp.Spring(2e6, 0.1, ports=2, name=f"mount{k}"))
    asm.add(vp.ModalSubstructure([[1.0, 0.5], [0.8, -0.6], [0.3, 1.0], [-0.4, 0.9]],
                                 [300.0, 900.0], [40.0, 25.0], 4, loss_factor=0.05,
                                 name="floor"))
    for k, d in enumerate(INTERFACE):
        asm.join(f"pump.{d}", f"mount{k}.in1")
        asm.join(f"mount{k}.out1", f"floor.in{k + 1}")
    rr = vp.random_power(asm, src.csd, at=src.refs())
    assert np.allclose(table[:, header.index("floor_psd")], rr.power_into("floor"), rtol=1e-9)
    assert np.allclose(table[:, 2], rr.input_power(), rtol=1e-9)
    text = capsys.readouterr().out
    assert "random sources pump" in text and "Hz" in text


# each: (model text, the words of the one line)
SOURCE_BAD = {
    "unknown key": (
        lambda: _receiver_text(source_extra='blocked_force = "forces.csv"'),
        "floor.toml: source 1 ('pump'): unknown key 'blocked_force' (did you mean "
        "'blocked_forces'?)"),
    "no forces": (
        lambda: _receiver_text(forces=""),
        "floor.toml: source 1 ('pump'): give exactly one of blocked_forces (a force spectrum "
        "file) and cross_spectrum (a force cross-spectrum file), got neither"),
    "labels differ": (
        lambda: _receiver_text(mobility='type = "uff"\nfile = "pump.uff"\ninputs = ["1:z", '
                               '"2:z", "3:z", "5:z"]', labels=[*INTERFACE[:3], "5:z"]),
        "floor.toml: source 1 ('pump'): mobility ('pump'): pump.uff: no FRF involves DOF "
        "'5:z'"),
    "mobility DOFs not the forces'": (
        lambda: _receiver_text(mobility='type = "mobility"\nfile = "pump.npz"\nn_in = 4',
                               labels=["in1", "in2", "in3", "in4"]),
        "floor.toml: source 1 ('pump'): blocked_forces: its DOFs (1:z, 2:z, 3:z, 4:z) are not "
        "the mobility's (in1, in2, in3, in4): no force at 'in1', 'in2', 'in3', 'in4'"),
    "dofs of the wrong length": (
        lambda: _receiver_text(mobility='type = "mobility"\nfile = "pump.npz"\nn_in = 4',
                               source_extra='dofs = ["1:z", "2:z"]'),
        "floor.toml: source 1 ('pump'): dofs has 2 labels but the mobility has 4 DOFs"),
    "forces off the sweep": (
        lambda: _receiver_text(sweep="[sweep]\nhz_min = 10.0\nhz_max = 300.0\npoints = 20"),
        "floor.toml: source 1 ('pump'): blocked_forces: 'forces' covers 125.664..2513.27 "
        "rad/s, not the sweep's 62.8319..1884.96 rad/s (no extrapolation)"),
    "velocities for forces": (
        lambda: _receiver_text(forces='blocked_forces = "velocities.uff"'),
        "floor.toml: source 1 ('pump'): blocked_forces: 'velocities.uff' holds velocity data"),
    "random and deterministic together": (
        lambda: _receiver_text(forces='cross_spectrum = "csd.csv"') + (
            '[[force]]\ndof = "floor.in1"\nvalue = 1.0\n'),
        "floor.toml: source 'pump' is random (a cross_spectrum) and [[force]] is "
        "deterministic"),
    "a joined label the source lacks": (
        lambda: _receiver_text().replace('"pump.4:z"', '"pump.9:z"'),
        "floor.toml: DOF reference 'pump.9:z': 'pump' has no DOF '9:z' (its DOFs: 1:z, 2:z, "
        "3:z, 4:z)"),
}


@pytest.mark.parametrize("case", list(SOURCE_BAD), ids=list(SOURCE_BAD))
def test_a_bad_source_section_is_one_line_exit_2_and_nothing_written(tmp_path, capsys, case):
    text, words = SOURCE_BAD[case]
    _source_files(tmp_path)
    _velocity_spectrum_uff(tmp_path / "velocities.uff")  # velocities where forces belong
    model = tmp_path / "floor.toml"
    model.write_text(text())
    out = tmp_path / "out"
    assert main(["run", str(model), "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert words in line, line
    assert not out.exists()


def _spectrum_uff(path: Path, values, ordinate: int = 11, omega=W) -> None:
    """Datasets 58 of function type 12 (spectrum) at ``INTERFACE``, ordinate 11 (velocity)
    or 13 (force), SI.  (pyuff writes no type 12: written as type 0 and its code changed,
    as tests/test_measured.py does.)"""
    import pyuff

    path.unlink(missing_ok=True)
    sets = [pyuff.prepare_58(binary=0, func_type=0, rsp_node=k + 1, rsp_dir=3, ref_node=0,
                             ref_dir=0, data=values[:, k], x=vp.rad_to_hz(omega),
                             id1="running", rsp_ent_name="t", ref_ent_name="t",
                             abscissa_spacing=0,
                             abscissa_spec_data_type=18, ordinate_spec_data_type=ordinate,
                             orddenom_spec_data_type=0) for k in range(values.shape[1])]
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    text = path.read_text()
    path.write_text(text.replace("\n    0         0    0         0          t",
                                 "\n   12         0    0         0          t"))


def _velocity_spectrum_uff(path: Path) -> None:
    _spectrum_uff(path, np.ones((W.size, 4), complex), ordinate=11)


def test_blocked_forces_from_a_uff_force_spectrum(tmp_path):
    """``blocked_forces = "....uff"``: a UFF 58 force spectrum, the same as its values
    written as CSV (an ASCII file's grid is rounded: it is written on a wider one)."""
    _source_files(tmp_path)
    wide = vp.hz_to_rad(np.geomspace(19.0, 410.0, 50))
    _spectrum_uff(tmp_path / "forces.uff", np.exp(1j * np.outer(wide / 500, [1, 2, 3, 4])),
                  ordinate=13, omega=wide)
    back = vp.Spectrum.from_uff(tmp_path / "forces.uff")
    assert back.quantity == "force" and back.dofs == tuple(INTERFACE)
    _spectrum_csv(tmp_path / "forces.csv", back.omega, back.values, INTERFACE)
    powers = []
    for file in ("forces.csv", "forces.uff"):
        model = tmp_path / "floor.toml"
        model.write_text(_receiver_text(forces=f'blocked_forces = "{file}"'))
        out = tmp_path / f"out-{file}"
        assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
        powers.append(read_power_csv(out / "power.csv")[1])
    assert np.allclose(powers[0], powers[1], rtol=1e-9, atol=0)


def test_a_random_model_file_refuses_a_deterministic_solve(tmp_path):
    _source_files(tmp_path)
    model = tmp_path / "floor.toml"
    model.write_text(_receiver_text(forces='cross_spectrum = "csd.csv"'))
    spec = vp.io.load_model(model)
    assert spec.random is not None and spec.random.at == tuple(f"pump.{d}" for d in INTERFACE)
    with pytest.raises(vp.InputError, match="are random .cross-spectra.: solve with "
                       "vibropower.random_power"):
        spec.solve()
