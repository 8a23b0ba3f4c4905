"""Blocked forces from operational responses (issue 22, item 2): the regularised inverse.

Synthetic systems whose true forces are known: a random passive modal structure
(indicators and interface DOFs of one body), and FRF matrices built from a prescribed
singular-value spectrum, so that the conditioning is what the test says.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vibropower as vp

W = vp.hz_to_rad(np.geomspace(20.0, 2000.0, 240))


@contextlib.contextmanager
def _quiet():
    """Warnings off: for calls whose warnings another test checks."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        yield


def _passive(w, n_ind, n_c, seed=0, n_modes=14, eta=0.04):
    """FRF from n_c interface DOFs to n_ind indicators of a passive modal body, and the
    indicator-to-indicator block too (for held-out DOFs)."""
    rng = np.random.default_rng(seed)
    n = n_ind + n_c
    shapes = rng.normal(size=(n, n_modes))
    wr = np.geomspace(60.0, 3.0 * w[-1], n_modes)
    den = wr**2 - w[:, None] ** 2 + 1j * eta * wr**2
    y = 1j * w[:, None, None] * np.einsum("im,fm,jm->fij", shapes, 1 / den, shapes)
    ind = [f"i{k}" for k in range(n_ind)]
    ref = [f"c{k}" for k in range(n_c)]
    return vp.FRF(w, y[:, :n_ind, n_ind:], ind, ref, name="installed")


def _designed(w, m, s, seed=0, n=None):
    """An m x n FRF ``U diag(s) V^H`` (n = len(s) by default) with random orthonormal
    columns U, V per frequency: its singular values are s."""
    rng = np.random.default_rng(seed)
    k = len(s)
    n = k if n is None else n

    def unitary(rows):
        z = rng.normal(size=(w.size, rows, k)) + 1j * rng.normal(size=(w.size, rows, k))
        return np.linalg.qr(z)[0]

    h = np.einsum("fik,k,fjk->fij", unitary(m), np.asarray(s, float), unitary(n).conj())
    return vp.FRF(w, h, [f"i{k}" for k in range(m)], [f"c{k}" for k in range(n)])


def _forces(w, n, seed=1):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(w.size, n)) + 1j * rng.normal(size=(w.size, n))


def _responses(frf, f, snr_db=None, seed=2):
    u = np.einsum("fij,fj->fi", frf.H, f)
    if snr_db is not None:  # complex Gaussian noise, per frequency relative to the rms
        rng = np.random.default_rng(seed)
        sigma = np.sqrt(np.mean(np.abs(u) ** 2, axis=1, keepdims=True)) * 10 ** (-snr_db / 20)
        u = u + sigma * (rng.normal(size=u.shape) + 1j * rng.normal(size=u.shape)) / np.sqrt(2)
    return vp.Spectrum(frf.omega, u, frf.responses, name="operational")


def _rel(a, b):
    return np.linalg.norm(a - b, axis=tuple(range(1, a.ndim))) / np.linalg.norm(
        b, axis=tuple(range(1, b.ndim)))


def test_noiseless_blocked_forces_of_a_passive_structure_are_recovered_exactly():
    frf = _passive(W, 8, 4)
    f = _forces(W, 4)
    u = _responses(frf, f)
    with _quiet():
        exact = vp.blocked_forces(frf, u, regularisation=None)
        every = vp.blocked_forces(frf, u, regularisation="tsvd", parameter=4)
        gcv = vp.blocked_forces(frf, u)  # Tikhonov, lambda by GCV
    e0, e1, e2 = (float(np.max(_rel(b.values, f))) for b in (exact, every, gcv))
    print(f"noiseless recovery (cond up to {exact.condition.max():.3g}): pseudo-inverse "
          f"{e0:.2e}, TSVD keeping all {e1:.2e}, Tikhonov/GCV {e2:.2e}")
    assert e0 < 1e-10 and e1 < 1e-10
    assert e2 < 1e-6  # GCV goes to the bottom of its grid, 1e-4 s_min: a 1e-8 bias
    assert exact.dofs == ("c0", "c1", "c2", "c3") and exact.values.shape == (W.size, 4)
    assert np.all(exact.kept == 4) and np.all(exact.parameter == 0)
    assert np.allclose(exact.condition, exact.singular_values[:, 0] / exact.singular_values[:, -1])


