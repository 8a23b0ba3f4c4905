"""A covariance across a measured part's entries (``covariance=C``): its diagonal is the
variance path, a fully correlated error has a closed form on a 2 x 2 part that the
independent one does not give, Monte Carlo draws it, and bad covariances get one line."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_uncertainty import mounted as frame_on_mounts  # the frame on two mounts

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.core.frf_noise import covariance_from_sets, variance_from_sets
from vibropower.uncertainty.monte_carlo import _noisy, covariance_factor

W = vp.log_sweep(10.0, 400.0, 40)


def beam_mobility() -> np.ndarray:
    beam = vp.Beam("free-free", 2.0, inputs=[0.2], outputs=[1.0, 1.8], n_modes=8,
                   mass=20.0, omega1=60.0, loss_factor=0.05)
    return beam.substructure(W).matrix


def diagonal(v: np.ndarray) -> np.ndarray:
    """The covariance of independent entries of variance ``v`` ``(nf, n, n)``."""
    nf, m = v.shape[0], v.shape[1] * v.shape[2]
    c = np.zeros((nf, m, m), dtype=complex)
    c[:, np.arange(m), np.arange(m)] = v.reshape(nf, m)
    return c


def mounted(**noise) -> vp.Assembly:
    """The beam-like measured part on two mounts, driven at "a" (test_uncertainty's)."""
    return frame_on_mounts(vp.Substructure.from_mobility(
        W, beam_mobility(), 1, name="frame", dofs=["a", "b", "c"], **noise))


def chained(**noise) -> vp.Chain:
    y = beam_mobility()[:, :2, :2]
    return vp.Chain([vp.Substructure.from_mobility(W, y, 1, name="f", **noise),
                     vp.Spring(2e5, 0.1, name="m")], omega=W)


CHAIN_BC = {"force_in": 1.0, "velocity_out": 0.0}


# -- the diagonal is the variance path --------------------------------------------------------
def test_a_diagonal_covariance_gives_the_variance_path_everywhere():
    Y = beam_mobility()
    V = (0.02 * np.abs(Y)) ** 2
    r1, r2 = mounted(variance=V).solve(), mounted(covariance=diagonal(V)).solve()
    assert r2.system.parts[0].covariance is not None
    np.testing.assert_array_equal(r2.system.parts[0].variance, V)
    for f in (lambda r: vu.power_into_std(r, "m1"), lambda r: vu.power_std(r, "frame.b"),
              lambda r: vu.input_power_std(r), lambda r: vu.band_power_std(r, "m2")[1],
              lambda r: vu.frf_mean_shift(r, "m1"), lambda r: vu.frf_mean_shift(r, "input")):
        a, b = f(r1), f(r2)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())
    V2 = V[:, :2, :2]
    c1, c2 = chained(variance=V2).solve(**CHAIN_BC), chained(covariance=diagonal(V2)).solve(
        **CHAIN_BC)
    for f in (lambda r: vu.power_into_std(r, "m"), lambda r: vu.frf_mean_shift(r, 2)):
        a, b = f(c1), f(c2)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a).max())


# -- a fully correlated error on a 2 x 2 part: closed form ------------------------------------
C_D, FORCE, S2_REL = 30.0, 2.0, 0.05**2


def two_by_two():
    """A 2 x 2 mobility (two masses on a damped spring, passive), driven at "a", its "b"
    on a grounded damper ``c``: ``v_b = h F``, ``h = Y21 / (1 + c Y22)``, ``P = c |v_b|^2
    / 2``."""
    w = W[::8]
    m1, m2, k = 2.0, 1.0, 2e4 * (1 + 0.05j)
    z = np.zeros((w.size, 2, 2), dtype=complex)
    z[:, 0, 0] = 1j * w * m1 + k / (1j * w)
    z[:, 1, 1] = 1j * w * m2 + k / (1j * w)
    z[:, 0, 1] = z[:, 1, 0] = -k / (1j * w)
    y = np.linalg.solve(z, np.broadcast_to(np.eye(2), z.shape))
    return w, y


def damped(w, y, **noise) -> vp.Assembly:
    a = vp.Assembly(omega=w)
    a.add(vp.Substructure.from_mobility(w, y, 1, name="p", dofs=["a", "b"], **noise))
    a.add(vp.Damper(C_D, ports=1, name="d"))
    a.join("p.b", "d.in1")
    a.force("p.a", FORCE)
    return a


