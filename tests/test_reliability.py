"""Reliability, second round (issue 10): no silent wrong answer, no exit 1, no litter.

Each test reproduces one item of the issue; the item number is in the test's name.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import vibropower as vp
from vibropower.cli import main


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vibropower: error: ")
    assert "Traceback" not in err
    return lines[0]


def _write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# -- 1: a negligible mass beside a spring -----------------------------------------------
def _tiny_mass_chain():
    w = np.geomspace(1, 1000, 200)
    return vp.Chain([vp.Mass(1e-200, ports=2), vp.Spring(1e5, 0.05, ports=1)], omega=w), w


def _spring_power(w, K, eta, F=1.0):
    """1/2 Re(C) |F|^2 for a grounded spring, C = j w / (K (1 + j eta))."""
    return 0.5 * np.real(1j * w / (K * (1 + 1j * eta))) * abs(F) ** 2


def test_item1_negligible_mass_is_not_zero_power():
    chain, w = _tiny_mass_chain()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = chain.solve(force_in=1.0, velocity_out=[])
    np.testing.assert_allclose(res.power(1), _spring_power(w, 1e5, 0.05), rtol=1e-9)
    assert res.power(1)[0] == pytest.approx(2.4938e-7, rel=1e-4)  # the issue: 2.49e-7 W
    assert res.method == "direct" and "emm" in res.notes[0]
    # the recursion's own zeros are flagged, not passed
    emm = chain.solve(force_in=1.0, velocity_out=[], method="emm", check=False)
    assert not emm.check().ok
    with pytest.warns(vp.NumericalWarning, match="lost digits"):
        chain.solve(force_in=1.0, velocity_out=[], method="emm")


def test_item1_through_the_cli(tmp_path, capsys):
    model = _write(tmp_path, """
[sweep]
omega_min = 1.0
omega_max = 1000.0
points = 200
[[substructure]]
type = "mass"
mass = 1e-200
ports = 2
[[substructure]]
type = "spring"
stiffness = 1e5
loss_factor = 0.05
ports = 1
[boundary]
force_in = 1.0
velocity_out = []
""")
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 0
    _, table = vp.io.read_power_csv(tmp_path / "o" / "power.csv")
    np.testing.assert_allclose(table[:, 1], _spring_power(table[:, 0], 1e5, 0.05), rtol=1e-9)
    assert "warning" not in capsys.readouterr().err


# -- 2: a stiff spring under a light mass -----------------------------------------------
def _stiff_chain():
    w = np.geomspace(1, 1000, 108)
    return vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(1e16, 0.01, ports=1)], omega=w), w


def test_item2_auto_falls_back_to_direct_when_the_recursion_lost_digits():
    chain, w = _stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w  # 1/2 Re(Z) |V|^2, Z = j w m + K* / (j w)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        res = chain.solve(velocity_in=1.0, velocity_out=[])
    assert res.method == "direct"
    assert "emm: lost digits" in res.notes[0]
    np.testing.assert_allclose(res.power(1), exact, rtol=1e-9)


def test_item2_warning_covers_every_frequency_that_is_off():
    chain, w = _stiff_chain()
    exact = 0.5 * 1e16 * 0.01 / w
    emm = chain.solve(velocity_in=1.0, velocity_out=[], method="emm", check=False)
    off = np.abs(emm.power(1) - exact) > 1e-3 * exact
    assert off.sum() > 40  # the recursion really is wrong at many frequencies
    report = emm.check()
    flagged = np.any(report.power_error > vp.checks.POWER_TOL, axis=1)
    assert np.all(flagged[off])
    msg = next(m for m in report.messages if "lost digits" in m)
    assert f"at {flagged.sum()} frequencies" in msg
    with pytest.warns(vp.NumericalWarning, match="emm: lost digits"):
        chain.solve(velocity_in=1.0, velocity_out=[], method="emm")


def test_item2_sound_chains_are_not_flagged():
    from vibropower.raft import raft_chain

    w = vp.log_sweep(1.0, 2000.0, 300)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = raft_chain(w).solve(force_in=[1.0, 2.0], velocity_out=0)
    assert res.method == "emm"
    assert not np.any(res.check().power_error)


# -- 3: overflow is never written -----------------------------------------------------------
def test_item3_non_finite_results_are_not_written(tmp_path, capsys):
    model = _write(tmp_path, """