@pytest.mark.parametrize("regularisation, rule", [
    ("tikhonov", "gcv"), ("tikhonov", "rgcv"), ("tikhonov", "lcurve"), ("tikhonov", "kfold"),
    ("tikhonov", "risk"), ("tikhonov", "discrepancy"),
    ("tsvd", "gcv"), ("tsvd", "rgcv"), ("tsvd", "lcurve"), ("tsvd", "kfold"), ("tsvd", "risk"),
    ("tsvd", "discrepancy"),
])
def test_regularisation_beats_the_plain_inverse_on_an_ill_conditioned_case(regularisation, rule):
    frf = _designed(W, 8, [1.0, 0.3, 3e-2, 1e-3])  # condition number 1000
    f = _forces(W, 4)
    plain, chosen = [], []
    for draw in range(4):
        u = _responses(frf, f, snr_db=20, seed=draw)
        with _quiet():
            plain.append(_rel(vp.blocked_forces(frf, u, None).values, f))
            res = vp.blocked_forces(frf, u, regularisation, rule)
            chosen.append(_rel(res.values, f))
    plain, chosen = np.concatenate(plain), np.concatenate(chosen)
    print(f"20 dB SNR, cond 1e3, {regularisation}/{rule}: relative force error median "
          f"{np.median(chosen):.3f} (plain {np.median(plain):.1f}), rms "
          f"{np.sqrt(np.mean(chosen**2)):.2f} (plain {np.sqrt(np.mean(plain**2)):.1f})")
    assert np.median(chosen) < 0.1 * np.median(plain)
    # the risk rule's noise variance comes from the 4 residual degrees of freedom of one
    # frequency: where it comes out low it keeps a singular value that is all noise, and
    # 1/s = 1000 makes those few frequencies dominate the rms (Tikhonov 9.6, TSVD 12.8)
    limit = 0.75 if rule == "risk" else 0.5
    assert np.sqrt(np.mean(chosen**2)) < limit * np.sqrt(np.mean(plain**2))
    assert res.rule == rule and np.all(res.kept <= 4)


def test_tsvd_keeps_the_singular_values_above_the_noise():
    frf = _designed(W, 10, [1.0, 0.5, 0.2, 1e-6, 1e-7], seed=4)
    u = _responses(frf, _forces(W, 5), snr_db=40)
    with _quiet():
        given_ = vp.blocked_forces(frf, u, "tsvd", 3)
        corner = vp.blocked_forces(frf, u, "tsvd", "lcurve")
        gcv = vp.blocked_forces(frf, u, "tsvd", "gcv")
        robust = vp.blocked_forces(frf, u, "tsvd", "rgcv")
        tik = vp.blocked_forces(frf, u, "tikhonov", "gcv")
    counts = {name: np.bincount(r.kept, minlength=6)[1:].tolist()
              for name, r in (("lcurve", corner), ("gcv", gcv), ("rgcv", robust),
                              ("tikhonov gcv", tik))}
    print(f"singular values kept (1..5) over {W.size} frequencies: {counts}")
    assert np.all(given_.kept == 3) and np.all(given_.parameter == 3)
    assert np.all(corner.kept == 3)
    # GCV never keeps fewer than the three that carry signal; with 7 residual degrees of
    # freedom its estimate of the noise varies, so now and then it keeps a fourth
    assert np.all(gcv.kept >= 3) and np.mean(gcv.kept == 3) > 0.75
    assert np.all(tik.kept >= 3) and np.mean(tik.kept == 3) > 0.75
    # robust GCV weighs against the extra ones: fewer frequencies keep a fourth or fifth
    # (and where the forces hardly excite the third it may drop that one too)
    assert np.mean(robust.kept == 3) > 0.9 and np.sum(robust.kept > 3) < 0.6 * np.sum(gcv.kept > 3)


@pytest.mark.parametrize("regularisation, rule", [
    ("tikhonov", "gcv"), ("tikhonov", "rgcv"), ("tikhonov", "lcurve"), ("tikhonov", "kfold"),
    ("tikhonov", "risk"), ("tikhonov", "discrepancy"), ("tsvd", "gcv"), ("tsvd", "kfold"),
    ("tsvd", "risk"), ("tsvd", "discrepancy"), (None, None),
])
def test_the_cross_spectrum_route_equals_the_harmonic_route_for_a_rank_one_csd(
        regularisation, rule):
    frf = _passive(W, 9, 4, seed=5)
    f = _forces(W, 4, seed=6)
    u = _responses(frf, f, snr_db=30)
    with _quiet():
        one = vp.blocked_forces(frf, u, regularisation, rule, validate=["i3", "i7"])
        csd = vp.blocked_forces(frf, u.cross(), regularisation, rule, validate=["i3", "i7"])
    ff = one.values[:, :, None] * one.values[:, None, :].conj()
    err = float(np.max(_rel(csd.values, ff)))
    assert csd.cross and not one.cross
    assert err < 1e-9
    assert np.array_equal(csd.kept, one.kept)
    assert np.allclose(csd.parameter, one.parameter, rtol=1e-9)
    assert np.allclose(csd.validation.error, one.validation.error, rtol=1e-7,
                       atol=1e-12 * np.max(one.validation.error))
    assert np.allclose(csd.validation.error_db, one.validation.error_db, atol=1e-6)


