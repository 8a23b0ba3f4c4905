"""The FRF noise's correlation across lines in band values (``lines=``), and a Group's
covariance: a closed form on two lines, Monte Carlo with one error shared by every line,
and a Group of measured parts against its parts side by side."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_frf_covariance import beam_mobility
from test_uncertainty import W, frame, mounted

import vibropower as vp
from vibropower import uncertainty as vu
from vibropower.core.errors import InputError, UncertaintyError
from vibropower.studies.bands import band_edges
from vibropower.uncertainty.first_order import covariance_sqrt


# -- a closed form: a mass on a measured spring, one band of two lines ------------------------
def test_a_measured_spring_under_a_mass_on_two_lines_has_the_closed_forms():
    # the 1 kHz third-octave band sampled at its two edges only: the band mean is
    # (P1 + P2) / 2.  P = 1/2 F^2 Re Y, Y = 1 / (1/y + j w m), y = j w / k the spring's
    # measured mobility: dP = 1/2 F^2 Re(g dy), g = Y^2 / y^2
    _, lo, hi = band_edges("third-octave", 900.0, 1100.0)
    w = vp.hz_to_rad(np.array([lo[0], hi[0]]))
    m, F = 0.5, 3.0
    k = m * (2 * np.pi * 1000.0) ** 2 * (1 + 0.05j)  # the mass resonates inside the band
    y = 1j * w / k
    s = np.array([0.04, 0.07]) * np.abs(y)          # the lines' standard deviations
    a = vp.Assembly(omega=w)
    a.add(vp.Mass(m, name="m"))
    a.add(vp.Substructure.from_mobility(w, y[:, None, None], 1, name="s",
                                        variance=(s**2)[:, None, None]))
    a.join("m.in1", "s.in1")
    a.force("m.in1", F)
    Y = 1 / (1 / y + 1j * w * m)
    g = 0.5 * F**2 * Y**2 / y**2                    # dP_f = Re(g_f dy_f)
    L = np.array([0.5, 0.5])
    ind = np.sqrt(np.sum(L**2 * np.abs(g) ** 2 * s**2 / 2))
    cor = np.abs(np.sum(L * g * s)) / np.sqrt(2)    # dy_f = s_f z, one z for both lines
    bound = np.sum(L * np.abs(g) * s / np.sqrt(2))  # the lines' stds added
    got = {lines: vu.band_power_std(a, "input", lines=lines)[1] for lines in vu.LINES}
    assert all(v.shape == (1,) for v in got.values())
    np.testing.assert_allclose(got["independent"], ind, rtol=1e-10)
    np.testing.assert_allclose(got["correlated"], cor, rtol=1e-10)
    np.testing.assert_allclose(got["bound"], bound, rtol=1e-10)
    # the kernel turns by 49 degrees between the lines (the resonance between them):
    # correlated sits 9 % under the bound, 27 % above the independent lines
    assert got["independent"] < 0.85 * got["correlated"]
    assert got["correlated"] < 0.95 * got["bound"]
    # band_power from the lines' stds alone: independent and the bound, the same numbers
    line_std = vu.input_power_std(a)
    P = a.solve().input_power()
    np.testing.assert_allclose(vp.band_power(w, P, std=line_std).std, ind, rtol=1e-10)
    np.testing.assert_allclose(vp.band_power(w, P, std=line_std, lines="bound").std, bound,
                               rtol=1e-10)


# -- Monte Carlo with one error shared by every line --------------------------------------------
N_DRAWS = 1500
SE = 1 / np.sqrt(2 * N_DRAWS)   # the relative standard error of a std from N draws


def test_correlated_band_std_matches_monte_carlo_of_an_error_shared_across_lines():
    # the frame's 3 x 3 mobility at 0.3 % noise on its two mounts: per draw one complex
    # z_ij per entry, dY_ij(f) = sqrt(V_ij(f)) z_ij at every line, drawn here by hand
    part = frame(0.003)
    a = mounted(part)
    rng = np.random.default_rng(11)
    sd = np.sqrt(part.variance)
    draws = []
    for _ in range(N_DRAWS):
        z = (rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))) / np.sqrt(2)
        new = vp.Substructure.from_mobility(W, part.matrix + sd * z[None], 1, name="frame",
                                            dofs=["a", "b", "c"])
        with warnings.catch_warnings():  # a drawn part is non-passive at a line or two
            warnings.simplefilter("ignore", vp.NumericalWarning)
            draws.append(a.replaced({"frame": new}).solve().power_into("m1"))
    mc = vp.band_power(W, np.array(draws).T, "third-octave").values.std(axis=1, ddof=1)
    cor = vu.band_power_std(a, "m1", lines="correlated")[1]
    ind = vu.band_power_std(a, "m1")[1]
    assert np.all(np.abs(cor / mc - 1) < 4 * SE), cor / mc
    # the independent lines' figure is another one: 10 to 80 % off in some bands
    assert np.max(np.abs(ind / mc - 1)) > 10 * SE, ind / mc
    # the library's draws give the same (lines="correlated"), and the default the
    # independent figure
    lib = vu.monte_carlo(a, 600, seed=4, refs=["m1"], lines="correlated")
    mc2 = vp.band_power(W, lib.powers["m1"].T, "third-octave").values.std(axis=1, ddof=1)
    assert np.all(np.abs(cor / mc2 - 1) < 4 / np.sqrt(2 * 600)), cor / mc2
    # and the bound is above both
    bound = vu.band_power_std(a, "m1", lines="bound")[1]
    assert np.all(bound >= cor * (1 - 1e-12)) and np.all(bound >= ind * (1 - 1e-12))


def test_correlated_band_std_with_a_covariance_matches_monte_carlo():
    # a covariance across the entries (a shared error on every entry beside independent
    # ones), the same draw at every line through its Hermitian square root
    Y = beam_mobility()
    v = (0.003 * np.abs(Y)).reshape(W.size, -1)
    shared = 0.6 * np.einsum("fa,fb->fab", v, v)
    cov = shared + np.einsum("fa,ab->fab", 0.4 * v**2, np.eye(9))
    a = mounted(vp.Substructure.from_mobility(W, Y, 1, name="frame", dofs=["a", "b", "c"],
                                              covariance=cov))
    cor = vu.band_power_std(a, "m2", lines="correlated")[1]
    mc = vu.monte_carlo(a, 800, seed=2, refs=["m2"], lines="correlated")
    drawn = vp.band_power(W, mc.powers["m2"].T, "third-octave").values.std(axis=1, ddof=1)
    assert np.all(np.abs(cor / drawn - 1) < 4 / np.sqrt(2 * 800)), cor / drawn
    ind = vu.band_power_std(a, "m2")[1]
    assert np.max(np.abs(ind / drawn - 1)) > 0.15, ind / drawn


def test_the_hermitian_square_root_is_one_and_diagonal_for_independent_entries():
    rng = np.random.default_rng(0)
    b = rng.standard_normal((3, 4, 2)) + 1j * rng.standard_normal((3, 4, 2))
    c = b @ np.conj(np.swapaxes(b, 1, 2))             # rank 2 of 4: singular
    s = covariance_sqrt(c)
    np.testing.assert_allclose(s, np.conj(np.swapaxes(s, 1, 2)), atol=1e-12)
    np.testing.assert_allclose(s @ s, c, atol=1e-12)
    d = np.zeros((2, 3, 3), dtype=complex)
    d[:, [0, 1, 2], [0, 1, 2]] = [[4.0, 9.0, 0.0], [1.0, 2.0, 3.0]]
    np.testing.assert_allclose(covariance_sqrt(d), np.sqrt(d.real), atol=1e-14)


def test_lines_reach_objective_std_and_second_order_and_bad_values_get_one_line():
    from vibropower.design.objectives import MeanPower

    a = mounted(frame(0.003))
    res = a.solve()
    # objective_std: a sum over the sweep, as one band of unit weights
    b = lambda x: a  # noqa: E731  the objective's build: no parameters
    obj = MeanPower("m1", net=True)
    for lines in vu.LINES:
        value, std = vu.objective_std(b, {}, obj, lines=lines)
        assert np.isfinite(std) and std > 0
    _, s_ind = vu.objective_std(b, {}, obj)
    _, s_cor = vu.objective_std(b, {}, obj, lines="correlated")
    _, s_bnd = vu.objective_std(b, {}, obj, lines="bound")
    assert s_ind < s_bnd and s_cor <= s_bnd * (1 + 1e-12) and abs(s_cor / s_ind - 1) > 0.05
    so = vu.second_order(a, "m1", bands="octave", lines="correlated")
    np.testing.assert_allclose(so.std1, vu.band_power_std(res, "m1", "octave",
                                                          lines="correlated")[1],
                               rtol=1e-12)
    for bad in ("coherent", None, 1):
        with pytest.raises(UncertaintyError, match="lines must be one of") as e:
            vu.band_power_std(res, "m1", lines=bad)
        assert "\n" not in str(e.value)
    with pytest.raises(UncertaintyError, match="give bands= too"):
        vu.second_order(a, "m1", lines="bound")
    with pytest.raises(UncertaintyError, match="a bound is not a distribution"):
        vu.monte_carlo(a, 2, lines="bound")
    with pytest.raises(InputError, match="band_power_std"):
        vp.band_power(W, res.power_into("m1"), std=vu.power_into_std(res, "m1"),
                      lines="correlated")


# -- a Group keeps its parts' covariances --------------------------------------------------------
def _measured(name, Y, seed):
    """A 3-DOF measured part with a covariance across its entries (rank 5 of 9 plus a
    small diagonal), different per part."""
    rng = np.random.default_rng(seed)
    v = (0.01 * np.abs(Y)).reshape(W.size, -1)
    b = rng.standard_normal((9, 5)) + 1j * rng.standard_normal((9, 5))
    c = np.einsum("fa,ak,bk,fb->fab", v, b, np.conj(b), v) / 5 + \
        np.einsum("fa,ab->fab", 0.2 * v**2, np.eye(9))
    return vp.Substructure.from_mobility(W, Y, 1, name=name, dofs=["a", "b", "c"],
                                         covariance=c)


def _two_frames(grouped: bool):
    Y = beam_mobility()
    p, q = _measured("p", Y, 1), _measured("q", 1.3 * Y, 2)
    a = vp.Assembly(omega=W)
    if grouped:
        a.add(vp.Group([p, q], name="g"))
        dof = {n: f"g.{n}" for n in ("p/a", "p/b", "p/c", "q/a", "q/b", "q/c")}
    else:
        a.add(p), a.add(q)
        dof = {n: n.replace("/", ".") for n in ("p/a", "p/b", "p/c", "q/a", "q/b", "q/c")}
    a.add(vp.Spring(2e5, 0.1, ports=1, name="m1"))
    a.add(vp.Spring(3e5, 0.1, ports=2, name="link"))
    a.add(vp.Spring(1e5, 0.2, ports=1, name="m2"))
    a.join(dof["p/b"], "m1.in1")
    a.join(dof["p/c"], "link.in1")
    a.join(dof["q/b"], "link.out1")
    a.join(dof["q/c"], "m2.in1")
    a.force(dof["p/a"], 10.0)
    a.force(dof["q/a"], 4.0 + 3.0j)
    return a


def test_a_group_of_parts_with_covariances_has_their_first_order_std():
    g = vp.Group([_measured("p", beam_mobility(), 1), vp.Mass(2.0, name="x"),
                  _measured("q", beam_mobility(), 2)], name="g").substructure(W)
    assert g.covariance is not None and g.covariance.shape == (W.size, 49, 49)
    grouped, apart = _two_frames(True).solve(), _two_frames(False).solve()
    np.testing.assert_allclose(grouped.input_power(), apart.input_power(), rtol=1e-12)
    for f in (vu.input_power_std,
              lambda r: vu.power_into_std(r, "m1"), lambda r: vu.power_into_std(r, "m2"),
              lambda r: vu.power_into_std(r, "link"),
              lambda r: vu.band_power_std(r, "m2", lines="correlated")[1],
              lambda r: vu.band_power_std(r, "link")[1]):
        x, y = f(grouped), f(apart)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * np.abs(y).max())
    # the diagonal alone (the group's variance before) is another answer
    diag = _two_frames(True)
    part = diag.models[0].substructure(W)
    diag = diag.replaced({"g": part.with_variance(part.variance)})
    x, y = vu.power_into_std(diag.solve(), "link"), vu.power_into_std(apart, "link")
    assert np.max(np.abs(x / y - 1)) > 0.05


def test_a_chain_takes_lines_as_its_assembly_does():
    from test_frf_covariance import CHAIN_BC, chained, shared_error

    y = beam_mobility()[:, :2, :2]
    s2 = (0.05 * np.abs(y[:, 1, 0])) ** 2
    for noise in ({"variance": (0.03 * np.abs(y)) ** 2},
                  {"covariance": shared_error(y, s2)}):
        ch = chained(**noise)
        res, ares = ch.solve(**CHAIN_BC), ch.to_assembly(**CHAIN_BC).solve()
        for lines in vu.LINES:
            x = vu.band_power_std(res, "m", "octave", lines=lines)[1]
            y_ = vu.band_power_std(ares, "m", "octave", lines=lines)[1]
            np.testing.assert_allclose(x, y_, rtol=1e-8)
        ind = vu.band_power_std(res, "m", "octave")[1]
        cor = vu.band_power_std(res, "m", "octave", lines="correlated")[1]
        assert np.max(np.abs(cor / ind - 1)) > 0.1


def test_the_band_table_says_how_its_std_took_the_lines():
    res = mounted(frame(0.003)).solve()
    for lines in vu.LINES:
        assert vu.band_power_std(res, "m1", lines=lines)[0].lines == lines
    P, s = res.power_into("m1"), vu.power_into_std(res, "m1")
    assert vp.band_power(W, P, std=s).lines == "independent"
    assert vp.band_power(W, P, std=s, lines="bound").lines == "bound"


def test_a_diagonal_covariance_gives_the_variance_path_for_every_lines():
    from test_frf_covariance import diagonal
    from test_frf_covariance import mounted as frame_mounted

    V = (0.02 * np.abs(beam_mobility())) ** 2
    r1 = frame_mounted(variance=V).solve()
    r2 = frame_mounted(covariance=diagonal(V)).solve()
    for lines in vu.LINES:
        a = vu.band_power_std(r1, "m2", lines=lines)[1]
        b = vu.band_power_std(r2, "m2", lines=lines)[1]
        np.testing.assert_allclose(b, a, rtol=1e-12)


def test_a_group_places_each_parts_covariance_at_its_entries():
    # series parts (block diagonal) and mobility parts (inputs first, then outputs): the
    # group's covariance between two of its entries is the part's between the same
    # entries, zero across parts and on the entries between them.  Matrices of distinct
    # random entries, so that each part's entry is found in the group by its value
    rng = np.random.default_rng(5)

    def rand(*shape):
        return rng.standard_normal((W.size, *shape)) + 1j * rng.standard_normal((W.size,
                                                                                *shape))

    def cov(m):
        b = rand(m, m)
        return b @ np.conj(np.swapaxes(b, 1, 2))

    p = vp.Substructure.series(W, rand(2, 2), "p", covariance=cov(4))
    q = vp.Substructure.series(W, rand(1, 1), "q", variance=np.full((W.size, 1, 1), 3.0))
    a = vp.Substructure.from_mobility(W, rand(3, 3), 1, name="a", covariance=cov(9))
    b = vp.Substructure.from_mobility(W, rand(2, 2), 1, name="b", covariance=cov(4))
    c = vp.Substructure.from_mobility(W, rand(2, 2), 1, name="c")  # exact
    for parts in ([p, q], [a, b, c]):
        group = vp.Group(parts, name="g").substructure(W)
        n = group.matrix.shape[1]
        assert group.covariance.shape == (W.size, n * n, n * n)
        flat = group.matrix.reshape(W.size, -1)
        rest = group.covariance.copy()
        for part in parts:
            k = part.matrix.shape[1]
            at = [int(np.argmin(np.abs(flat[7] - e))) for e in part.matrix[7].ravel()]
            np.testing.assert_array_equal(flat[:, at], part.matrix.reshape(W.size, -1))
            want = part.covariance if part.covariance is not None else (
                np.zeros((W.size, k * k, k * k)) if part.variance is None else
                np.einsum("fa,ab->fab", part.variance.reshape(W.size, -1), np.eye(k * k)))
            np.testing.assert_array_equal(group.covariance[:, at][:, :, at], want)
            rest[:, np.array(at)[:, None], np.array(at)[None, :]] = 0
        assert np.all(rest == 0)


def _impedance_frames(grouped: bool):
    """`_two_frames` with both measured frames stored as impedances (their noise on Z)."""
    a = _two_frames(grouped)
    parts = {}
    for m in a.models:
        if isinstance(m, vp.Group):
            subs = [vp.Substructure.from_impedance(W, s.impedance(), s.n_in, name=s.name,
                                                   dofs=s.dofs, covariance=s.covariance)
                    for s in m.parts]
            parts[m.name] = vp.Group(subs, name=m.name)
        elif isinstance(m, vp.Substructure) and m.covariance is not None:
            parts[m.name] = vp.Substructure.from_impedance(
                W, m.impedance(), m.n_in, name=m.name, dofs=m.dofs, covariance=m.covariance)
    return a.replaced(parts)


def test_a_group_of_measured_impedances_keeps_their_noise():
    """Measured parts stored as impedances make an impedance group (a mobility group's
    entries would not be the measured ones, and their noise was silently dropped)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", vp.NumericalWarning)
        g = _impedance_frames(True).models[0].substructure(W)
    assert g.form == "impedance" and g.covariance is not None
    grouped, apart = _impedance_frames(True).solve(), _impedance_frames(False).solve()
    x, y = vu.power_into_std(grouped, "link"), vu.power_into_std(apart, "link")
    assert np.all(y > 0)
    np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-12 * y.max())


