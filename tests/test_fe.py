"""FE models: modal reduction with residual flexibility against exact condensation and Beam."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp

import vibropower as vp
from vibropower.io.fe_files import read_matrix
from vibropower.io.model_file import load_model
from vibropower.models.beam import beam_frequency_parameters
from vibropower.models.fe import FEModel, euler_bernoulli_beam

L, E, I2, RHO, A = 6.0, 2.1e11, 2e-6, 7850.0, 2e-3
ETA = 0.02
INPUTS, OUTPUTS = ["w@0"], ["w@1.8", "slope@6", "w@6"]
OMEGA_EL = beam_frequency_parameters("free-free", 25) ** 2 * np.sqrt(E * I2 / (RHO * A * L**4))


@pytest.fixture(scope="module")
def beam_fe():
    M, K, labels = euler_bernoulli_beam(200, L, E, I2, RHO, A)
    w = np.geomspace(0.05 * OMEGA_EL[0], OMEGA_EL[19], 600)  # up to the 20th elastic mode
    kw = dict(loss_factor=ETA, dofs=labels, inputs=INPUTS, outputs=OUTPUTS, name="fe beam")
    ys = {
        res: FEModel(M, K, n_modes=30, residual=res, **kw).substructure(w).matrix
        for res in (True, "static", False)
    }
    exact = FEModel(M, K, method="exact", **kw).substructure(w).matrix
    return w, ys, exact, (M, K, labels)


def _rel(a, b):
    """Per-frequency relative error in the Frobenius norm, max over the sweep."""
    return float(np.max(np.linalg.norm(a - b, axis=(1, 2)) / np.linalg.norm(b, axis=(1, 2))))


def test_fe_beam_30_modes_with_residual_matches_exact_condensation(beam_fe):
    w, ys, exact, _ = beam_fe
    err = {k: _rel(y, exact) for k, y in ys.items()}
    print(f"FE 200 elements, 30 modes, max error to omega_20: {err}")
    # measured: 0.9 % with the residual and its inertia term, 7 % static only, 150 % none
    assert err[True] < 0.01
    assert err["static"] > err[True] and err[False] > 0.5


def test_fe_beam_matches_analytic_beam_below_20th_mode(beam_fe):
    w, ys, exact, _ = beam_fe
    beam = vp.Beam(
        "free-free", length=L, youngs_modulus=E, density=RHO, area=A, second_moment=I2,
        inputs=[0.0], outputs=[1.8, (6.0, "slope"), 6.0], n_modes=400, loss_factor=ETA,
    ).substructure(w)
    # The analytic beam's slope drive point converges like 1/n_modes (no residual
    # there), so compare the translations, where 400 modes are exact to ~1e-4.
    t = [0, 1, 3]
    err = _rel(ys[True][:, t][:, :, t], beam.matrix[:, t][:, :, t])
    print(f"FE (30 modes + residual) vs analytic Beam, translations: {err:.3g}")
    assert err < 0.01
    assert beam.dofs == ("w@0", "w@1.8", "slope@6", "w@6")


def test_rigid_body_modes_and_natural_frequencies(beam_fe):
    M, K, labels = beam_fe[3]
    fe = FEModel(M, K, dofs=labels, inputs=INPUTS, n_modes=12)
    red = fe.reduce()
    assert fe._memo["residual_check"] < 1e-8  # measured 6e-10: the bordered solve holds
    assert red.n_rigid == 2
    om = fe.natural_frequencies
    assert np.all(om[:2] == 0)
    assert np.allclose(om[2:], OMEGA_EL[:10], rtol=1e-5)


def test_terminal_labels_and_model_protocol(beam_fe):
    M, K, labels = beam_fe[3]
    fe = FEModel(M, K, dofs=labels, inputs=["w@0", 3], outputs=[labels[-2]], n_modes=8)
    assert isinstance(fe, vp.core.substructure.Model)
    s = fe.substructure(np.array([10.0, 20.0]))
    assert s.dofs == ("w@0", "slope@0.03", "w@6") and s.n_in == 2
    assert np.allclose(s.matrix, np.swapaxes(s.matrix, 1, 2))  # reciprocity


def test_warns_past_highest_kept_mode(beam_fe):
    M, K, labels = beam_fe[3]
    fe = FEModel(M, K, dofs=labels, inputs=INPUTS, n_modes=6)
    with pytest.warns(vp.NumericalWarning, match="past the highest kept mode"):
        fe.substructure(np.array([10.0, 1.1 * OMEGA_EL[3]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fe.substructure(np.array([10.0, 0.9 * OMEGA_EL[3]]))


def _spring_chain(n=10):
    """n masses in a line, grounded at one end by a spring: no rigid-body mode."""
    k = 1e5 * (1 + np.arange(n) / n)
    main = np.append(k[:-1] + k[1:], k[-1])
    K = sp.diags([main, -k[1:], -k[1:]], [0, -1, 1]).tocsc()
    M = sp.diags(np.linspace(1.0, 2.0, n)).tocsc()
    return M, K


def test_non_proportional_viscous_damping_against_exact():
    M, K = _spring_chain()
    C = sp.csc_matrix(([40.0, 15.0], ([0, 6], [0, 6])), shape=M.shape)  # two dashpots
    w = np.linspace(5.0, 150.0, 200)
    kw = dict(damping=C, inputs=[9], outputs=[0, 4])
    y = FEModel(M, K, n_modes=9, **kw).substructure(w).matrix
    ex = FEModel(M, K, method="exact", **kw).substructure(w).matrix
    assert FEModel(M, K, n_modes=9, **kw).reduce().modal_damping is not None
    # measured 1.0e-3: the damping coupling of the one truncated mode to the kept ones is
    # what the residual leaves out (its own damping, carried in the residual, changes
    # the error by 5e-6 here)
    assert _rel(y, ex) < 3e-3


def test_no_rigid_modes_residual_is_exact_static():
    M, K = _spring_chain()
    fe = FEModel(M, K, n_modes=3, inputs=[9], outputs=[2])
    y = fe.substructure(np.array([1e-3])).matrix[0] / 1e-3j
    idx = [9, 2]
    static = np.linalg.inv(K.toarray())[np.ix_(idx, idx)]
    assert np.allclose(y, static, rtol=1e-8)


def test_readers_and_model_file(tmp_path, beam_fe):
    M, K, labels = euler_bernoulli_beam(20, L, E, I2, RHO, A)
    scipy.io.mmwrite(tmp_path / "M.mtx", M)
    sp.save_npz(tmp_path / "K.npz", K)
    assert (read_matrix(tmp_path / "M.mtx") != M).nnz == 0
    assert (read_matrix(tmp_path / "K.npz") != K).nnz == 0
    (tmp_path / "dofs.txt").write_text("# labels\n" + "\n".join(labels) + "\n")
    text = f"""