def test_a_partially_coherent_force_csd_is_recovered_from_the_response_csd():
    frf = _passive(W, 8, 3, seed=7)
    rng = np.random.default_rng(8)
    L = rng.normal(size=(W.size, 3, 2)) + 1j * rng.normal(size=(W.size, 3, 2))
    sff = L @ L.conj().transpose(0, 2, 1)  # rank 2 of 3: partially coherent
    suu = frf.H @ sff @ frf.H.conj().transpose(0, 2, 1)
    with _quiet():
        got = vp.blocked_forces(frf, vp.CrossSpectrum(W, suu, frf.responses), None)
    assert float(np.max(_rel(got.values, sff))) < 1e-9
    assert isinstance(got.spectrum(), vp.CrossSpectrum) and got.spectrum().quantity == "force"


def test_on_board_validation_is_small_at_held_out_indicators():
    frf = _passive(W, 10, 4, seed=9)
    f = _forces(W, 4)
    with _quiet():
        clean = vp.blocked_forces(frf, _responses(frf, f), None, validate=["i2", "i8"])
        noisy = vp.blocked_forces(frf, _responses(frf, f, snr_db=30), validate=["i2", "i8"])
    v = clean.validation
    assert v.dofs == ("i2", "i8") and clean.indicators == tuple(
        f"i{k}" for k in (0, 1, 3, 4, 5, 6, 7, 9))
    assert np.all(v.error_db < -200) and np.all(np.abs(v.level_db) < 1e-8)
    nv = noisy.validation
    print(f"validation at 30 dB SNR, per third-octave band: error {nv.error_db.min():.1f}.."
          f"{nv.error_db.max():.1f} dB, level difference up to "
          f"{np.abs(nv.level_db).max():.2f} dB over {len(nv.bands)} bands")
    assert nv.bands[0] == "20" and len(nv.bands) == len(nv.centres_hz) == nv.error_db.shape[0]
    assert np.all(nv.error_db < -10) and np.all(np.abs(nv.level_db) < 1.0)
    assert np.all(nv.total_error_db < -20)
    rows = nv.table().splitlines()
    assert rows[0].startswith("band_Hz,i2 error_dB,i8 error_dB") and len(rows) == 1 + len(nv.bands)


def test_the_forces_predict_responses_on_another_structure():
    frf = _passive(W, 8, 3, seed=10)
    other = _passive(W, 5, 3, seed=11)
    f = _forces(W, 3)
    with _quiet():
        bf = vp.blocked_forces(frf, _responses(frf, f), None)
    pred = bf.predict(other)
    assert pred.dofs == other.responses
    assert np.max(_rel(pred.values, np.einsum("fij,fj->fi", other.H, f))) < 1e-10


def _refusal(call, culprit, exc=vp.InputError):
    with _quiet(), pytest.raises(exc) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and culprit in msg, msg


def test_bad_inverse_inputs_are_refused_in_one_line():
    frf = _passive(W, 6, 3)
    u = _responses(frf, _forces(W, 3))
    shifted = vp.Spectrum(W * 1.01, u.values, u.dofs, name="shifted")
    _refusal(lambda: vp.blocked_forces(frf, shifted), "frequency grids of FRF 'installed'")
    _refusal(lambda: vp.blocked_forces(frf, u, validate=["i1", "x9"]), "'x9'")
    _refusal(lambda: vp.blocked_forces(frf, u.select(["i0", "i1", "i2"])), "'i3', 'i4', 'i5'")
    _refusal(lambda: vp.blocked_forces(frf, u, None, "gcv"), "without regularisation")
    _refusal(lambda: vp.blocked_forces(frf, u, "tsvd", 1.5), "integer >= 1")
    _refusal(lambda: vp.blocked_forces(frf, u, "tsvd", 4), "more singular values")
    _refusal(lambda: vp.blocked_forces(frf, u, "tikhonov", -1.0), "> 0")
    _refusal(lambda: vp.blocked_forces(frf, u, "ridge"), "regularisation must be")
    _refusal(lambda: vp.blocked_forces(frf, u, parameter="aic"), "gcv, rgcv, lcurve, kfold")
    _refusal(lambda: vp.blocked_forces(frf, vp.Spectrum(W, u.values, u.dofs, "force")),
             "forces")
    _refusal(lambda: vp.blocked_forces(frf, u, validate=list(frf.responses)), "keep some")
    # the noise-aware rules estimate the noise from the residual of an over-determined fit
    square = frf.select(responses=["i0", "i1", "i2"])
    _refusal(lambda: vp.blocked_forces(square, u, parameter="risk"),
             "more indicators than the 3 forces, got 3")
    _refusal(lambda: vp.blocked_forces(u, u), "frf must be a vibropower.FRF")


