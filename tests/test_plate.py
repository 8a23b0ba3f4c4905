"""Simply supported Kirchhoff plates: modal sums, the infinite-plate limit, the residual,
reciprocity and passivity, and the plate in chains, assemblies and model files."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import vibropower as vp
from vibropower.io.model_file import load_model
from vibropower.studies.bands import band_power

# A 2 x 1.5 x 0.01 m steel plate
STEEL = dict(lx=2.0, ly=1.5, thickness=0.01, youngs_modulus=2.1e11, density=7850.0,
             poisson=0.3)
D = 2.1e11 * 0.01**3 / (12 * (1 - 0.3**2))  # N m
MPP = 7850.0 * 0.01  # kg/m^2
P1, P2, P3 = (0.83, 0.67), (1.41, 0.29), (0.37, 1.12)


def textbook_modes(points, n_modes, lx=2.0, ly=1.5, nmax=200):
    """Mass-normalised phi_mn at the points (n, p) and omega_mn (p,) of the n_modes lowest
    modes, ties by (m, n): written from the textbook formulas, not from the model."""
    m, n = np.meshgrid(np.arange(1, nmax + 1), np.arange(1, nmax + 1), indexing="ij")
    m, n = m.ravel(), n.ravel()
    k2 = (m * np.pi / lx) ** 2 + (n * np.pi / ly) ** 2
    order = np.argsort(k2, kind="stable")[:n_modes]
    m, n, k2 = m[order], n[order], k2[order]
    xy = np.array(points)
    phi = 2 / np.sqrt(MPP * lx * ly) * (np.sin(np.outer(xy[:, 0], m) * np.pi / lx)
                                        * np.sin(np.outer(xy[:, 1], n) * np.pi / ly))
    return phi, np.sqrt(D / MPP) * k2


def modal_sum(points, n_modes, omega, eta, **kw):
    """Y_ij = j w sum phi_i phi_j / (w_mn^2 (1 + j eta) - w^2) over the n_modes lowest."""
    phi, wmn = textbook_modes(points, n_modes, **kw)
    w = np.asarray(omega)[:, None]
    g = 1j * w / (wmn**2 * (1 + 1j * eta) - w**2)  # (nf, p)
    return np.einsum("ip,fp,jp->fij", phi, g, phi), wmn


def test_modal_sum_matches_an_independent_one():
    plate = vp.Plate(**STEEL, loss_factor=0.03, inputs=[P1, P2], outputs=[P3], n_modes=60,
                     residual=False)
    w = vp.hz_to_rad(np.linspace(5.0, 900.0, 400))
    with pytest.warns(vp.NumericalWarning, match="runs past the highest kept mode"):
        y = plate.substructure(w).mobility()
    ref, wmn = modal_sum([P1, P2, P3], 60, w, 0.03)
    w61 = modal_sum([P1], 61, w[:1], 0.0)[1]
    assert w61[59] < w61[60]  # no tie at the cut: the same 60 modes
    np.testing.assert_allclose(plate.natural_frequencies(), wmn, rtol=1e-13)
    scale = np.abs(ref).max(axis=(1, 2))[:, None, None]
    assert np.abs(y - ref).max() / scale.min() < 1e-10
    assert np.all(np.abs(y - ref) <= 1e-10 * scale)  # driving-point and transfer terms
    # the first modes: (1,1) at 17.07 Hz (D = 19231 N m), then (2,1), (1,2)
    m, n = plate.mode_indices()
    assert list(zip(m[:3], n[:3], strict=True)) == [(1, 1), (2, 1), (1, 2)]
    assert abs(plate.bending_stiffness - D) < 1e-9 * D


def test_labels_and_terminals():
    sub = vp.Plate(**STEEL, inputs=[(0.5, 0.3)], outputs=[(1.2, 0.9), (0.5, 0.3)],
                   n_modes=10).substructure(np.array([10.0, 20.0]))
    assert sub.dofs == ("w@(0.5 0.3)", "w@(1.2 0.9)", "w@(0.5 0.3)#2")
    assert (sub.n_in, sub.n_out) == (1, 2)


@pytest.mark.parametrize("point", [P1, (1.23, 0.61)])
def test_band_mean_is_the_infinite_plate_mobility(point):
    """Third-octave band means of Re(Y) from 500 Hz to 3.15 kHz within 1 dB of
    1 / (8 sqrt(D m'')) (measured: at most 0.53 and 0.46 dB at these points).

    A single point is a statistical sample: the edges' reflections make the band means
    scatter about the infinite-plate value, more within a bending wavelength or so of an
    edge (0.44 m at 500 Hz).  Of five points tried, (0.7, 0.45) gives -1.74 dB at 500 Hz
    and (0.61, 0.9) -1.05 dB at 630 Hz; the other three stay within 0.85 dB.
    """
    plate = vp.Plate(**STEEL, loss_factor=0.05, inputs=[point])
    f = np.arange(440.0, 3600.0, 0.25)  # Hz: half-power bandwidth >= 22 Hz
    w = vp.hz_to_rad(f)
    y = plate.substructure(w).mobility()[:, 0, 0]
    y_inf = 1 / (8 * np.sqrt(D * MPP))
    assert abs(plate.infinite_plate_mobility - y_inf) < 1e-12 * y_inf
    bp = band_power(w, y.real, "third-octave", how="mean")
    assert bp.labels == ("500", "630", "800", "1000", "1250", "1600", "2000", "2500", "3150")
    err_db = 10 * np.log10(bp.values / y_inf)
    assert np.all(np.abs(err_db) < 1.0), dict(zip(bp.labels, err_db.round(2), strict=True))
    # and the band means scatter about it: their mean is within 0.2 dB
    assert abs(err_db.mean()) < 0.2
    # modal overlap eta f n(f) above 2 from the 500 Hz band on: n(f) counted in it (10
    # modes in 447-562 Hz, 0.087 /Hz; Weyl's leading term says 0.096), 2.2 at 500 Hz
    om = vp.rad_to_hz(plate.natural_frequencies(w[-1]))
    n_f = np.sum((om > 447) & (om < 562)) / (562 - 447)
    assert 0.05 * 500 * n_f > 2.0


def test_residual_brings_few_modes_to_the_many_mode_limit():
    """20 modes with the residual against the pure modal sum of 10 000: far closer below
    the highest kept mode than 20 modes without it, and the many-mode sums converge to
    the residual model as 1/N (the double series' tail)."""
    pts = [P1, P2]
    few = {r: vp.Plate(**STEEL, loss_factor=0.05, inputs=pts, n_modes=20, residual=r)
           for r in (False, "static", True)}
    top = few[True].natural_frequencies()[-1]  # 1665 rad/s, 265 Hz
    w = np.linspace(0.02, 0.5, 100) * top
    ref, _ = modal_sum(pts, 10_000, w, 0.05)

    def err(y, against):
        return (np.abs(y - against).max(axis=0) / np.abs(against).max(axis=0)).max()

    e = {r: err(p.substructure(w).mobility(), ref) for r, p in few.items()}
    # measured (largest error of any entry over 0.02 .. 0.5 of the top kept mode): 4.2 %
    # without, 0.25 % static, 0.02 % with the correction
    assert e[False] > 0.03
    assert e["static"] < e[False] / 4 and e[True] < e[False] / 4
    # why: the pure sums converge to the plate's all-mode static flexibility G0 like 1/N,
    # the gap halving as N doubles (0.3 % of G0 is still missing at N = 10 000)
    G0 = np.diag(few[True].static_flexibility())
    gaps = []
    for n_modes in (2500, 5000, 10_000):
        phi, wmn = textbook_modes(pts, n_modes)
        gaps.append(G0 - (phi**2 / wmn**2).sum(axis=1))
    gaps = np.array(gaps)
    assert np.all(gaps > 0) and np.all(gaps[-1] / G0 < 5e-3)
    ratios = gaps[:-1] / gaps[1:]
    assert np.all((1.6 < ratios) & (ratios < 2.4)), ratios
    # against the 10 000-mode model with its own residual (the converged reference):
    conv = vp.Plate(**STEEL, loss_factor=0.05, inputs=pts, n_modes=10_000).substructure(w)
    e_conv = {r: err(p.substructure(w).mobility(), conv.mobility()) for r, p in few.items()}
    assert e_conv[False] > 0.03  # measured 4.2 %, 0.26 %, 0.032 %
    assert e_conv["static"] < 4e-3
    assert e_conv[True] < 5e-4 and e_conv[True] < e_conv[False] / 50
    # the correction term matters nearer the top kept mode: 0.5 .. 0.8 of it (measured
    # 34 %, 9.3 %, 4.0 %)
    w2 = np.linspace(0.5, 0.8, 60) * top
    conv2 = vp.Plate(**STEEL, loss_factor=0.05, inputs=pts, n_modes=10_000).substructure(w2)
    e2 = {r: err(p.substructure(w2).mobility(), conv2.mobility()) for r, p in few.items()}
    assert e2[True] < e2["static"] / 2 < e2[False] / 4


def test_static_flexibility_closed_form():
    """Centre of a square plate: 0.01160 F a^2 / D (Timoshenko & Woinowsky-Krieger, table
    of the simply supported plate under a central load); a long strip: the 1-D series
    (7/16) zeta(3) / pi^3 F a^2 / D; and, between distinct points, the double sum."""
    sq = vp.Plate(1.0, 1.0, 0.01, 2.1e11, 7850.0, inputs=[(0.5, 0.5)])
    assert abs(sq.static_flexibility()[0, 0] * D / 1.0**2 - 0.01160) < 1e-5
    zeta3 = 1.2020569031595942
    for lx, ly, pt in ((1.0, 20.0, (0.5, 10.0)), (20.0, 1.0, (10.0, 0.5))):
        strip = vp.Plate(lx, ly, 0.01, 2.1e11, 7850.0, inputs=[pt])
        assert abs(strip.static_flexibility()[0, 0] * D - 7 / 16 * zeta3 / np.pi**3) < 1e-9
    # distinct points: sum_mn phi phi / w^2 of 200 x 200 modes (tail ~1e-6 of it)
    plate = vp.Plate(**STEEL, inputs=[P1, P2, P3])
    G = plate.static_flexibility()
    m, n = np.meshgrid(np.arange(1, 401), np.arange(1, 401), indexing="ij")
    xy = np.array([P1, P2, P3])
    psi = (np.sin(np.pi * xy[:, 0, None, None] * m / 2.0)
           * np.sin(np.pi * xy[:, 1, None, None] * n / 1.5))
    k2 = (m * np.pi / 2.0) ** 2 + (n * np.pi / 1.5) ** 2
    brute = 4 / (2.0 * 1.5 * D) * np.einsum("imn,jmn,mn->ij", psi, psi, 1 / k2**2)
    off = ~np.eye(3, dtype=bool)
    np.testing.assert_allclose(G[off], brute[off], rtol=1e-5)
    # the driving points: the brute sum falls short by its 1/N tail, 0.2 %
    assert np.all(np.abs(np.diag(brute) / np.diag(G) - 1) < 3e-3)
    assert np.all(np.diag(brute) < np.diag(G))
    # R1 = sum over the truncated modes of phi phi / w^4 (terms ~ 1/k^8): a direct sum
    # over 1.7 million modes leaves ~1e-9 of it, for a plate longer along x or along y
    for lx, ly in ((2.0, 1.5), (1.5, 2.0)):
        pts = [(x * lx / 2.0, y * ly / 1.5) for x, y in (P1, P2, P3)]
        plate = vp.Plate(lx, ly, 0.01, 2.1e11, 7850.0, inputs=pts, n_modes=1000)
        _, R1 = plate.residual_flexibility()
        phi, wmn = textbook_modes(pts, 1300 * 1300, lx=lx, ly=ly, nmax=1300)
        direct = (phi[:, 1000:] / wmn[1000:] ** 4) @ phi[:, 1000:].T
        assert np.abs(R1 - direct).max() < 1e-8 * np.abs(R1).max()
    # residual of the kept modes: what the modes 61.. add, positive semi-definite
    R0, R1 = vp.Plate(**STEEL, inputs=[P1, P2, P3], n_modes=60).residual_flexibility()
    assert np.linalg.eigvalsh(R0).min() > 0 and np.linalg.eigvalsh(R1).min() > 0
    assert np.all(np.diag(R0) < 0.1 * np.diag(G))


def test_reciprocal_and_passive():
    plate = vp.Plate(**STEEL, loss_factor=0.02, inputs=[P1, (0.05, 0.7)],
                     outputs=[P2, P3, (2.0, 0.4)])
    w = vp.log_sweep(5.0, 2e4, 800)
    y = plate.substructure(w).mobility()
    assert np.array_equal(y, np.swapaxes(y, 1, 2))
    herm = 0.5 * (y + np.conj(np.swapaxes(y, 1, 2)))
    lam = np.linalg.eigvalsh(herm)
    assert lam.min() >= -1e-12 * np.abs(lam).max()
    d = np.diagonal(y, axis1=1, axis2=2)
    assert np.all(d[:, :4].real > 0)
    assert np.all(d[:, 4] == 0)  # a terminal on a supported edge does not move


def test_plate_in_a_chain_agrees_with_direct_and_by_hand():
    """A 20 kg machine on a 1e5 N/m mount on the plate."""
    plate = vp.Plate(**STEEL, loss_factor=0.05, inputs=[P1], name="deck")
    w = vp.log_sweep(10.0, 5000.0, 300)
    chain = vp.Chain([vp.Mass(20.0, ports=2), vp.Spring(1e5, 0.1), plate], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=[])
    ref = chain.solve(force_in=1.0, velocity_out=[], method="direct")
    np.testing.assert_allclose(res.interface_powers(), ref.interface_powers(), rtol=1e-9,
                               atol=1e-18)
    yp = plate.substructure(w).mobility()[:, 0, 0]
    v1 = 1 / (1j * w * 20.0 + 1 / (1j * w / (1e5 * (1 + 0.1j)) + yp))
    np.testing.assert_allclose(res.velocity(1)[:, 0], v1, rtol=1e-10)
    p_plate = res.power(3)
    assert np.all(p_plate > 0) and np.all(p_plate <= res.power(1) * (1 + 1e-12))


def test_plate_in_an_assembly():
    """Driven at one point, a 5 kg mass on a spring at another: the point mobility is
    Y_AA - Y_AB^2 / (Y_BB + Y_spring-mass)."""
    w = vp.log_sweep(20.0, 3000.0, 200)
    plate = vp.Plate(**STEEL, loss_factor=0.05, inputs=[P1], outputs=[P2], name="deck")
    asm = vp.Assembly(omega=w)
    asm.add(plate)
    asm.add(vp.Spring(2e5, 0.1, name="mount"))
    asm.add(vp.Mass(5.0, name="box"))
    asm.join("deck.w@(1.41 0.29)", "mount.in1")
    asm.join("mount.out1", "box.in1")
    asm.force("deck.w@(0.83 0.67)", 1.0)
    res = asm.solve()
    y = plate.substructure(w).mobility()
    ysm = 1j * w / (2e5 * (1 + 0.1j)) + 1 / (1j * w * 5.0)
    v = y[:, 0, 0] - y[:, 0, 1] * y[:, 1, 0] / (y[:, 1, 1] + ysm)
    np.testing.assert_allclose(res.velocity("deck.w@(0.83 0.67)"), v, rtol=1e-9)
    total = res.power_into("deck") + res.power_into("mount") + res.power_into("box")
    np.testing.assert_allclose(res.input_power(), total, rtol=1e-9)
    assert np.all(res.power_into("deck") > 0)


MODEL = """
title = "machine on a mount on a plate"
[sweep]
hz_min = 5.0
hz_max = 500.0
points = 120

[[substructure]]
name = "machine"
type = "mass"
mass = 20.0
ports = 2

[[substructure]]
name = "mount"
type = "spring"
stiffness = 1e5
loss_factor = 0.1

[[substructure]]
name = "deck"
type = "plate"
lx = 2.0
ly = 1.5
thickness = 0.01
youngs_modulus = 2.1e11
density = 7850.0
poisson = 0.3
loss_factor = 0.05
inputs = [[0.83, 0.67]]
n_modes = 80
residual = "static"

[boundary]
force_in = 1.0
velocity_out = []
"""


def test_model_file_plate(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(MODEL)
    spec = load_model(path)
    assert spec.chain[2].dofs == ("w@(0.83 0.67)",)
    res = spec.solve()
    w = spec.omega
    plate = vp.Plate(**STEEL, loss_factor=0.05, inputs=[P1], n_modes=80, residual="static")
    chain = vp.Chain([vp.Mass(20.0, ports=2), vp.Spring(1e5, 0.1), plate], omega=w)
    np.testing.assert_allclose(res.interface_powers(), chain.solve(force_in=1.0, velocity_out=[])
                               .interface_powers(), rtol=1e-12)


@pytest.mark.parametrize("line, match", [
    ("thicknes = 0.01", r"unknown key 'thicknes' \(did you mean 'thickness'\?\)"),
    ("inputs = [[2.5, 0.3]]", r"'deck'.*inputs\[0\] at \(x, y\) = \(2\.5, 0\.3\) m is off"),
    ("inputs = [0.5]", r"inputs\[0\] must be a point \[x, y\] in m"),
    ("inputs = [[0.5, true]]", r"inputs\[0\] must be a point"),
    ("outputs = 3", "outputs must be an array of points"),
    ('residual = "yes"', "residual must be true, false or \"static\""),
    ("n_modes = 0", "n_modes must be an integer in 1..10000"),
    ("n_modes = 2.5", "n_modes must be an integer"),
    ("lx = -2.0", "lx must be finite and > 0"),
    ('density = "steel"', "density must be a number"),
    ("poisson = 0.5", r"poisson must be in \(-1, 0\.5\)"),
    ("loss_factor = 12.0", r"loss_factor must be in \[0, 10\)"),
])
def test_model_file_refuses_bad_plates(tmp_path, line, match):
    key = line.split(" =")[0]
    head, deck = MODEL.split('name = "deck"')
    deck = "\n".join(ln for ln in deck.splitlines() if not ln.startswith(key + " ="))
    text = head + 'name = "deck"\n' + line + deck
    path = tmp_path / "m.toml"
    path.write_text(text)
    with pytest.raises(vp.ModelFileError, match=match) as info:
        load_model(path)
    assert "\n" not in str(info.value) and str(info.value).startswith("m.toml")


@pytest.mark.parametrize("kw, match", [
    (dict(lx=0.0), "plate 'p': lx must be finite and > 0"),
    (dict(ly=np.nan), "plate 'p': ly must be finite and > 0"),
    (dict(thickness=-0.01), "plate 'p': thickness must be finite and > 0"),
    (dict(youngs_modulus=None), "plate 'p': youngs_modulus must be a number"),
    (dict(poisson=True), "plate 'p': poisson must be a number"),
    (dict(poisson=-1.0), "plate 'p': poisson must be in"),
    (dict(inputs=[(0.5, 1.6)]), r"plate 'p': inputs\[0\] at \(x, y\) = \(0\.5, 1\.6\) m is off "
                                r"the plate \(0\.\.2 m, 0\.\.1\.5 m\)"),
    (dict(outputs=[(0.5,)]), r"plate 'p': outputs\[0\] must be a point \(x, y\)"),
    (dict(inputs="0.5,0.3"), "plate 'p': inputs must be a sequence of points"),
    (dict(inputs=[]), "plate 'p': needs at least one terminal"),
    (dict(n_modes=0), "plate 'p': n_modes must be an integer in 1..10000 or None"),
    (dict(n_modes=True), "plate 'p': n_modes must be an integer"),
    (dict(residual="yes"), "plate 'p': residual must be True, False or 'static'"),
    (dict(residual=1), "plate 'p': residual must be True, False or 'static'"),
    (dict(loss_factor=-0.1), "plate 'p': loss_factor must be finite and >= 0"),
    (dict(loss_factor=[0.1, 0.2]), "plate 'p': loss_factor must be one number"),
])
def test_bad_values_refused_in_one_line(kw, match):
    args = {**STEEL, "inputs": [P1], "name": "p", **kw}
    with pytest.raises(vp.InputError, match=match) as info:
        vp.Plate(**args).substructure(np.array([10.0, 100.0]))
    assert "\n" not in str(info.value)


def test_automatic_modes_follow_the_sweep():
    plate = vp.Plate(**STEEL, inputs=[P1])
    for wmax in (50.0, 2e3, 2e4):
        om = plate.natural_frequencies(wmax)
        assert np.all(np.diff(om) >= 0)
        ref = modal_sum([P1], 5000, np.array([1.0]), 0.0)[1]
        assert om.size == max(1, int(np.sum(ref <= 3 * wmax)))
    with pytest.raises(vp.InputError, match="n_modes=None picks the modes from the sweep"):
        plate.natural_frequencies()
    # a sweep beyond what 10 000 modes cover: bounded, with the warning
    big = vp.Plate(0.5, 0.5, 0.0005, 2.1e11, 7850.0, inputs=[(0.2, 0.3)])
    assert big.natural_frequencies(1e8).size == 10_000
    with pytest.warns(vp.NumericalWarning, match="runs past the highest kept mode"):
        big.substructure(np.array([1e3, 1e6]))


def test_thick_plate_warns():
    """Bending wavelength 2 pi (D / (m'' w^2))^(1/4) under 6 h: Kirchhoff is doubtful."""
    plate = vp.Plate(**STEEL, inputs=[P1], n_modes=50)
    w_thin = (2 * np.pi / (6 * 0.01)) ** 2 * np.sqrt(D / MPP)  # 27 kHz
    with pytest.warns(vp.NumericalWarning) as rec:  # and: past the highest kept mode
        plate.substructure(np.array([10.0, 1.01 * w_thin]))
    assert any("under 6 thicknesses" in str(r.message) for r in rec)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vp.Plate(**STEEL, inputs=[P1]).substructure(np.array([10.0, 0.99 * w_thin]))


def test_memory_estimate_and_bounded_working_memory(monkeypatch):
    import vibropower.core.limits as limits

    plate = vp.Plate(**STEEL, inputs=[P1, P2], outputs=[P3])
    assert limits.model_terminals(plate) == 3
    assert limits.model_modes(plate) == 0
    assert limits.model_modes(vp.Plate(**STEEL, inputs=[P1], n_modes=500)) == 500
    monkeypatch.setattr(limits, "MEMORY_LIMIT", 10_000_000)
    with pytest.raises(limits.MemoryLimitError, match="3 terminal DOFs on 100000 frequencies"):
        vp.Chain([plate], omega=vp.log_sweep(1.0, 1e3, 100_000))
    monkeypatch.setattr(limits, "MEMORY_LIMIT", None)
    # ~1000 modes on 8000 frequencies: one (nf, p) complex array alone would be 128 MB;
    # the sum runs over blocks of modes
    w = vp.hz_to_rad(np.linspace(500.0, 3400.0, 8000))
    one = vp.Plate(**STEEL, loss_factor=0.05, inputs=[P1])
    tracemalloc.start()
    one.substructure(w)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert one.natural_frequencies(w[-1]).size > 900
    assert peak < 30e6