[sweep]
omega_min = 10.0
omega_max = {0.9 * OMEGA_EL[5]}
points = 20
[[substructure]]
name = "fe beam"
type = "fe"
mass = "M.mtx"
stiffness = "K.npz"
dofs = "dofs.txt"
loss_factor = 0.01
inputs = ["w@0"]
outputs = ["w@6"]
n_modes = 10
[boundary]
force_in = [1.0]
force_out = [0.0]
"""
    (tmp_path / "m.toml").write_text(text)
    spec = load_model(tmp_path / "m.toml")
    sub = spec.chain[0]
    ref = FEModel(M, K, loss_factor=0.01, dofs=labels, inputs=["w@0"], outputs=["w@6"],
                  n_modes=10).substructure(spec.omega)
    assert sub.dofs == ("w@0", "w@6")
    assert np.allclose(sub.matrix, ref.matrix, rtol=1e-12)
    assert np.all(spec.solve().input_power > 0)


@pytest.mark.parametrize(
    "kw, needle",
    [
        (dict(inputs=["nope"]), "no DOF labelled 'nope'"),
        (dict(inputs=[99]), "DOF index 99"),
        (dict(inputs=[0], n_modes=50), "n_modes must be an integer"),
        (dict(inputs=[0], residual="yes"), "residual must be"),
        (dict(inputs=[0], method="fast"), "method must be"),
        (dict(inputs=[0], loss_factor=-1.0), "loss_factor"),
        (dict(inputs=[0, 0]), "used twice"),
    ],
)
def test_errors_name_the_field(kw, needle):
    M, K = _spring_chain()
    with pytest.raises(vp.InputError, match=needle):
        FEModel(M, K, **kw).substructure(np.array([1.0]))


def test_asymmetric_and_mismatched_matrices():
    M, K = _spring_chain()
    Ka = K.tolil()
    Ka[0, 1] = 5.0
    with pytest.raises(vp.InputError, match="stiffness is not symmetric"):
        FEModel(M, Ka, inputs=[0]).substructure(np.array([1.0]))
    with pytest.raises(vp.InputError, match="mass is 3x3"):
        FEModel(np.eye(3), K, inputs=[0]).substructure(np.array([1.0]))


def test_missing_rigid_mode_is_refused():
    # a free chain of masses (one rigid mode) with only that mode kept: no elastic mode to
    # tell the rigid one by, so nothing is flagged rigid and K is singular
    n = 6
    k = np.full(n - 1, 1e4)
    K = sp.diags([np.r_[k, 0] + np.r_[0, k], -k, -k], [0, -1, 1]).tocsc()
    fe = FEModel(sp.eye(n).tocsc(), K, inputs=[0], n_modes=1)
    with pytest.raises(vp.InputError, match="all 1 kept modes are rigid-body modes"):
        fe.substructure(np.array([1.0]))
    ok = FEModel(sp.eye(n).tocsc(), K, inputs=[0], n_modes=3)
    assert ok.reduce().n_rigid == 1


def test_residual_flexibility_against_the_full_eigendecomposition(beam_fe):
    import scipy.linalg
    from scipy.sparse.linalg import splu

    M, K, labels = beam_fe[3]
    fe = FEModel(M, K, dofs=labels, inputs=INPUTS, outputs=OUTPUTS, n_modes=30)
    red = fe.reduce()
    idx, _ = fe.terminals()
    lam, phi = scipy.linalg.eigh(K.toarray(), M.toarray())  # all 402 modes, dense
    b = phi[idx]
    ref = (b[:, 30:] / lam[30:]) @ b[:, 30:].T  # sum over the truncated modes
    ref1 = (b[:, 30:] / lam[30:] ** 2) @ b[:, 30:].T
    err = np.max(np.abs(red.residual - ref)) / np.max(np.abs(ref))
    err1 = np.max(np.abs(red.residual_inertia - ref1)) / np.max(np.abs(ref1))
    # For comparison, the residual from a shifted static solve (K - sigma M)^-1 less the
    # kept modes' shifted terms: the rigid terms 1/|sigma| swamp the elastic flexibility.
    sigma = -1.0
    x = splu((K - sigma * M).tocsc()).solve(np.eye(K.shape[0])[:, idx])
    kept = (red.shapes / (red.eigenvalues - sigma)) @ red.shapes.T
    shifted = x[idx] - kept
    err_shift = np.max(np.abs(shifted - ref)) / np.max(np.abs(ref))
    print(f"residual flexibility vs full eigendecomposition: {err:.2e} (inertia term "
          f"{err1:.2e}); from a shifted solve: {err_shift:.2e}")
    # 5e-8 and 8e-11 when the analytic kept-mode terms were subtracted after the solve;
    # 6e-11 and 1.3e-10 with the computed x projected off the kept modes (issue 21 item 19)
    assert err < 1e-9 and err1 < 1e-9
    assert err_shift > 100 * err


def _split_chain(k_mid):
    """Six unit masses: two free trios joined by a spring k_mid (negative: indefinite K)."""
    k = np.array([1e4, 1e4, k_mid, 1e4, 1e4])
    K = sp.diags([np.r_[k, 0] + np.r_[0, k], -k, -k], [0, -1, 1]).tocsc()
    return sp.eye(6).tocsc(), K


@pytest.mark.parametrize("k_mid", [-0.3, -300.0])
def test_indefinite_stiffness_is_refused(k_mid):
    # -0.3 N/m gives the eigenvalue -0.2 (rad/s)^2, which was taken for a rigid-body mode;
    # -300 N/m gives -207, farther below the shift than the modes nearest it
    M, K = _split_chain(k_mid)
    eig = np.linalg.eigvalsh(K.toarray())[0]
    assert eig < -0.19
    for method in ("modal", "exact"):
        fe = FEModel(M, K, inputs=[0], n_modes=4, method=method, name="split")
        with pytest.raises(vp.InputError, match=r"FE model 'split': stiffness is not "
                           rf"positive semi-definite: it has the eigenvalue {eig:.4g} ") as info:
            fe.substructure(np.array([1.0]))
        assert "\n" not in str(info.value)
    ok = FEModel(*_split_chain(0.3), inputs=[0], n_modes=4)
    assert ok.reduce().n_rigid == 1


def test_indefinite_stiffness_of_a_large_model_is_refused():
    # 3002 DOFs (the eigenvalue is then found by eigsh, not densely), a -1e6 N/m spring
    # to ground: the eigenvalue -1.35e5 (rad/s)^2 is 3e-12 of max K_ii / M_ii (4e16, the
    # rotations), within RIGID_TOL of it but far beyond round-off; the exact path let
    # it through
    M, K, labels = euler_bernoulli_beam(1500, L, E, I2, RHO, A)
    K = K + sp.csr_matrix(([-1e6], ([0], [0])), shape=K.shape)
    for method in ("modal", "exact"):
        fe = FEModel(M, K, dofs=labels, inputs=["w@0"], n_modes=10, method=method, name="b")
        with pytest.raises(vp.InputError, match=r"FE model 'b': stiffness is not positive "
                           r"semi-definite: it has the eigenvalue -1.35e\+05 "):
            fe.substructure(np.array([10.0]))


@pytest.mark.parametrize("lumped", [True, False])
def test_indefinite_mass_is_refused(lumped):
    M, K = _spring_chain()
    Md = M.toarray()
    if lumped:
        Md[3, 3] = -0.5
    else:  # positive diagonal, a negative eigenvalue: 1.4 - 1.6 = -0.2
        Md[3, 4] = Md[4, 3] = 1.6
    for method in ("modal", "exact"):
        fe = FEModel(Md, K, inputs=[0], n_modes=4, method=method, name="chain")
        with pytest.raises(vp.InputError, match="FE model 'chain': mass is not positive "
                           "definite: it has the eigenvalue -0.") as info:
            fe.substructure(np.array([1.0]))
        assert "\n" not in str(info.value)


def test_rigid_modes_of_an_ill_conditioned_beam_are_round_off_not_negative():
    # 60 m in 3000 elements: max K_ii / M_ii = 7e13, and the rigid-body eigenvalues come
    # out at -1e-4 (rad/s)^2, above RIGID_TOL of the 40th mode (4e-5): round-off, not an
    # indefinite stiffness; the first elastic mode (1.033 (rad/s)^2) stays elastic
    M, K, labels = euler_bernoulli_beam(3000, 60.0, E, I2, RHO, A)
    red = FEModel(M, K, dofs=labels, inputs=["w@0"], n_modes=40, residual=False).reduce()
    assert red.n_rigid == 2
    exact = (beam_frequency_parameters("free-free", 1)[0] / 60.0) ** 4 * E * I2 / (RHO * A)
    assert red.eigenvalues[2] == pytest.approx(exact, rel=1e-3)  # the FE discretisation


def test_modal_reduction_is_reproducible(beam_fe):
    # ARPACK's own start vector is random: two builds differed by up to 1e-5
    M, K, labels = beam_fe[3]
    w = beam_fe[0]
    ys = [FEModel(M, K, loss_factor=ETA, dofs=labels, inputs=INPUTS, outputs=OUTPUTS,
                  n_modes=30).substructure(w).matrix for _ in range(3)]
    assert np.array_equal(ys[0], ys[1]) and np.array_equal(ys[0], ys[2])


# -- issue 24: modal damping and the damped residual -------------------------------------
# The outside benchmark (Sandia ForceFinder's beam system A): two aluminium beams of 8
# Euler-Bernoulli elements, the source grounded at both ends by stiff springs, joined to
# the receiver by springs at two node pairs, 2 % modal viscous damping on every mode of
# each beam.  The ground springs make two 29.4 kHz modes that carry most of the power
# put in at a grounded end: truncated, their damping must come through the residual.
BL, BE, BRHO, BB, BH = 4.0, 69.8e9, 2700.0, 0.02, 0.015
SRC_T = ["w@0", "w@1", "slope@1", "w@1.5", "slope@1.5"]  # drive, then the connectors
REC_T = ["w@1.5", "slope@1.5", "w@2", "slope@2"]
CONNECTORS = [("w@1", "w@1.5", 1e9), ("slope@1", "slope@1.5", 110.0),
              ("w@1.5", "w@2", 1e9), ("slope@1.5", "slope@2", 110.0)]


def _modal_damping_matrix(K, M, zeta=0.02):
    """The benchmark's C = M Phi diag(2 zeta omega_n) Phi^T M (mass-normalised Phi)."""
    import scipy.linalg

    lam, phi = scipy.linalg.eigh(K, M)
    mp = M @ phi
    return (mp * (2 * zeta * np.sqrt(np.clip(lam, 0, None)))) @ mp.T, np.sqrt(np.abs(lam))