def test_a_rank_deficient_frf_is_singular_without_regularisation_only():
    frf = _designed(W, 6, [1.0, 0.5, 0.0])
    u = _responses(frf, _forces(W, 3))
    _refusal(lambda: vp.blocked_forces(frf, u, None), "rank < 3 over", vp.SingularSystemError)
    with _quiet():
        res = vp.blocked_forces(frf, u, "tsvd", "gcv")
    assert np.all(res.kept == 2) and np.all(np.isinf(res.condition))


def test_under_determined_and_ill_conditioned_inverses_warn():
    frf = _designed(W, 3, [1.0, 0.5, 0.2], n=4)  # 3 indicators for 4 forces
    u = _responses(frf, _forces(W, 4))
    with pytest.warns(vp.NumericalWarning, match="3 indicators for 4 forces: under-determined"):
        vp.blocked_forces(frf, u)
    ill = _designed(W, 8, [1.0, 0.1, 1e-3])
    u = _responses(ill, _forces(W, 3))
    with pytest.warns(vp.NumericalWarning, match=r"condition number exceeds 100 \(up to 1e\+03\)"
                      r" over 20\.\.2000 Hz \(240 of 240"):
        vp.blocked_forces(ill, u, None)
    with warnings.catch_warnings():  # a well-conditioned, over-determined case is quiet
        warnings.simplefilter("error")
        good = _designed(W, 8, [1.0, 0.5, 0.2])
        vp.blocked_forces(good, _responses(good, _forces(W, 3)))
        vp.blocked_forces(ill, u, None, condition_limit=2e3)


@settings(max_examples=25, deadline=None)
@given(m=st.integers(1, 7), n=st.integers(1, 4), seed=st.integers(0, 2**32 - 1),
       rule=st.sampled_from(["gcv-lcurve", "gcv", "rgcv", "lcurve", "kfold", "risk",
                             "discrepancy"]))
def test_regularised_forces_never_fit_worse_than_no_force(m, n, seed, rule):
    # the filtered solution's residual is at most ||u|| (phi in [0, 1]) and the force CSD
    # it gives is Hermitian positive semi-definite, for any shape and any chosen parameter
    if rule == "kfold" and m < 2:
        m = 2
    if rule in ("risk", "discrepancy") and m <= n:  # they need residual degrees of freedom
        m = n + 1
    rng = np.random.default_rng(seed)
    w = W[:6]
    h = rng.normal(size=(6, m, n)) + 1j * rng.normal(size=(6, m, n))
    frf = vp.FRF(w, h, [f"i{k}" for k in range(m)], [f"c{k}" for k in range(n)])
    u = vp.Spectrum(w, rng.normal(size=(6, m)) + 1j * rng.normal(size=(6, m)), frf.responses)
    with _quiet():
        res = vp.blocked_forces(frf, u, parameter=rule)
        csd = vp.blocked_forces(frf, u.cross(), parameter=rule)
    resid = np.linalg.norm(np.einsum("fij,fj->fi", h, res.values) - u.values, axis=1)
    assert np.all(resid <= np.linalg.norm(u.values, axis=1) * (1 + 1e-12))
    ev = np.linalg.eigvalsh(csd.values)
    assert np.all(ev >= -1e-10 * np.max(np.abs(ev)))
    assert np.all((res.kept >= 0) & (res.kept <= min(m, n)))