def closed_form(y, s2):
    """``(P, std, mean shift)`` of the damper's power under ``dY = e ones``, ``E|e|^2 =
    s2``; and the std and shift of independent entries of variance ``s2`` each."""
    den = 1 + C_D * y[:, 1, 1]
    h = y[:, 1, 0] / den
    d21, d22 = 1 / den, -C_D * y[:, 1, 0] / den**2     # dh/dY21, dh/dY22
    A = C_D * FORCE**2 / 2                               # P = A |h|^2
    D = d21 + d22                                        # dh/de, every entry moved by e
    std = np.sqrt(2 * A**2 * np.abs(h) ** 2 * np.abs(D) ** 2 * s2)
    std_ind = np.sqrt(2 * A**2 * np.abs(h) ** 2 * (np.abs(d21) ** 2 + np.abs(d22) ** 2) * s2)
    return A * np.abs(h) ** 2, std, A * np.abs(D) ** 2 * s2, std_ind, \
        A * (np.abs(d21) ** 2 + np.abs(d22) ** 2) * s2


def shared_error(y, s2):
    """``C = s2 ones(4, 4)``: the same complex error on every entry (rank one)."""
    return s2[:, None, None] * np.ones((y.shape[0], 4, 4), dtype=complex)


def test_a_fully_correlated_error_has_the_closed_form_the_independent_one_misses():
    w, y = two_by_two()
    s2 = S2_REL * np.abs(y[:, 1, 0]) ** 2
    P, std, shift, std_ind, shift_ind = closed_form(y, s2)
    res = damped(w, y, covariance=shared_error(y, s2)).solve()
    np.testing.assert_allclose(res.power_into("d"), P, rtol=1e-10)
    np.testing.assert_allclose(vu.power_into_std(res, "d"), std, rtol=1e-9)
    np.testing.assert_allclose(vu.frf_mean_shift(res, "d"), shift, rtol=1e-8)
    ind = damped(w, y, variance=s2[:, None, None] * np.ones((w.size, 2, 2))).solve()
    np.testing.assert_allclose(vu.power_into_std(ind, "d"), std_ind, rtol=1e-9)
    np.testing.assert_allclose(vu.frf_mean_shift(ind, "d"), shift_ind, rtol=1e-8)
    # the correlation matters here: Y21 and Y22 move h against each other
    assert np.max(np.abs(std / std_ind - 1)) > 0.3


def test_monte_carlo_of_the_shared_error_agrees_with_the_closed_form():
    w, y = two_by_two()
    s2 = S2_REL * np.abs(y[:, 1, 0]) ** 2
    P, std, shift, std_ind, _ = closed_form(y, s2)
    n = 3000
    mc = vu.monte_carlo(damped(w, y, covariance=shared_error(y, s2)), n, seed=7, refs=["d"])
    s_mc = mc.std("d")
    se_std = std / np.sqrt(2 * (n - 1))
    assert np.all(np.abs(s_mc - std) < 3 * se_std + 0.02 * std), s_mc / std
    # and not the independent entries' spread, many standard errors away
    far = np.abs(std_ind - std) > 10 * se_std
    assert far.any() and np.all(np.abs(s_mc - std_ind)[far] > 5 * se_std[far])



def test_monte_carlo_mean_of_the_shared_error_is_the_nominal_plus_the_shift():
    """At 20 % noise (the pole of ``h`` in ``e`` 7 or more standard deviations away) the
    draws' mean is 5.5-9.8 standard errors above the nominal value, within 2.1 of the
    nominal plus :func:`frf_mean_shift`'s shift."""
    w, y = two_by_two()
    s2 = 0.2**2 * np.abs(y[:, 1, 0]) ** 2
    P, _, shift, _, _ = closed_form(y, s2)
    res = damped(w, y, covariance=shared_error(y, s2))
    np.testing.assert_allclose(vu.frf_mean_shift(res, "d"), shift, rtol=1e-8)
    n = 3000
    mc = vu.monte_carlo(res, n, seed=8, refs=["d"])
    se = mc.std("d") / np.sqrt(n)
    assert np.all(np.abs(mc.mean("d") - (P + shift)) < 3 * se)
    assert np.all(mc.mean("d") - P > 4 * se)