@pytest.fixture(scope="module")
def benchmark():
    M, K, labels = euler_bernoulli_beam(8, BL, BE, BB * BH**3 / 12, BRHO, BB * BH)
    M, K = M.toarray(), K.toarray()
    Ks = K.copy()
    for i, k in ((0, 1e9), (1, 1e2), (-2, 1e9), (-1, 1e2)):  # ground springs, both ends
        Ks[i, i] += k
    Cs, wn_s = _modal_damping_matrix(Ks, M)
    Cr, _ = _modal_damping_matrix(K, M)
    w = 2 * np.pi * np.geomspace(1.0, 200.0, 300)

    def input_power(source, receiver):
        a = vp.Assembly(w)
        a.add(FEModel(M, Ks, dofs=labels, inputs=SRC_T, name="source", **source), "source")
        a.add(FEModel(M, K, dofs=labels, inputs=REC_T, name="receiver", **receiver),
              "receiver")
        for i, (s, r, k) in enumerate(CONNECTORS):
            sub = vp.Spring(k, ports=2, name=f"c{i}").substructure(w)
            a.add(sub, f"c{i}")
            a.join(f"source.{s}", f"c{i}.{sub.dofs[0]}")
            a.join(f"receiver.{r}", f"c{i}.{sub.dofs[1]}")
        a.force("source.w@0", np.ones(w.size))  # 1 N at the grounded end
        return a.solve().input_power()

    exact = input_power(dict(method="exact", damping=Cs), dict(method="exact", damping=Cr))
    return dict(M=M, K=K, Ks=Ks, Cs=Cs, Cr=Cr, wn_s=wn_s, labels=labels, w=w,
                input_power=input_power, exact=exact)