def test_in_situ_blocked_forces_of_a_plate_source_from_an_assembly_solve():
    # ISO 20270's premise through vibropower's own forward solve: a source plate driven
    # at two internal points the inverse never sees, joined at four feet to a receiver
    # plate; the receiver's responses at 8 indicators and the assembly's FRFs from the
    # four interface DOFs to them give the source's blocked forces, Y_cc^-1 Y_cd F_d of
    # its free mobility (the forces that hold its feet still)
    w = vp.hz_to_rad(np.geomspace(20.0, 500.0, 120))
    feet = [(0.1, 0.1), (0.5, 0.1), (0.1, 0.3), (0.5, 0.3)]
    src = vp.Plate(0.6, 0.4, 0.008, 2.1e11, 7850.0, 0.3, 0.02, inputs=[(0.23, 0.17),
                   (0.41, 0.26)], outputs=feet, name="src")
    indicators = [(0.62, 0.45), (1.2, 0.42), (0.8, 0.8), (1.0, 0.3), (0.55, 0.75),
                  (1.3, 0.66), (0.9, 0.6), (0.75, 0.35)]
    recv = vp.Plate(2.0, 1.5, 0.012, 2.1e11, 7850.0, 0.3, 0.03,
                    inputs=[(0.7, 0.5), (1.1, 0.5), (0.7, 0.7), (1.1, 0.7), *indicators],
                    name="recv")
    s, r = src.substructure(w), recv.substructure(w)
    drives, interface, ind = s.dofs[:2], s.dofs[2:], r.dofs[4:]

    def responses(loads):
        asm = vp.Assembly(w)
        asm.add(src)
        asm.add(recv)
        asm.join([f"src.{d}" for d in interface], [f"recv.{d}" for d in r.dofs[:4]])
        for ref, value in loads:
            asm.force(ref, value)
        res = asm.solve(backend="numpy")
        return np.column_stack([res.velocity(f"recv.{d}") for d in ind])

    F = _forces(w, 2, seed=12)
    u = responses([(f"src.{d}", F[:, k]) for k, d in enumerate(drives)])
    H = np.stack([responses([(f"src.{c}", 1.0)]) for c in interface], axis=2)
    Y = s.mobility()
    true = np.linalg.solve(Y[:, 2:, 2:], (Y[:, 2:, :2] @ F[:, :, None]))[..., 0]
    with _quiet():
        got = vp.blocked_forces(vp.FRF(w, H, ind, interface), vp.Spectrum(w, u, ind), None)
    err = float(np.max(_rel(got.values, true)))
    print(f"in-situ blocked forces of a plate source against Y_cc^-1 Y_cd F: {err:.2e} "
          f"(condition number {got.condition.min():.3g}..{got.condition.max():.3g})")
    assert err < 1e-8
    assert got.dofs == interface


@pytest.mark.parametrize("regularisation", ["tikhonov", "tsvd"])
def test_one_parameter_per_band_pools_the_rule_over_the_bands_frequencies(regularisation):
    frf = _designed(W, 8, [1.0, 0.3, 3e-2, 1e-3])
    f = _forces(W, 4)
    per_f, per_b = [], []
    for draw in range(4):
        u = _responses(frf, f, snr_db=20, seed=draw)
        with _quiet():
            one = vp.blocked_forces(frf, u, regularisation, "gcv")
            band = vp.blocked_forces(frf, u, regularisation, "gcv", choose_per="third-octave")
        per_f.append(_rel(one.values, f))
        per_b.append(_rel(band.values, f))
    assert band.choose_per == "third-octave" and one.choose_per == "frequency"
    hz = vp.rad_to_hz(W)
    _, lower, upper = vp.studies.bands.band_edges("third-octave", hz[0], hz[-1])
    rel = band.parameter / band.singular_values[:, 0]  # lambda / s_1, or the count
    for lo, hi in zip(lower, upper, strict=True):
        inside = (hz >= lo) & (hz < hi)
        if inside.any():
            assert np.ptp(rel[inside] if regularisation == "tikhonov"
                          else band.kept[inside]) <= 1e-12 * np.max(np.abs(rel))
    rms_f = np.sqrt(np.mean(np.concatenate(per_f) ** 2))
    rms_b = np.sqrt(np.mean(np.concatenate(per_b) ** 2))
    print(f"{regularisation}/GCV at 20 dB SNR, cond 1e3: rms force error {rms_f:.2f} chosen per "
          f"frequency, {rms_b:.2f} per third-octave band")
    assert rms_b < rms_f
    _refusal(lambda: vp.blocked_forces(frf, u, choose_per="decade"), "choose_per must be")
    _refusal(lambda: vp.blocked_forces(frf, u, regularisation, 2, choose_per="octave"),
             "needs a rule")