def test_a_group_that_must_drop_its_parts_noise_says_so():
    p = _measured("p", beam_mobility(), 1)
    z = vp.Substructure.from_impedance(W, p.impedance(), 1, name="z", dofs=["a", "b", "c"],
                                       variance=np.abs(p.impedance()) ** 2 / 100)
    with pytest.warns(vp.NumericalWarning, match="FRF noise is dropped"):
        g = vp.Group([p, z], name="g").substructure(W)
    assert g.variance is None and g.covariance is None


def test_the_bound_is_at_least_the_others_for_signed_weights():
    """``frf_band_variance(..., "bound")`` of ``P_10 - P_11`` (a signed weight) is at
    least the independent and the correlated value (Minkowski with ``|L|``)."""
    from vibropower.uncertainty import first_order as fo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        res = mounted(frame(0.003)).solve()
    kernels = fo._kernels(res, fo.objective_lines(res, "m1", fo.kind_of("m1")), "auto")
    L = np.zeros((1, res.omega.size))
    L[0, 10], L[0, 11] = 1.0, -1.0
    v = {ln: fo.frf_band_variance(fo.parts_of(res), kernels, L, ln)[0] for ln in fo.LINES}
    assert v["bound"] >= max(v["independent"], v["correlated"]) * (1 - 1e-12), v


def test_a_group_whose_dense_covariance_would_not_fit_is_refused_naming_it(monkeypatch):
    from vibropower.core import limits

    parts = [_measured("p", beam_mobility(), 1), _measured("q", beam_mobility(), 2)]
    need = 16.0 * W.size * 6.0**4
    monkeypatch.setattr(limits, "MEMORY_LIMIT", int(need / 2))
    with pytest.raises(limits.MemoryLimitError, match="covariance of group 'g'") as err:
        vp.Group(parts, name="g").substructure(W)
    assert "\n" not in str(err.value)
    monkeypatch.setattr(limits, "MEMORY_LIMIT", int(need * 2))
    assert vp.Group(parts, name="g").substructure(W).covariance is not None
