"""Random excitation: the CSD formula against many random-phase harmonic solves."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower.io import load_model
from vibropower.studies.random_excitation import check_csd, random_power

W = vp.log_sweep(5.0, 800.0, 40)


def _chain():
    machine = vp.RigidBody(
        mass=200.0, inertia=vp.inertia_tensor(20.0, 20.0, 20.0),
        inputs=[((0.2, 0.0, 0.0), "z"), ((-0.1, 0.1, 0.0), "z")],
        outputs=[((-0.5, 0.0, 0.0), "z"), ((0.5, 0.0, 0.0), "z")], name="machine",
    )
    mounts = vp.IsolatorSet(stiffness=[4e5, 3e5], loss_factor=0.2, name="mounts")
    base = vp.Beam("pinned-pinned", length=3.0, mass=80.0, omega1=150.0, inputs=[1.0, 2.0],
                   loss_factor=0.03, name="base")
    return vp.Chain([machine, mounts, base], omega=W)


def _csd(nf, rng):
    """A frequency-dependent, partially coherent 2x2 force CSD (N^2/Hz, peak convention)."""
    L = rng.normal(size=(nf, 2, 2)) + 1j * rng.normal(size=(nf, 2, 2))
    return np.einsum("fij,fkj->fik", L, np.conj(L))


def test_psd_equals_the_mean_of_random_phase_harmonic_solves():
    chain = _chain()
    rng = np.random.default_rng(12)
    S = _csd(W.size, rng)
    rr = random_power(chain, S)
    # Monte Carlo: F_1 = L z with S = L L^H and independent unit random-phase z, so that
    # E[F_1 F_1^H] = S; each realisation is an ordinary harmonic solve, P = 1/2 Re F^H V.
    Lc = np.linalg.cholesky(S)
    n = 400
    samples = np.empty((n, W.size, 4))
    for m in range(n):
        z = np.exp(2j * np.pi * rng.random((W.size, 2)))
        f = np.einsum("fij,fj->fi", Lc, z)
        samples[m] = chain.solve(force_in=f, velocity_out=0, check=False).interface_powers()
    mean, sem = samples.mean(axis=0), samples.std(axis=0, ddof=1) / np.sqrt(n)
    z_score = np.abs(mean - rr.psd) / np.where(sem > 0, sem, 1)
    worst = float(z_score.max())
    rel = float(np.max(np.abs(mean - rr.psd)[:, :3] / rr.psd[:, :3]))
    print(f"PSD vs {n} random-phase solves: max |error| / standard error {worst:.2f}, "
          f"max relative error {rel:.3g}")
    assert worst < 5.0  # 160 cells: |z| > 5 has probability ~1e-4 even once
    assert np.all(rr.psd[:, 3] == 0)  # blocked end: no power out


def test_uncorrelated_forces_add_their_powers_and_rms_convention():
    chain = _chain()
    rr = random_power(chain, np.diag([2.0, 3.0]))
    one = chain.solve(force_in=[1.0, 0.0], velocity_out=0).interface_powers()
    two = chain.solve(force_in=[0.0, 1.0], velocity_out=0).interface_powers()
    assert np.allclose(rr.psd, 2.0 * one + 3.0 * two, rtol=1e-12, atol=0)
    rms = random_power(chain, np.diag([1.0, 1.5]), convention="rms")
    assert np.allclose(rms.psd, rr.psd, rtol=1e-12)
    assert np.allclose(rr.dissipated(1) + rr.dissipated(2) + rr.dissipated(3), rr.power(1))
    # velocity CSD at the input: diagonal real, >= 0
    assert np.all(np.real(np.einsum("fii->fi", rr.velocity_csd[0])) >= 0)


def test_free_end_and_band_integral():
    chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(stiffness=1e4, damping=30.0)], omega=W)
    rr = random_power(chain, 1.0, force_out=0)  # free far end: nothing dissipates
    assert np.allclose(rr.psd, 0.0, atol=1e-18)
    rr = random_power(chain, np.array([[1.0]]))
    bands = vp.band_power(rr.omega, rr.psd, "octave", how="integral")
    assert bands.values.shape[1] == 3 and np.all(bands.values[:, 0] > 0)


@pytest.mark.parametrize(
    "S, needle",
    [
        (np.array([[1.0, 2.0], [0.0, 1.0]]), "not Hermitian"),
        (np.array([[1.0, 2.0], [2.0, 1.0]]), "not positive semi-definite"),
        (np.ones((3, 3)), "must have shape"),
    ],
)
def test_bad_csd(S, needle):
    with pytest.raises(vp.InputError, match=needle):
        check_csd(S, 5, 2)


def test_bad_end_and_system():
    chain = _chain()
    with pytest.raises(vp.BoundaryError, match="homogeneous"):
        random_power(chain, np.eye(2), velocity_out=[1.0, 0.0])
    with pytest.raises(vp.InputError, match="must be a Chain"):
        random_power([1, 2], np.eye(2))


# -- spectra from files in model files -------------------------------------------------------
SPEC_MODEL = """
[sweep]
hz_min = 2.0
hz_max = 100.0
points = 60
[[substructure]]
name = "machine"
type = "rigid_body"
mass = 100.0
inertia = [10.0, 10.0, 10.0]
inputs = [{ position = [0.1, 0.0, 0.0] }, { position = [-0.2, 0.0, 0.0] }]
outputs = [{ position = [-0.5, 0.0, 0.0] }, { position = [0.5, 0.0, 0.0] }]
[[substructure]]
name = "mounts"
type = "isolators"
stiffness = 2e5
loss_factor = 0.2
count = 2
[boundary]
force_in = { file = "FILE" }
velocity_out = 0
"""


def _force(f_hz):
    return np.column_stack([1.0 / (1 + f_hz / 30.0), 0.5j * np.exp(-f_hz / 50.0)])


@pytest.mark.parametrize("kind", ["csv", "npz"])
def test_force_spectrum_from_a_file(tmp_path, kind):
    f = np.linspace(1.0, 120.0, 300)
    F = _force(f)
    if kind == "csv":
        rows = np.column_stack([f, F[:, 0].real, F[:, 0].imag, F[:, 1].real, F[:, 1].imag])
        np.savetxt(tmp_path / "force.csv", rows, delimiter=",", fmt="%.17g", comments="",
                   header="frequency_Hz,F1_re,F1_im,F2_re,F2_im")
    else:
        np.savez(tmp_path / "force.npz", omega=2 * np.pi * f, value=F)
    (tmp_path / "m.toml").write_text(SPEC_MODEL.replace("FILE", f"force.{kind}"))
    spec = load_model(tmp_path / "m.toml")
    res = spec.solve()
    fh = spec.omega / (2 * np.pi)
    expect = np.column_stack([np.interp(fh, f, F[:, j].real) + 1j * np.interp(fh, f, F[:, j].imag)
                              for j in range(2)])
    assert np.allclose(res.force(1), expect, rtol=1e-12, atol=0)
    direct = spec.chain.solve(force_in=expect, velocity_out=0)
    assert np.allclose(res.interface_powers(), direct.interface_powers(), rtol=1e-12, atol=0)


def test_spectrum_file_errors(tmp_path):
    f = np.linspace(5.0, 50.0, 20)  # does not cover 2..100 Hz
    np.savez(tmp_path / "short.npz", frequency_hz=f, value=_force(f))
    (tmp_path / "m.toml").write_text(SPEC_MODEL.replace("FILE", "short.npz"))
    with pytest.raises(vp.ModelFileError, match=r"\[boundary\]: force_in: spectrum file "
                       r"'short.npz' covers"):
        load_model(tmp_path / "m.toml")
    np.savez(tmp_path / "one.npz", frequency_hz=np.linspace(1, 200, 9), value=np.ones(9))
    (tmp_path / "m.toml").write_text(SPEC_MODEL.replace("FILE", "one.npz"))
    with pytest.raises(vp.ModelFileError, match="1 value columns but the interface has 2"):
        load_model(tmp_path / "m.toml")
    (tmp_path / "m.toml").write_text(SPEC_MODEL.replace("FILE", "none.csv"))
    with pytest.raises(vp.ModelFileError, match="'none.csv' not found"):
        load_model(tmp_path / "m.toml")


def test_velocity_spectrum_from_a_file(tmp_path):
    f = np.linspace(1.0, 120.0, 300)
    v = np.column_stack([1e-3 * np.ones_like(f), 1e-3j * f / 100.0])
    np.savez(tmp_path / "v.npz", frequency_hz=f, value=v)
    text = SPEC_MODEL.replace('force_in = { file = "FILE" }', 'velocity_in = { file = "v.npz" }')
    (tmp_path / "m.toml").write_text(text)
    spec = load_model(tmp_path / "m.toml")
    res = spec.solve()
    fh = spec.omega / (2 * np.pi)
    assert np.allclose(res.velocity(1)[:, 1], 1e-3j * fh / 100.0, rtol=1e-12)
    assert res.case == 2


def test_random_result_exports():
    pytest.importorskip("xarray")
    rr = random_power(_chain(), np.eye(2))
    df = rr.to_dataframe()
    assert list(df.columns) == ["frequency_Hz", "p1", "p2", "p3", "p4"]
    assert np.array_equal(df["p3"].to_numpy(), rr.power(3))
    ds = rr.to_xarray()
    assert np.array_equal(ds["psd"].values, rr.psd) and ds.attrs["convention"] == "peak"


# -- assemblies: a CSD at any set of DOFs ------------------------------------------------
def _tree(omega):
    """A machine on two mounts on a beam, a second branch (a fender) on the beam: a tree."""
    asm = vp.Assembly(omega)
    asm.add(vp.RigidBody(mass=300.0, inertia=vp.inertia_tensor(30, 40, 30), name="pump",
                         inputs=[vp.Terminal((0.1, 0, 0.2), "z", "drive"),
                                 vp.Terminal((-0.2, 0, 0.2), "z", "aux")],
                         outputs=[vp.Terminal((-0.5, 0, 0), "z", "foot1"),
                                  vp.Terminal((0.5, 0, 0), "z", "foot2")]))
    asm.add(vp.IsolatorSet(stiffness=[8e5, 6e5], loss_factor=0.2, name="mounts"))
    asm.add(vp.Beam("clamped-clamped", length=6.0, mass=900.0, omega1=120.0, n_modes=20,
                    loss_factor=0.02, inputs=[2.0, 3.0, 5.0], name="hull"))
    asm.add(vp.Spring(5e5, 0.1, ports=1, name="fender"))
    asm.join(["pump.foot1", "pump.foot2"], ["mounts.top1", "mounts.top2"])
    asm.join(["mounts.bottom1", "mounts.bottom2"], ["hull.w@2", "hull.w@3"])
    asm.join("hull.w@5", "fender.in1")
    return asm


def test_assembly_random_power_is_the_eigen_sum_of_harmonic_solves():
    """Rank-2 S_FF = sum_k lam_k u_k u_k^H at two DOFs: every mean power density equals
    sum_k lam_k P(u_k), P(u) the harmonic power with forces u at those DOFs (issue 20)."""
    rng = np.random.default_rng(5)
    at = ["pump.drive", "hull.w@5"]
    U = np.linalg.qr(rng.normal(size=(W.size, 2, 2)) + 1j * rng.normal(size=(W.size, 2, 2)))[0]
    lam = np.abs(rng.normal(size=(W.size, 2))) + 0.1
    S = np.einsum("fik,fk,fjk->fij", U, lam, np.conj(U))
    rr = random_power(_tree(W), S, at=at)
    assert rr.psd.shape == (W.size, len(rr.dofs)) and rr.at == tuple(at)
    ref_dof = np.zeros_like(rr.psd)
    ref_in = np.zeros(W.size)
    for k in range(2):
        asm = _tree(W)
        for j, ref in enumerate(at):
            asm.force(ref, U[:, j, k])
        res = asm.solve(method="direct")  # an independent path: the sparse direct solve
        ref_dof += lam[:, k, None] * res.dof_powers()
        ref_in += lam[:, k] * res.input_power()
    scale = np.abs(ref_dof).max()
    np.testing.assert_allclose(rr.psd, ref_dof, rtol=1e-10, atol=1e-10 * scale)
    np.testing.assert_allclose(rr.input_power(), ref_in, rtol=1e-10)
    for name in rr.names:
        sl = res.part_slice(name)
        np.testing.assert_allclose(rr.power_into(name), ref_dof[:, sl].sum(1), rtol=1e-10,
                                   atol=1e-10 * scale)
    np.testing.assert_allclose(rr.power("hull.w@2"), ref_dof[:, res.index("hull.w@2")],
                               rtol=1e-10, atol=1e-10 * scale)
    # the sources' power goes into the parts, and the rigid pump absorbs none of it
    np.testing.assert_allclose(rr.powers().sum(1), rr.input_power(), rtol=1e-8)
    assert np.all(rr.power_into("hull") > 0) and np.all(rr.velocity_psd >= 0)
    # rms: a one-sided G_FF = S / 2 gives the same densities
    rms = random_power(_tree(W), S / 2, at=at, convention="rms")
    np.testing.assert_allclose(rms.psd, rr.psd, rtol=1e-12, atol=1e-14 * scale)


def test_assembly_random_power_refuses_what_does_not_fit():
    asm = _tree(W)
    S = np.eye(2)
    with pytest.raises(vp.InputError, match="at="):
        random_power(asm, S)
    with pytest.raises(vp.InputError, match="no DOF 'w@9'"):
        random_power(asm, S, at=["pump.drive", "hull.w@9"])
    with pytest.raises(vp.InputError, match="listed twice"):
        random_power(asm, S, at=["pump.drive", "pump.drive"])
    with pytest.raises(vp.InputError, match=r"shape \(nf, r, r\)"):
        random_power(asm, np.eye(3), at=["pump.drive", "pump.aux"])
    with pytest.raises(vp.BoundaryError, match="velocity_out"):
        random_power(asm, S, at=["pump.drive", "pump.aux"], velocity_out=0)
    with pytest.raises(vp.InputError, match="method"):
        random_power(asm, S, at=["pump.drive", "pump.aux"], method="emm")
    asm.force("pump.drive", 1.0)
    with pytest.raises(vp.BoundaryError, match="own force at 'pump.drive'"):
        random_power(asm, S, at=["pump.drive", "pump.aux"])