def test_benchmark_assembly_matches_one_global_fe_model(benchmark):
    b = benchmark
    M, n = b["M"], b["M"].shape[0]
    Mg = np.block([[M, 0 * M], [0 * M, M]])
    Kg = np.block([[b["Ks"], 0 * M], [0 * M, b["K"]]])
    Cg = np.block([[b["Cs"], 0 * M], [0 * M, b["Cr"]]])
    for s, r, k in CONNECTORS:
        i, j = b["labels"].index(s), n + b["labels"].index(r)
        Kg[np.ix_([i, j], [i, j])] += k * np.array([[1, -1], [-1, 1]])
    y = FEModel(Mg, Kg, damping=Cg, inputs=[0], method="exact").substructure(b["w"]).matrix
    p = 0.5 * y[:, 0, 0].real
    assert np.max(np.abs(b["exact"] / p - 1)) < 1e-6  # measured 4e-9
    assert b["wn_s"][-2] / (2 * np.pi) == pytest.approx(29436, rel=1e-3)  # the spring modes


@pytest.mark.parametrize("n_modes", [17, 16])  # one, then both ground-spring modes truncated
def test_benchmark_damped_residual_keeps_the_truncated_modes_dissipation(benchmark, n_modes):
    b = benchmark
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)  # the receiver's 12 modes
        p = b["input_power"](dict(damping=b["Cs"], n_modes=n_modes),
                             dict(damping=b["Cr"], n_modes=12))
        pz = b["input_power"](dict(damping_ratio=0.02, n_modes=n_modes),
                              dict(damping_ratio=0.02, n_modes=12))
    err = np.max(np.abs(p / b["exact"] - 1))
    err_z = np.max(np.abs(pz / b["exact"] - 1))
    err_cz = np.max(np.abs(pz / p - 1))
    print(f"benchmark, source {n_modes} modes: input power vs exact {err:.2e} (damping=C), "
          f"{err_z:.2e} (damping_ratio); damping_ratio vs C {err_cz:.2e}")
    # measured 3.4e-3 for both (the receiver's truncation), damping_ratio within 6e-7 of
    # C; before the damped residual the power was 48 % (17 modes) and 97 % (16) low at
    # the worst frequency
    assert err < 0.01 and err_z < 0.01
    # the truncated modes really carry the power: without the residual's damping the
    # drive point's Re Y keeps only 52 % (17 modes) or 4 % (16) of itself somewhere
    fe = FEModel(b["M"], b["Ks"], damping=b["Cs"], dofs=b["labels"], inputs=SRC_T,
                 n_modes=n_modes)
    red = fe.reduce()
    w = b["w"]
    y = fe.substructure(w).matrix[:, 0, 0]
    undamped = y - w**2 * red.residual_damping[0, 0]
    frac = undamped.real / y.real
    print(f"kept modes alone: {frac.min():.3f}..{frac.max():.3f} of the drive point's Re Y")
    assert np.min(frac) < 0.6