# -- a general covariance against differences in the error's directions ---------------------
def test_first_order_and_mean_shift_of_a_rank_two_covariance_match_differences():
    """``C = s2 (u u^H + q q^H)``: ``dM = e1 u + e2 q``, so ``Var P = s2/2 sum |dP/dt|^2``
    over both directions and the shift ``s2/4`` times the Laplacian of ``P(M + t u)`` in
    ``t``'s real and imaginary parts (each direction), by central differences."""
    rng = np.random.default_rng(3)
    Y = beam_mobility()
    scale = np.abs(Y).reshape(W.size, 9)
    dirs = [scale * (rng.standard_normal((W.size, 9)) + 1j * rng.standard_normal((W.size, 9)))
            for _ in range(2)]
    s2 = 1e-4
    C = s2 * sum(np.einsum("fa,fb->fab", u, np.conj(u)) for u in dirs)
    res = mounted(covariance=C).solve()
    std = vu.power_into_std(res, "m1")
    shift = vu.frf_mean_shift(res, "m1")

    def power(dm):
        part = vp.Substructure.from_mobility(W, Y + dm.reshape(W.size, 3, 3), 1,
                                             name="frame", dofs=["a", "b", "c"])
        return mounted().replaced({"frame": part}).solve().power_into("m1")

    p0 = power(np.zeros((W.size, 9)))
    var, lap = np.zeros(W.size), np.zeros(W.size)
    for u in dirs:
        for t in (1e-4, 1e-4j):
            hi, lo = power(t * u), power(-t * u)
            var += 0.5 * s2 * ((hi - lo) / (2 * abs(t))) ** 2
            lap += (hi - 2 * p0 + lo) / abs(t) ** 2
    np.testing.assert_allclose(std, np.sqrt(var), rtol=1e-5)
    np.testing.assert_allclose(shift, s2 / 4 * lap, rtol=1e-4, atol=1e-6 * np.abs(shift).max())


def test_a_chain_with_a_covariance_matches_its_assembly():
    y = beam_mobility()[:, :2, :2]
    s2 = (0.05 * np.abs(y[:, 1, 0])) ** 2
    C = shared_error(y, s2)
    ch = chained(covariance=C)
    res = ch.solve(**CHAIN_BC)
    asm = ch.to_assembly(**CHAIN_BC)
    assert asm.models[0].covariance is not None
    ares = asm.solve()
    np.testing.assert_allclose(vu.power_into_std(res, "m"), vu.power_into_std(ares, "m"),
                               rtol=1e-8)
    np.testing.assert_allclose(vu.frf_mean_shift(res, "m"), vu.frf_mean_shift(ares, "m"),
                               rtol=1e-7)


# -- the draws ---------------------------------------------------------------------------------
def test_the_draws_have_the_covariance_and_no_pseudo_covariance_even_when_singular():
    w, y = two_by_two()
    rng = np.random.default_rng(11)
    u = rng.standard_normal((w.size, 4)) + 1j * rng.standard_normal((w.size, 4))
    C = np.einsum("fa,fb->fab", u, np.conj(u))            # rank one: no Cholesky factor
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(C)
    L = covariance_factor(C)
    np.testing.assert_allclose(L @ np.conj(np.swapaxes(L, 1, 2)), C, atol=1e-12 * 16)
    sub = vp.Substructure.from_mobility(w, y, 1, covariance=C)
    n = 4000
    d = np.array([(_noisy(sub, rng).matrix - y).reshape(w.size, 4) for _ in range(n)])
    emp = np.einsum("kfa,kfb->fab", d, np.conj(d)) / n
    pseudo = np.einsum("kfa,kfb->fab", d, d) / n
    tol = 5 * np.abs(C).max() / np.sqrt(n)
    assert np.abs(emp - C).max() < tol and np.abs(pseudo).max() < tol


# -- the estimate from repeated sets -----------------------------------------------------------
def test_covariance_from_sets_is_numpys_cov_of_the_flattened_sets():
    rng = np.random.default_rng(5)
    K, nf, n = 7, 4, 3
    sets = rng.standard_normal((K, nf, n, n)) + 1j * rng.standard_normal((K, nf, n, n))
    mean, c1 = covariance_from_sets(sets, of_mean=False)
    _, cm = covariance_from_sets(sets)
    np.testing.assert_allclose(mean, sets.mean(axis=0))
    flat = sets.reshape(K, nf, n * n)
    for f in range(nf):
        np.testing.assert_allclose(c1[f], np.cov(flat[:, f, :].T), rtol=1e-12)
    np.testing.assert_allclose(cm, c1 / K, rtol=1e-15)
    np.testing.assert_allclose(np.einsum("faa->fa", cm).real.reshape(nf, n, n),
                               variance_from_sets(sets)[1], rtol=1e-12)
    # rank K - 1 < n^2: singular, and still a valid covariance for a part
    s = vp.Substructure.from_mobility(np.arange(1.0, nf + 1), mean, 1, covariance=cm)
    np.testing.assert_allclose(s.variance, variance_from_sets(sets)[1], rtol=1e-12)