def test_the_noise_aware_rules_keep_the_signal_and_per_band_drop_the_noise():
    # 10 indicators, 5 forces, singular values (1, 0.5, 0.2, 1e-6, 1e-7), 40 dB SNR: the
    # first three components carry |beta|^2 ~ 1e4 sigma^2, the last two only noise.  With
    # sigma^2 from the least-squares residual (5 residual degrees of freedom a frequency)
    # neither noise-aware rule ever drops a signal component.  Per frequency the risk
    # rule keeps a noise-only one now and then (a third of the frequencies): its
    # estimate of the cost of dropping it, (|beta|^2 - sigma^2) / s^2, is as noisy as the
    # cost itself (docs/theory.md).  Per third-octave band the discrepancy principle
    # keeps exactly the three, and the risk rule nearly so.
    frf = _designed(W, 10, [1.0, 0.5, 0.2, 1e-6, 1e-7], seed=4)
    u = _responses(frf, _forces(W, 5), snr_db=40)
    kept = {}
    with _quiet():
        for reg in ("tsvd", "tikhonov"):
            for rule in ("risk", "discrepancy"):
                for per in ("frequency", "third-octave"):
                    res = vp.blocked_forces(frf, u, reg, rule, choose_per=per)
                    kept[reg, rule, per] = res.kept
                    assert np.all(res.kept >= 3), (reg, rule, per)
    print("singular values kept (1..5):",
          {k: np.bincount(v, minlength=6)[1:].tolist() for k, v in kept.items()})
    for reg in ("tsvd", "tikhonov"):
        assert np.all(kept[reg, "discrepancy", "third-octave"] == 3)
        assert np.mean(kept[reg, "discrepancy", "frequency"] == 3) > 0.85
        assert np.mean(kept[reg, "risk", "frequency"] == 3) > 0.55
    assert np.mean(kept["tsvd", "risk", "third-octave"] == 3) > 0.9


def _repeated(m=8, n=4, draws=4000, seed=5, sigma=0.3, sigma_h=0.0):
    """One FRF matrix and one force vector at ``draws`` copies of a frequency, each
    copy its own noise draw: the inverse's Monte Carlo in one batched call."""
    rng = np.random.default_rng(seed)
    H0 = rng.normal(size=(m, n)) + 1j * rng.normal(size=(m, n))
    f0 = rng.normal(size=n) + 1j * rng.normal(size=n)
    w = np.linspace(100.0, 101.0, draws)

    def cn(*shape):
        return (rng.normal(size=shape) + 1j * rng.normal(size=shape)) / 2**0.5

    H = H0 + sigma_h * cn(draws, m, n)
    u = H0 @ f0 + sigma * cn(draws, m)
    ind, refs = [f"i{k}" for k in range(m)], [f"c{k}" for k in range(n)]
    return vp.FRF(w, H, ind, refs), vp.Spectrum(w, u, ind), H0, f0


@pytest.mark.parametrize("regularisation, parameter", [(None, None), ("tikhonov", 0.3),
                                                       ("tsvd", 3)])
def test_the_force_covariance_matches_a_monte_carlo_of_the_inverse(regularisation, parameter):
    # response noise of known variance sigma^2 on 8 indicators, 4 forces, a fixed
    # parameter (so T is one matrix): the spread of 4000 draws of the forces about their
    # mean is sigma^2 T T^H, and the residual's estimate averages to it.  Sampling error
    # of a 4000-draw covariance: about 1/sqrt(4000) = 1.6 % (measured 1-5 % over 6
    # random seeds); the estimate's mean is within 2 % of it
    sigma = 0.3
    frf, ops, _, _ = _repeated(sigma=sigma)
    bf = vp.blocked_forces(frf, ops, regularisation, parameter)
    d = bf.values - bf.values.mean(axis=0)
    empirical = d.T @ d.conj() / (d.shape[0] - 1)
    exact = sigma**2 * bf.transfer[0] @ bf.transfer[0].conj().T
    C = bf.covariance()
    assert C.shape == (frf.omega.size, 4, 4) and np.allclose(C, C.conj().transpose(0, 2, 1))
    assert np.mean(bf.noise_variance) == pytest.approx(sigma**2, rel=0.03)
    assert np.linalg.norm(empirical - exact) / np.linalg.norm(exact) < 0.06
    assert np.linalg.norm(C.mean(axis=0) - exact) / np.linalg.norm(exact) < 0.03
    # given the noise variance instead, it is that exactly
    assert np.allclose(bf.covariance(response_noise=sigma**2)[0], exact, rtol=1e-12)


def test_the_residual_sees_frf_noise_to_first_order():
    # noise on the FRFs too (20 dB below their rms): the force error about the true
    # forces is T (sigma_u^2 + sigma_H^2 |f|^2) T^H to first order; the residual's
    # estimate sees the FRF part in dH f, and the variances given explicitly give it
    # too (1-5 % over 6 random seeds, 4000 draws; the second-order bias of errors in
    # variables, |E f - f| / |f| about 2 % here, is what neither sees)
    frf, ops, H0, f0 = _repeated(sigma=0.3, sigma_h=0.1 * np.sqrt(2.0))
    bf = vp.blocked_forces(frf, ops, None)
    d = bf.values - f0
    empirical = d.T @ d.conj() / d.shape[0]
    P = np.linalg.pinv(H0)
    exact = (0.3**2 + 0.02 * np.sum(np.abs(f0) ** 2)) * P @ P.conj().T
    for C in (bf.covariance(), bf.covariance(response_noise=0.3**2, frf_noise=0.02)):
        assert np.linalg.norm(C.mean(axis=0) - exact) / np.linalg.norm(exact) < 0.06
    assert np.linalg.norm(empirical - exact) / np.linalg.norm(exact) < 0.08