def test_damping_ratio_residual_is_exact_when_the_terminals_span_the_truncated_modes(benchmark):
    # 16 of the source's 18 modes kept: its 5 terminals span the 2 truncated modes, so the
    # Rayleigh-Ritz estimate of sum b b^T 2 zeta / omega^3 is exact
    b = benchmark
    kw = dict(dofs=b["labels"], inputs=SRC_T, n_modes=16)
    red_c = FEModel(b["M"], b["Ks"], damping=b["Cs"], **kw).reduce()
    red_z = FEModel(b["M"], b["Ks"], damping_ratio=0.02, **kw).reduce()
    d = np.max(np.abs(red_z.residual_damping - red_c.residual_damping))
    assert d < 1e-6 * np.max(np.abs(red_c.residual_damping))
    assert np.allclose(np.diag(red_z.modal_damping), np.diag(red_c.modal_damping), rtol=1e-8)


def test_residual_damping_against_the_full_eigendecomposition(beam_fe):
    import scipy.linalg

    M, K, labels = beam_fe[3]
    lam, phi = scipy.linalg.eigh(K.toarray(), M.toarray())  # all 402 modes, dense
    lam[:2] = 0.0
    zeta = 0.02
    mp = M @ phi
    C = (mp * (2 * zeta * np.sqrt(lam))) @ mp.T  # 2 % on every mode
    kw = dict(dofs=labels, inputs=INPUTS, outputs=OUTPUTS, n_modes=30)
    red_c = FEModel(M, K, damping=C, **kw).reduce()
    red_z = FEModel(M, K, damping_ratio=zeta, **kw).reduce()
    idx, _ = FEModel(M, K, **kw).terminals()
    bt, lt = phi[idx, 30:], lam[30:]
    ref = (bt * (2 * zeta / lt**1.5)) @ bt.T  # sum over the 372 truncated modes
    err_c = np.max(np.abs(red_c.residual_damping - ref)) / np.max(np.abs(ref))
    # the Ritz estimate on the span of the 4 terminal residual vectors bounds it from
    # above (Loewner order) and is close where few truncated modes dominate
    diff = np.linalg.eigvalsh(red_z.residual_damping - ref)
    err_z = np.max(np.abs(red_z.residual_damping - ref)) / np.max(np.abs(ref))
    print(f"residual damping vs all modes: from C {err_c:.2e}, from damping_ratio {err_z:.2e}")
    assert err_c < 1e-6
    assert diff.min() > -1e-9 * np.max(np.abs(ref))
    assert err_z < 0.1  # measured 5.8e-2