def test_the_covariance_is_kept_by_renaming_and_slicing_and_dropped_by_with_variance():
    Y = beam_mobility()
    C = diagonal((0.01 * np.abs(Y)) ** 2)
    a = mounted(covariance=C)
    part = a.models[0]
    assert part.renamed("other").covariance is part.covariance
    assert part.renamed("other", dofs=["x", "y", "z"]).covariance is part.covariance
    sliced = a.system().frequency_slice(slice(5, 9))
    np.testing.assert_array_equal(sliced.parts[0].covariance, part.covariance[5:9])
    assert part.with_variance(part.variance).covariance is None
    assert part.with_covariance(None).variance is None
    z = vp.Substructure.from_impedance(W, np.eye(2) * 5.0, 1, covariance=np.eye(4) * 0.01)
    assert z.covariance.shape == (W.size, 4, 4) and np.all(z.variance == 0.01)
    both = vp.Substructure.from_mobility(W, Y, 1, variance=part.variance, covariance=C)
    assert both.covariance is not None
    assert not part.covariance.flags.writeable and not part.variance.flags.writeable


def test_from_uff_takes_a_covariance(tmp_path):
    pytest.importorskip("pyuff")
    from vibropower.io.uff import write_uff

    y = 1 / (1j * W * 2.0)
    path = tmp_path / "m.uff"
    write_uff(path, vp.Substructure.from_mobility(W, y[:, None, None], 1, dofs=["1:z"]))
    c = (0.05 * np.abs(y))[:, None, None] ** 2 + 0j
    u = vp.Substructure.from_uff(path, ["1:z"], covariance=c)
    np.testing.assert_allclose(u.variance[:, 0, 0], (0.05 * np.abs(y)) ** 2)


# -- bad inputs: one line each ---------------------------------------------------------------
@pytest.mark.parametrize(("cov", "match"), [
    (np.eye(3), "shape"),
    ("many", "numbers"),
    (np.full((4, 4), np.nan), "finite"),
    (np.triu(np.ones((4, 4))), "Hermitian"),
    (np.diag([1.0, 1.0, 1.0, -1.0]), "positive semi-definite"),
    (np.ones((4, 4)) * 1j, "Hermitian"),
])
def test_bad_covariances_get_one_line_errors(cov, match):
    y = np.eye(2) * (1 + 1j)
    with pytest.raises(vp.UncertaintyError, match=match) as e:
        vp.Substructure.from_mobility(W, y, 1, name="p", covariance=cov)
    assert "\n" not in str(e.value) and "'p'" in str(e.value)


def test_a_variance_other_than_the_covariances_diagonal_and_bad_sets_are_refused():
    y = np.eye(2) * (1 + 1j)
    with pytest.raises(vp.UncertaintyError, match="diagonal") as e:
        vp.Substructure.from_mobility(W, y, 1, variance=0.5, covariance=np.eye(4))
    assert "\n" not in str(e.value)
    for sets, match in [(np.ones((1, 3, 2, 2)), "at least 2"), (np.ones((3, 2, 2)), "shape"),
                        (np.ones((3, 2, 2, 3)), "shape"),
                        (np.full((3, 2, 2, 2), np.nan), "finite")]:
        with pytest.raises(vp.UncertaintyError, match=match):
            covariance_from_sets(sets)
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # rounding below zero is no error, and no warning
        u = np.ones(4) / 3
        near = np.outer(u, u) - 1e-14 * np.eye(4)
        vp.Substructure.from_mobility(W, y, 1, covariance=near)


def test_objective_std_and_second_order_read_the_covariance():
    """A band objective: a diagonal ``C`` gives the variance path's spread; the shared
    error on the 2 x 2 part gives the closed form's lines summed with their weights
    (``MeanPower`` over the band: the lines independent); ``second_order`` under the noise
    alone takes :func:`frf_mean_shift`'s shift."""
    V = (0.02 * np.abs(beam_mobility())) ** 2
    obj = vp.design.MeanPower("m1", band=(20.0, 300.0))

    def build(noise):
        return lambda x: mounted(**noise).replaced(
            {"m1": vp.Spring(x["k"], 0.1, ports=1, name="m1")})

    x = {"k": 2e5}
    v1, s1 = vu.objective_std(build({"variance": V}), x, obj)
    v2, s2 = vu.objective_std(build({"covariance": diagonal(V)}), x, obj)
    assert v1 == v2 and s1 > 0 and abs(s2 / s1 - 1) < 1e-12
    w, y = two_by_two()
    sv = S2_REL * np.abs(y[:, 1, 0]) ** 2
    _, std, shift, _, _ = closed_form(y, sv)
    a = damped(w, y, covariance=shared_error(y, sv))
    obj_d = vp.design.MeanPower("d")
    weights = obj_d.weights(w)
    _, s = vu.objective_std(lambda x: a, {}, obj_d)
    np.testing.assert_allclose(s, np.sqrt(np.sum((weights * std) ** 2)), rtol=1e-9)
    so = vu.second_order(a, "d")
    np.testing.assert_allclose(so.frf_shift, shift, rtol=1e-8)
    np.testing.assert_allclose(so.std, std, rtol=1e-9)