def test_the_covariance_is_refused_without_a_residual_and_checks_its_variances():
    frf, ops = _repeated(m=4, draws=3)[:2]
    bf = vp.blocked_forces(frf, ops, None)
    assert bf.noise_variance is None
    with pytest.raises(vp.InputError, match="no residual"):
        bf.covariance()
    assert bf.covariance(response_noise=np.ones((3, 4))).shape == (3, 4, 4)
    with pytest.raises(vp.InputError, match="response_noise"):
        bf.covariance(response_noise=np.ones(5))
    # per indicator needs (nf, m): an (m,) was broadcast per indicator where m != nf,
    # and would be read per frequency where m == nf
    with pytest.raises(vp.InputError, match=r"response_noise of shape \(4,\)"):
        bf.covariance(response_noise=np.ones(4))
    with pytest.raises(vp.InputError, match="frf_noise"):
        bf.covariance(frf_noise=-1.0)


def test_the_frf_noise_compensation_takes_out_the_attenuation_of_errors_in_variables():
    # 20 dB FRF noise (sigma_H^2 = 0.02 per entry) and response noise on 8 indicators, 4
    # forces, 4000 draws: least squares' forces are attenuated, |E f - f| / |f| =
    # 1.3-2.3 % over random seeds 1-6, against a Monte Carlo standard error of
    # 0.2-0.3 %; compensated with the known variance, 0.16-0.31 % (the (m - n)
    # sigma_H^2 of the second-order bias; m sigma_H^2 would over-correct)
    frf, ops, H0, f0 = _repeated(sigma=0.3, sigma_h=0.1 * np.sqrt(2.0), seed=1)
    plain = vp.blocked_forces(frf, ops, None)
    comp = vp.blocked_forces(frf, ops, None, frf_noise=0.02)
    default = vp.blocked_forces(frf, ops, frf_noise=np.full(frf.omega.size, 0.02))

    def bias(bf):
        return np.linalg.norm(bf.values.mean(axis=0) - f0) / np.linalg.norm(f0)

    assert bias(plain) > 0.012
    assert bias(comp) < 0.25 * bias(plain) and bias(default) < 0.25 * bias(plain)
    # it is the attenuation that goes: the plain mean is f shrunk along H^H H's small
    # singular directions, (I - (m - n) sigma_H^2 (H^H H)^-1) f to second order
    G = np.linalg.inv(H0.conj().T @ H0)
    shrunk = f0 - 4 * 0.02 * G @ f0
    off = np.linalg.norm(plain.values.mean(axis=0) - f0)
    assert np.linalg.norm(plain.values.mean(axis=0) - shrunk) < 0.2 * off  # 0.12
    textbook = f0 - 8 * 0.02 * G @ f0  # m sigma_H^2: no nearer than f itself (1.0)
    assert np.linalg.norm(plain.values.mean(axis=0) - textbook) > 0.8 * off
    # the forces are the compensated inverse's (for a cross-spectrum too: a rank-one
    # S_uu gives f f^H), and zero noise changes nothing
    assert np.allclose(comp.values, np.einsum("fnm,fm->fn", comp.transfer, ops.values))
    csd = vp.blocked_forces(frf, ops.cross(), None, frf_noise=0.02)
    assert np.allclose(csd.values, np.einsum("fi,fj->fij", comp.values, comp.values.conj()),
                       rtol=1e-10, atol=1e-12 * np.max(np.abs(csd.values)))
    assert np.allclose(vp.blocked_forces(frf, ops, None, frf_noise=0.0).values, plain.values,
                       rtol=1e-14, atol=0)


def test_the_compensation_is_bounded_where_the_expansion_fails_and_checks_its_variance():
    # an ill-conditioned FRF (s = 1, 0.3, 0.01) and an FRF variance as large as the small
    # singular value squared: the expansion does not hold there, and the compensation
    # is held at EIV_LIMIT, ||T_c - T|| <= EIV_LIMIT ||T|| at every frequency
    frf = _designed(W, 6, [1.0, 0.3, 0.01])
    u = _responses(frf, _forces(W, 3), snr_db=30)
    with _quiet():
        plain = vp.blocked_forces(frf, u, None)
        comp = vp.blocked_forces(frf, u, None, frf_noise=1e-4)
    extra = np.linalg.norm(comp.transfer - plain.transfer, ord=2, axis=(1, 2))
    assert np.all(extra <= vp.sources.inverse.EIV_LIMIT * np.linalg.norm(
        plain.transfer, ord=2, axis=(1, 2)) * (1 + 1e-12))
    assert np.max(extra / np.linalg.norm(plain.transfer, ord=2, axis=(1, 2))) > 0.4
    for bad, words in [(-1.0, "finite and >= 0"), (np.ones((W.size, 3, 3)), "does not fit"),
                       ("x", "real variances")]:
        with _quiet(), pytest.raises(vp.InputError, match=words) as info:
            vp.blocked_forces(frf, u, None, frf_noise=bad)
        assert "\n" not in str(info.value) and str(info.value).startswith("blocked_forces")