def test_damping_ratio_matches_its_modal_damping_matrix(beam_fe):
    # kept modes exactly, truncated through the residual: against the exact solve with
    # C = M Phi diag(2 zeta omega) Phi^T M, which the exact path builds itself
    w, _, _, (M, K, labels) = beam_fe
    kw = dict(dofs=labels, inputs=INPUTS, outputs=OUTPUTS)
    fe = FEModel(M, K, damping_ratio=0.02, n_modes=30, **kw)
    w = w[w < 0.2 * np.sqrt(fe.reduce().lowest_truncated)][::8]  # below its warning; the
    # exact path solves a dense system at every frequency: 40 of them
    y = fe.substructure(w).matrix
    ex = FEModel(M, K, damping_ratio=0.02, method="exact", **kw).substructure(w).matrix
    err = _rel(y, ex)
    print(f"damping_ratio=0.02, 30 modes + damped residual vs exact: {err:.2e}")
    assert err < 0.01


def test_damped_residual_warns_near_the_lowest_truncated_mode():
    M, K = _spring_chain()
    fe = FEModel(M, K, damping_ratio=0.02, n_modes=6, inputs=[9], outputs=[0])
    wt = np.sqrt(fe.reduce().lowest_truncated)
    assert wt > fe.natural_frequencies[-1]
    with pytest.warns(vp.NumericalWarning, match="of the lowest truncated mode"):
        fe.substructure(np.array([1.0, 0.3 * wt]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fe.substructure(np.array([1.0, 0.15 * wt]))
        # no viscous damping in the residual: nothing to warn about
        FEModel(M, K, loss_factor=0.02, n_modes=6, inputs=[9]).substructure(
            np.array([1.0, 0.3 * wt]))


@pytest.mark.parametrize(
    "kw, needle",
    [
        (dict(damping_ratio=0.02, loss_factor=0.01), "damping_ratio cannot be combined"),
        (dict(damping_ratio=0.02, damping=np.eye(10)), "damping_ratio cannot be combined"),
        (dict(damping_ratio=-0.1), "damping_ratio must be finite and >= 0"),
        (dict(damping_ratio=[0.01, 0.02]), "damping_ratio must be one number or 4"),
        (dict(damping_ratio="2%"), "damping_ratio must be a number"),
        (dict(damping_ratio=[0.01] * 10, method="exact"), "damping_ratio must be one number "
         "with method='exact'"),
    ],
)
def test_damping_ratio_refusals(kw, needle):
    M, K = _spring_chain()
    with pytest.raises(vp.InputError, match=needle) as info:
        FEModel(M, K, inputs=[0], n_modes=4, name="chain", **kw).substructure(np.array([1.0]))
    assert str(info.value).startswith("FE model 'chain': ") and "\n" not in str(info.value)


def test_modal_substructure_dofs():
    w = np.array([10.0, 50.0])
    body = vp.ModalSubstructure([[1.0, 0.8], [1.0, -1.2]], [0.0, 120.0], [40.0, 20.0], 1,
                                damping_ratios=0.02, name="plate", dofs=["hub.z", "rim.z"])
    s = body.substructure(w)
    assert s.dofs == ("hub.z", "rim.z")
    a = vp.Assembly(w)
    a.add(s, "plate")
    a.force("plate.hub.z", [1.0, 1.0])
    assert np.all(a.solve().power("plate.hub.z") > 0)
    with pytest.raises(vp.InputError, match="'plate': dofs has 1 labels for 2 terminals"):
        vp.ModalSubstructure(np.ones((2, 1)), [10.0], 1.0, 1, name="plate",
                             dofs=["a"]).substructure(w)
    with pytest.raises(vp.InputError, match="'plate': dofs must be a sequence of labels"):
        vp.ModalSubstructure(np.ones((2, 1)), [10.0], 1.0, 1, name="plate",
                             dofs="ab").substructure(w)


def test_model_file_keys_modal_dofs_and_fe_damping_ratio(tmp_path):
    M, K = _spring_chain()
    scipy.io.mmwrite(tmp_path / "M.mtx", M)
    scipy.io.mmwrite(tmp_path / "K.mtx", K)
    sweep = "[sweep]\nomega_min = 5.0\nomega_max = 50.0\npoints = 5\n"
    bnd = "[boundary]\nforce_in = [1.0]\nforce_out = [0.0]\n"
    fe = ('[[substructure]]\nname = "chain"\ntype = "fe"\nmass = "M.mtx"\nstiffness = '
          '"K.mtx"\ninputs = [9]\noutputs = [0]\nn_modes = 6\n')
    modal = ('[[substructure]]\nname = "plate"\ntype = "modal"\nshapes = [[1.0, 0.8], '
             '[1.0, -1.2]]\nnatural_frequencies = [0.0, 120.0]\nmodal_masses = [40.0, 20.0]'
             '\nn_in = 1\ndamping_ratios = 0.02\n')
    (tmp_path / "m.toml").write_text(sweep + modal + 'dofs = ["hub.z", "rim.z"]\n' + fe
                                     + "damping_ratio = [0.01, 0.01, 0.02, 0.02, 0.03, 0.03]\n"
                                     + bnd)
    spec = load_model(tmp_path / "m.toml")
    assert spec.chain[0].dofs == ("hub.z", "rim.z")
    ref = FEModel(M, K, damping_ratio=[0.01, 0.01, 0.02, 0.02, 0.03, 0.03], inputs=[9],
                  outputs=[0], n_modes=6).substructure(spec.omega)
    assert np.allclose(spec.chain[1].matrix, ref.matrix, rtol=1e-12)
    bad = {
        'dofs = "hub.z"\n': "substructure 1 ('plate'): dofs must be an array of labels",
        'dofs = ["a"]\n': "substructure 1 ('plate'): modal substructure 'plate': dofs has 1 "
                          "labels",
    }
    for key, needle in bad.items():
        (tmp_path / "m.toml").write_text(sweep + modal + key + fe + bnd)
        with pytest.raises(vp.ModelFileError, match=re.escape(needle)):
            load_model(tmp_path / "m.toml")
    bad = {
        "damping_ratio = 0.02\nloss_factor = 0.01\n": "substructure 2 ('chain'): "
        "damping_ratio cannot be combined with loss_factor",
        'damping_ratio = "2%"\n': "substructure 2 ('chain'): damping_ratio must be a number",
        "damping_ratio = [0.01, 0.02]\n": "substructure 2 ('chain'): FE model 'chain': "
        "damping_ratio must be one number or 6",
    }
    for key, needle in bad.items():
        (tmp_path / "m.toml").write_text(sweep + modal + fe + key + bnd)
        with pytest.raises(vp.ModelFileError, match=re.escape(needle)) as info:
            load_model(tmp_path / "m.toml")
        assert "\n" not in str(info.value)


# -- issue 21, item 19: fine free-free meshes -----------------------------------------------
@pytest.fixture(scope="module")
def fine_beams():
    """The free-free beam of these tests in 600, 2000 and 3000 elements (2 mm at 3000:
    max K_ii / M_ii = 7e17), 30 modes with the residual."""
    out = {}
    for ne in (600, 2000, 3000):
        M, K, labels = euler_bernoulli_beam(ne, L, E, I2, RHO, A)
        out[ne] = FEModel(M, K, loss_factor=ETA, dofs=labels, inputs=INPUTS, outputs=OUTPUTS,
                          n_modes=30, name="fine")
    return out


def test_fine_free_free_mesh_reduces_with_the_residual_converged(fine_beams):
    # Before: 2000 elements "elastic flexibility is singular ... raise n_modes" (a round-off
    # residual of 2e-6 taken for a missed rigid mode), 3000 "cannot factorise K - shift M"
    # (shift -1 lost against K's entries); and the residual from subtracting the kept
    # modes was 65 % off at 2000 elements, 1.4 % at 600.
    reds = {ne: fe.reduce() for ne, fe in fine_beams.items()}
    assert all(r.n_rigid == 2 for r in reds.values())
    for ne in (2000, 3000):
        for key in ("residual", "residual_inertia"):
            a, b = getattr(reds[ne], key), getattr(reds[600], key)
            assert np.max(np.abs(a - b)) < 1e-4 * np.max(np.abs(b)), (ne, key)
    assert reds[3000].eigenvalues[2] == pytest.approx(reds[600].eigenvalues[2], rel=1e-4)


def test_fine_free_free_mesh_mobility_matches_the_analytic_beam(fine_beams):
    w = np.geomspace(0.05 * OMEGA_EL[0], OMEGA_EL[19], 200)
    y = fine_beams[3000].substructure(w).matrix
    beam = vp.Beam("free-free", length=L, youngs_modulus=E, density=RHO, area=A,
                   second_moment=I2, inputs=[0.0], outputs=[1.8, 6.0], n_modes=400,
                   loss_factor=ETA).substructure(w).matrix
    t = [0, 1, 3]  # the translations (the analytic slope converges slowly)
    err = np.linalg.norm(y[:, t][:, :, t] - beam, axis=(1, 2)) / np.linalg.norm(beam, axis=(1, 2))
    assert err.max() < 0.01  # measured 0.2 %, as 200 elements


def test_a_shift_lost_to_round_off_is_refused_naming_it():
    M, K, labels = euler_bernoulli_beam(3000, L, E, I2, RHO, A)
    fe = FEModel(M, K, dofs=labels, inputs=["w@0"], shift=-1.0, name="fine")
    with pytest.raises(vp.InputError, match=r"FE model 'fine': shift -1 \(rad/s\)\^2 is lost "
                       r"to round-off in K - shift M: the model's eigenvalue scale max "
                       r"K_ii / M_ii is 7.022e\+17, so give shift <= -1.4e\+05"):
        fe.reduce()
    assert FEModel(M, K, dofs=labels, inputs=["w@0"]).reduce().n_rigid == 2


def test_exact_path_on_a_fine_damped_mesh_does_not_say_add_damping():
    M, K, labels = euler_bernoulli_beam(3000, L, E, I2, RHO, A)
    fe = FEModel(M, K, loss_factor=ETA, dofs=labels, inputs=["w@0"], method="exact",
                 name="fine")
    with pytest.raises(vp.InputError) as info:
        fe.substructure(np.array([0.1]))
    msg = str(info.value)
    assert "add damping" not in msg and "use method='modal'" in msg
    assert "singular to working precision at 0.1 rad/s although damped" in msg


def test_a_matrix_file_ending_in_a_bare_exponent_is_refused_not_a_crash(tmp_path):
    """`1 1 1e` at the end of a .mtx with no newline after: scipy 1.17's reader read past
    the end and the process died of a segmentation fault (found by the fuzz run of
    issue 21); it is now a clean error.  Run in a child process: a crash must not take
    the test run with it."""
    import os
    import subprocess
    import sys

    path = tmp_path / "k.mtx"
    path.write_text("%%MatrixMarket matrix coordinate real symmetric\n2 2 2\n1 1 1e")
    code = ("import vibropower as vp\nfrom vibropower.io.fe_files import read_matrix\n"
            f"try:\n    read_matrix({str(path)!r}, 'stiffness')\n"
            "except vp.InputError as e:\n    print(e)\n")
    env = dict(os.environ)
    src = str(Path(vp.__file__).parents[1])  # this vibropower, wherever it is imported from
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")])
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0, (run.returncode, run.stderr[-500:])
    assert run.stdout.startswith("cannot read stiffness file 'k.mtx': ")