[sweep]
omega_min = 1.0
omega_max = 100.0
points = 5
[[substructure]]
type = "mass"
mass = 1.0
ports = 2
[[substructure]]
type = "damper"
damping = 1e-3
ports = 1
[boundary]
force_in = [1e308]
velocity_out = []
""")
    out = tmp_path / "o"
    assert main(["run", str(model), "--out", str(out)]) == 2
    line = _one_error_line(capsys)
    assert "not finite" in line and "nothing written" in line
    assert not out.exists() or not any(out.iterdir())


def test_item3_writers_refuse_inf():
    from vibropower.io.output import interfaces_npz_writer, power_csv_writer

    chain, _ = _tiny_mass_chain()
    res = chain.solve(force_in=1.0, velocity_out=[], check=False)
    V1 = np.full_like(res.velocities[0], np.inf)
    bad = vp.Result(res.omega, res.forces, (V1, *res.velocities[1:]),
                    res.names, res.case, res.method, substructures=res.substructures)
    for writer in (power_csv_writer, interfaces_npz_writer):
        with pytest.raises(vp.NonFiniteResultError, match="V1 is not finite"):
            writer(bad)


# -- 4: check() and NaN -------------------------------------------------------------------
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_item4_check_fails_on_non_finite(value):
    chain, _ = _tiny_mass_chain()
    res = chain.solve(force_in=1.0, velocity_out=[], check=False)
    V = res.velocities[1].copy()
    V[3] = value
    bad = vp.Result(res.omega, res.forces, (res.velocities[0], V, *res.velocities[2:]),
                    res.names, res.case, res.method, substructures=res.substructures)
    report = bad.check()
    assert not report.ok
    assert "non-finite" in report.messages[0] and "1 frequencies" in report.messages[0]


# -- 5: a massless element at a free end ----------------------------------------------------
def test_item5_massless_element_at_a_free_end_balances():
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(100.0, loss_factor=0.1, ports=2)],
                     omega=np.logspace(0, 2, 5))
    for method in ("auto", "direct", "emm"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                res = chain.solve(force_in=1.0, force_out=0, method=method)
        except vp.NotApplicableError:
            continue  # emm cannot start from a series element at the end
        report = res.check()
        assert report.ok, report.messages
        assert report.balance_residual.max() < 1e-6
        # a free massless spring carries no force: no power leaves the mass
        assert np.all(np.abs(res.power(2)) < 1e-15)


# -- 10: more refusals ----------------------------------------------------------------------
_MASS_MODEL = """
[sweep]
omega_min = 1.0
omega_max = 100.0
points = 5
[[substructure]]
type = "mass"
mass = 1.0
[boundary]
force_in = 1.0
velocity_out = []
"""


def test_item10_bom_is_named(tmp_path, capsys):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + _MASS_MODEL.encode())
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "byte-order mark (BOM)" in _one_error_line(capsys)


def test_item10_degenerate_sweep_is_refused(tmp_path, capsys):
    with pytest.raises(vp.InputError, match="omega_max equals omega_min"):
        vp.log_sweep(10.0, 10.0, 5)
    assert vp.log_sweep(10.0, 10.0, 1).tolist() == [10.0]
    text = _MASS_MODEL.replace("omega_max = 100.0", "omega_max = 1.0")
    assert main(["run", str(_write(tmp_path, text)), "--out", str(tmp_path / "o")]) == 2
    assert "omega_max equals omega_min" in _one_error_line(capsys)


def test_item10_unsorted_grids_one_rule():
    with pytest.raises(vp.InputError, match="strictly increasing"):
        vp.Chain([vp.Mass(1.0)], omega=[1.0, 3.0, 2.0])
    with pytest.raises(vp.InputError, match="strictly increasing"):
        vp.Substructure.from_mobility([1.0, 1.0], np.eye(1), 1)


def test_item10_value_on_an_end_without_dofs():
    chain = vp.Chain([vp.Mass(1.0)], omega=[1.0, 2.0])
    with pytest.raises(vp.BoundaryError, match="velocity_out is .* no DOFs"):
        chain.solve(force_in=1.0, velocity_out=5)
    chain.solve(force_in=1.0, velocity_out=0)  # 0 (or []) stays valid


def test_item10_inertia_triangle_inequality():
    with pytest.raises(vp.InputError, match="'pump': principal moments .* triangle inequality"):
        vp.RigidBody(1.0, vp.inertia_tensor(1, 1, 5), inputs=[((0, 0, 0), "z")],
                     name="pump").substructure(np.array([1.0]))
    vp.RigidBody(1.0, vp.inertia_tensor(1, 1, 2), inputs=[((0, 0, 0), "z")]).substructure(
        np.array([1.0]))  # a thin disc: J_zz = J_xx + J_yy is allowed


def test_item10_resonance_on_the_grid_names_the_frequency(tmp_path, capsys):
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(1e4, ports=1)], omega=[50.0, 100.0, 200.0])
    with pytest.raises(vp.SingularSystemError, match=r"singular at 1 of 3 frequencies \(100 rad"):
        chain.solve(force_in=1.0, velocity_out=[])
    modal = vp.ModalSubstructure(np.ones((1, 1)), [100.0], 1.0, 1, name="hull")
    with pytest.raises(vp.InputError, match=r"'hull'.*\(first at omega = 100 rad/s\)"):
        vp.Chain([modal], omega=[50.0, 100.0])


def test_item10_numpy_warnings_do_not_leak(tmp_path, capsys):
    text = _MASS_MODEL.replace("mass = 1.0", "mass = 1e-300").replace(
        "force_in = 1.0", "force_in = 1e300")
    status = main(["run", str(_write(tmp_path, text)), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and "not finite" in err
    assert "RuntimeWarning" not in err and "overflow encountered" not in err