def test_the_default_rule_is_gcv_capped_at_the_l_curve_corner():
    # lambda = min(GCV's, the corner's) per frequency, and per band; TSVD keeps the more
    frf = _passive(W, 8, 4)
    u = _responses(frf, _forces(W, 4), snr_db=25)
    with _quiet():
        got = vp.blocked_forces(frf, u)
        gcv = vp.blocked_forces(frf, u, "tikhonov", "gcv")
        corner = vp.blocked_forces(frf, u, "tikhonov", "lcurve")
        band = [vp.blocked_forces(frf, u, "tikhonov", r, choose_per="third-octave")
                for r in ("gcv-lcurve", "gcv", "lcurve")]
        tsvd = [vp.blocked_forces(frf, u, "tsvd", r) for r in ("gcv-lcurve", "gcv", "lcurve")]
    assert got.rule == vp.sources.inverse.DEFAULT_RULE == "gcv-lcurve"
    assert np.array_equal(got.parameter, np.minimum(gcv.parameter, corner.parameter))
    assert np.any(gcv.parameter > corner.parameter) and np.any(gcv.parameter < corner.parameter)
    assert np.array_equal(band[0].parameter, np.minimum(band[1].parameter, band[2].parameter))
    assert np.array_equal(tsvd[0].kept, np.maximum(tsvd[1].kept, tsvd[2].kept))
    # without noise the L-curve has no corner; the default keeps GCV's near-exact forces
    # (9e-9: the smallest candidate lambda, 1e-4 s_min, leaves (1e-4)^2)
    with _quiet():
        clean = vp.blocked_forces(frf, _responses(frf, _forces(W, 4)))
        corner = vp.blocked_forces(frf, _responses(frf, _forces(W, 4)), "tikhonov", "lcurve")
    assert np.max(_rel(clean.values, _forces(W, 4))) < 1e-8
    assert np.max(_rel(corner.values, _forces(W, 4))) > 1e-3


@pytest.mark.parametrize("regularisation", ["tikhonov", "tsvd"])
def test_without_redundant_indicators_the_cross_validating_rules_give_least_squares(
        regularisation):
    """As many indicators as forces: no residual to cross-validate on, GCV's function is
    flat towards no regularisation and its choice was arbitrary (a 2 x 2 case of
    condition 8 lost 85 % of its clean forces).  GCV, robust GCV and the default rule
    now give least squares: clean forces exact, as the plain inverse's."""
    frf = _designed(W, 4, [1.0, 0.5, 0.2, 1 / 30], seed=4)
    f = _forces(W, 4, seed=5)
    u = _responses(frf, f)
    with _quiet():
        plain = vp.blocked_forces(frf, u, regularisation=None)
        for rule in ("gcv-lcurve", "gcv", "rgcv"):
            got = vp.blocked_forces(frf, u, regularisation, rule)
            assert np.max(_rel(got.values, f)) < 1e-7, rule
            if regularisation == "tsvd":
                assert np.all(got.kept == 4)
        # per band too: each frequency keeps what it has (a rank-deficient line does not
        # truncate the band's others)
        h = frf.H.copy()
        low = slice(0, 3)
        s = np.linalg.svd(h[low], compute_uv=False)
        u_, _, vh_ = np.linalg.svd(h[low])
        h[low] = np.einsum("fik,fk,fkj->fij", u_[..., :1], s[:, :1], vh_[:, :1])
        deficient = vp.FRF(W, h, frf.responses, frf.references)
        pooled = vp.blocked_forces(deficient, _responses(deficient, f), regularisation,
                                   "gcv", choose_per="third-octave")
        if regularisation == "tsvd":
            assert np.all(pooled.kept[3:] == 4)
        # the L-curve still chooses by itself (it needs no residual degree of freedom)
        lc = vp.blocked_forces(frf, u, regularisation, "lcurve")
    assert np.max(_rel(plain.values, f)) < 1e-10
    assert np.max(_rel(lc.values, f)) > 1e-7
