"""Sources as parts of assemblies (issue 22, item 3): the Norton equivalent on any receiver.

The benchmark: a plate source driven at two internal points the inverse never sees
stands on four mounts (springs) on a receiver plate; vibropower's own assembly solve
gives the responses at 8 indicators on the receiver (2x the 4 interface forces) and the
FRFs from the interface to them.  The blocked forces found from them must be those of a
direct solve with the interface held, and the source, carried to a second, different
receiver on its own mounts, must put into it the power the full model does.
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vibropower as vp

W = vp.hz_to_rad(np.geomspace(20.0, 500.0, 80))
FEET = [(0.1, 0.1), (0.5, 0.1), (0.1, 0.3), (0.5, 0.3)]
INDICATORS = [(0.62, 0.45), (1.2, 0.42), (0.8, 0.8), (1.0, 0.3), (0.55, 0.75), (1.3, 0.66),
              (0.9, 0.6), (0.75, 0.35)]


@contextlib.contextmanager
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        yield


def _source_plate():
    return vp.Plate(0.6, 0.4, 0.008, 2.1e11, 7850.0, 0.3, 0.02,
                    inputs=[(0.23, 0.17), (0.41, 0.26)], outputs=FEET, name="src")


def _receivers():
    first = vp.Plate(2.0, 1.5, 0.012, 2.1e11, 7850.0, 0.3, 0.03,
                     inputs=[(0.7, 0.5), (1.1, 0.5), (0.7, 0.7), (1.1, 0.7), *INDICATORS],
                     name="recv")
    second = vp.Plate(1.4, 1.1, 0.010, 2.1e11, 7850.0, 0.3, 0.015,
                      inputs=[(0.3, 0.35), (0.7, 0.35), (0.3, 0.55), (0.7, 0.55)],
                      name="recv2")
    return first, second


MOUNTS = [vp.Spring(1e7, 0.1, ports=2, name=f"mount{k}") for k in range(4)]


def _installed(source, receiver, loads=(), w=W):
    """``source`` (a plate or a vp.Source, named "src") on the four mounts on ``receiver``."""
    asm = vp.Assembly(w)
    asm.add(source)
    interface = (_source_plate().substructure(w).dofs[2:] if not isinstance(source, vp.Source)
                 else source.dofs)
    for m in MOUNTS:
        asm.add(m)
    asm.add(receiver)
    tops = receiver.substructure(w).dofs[:4]
    for k, m in enumerate(MOUNTS):
        asm.join(f"src.{interface[k]}", f"{m.name}.in1")
        asm.join(f"{m.name}.out1", f"{receiver.name}.{tops[k]}")
    for ref, value in loads:
        asm.force(ref, value)
    return asm


@pytest.fixture(scope="module")
def bench():
    """Forward simulation: drives, interface, indicators, F, u, H, the direct f_bl."""
    plate = _source_plate()
    s = plate.substructure(W)
    drives, interface = s.dofs[:2], s.dofs[2:]
    recv, recv2 = _receivers()
    ind = recv.substructure(W).dofs[4:]
    rng = np.random.default_rng(0)
    F = rng.normal(size=(W.size, 2)) + 1j * rng.normal(size=(W.size, 2))
    drive = [(f"src.{d}", F[:, k]) for k, d in enumerate(drives)]

    def at_indicators(loads):
        res = _installed(plate, recv, loads).solve()
        return np.column_stack([res.velocity(f"recv.{d}") for d in ind])

    u = at_indicators(drive)
    H = np.stack([at_indicators([(f"src.{c}", 1.0)]) for c in interface], axis=2)
    held = vp.Assembly(W)  # the source alone, its interface held still
    held.add(plate)
    for c in interface:
        held.velocity(f"src.{c}", 0.0)
    for ref, value in drive:
        held.force(ref, value)
    res = held.solve()
    # the force the source exerts on the constraint: minus the constraint's force on it
    f_direct = -np.column_stack([res.force(f"src.{c}") for c in interface])
    Ys = vp.Substructure.from_mobility(W, s.mobility()[:, 2:, 2:], 4, dofs=interface)
    return dict(plate=plate, drives=drives, interface=interface, ind=ind, F=F, drive=drive,
                u=u, H=H, f_direct=f_direct, Ys=Ys, recv=recv, recv2=recv2)


def _rel(a, b):
    return np.linalg.norm(a - b, axis=tuple(range(1, a.ndim))) / np.linalg.norm(
        b, axis=tuple(range(1, b.ndim)))


def test_in_situ_blocked_forces_on_four_mounts_equal_a_direct_blocked_solve(bench):
    frf = vp.FRF(W, bench["H"], bench["ind"], bench["interface"])
    with _quiet():
        bf = vp.blocked_forces(frf, vp.Spectrum(W, bench["u"], bench["ind"]), None)
    err = float(np.max(_rel(bf.values, bench["f_direct"])))
    print(f"in-situ blocked forces (8 indicators, 4 mounts) against the held source: {err:.2e}"
          f" (condition number {bf.condition.min():.3g}..{bf.condition.max():.3g})")
    assert err < 1e-8
    assert bf.condition.max() > 10  # not a trivially conditioned case


def test_the_source_on_a_second_receiver_gives_the_power_of_the_full_model(bench):
    frf = vp.FRF(W, bench["H"], bench["ind"], bench["interface"])
    with _quiet():
        bf = vp.blocked_forces(frf, vp.Spectrum(W, bench["u"], bench["ind"]), None)
    src = vp.Source("src", bench["Ys"], bf)
    recv2 = bench["recv2"]
    pred = _installed(src, recv2).solve()
    full = _installed(bench["plate"], recv2, bench["drive"]).solve()
    parts = ["recv2", *(m.name for m in MOUNTS)]
    errs = {p: float(np.max(np.abs(pred.power_into(p) - full.power_into(p))
                            / np.abs(full.power_into(p)))) for p in parts}
    print(f"power on the second receiver, source part against full model: {errs}")
    assert max(errs.values()) < 1e-8
    # what the source part absorbs is not the real source's: only the receiver side counts
    assert not np.allclose(pred.power_into("src"), full.power_into("src"), rtol=1e-3)
    # the installed-power function, the receiver side's mobility at the mount tops
    side = vp.Assembly(W)
    for m in MOUNTS:
        side.add(m)
    side.add(recv2)
    for k, m in enumerate(MOUNTS):
        side.join(f"{m.name}.out1", f"recv2.{recv2.substructure(W).dofs[k]}")
    yr = vp.sources.receiver_mobility(side, [f"{m.name}.in1" for m in MOUNTS],
                                      dofs=src.dofs)
    p_inst = vp.sources.installed_power(src, yr)
    into = sum(full.power_into(p) for p in parts)
    assert np.max(np.abs(p_inst.sum(axis=1) - into) / into) < 1e-8
    for k, m in enumerate(MOUNTS):  # per contact: the power through each mount's top
        assert np.allclose(p_inst[:, k], full.power(f"{m.name}.in1"), rtol=1e-8, atol=0)


def test_a_random_source_on_the_second_receiver_equals_the_full_random_model(bench):
    # partially coherent internal forces (rank 1 of 2 plus a little incoherent part)
    rng = np.random.default_rng(3)
    a = rng.normal(size=(W.size, 2, 1)) + 1j * rng.normal(size=(W.size, 2, 1))
    S_FF = a @ a.conj().transpose(0, 2, 1) + 0.1 * np.eye(2)
    H = bench["H"]
    # the indicators' response cross-spectrum: drives to indicators, from the full model
    plate, recv = bench["plate"], bench["recv"]
    T = np.stack([np.column_stack([_installed(plate, recv, [(f"src.{d}", 1.0)]).solve()
                                   .velocity(f"recv.{i}") for i in bench["ind"]])
                  for d in bench["drives"]], axis=2)
    S_uu = T @ S_FF @ T.conj().transpose(0, 2, 1)
    with _quiet():
        bf = vp.blocked_forces(vp.FRF(W, H, bench["ind"], bench["interface"]),
                               vp.CrossSpectrum(W, S_uu, bench["ind"]), None)
    src = vp.Source("src", bench["Ys"], bf)
    assert src.random and src.assembly_loads() == []
    pred = vp.random_power(_installed(src, bench["recv2"]), src.csd, at=src.refs())
    full = vp.random_power(_installed(plate, bench["recv2"]), S_FF,
                           at=[f"src.{d}" for d in bench["drives"]])
    err = float(np.max(np.abs(pred.power_into("recv2") - full.power_into("recv2"))
                       / full.power_into("recv2")))
    print(f"random source on the second receiver: mean power density error {err:.2e}")
    assert err < 1e-8


def test_with_20_db_noise_the_band_power_on_the_second_receiver_is_within_a_db(bench):
    # complex Gaussian noise at 20 dB SNR (per frequency, relative to the rms) on the FRFs
    # and the responses, 4 seeded draws; the band power into the second receiver of each
    # estimate by superposition of unit forces at the source part's DOFs
    Ys, recv2 = bench["Ys"], bench["recv2"]
    A, B = [], []
    for c in bench["interface"]:
        res = _installed(vp.Source("src", Ys, vp.Spectrum(W, np.eye(4)[[bench["interface"]
                                                                         .index(c)] * W.size],
                                                          bench["interface"], "force")),
                         recv2).solve()
        sl = res.part_slice("recv2")
        A.append(res.forces[:, sl])
        B.append(res.velocities[:, sl])
    A, B = np.stack(A, axis=2), np.stack(B, axis=2)

    def band(f):
        p = 0.5 * np.sum(np.real(np.conj(A @ f[..., None]) * (B @ f[..., None]))[..., 0], axis=1)
        return vp.band_power(W, p, partial="keep").values

    truth = band(bench["f_direct"])
    rng = np.random.default_rng(1)

    def noisy(x):
        axes = tuple(range(1, x.ndim))
        sigma = 0.1 * np.sqrt(np.mean(np.abs(x) ** 2, axis=axes, keepdims=True))
        return x + sigma * (rng.normal(size=x.shape) + 1j * rng.normal(size=x.shape)) / 2**0.5

    rules = [(None, None), ("tikhonov", None), ("tikhonov", "gcv"), ("tikhonov", "lcurve"),
             ("tsvd", "gcv")]
    err: dict = {r: [] for r in rules}
    best = []
    for _ in range(4):
        frf = vp.FRF(W, noisy(bench["H"]), bench["ind"], bench["interface"])
        ops = vp.Spectrum(W, noisy(bench["u"]), bench["ind"])
        with _quiet():
            for reg, rule in rules:
                bf = vp.blocked_forces(frf, ops, reg, rule)
                err[(reg, rule)].append(np.abs(10 * np.log10(band(bf.values) / truth)))
            grid = np.array([np.abs(10 * np.log10(band(vp.blocked_forces(
                frf, ops, "tikhonov", p).values) / truth)) for p in np.geomspace(1e-4, 1, 25)])
        best.append(grid.min(axis=0))
    best = np.array(best)
    summary = {f"{r[0]}/{r[1]}": (round(float(np.mean(e)), 2),
                                  f"{np.mean(np.array(e) <= best + 1):.0%}")
               for r, e in err.items()}
    print(f"20 dB SNR, 4 draws: mean |band error| dB and share within 1 dB of the best lambda: "
          f"{summary}")
    for (reg, rule), e in err.items():
        e = np.array(e)
        assert np.mean(e) < 0.8, (reg, rule)
        if rule != "gcv":  # every band, on average over the draws; GCV's lambda is too
            # large at 50-63 Hz (2-3 dB low there: docs/benchmarks.md); the default
            # (rule None: GCV capped at the L-curve's corner) is not
            assert np.all(np.mean(e, axis=0) < 2.0), (reg, rule)
        if reg is not None:  # the parameter chosen from the data, against hindsight
            assert np.mean(e <= best + 1) >= 0.85, (reg, rule)
    # the L-curve's corner and the default: worse than plain least squares by more than
    # 1 dB in at most 1 of 20 band-draws (1 of 60 here, at 63 Hz)
    for rule in ("lcurve", None):
        worse = np.array(err[("tikhonov", rule)]) > np.array(err[(None, None)]) + 1
        assert np.mean(worse) <= 0.05, rule


def test_the_free_velocity_is_the_unsupported_source_running(bench):
    # ISO 9611: v_f = Y_s f_bl, the velocity of the running source with nothing at its feet
    src = vp.Source("src", bench["Ys"], vp.Spectrum(W, bench["f_direct"], bench["interface"],
                                                     "force"))
    free = vp.Assembly(W)
    free.add(bench["plate"])
    for ref, value in bench["drive"]:
        free.force(ref, value)
    res = free.solve()
    v = np.column_stack([res.velocity(f"src.{c}") for c in bench["interface"]])
    vf = src.free_velocity()
    assert vf.dofs == src.dofs and vf.quantity == "velocity"
    assert float(np.max(_rel(vf.values, v))) < 1e-10
    pc = vp.sources.characteristic_power(src)
    ys = np.abs(np.diagonal(bench["Ys"].mobility(), axis1=1, axis2=2))
    assert np.allclose(pc, 0.5 * np.abs(v) ** 2 / ys, rtol=1e-10, atol=0)


def _one_contact(ys, yi, w):
    """A one-DOF source ``ys`` with a 1 N blocked force, joined to a receiver ``yi``."""
    ones = np.ones((w.size, 1, 1))
    source = vp.Source("s", vp.Substructure.from_mobility(w, ys * ones, 1, dofs=["c"]),
                       vp.Spectrum(w, np.ones(w.size), ["c"], "force"))
    receiver = vp.Substructure.from_mobility(w, yi * ones, 1, name="i", dofs=["c"])
    asm = vp.Assembly(w)
    asm.add(source)
    asm.add(receiver)
    asm.join("s.c", "i.c")
    return source, receiver, asm.solve()


def test_the_en12354_coupling_term_of_the_worked_example_through_a_coupled_model():
    w = vp.hz_to_rad(np.array([125.0, 250.0]))
    source, receiver, res = _one_contact(2e-4 + 1e-4j, 3e-5 + 1e-5j, w)
    p_c = vp.sources.characteristic_power(source)[:, 0]
    p_inst = res.power_into("i")
    d_c = 10 * np.log10(p_c / p_inst)
    print(f"coupling term, source 2e-4+1e-4j on receiver 3e-5+1e-5j: {d_c[0]:.3f} dB")
    assert np.allclose(np.round(d_c, 2), 9.86, atol=0)
    assert np.allclose(vp.sources.coupling_term(source, receiver)[:, 0], d_c, rtol=1e-12)
    assert np.allclose(vp.sources.installed_power(source, receiver)[:, 0], p_inst, rtol=1e-12)


def test_a_resiliently_mounted_mass_has_the_en12354_mobility_and_couples_by_it():
    # 120 kg on four 1e6 N/m springs (loss factor 0.1): the mobility at the feet, all
    # four joined and driven together, from an assembly of vibropower's own parts
    w = vp.hz_to_rad(np.array([10.0, 125.0, 250.0]))  # mounted resonance: 29 Hz
    asm = vp.Assembly(w)
    asm.add(vp.Mass(120.0, name="m"))
    for k in range(4):
        asm.add(vp.Spring(1e6, 0.1, ports=2, name=f"k{k}"))
    asm.join("m.in1", *[f"k{k}.in1" for k in range(4)])
    asm.join(*[f"k{k}.out1" for k in range(4)])
    asm.force("k0.out1", 1.0)
    Ys = asm.solve().velocity("k0.out1")
    print(f"mounted mass: |Y| = {abs(Ys[1]):.4g} m/(N s) at 125 Hz")
    assert f"{abs(Ys[1]):.3g}" == "0.000185"
    # below the mounted resonance the mass's mobility, above it the springs'
    assert abs(Ys[0] - 1 / (1j * w[0] * 120.0)) < 0.15 * abs(Ys[0])
    assert abs(Ys[1] - 1j * w[1] / 4e6 / (1 + 0.1j)) < 0.06 * abs(Ys[1])
    # as a source on a stiff floor (1e-6 m/(N s), real): the coupling term is the power
    # ratio of the coupled model
    source, _, res = _one_contact(Ys[:, None, None], 1e-6, w)
    d_c = vp.sources.coupling_term(source, 1e-6 * np.ones((w.size, 1, 1)))[:, 0]
    p_c = vp.sources.characteristic_power(source)[:, 0]
    assert np.allclose(p_c * 10 ** (-d_c / 10), res.power_into("i"), rtol=1e-12)


@settings(max_examples=40, deadline=None)
@given(ys=st.tuples(st.floats(1e-7, 1e-2), st.floats(-1e-2, 1e-2)),
       yr=st.tuples(st.floats(1e-7, 1e-2), st.floats(-1e-2, 1e-2)),
       f=st.tuples(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0)))
def test_one_contact_installed_power_is_the_characteristic_power_less_the_coupling_term(
        ys, yr, f):
    w = np.array([100.0])
    y_s, y_r, f_bl = complex(*ys), complex(*yr), complex(*f)
    source = vp.Source("s", vp.Substructure.from_mobility(w, [[[y_s]]], 1, dofs=["c"]),
                       vp.Spectrum(w, [f_bl], ["c"], "force"))
    p = vp.sources.installed_power(source, [[y_r]])[0, 0]
    # the receiver takes 1/2 |f|^2 Re Y_r with f = v_f / (Y_s + Y_r)
    assert p == pytest.approx(0.5 * abs(y_s * f_bl / (y_s + y_r)) ** 2 * y_r.real, rel=1e-9)
    p_c = vp.sources.characteristic_power(source)[0, 0]
    d_c = vp.sources.coupling_term(y_s, y_r)
    assert p_c * 10 ** (-d_c / 10) == pytest.approx(p, rel=1e-9, abs=1e-300)
    # (1e-300: a force of 1e-160 N gives subnormal powers, rounded to a few digits)
    assert p <= p_c * abs(y_s) * y_r.real / (y_s.real + y_r.real) ** 2 * (1 + 1e-9) + 1e-300


def test_a_rank_one_random_source_is_the_deterministic_source(bench):
    rng = np.random.default_rng(4)
    f = rng.normal(size=(W.size, 4)) + 1j * rng.normal(size=(W.size, 4))
    det = vp.Source("src", bench["Ys"], vp.Spectrum(W, f, bench["interface"], "force"))
    rnd = vp.Source("src", bench["Ys"], vp.Spectrum(W, f, bench["interface"], "force").cross())
    p_det = _installed(det, bench["recv2"]).solve().power_into("recv2")
    p_rnd = vp.random_power(_installed(rnd, bench["recv2"]), rnd.csd, at=rnd.refs())
    assert np.allclose(p_rnd.power_into("recv2"), p_det, rtol=1e-10, atol=0)
    S = rnd.free_velocity().values
    v = det.free_velocity().values
    assert np.allclose(S, v[:, :, None] * v[:, None, :].conj(), rtol=1e-12, atol=0)
    r2 = bench["recv2"].substructure(W)
    assert np.allclose(vp.sources.installed_power(rnd, r2), vp.sources.installed_power(det, r2),
                       rtol=1e-9, atol=1e-30)


def _refusal(call, culprit, exc=vp.InputError):
    with _quiet(), pytest.raises(exc) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and culprit in msg, msg


def test_bad_sources_are_refused_in_one_line(bench):
    Ys, dofs = bench["Ys"], bench["interface"]
    f = vp.Spectrum(W, bench["f_direct"], dofs, "force")
    _refusal(lambda: vp.Source("s", Ys, vp.Spectrum(W, bench["f_direct"], dofs)),
             "is a velocity spectrum: give forces")
    wrong = vp.Spectrum(W, bench["f_direct"], [*dofs[:3], "x"], "force")
    _refusal(lambda: vp.Source("s", Ys, wrong), "no force at 'w@(0.5 0.3)'; no mobility at 'x'")
    _refusal(lambda: vp.Source("s", Ys, vp.Spectrum(W * 1.01, f.values, dofs, "force")),
             "frequency grids of Source 's' mobility")
    _refusal(lambda: vp.Source("s.x", Ys, f), "contains '.'")
    _refusal(lambda: vp.Source("s", Ys, f.values), "must be a BlockedForces")
    C = np.broadcast_to(np.eye(4, dtype=complex), (W.size, 4, 4)).copy()
    skew, negative = C.copy(), C.copy()
    skew[:, 0, 1] = 0.5j
    negative[3, 2, 2] = -0.5
    _refusal(lambda: vp.Source("s", Ys, f, error_covariance=skew), "is not Hermitian")
    _refusal(lambda: vp.Source("s", Ys, f, error_covariance=negative),
             "is not positive semi-definite (eigenvalue -0.5 at")
    src = vp.Source("src", Ys, f)
    asm = vp.Assembly(W[:-1])
    asm.add(src)
    _refusal(asm.system, "its blocked forces are on 80 frequencies", vp.InterfaceError)
    deterministic = _installed(src, bench["recv2"])
    _refusal(lambda: vp.random_power(deterministic, np.eye(4), at=src.refs()),
             "has its own force at 'src.", vp.BoundaryError)
    _refusal(lambda: vp.sources.installed_power(src, np.eye(3)), "shape (80, 4, 4)")
    _refusal(lambda: vp.sources.receiver_mobility(deterministic, src.refs()),
             "has its own load at 'src.")


def test_a_model_as_the_free_mobility_is_evaluated_on_the_forces_grid():
    # a 2 kg rigid mass as the source, its one DOF "in1" driven by a 3 N blocked force,
    # on a grounded damper: every watt the force delivers goes into the damper
    w = np.array([5.0, 50.0])
    src = vp.Source("m", vp.Mass(2.0, name="anything"),
                    vp.Spectrum(w, 3.0 * np.ones(w.size), ["in1"], "force"))
    assert src.mobility.name == "m" and np.allclose(src.Y[:, 0, 0], 1 / (2j * w))
    asm = vp.Assembly(w)
    asm.add(src)
    asm.add(vp.Damper(10.0, ports=1, name="c"))
    asm.join("m.in1", "c.in1")
    res = asm.solve()
    # Norton: the damper's velocity is v_f / (1 + Y_s / Y_c), Y_c = 1 / c
    v = (3.0 / (2j * w)) / (1 + 10.0 / (2j * w))
    assert np.allclose(res.power_into("c"), 0.5 * 10.0 * np.abs(v) ** 2, rtol=1e-12, atol=0)
    assert np.allclose(vp.sources.installed_power(src, vp.Damper(10.0, ports=1))[:, 0],
                       res.power_into("c"), rtol=1e-12, atol=0)


# The noisy must-show on a layout that has well-conditioned bands: the close
# layout of benchmarks/bench_source_transfer.py (two indicators beside each of four stiff
# mounts on a damped receiver, ISO 20270's advice), 400 lines 20-2000 Hz (20 a band), 4
# seeded draws of 20 dB SNR complex Gaussian noise on the FRFs and on the responses.  The
# quantity is the third-octave band power into the second receiver, 10 log10(P / P_true).
# The bounds below hold for random seeds 1-5 of the noise (numbers in the comments: worst of them);
# with 10 lines a band the noise alone takes least squares past 1 dB now and then.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_source_transfer as transfer  # noqa: E402

_CLOSE_RULES = [(None, None, "frequency"), ("tikhonov", "gcv-lcurve", "frequency"),
                ("tikhonov", "gcv", "frequency"),
                ("tikhonov", "lcurve", "frequency"), ("tikhonov", "kfold", "frequency"),
                ("tsvd", "gcv", "frequency"), ("tsvd", "risk", "frequency")]


@pytest.fixture(scope="module")
def close_run():
    sys_ = transfer.system(transfer.grid("close", 400), "close")
    errors, best, cond, _, labels, corrected = transfer.run(sys_, draws=4, seed=1,
                                                            rules=_CLOSE_RULES, correct=True)
    return dict(errors=errors, best=best, cond=cond, labels=labels, corrected=corrected,
                efficiency=transfer.efficiency(sys_), system=sys_)


def test_the_close_layout_without_noise_is_exact(close_run):
    # the same premise as the spread layout's: in-situ blocked forces equal the source's
    # own Y_cc^-1 Y_cd F_d, and carried to the second receiver they give its power
    s = close_run["system"]
    frf = vp.FRF(s["w"], s["H"], s["ind"], s["interface"])
    with _quiet():
        bf = vp.blocked_forces(frf, vp.Spectrum(s["w"], s["u"], s["ind"]), None)
    err_f = float(np.max(_rel(bf.values, s["f_bl"])))
    err_p = float(np.max(np.abs(transfer.power(s, bf.values) - s["truth"]) / s["truth"]))
    print(f"close layout, noiseless: blocked forces {err_f:.1e}, power on the second "
          f"receiver {err_p:.1e}")
    assert err_f < 1e-8 and err_p < 1e-8


def test_the_close_layout_has_well_and_ill_conditioned_bands(close_run):
    cond = close_run["cond"]
    print("close layout, band condition numbers:",
          dict(zip(close_run["labels"], np.round(cond, 1).tolist(), strict=True)))
    assert np.sum(cond < 10) >= 8 and np.sum(cond >= 10) >= 10


def test_with_20_db_noise_well_conditioned_bands_are_within_a_db(close_run):
    errors, cond, eff = close_run["errors"], close_run["cond"], close_run["efficiency"]
    good = cond < 10
    # 630 Hz: well conditioned, but the blocked forces drive the second receiver with 1 %
    # of the power forces of their size would on average over directions (efficiency):
    # any force error then adds relatively much power, and least squares is 0.65-0.8 dB
    # high there on average, 1.6 dB in its worst draw, as every rule.  It is the
    # quantity's sensitivity, not the inverse's conditioning.
    quiet = eff < 0.05
    assert [lab for lab, q in zip(close_run["labels"], good & quiet, strict=True) if q] == ["630"]
    assert np.mean(errors[(None, None, "frequency")][:, good & quiet]) > 0.5
    rest = good & ~quiet
    for key, e in errors.items():
        a = np.abs(e[:, rest])
        if key[1] in ("gcv", "kfold") and key[0] == "tikhonov":
            # they regularise more: 1.26 dB at worst (200 Hz), once in 32 band-draws
            assert np.mean(a <= 1.0) >= 0.9 and np.all(a <= 1.5), key
        else:  # least squares, the L-curve, TSVD GCV and risk: 0.89 dB at worst
            assert np.all(a <= 1.0), key


def test_where_ill_conditioned_no_rule_is_worse_than_least_squares(close_run):
    errors, cond = close_run["errors"], close_run["cond"]
    ill = cond >= 10
    plain = np.abs(errors[(None, None, "frequency")])
    for key, e in errors.items():
        a = np.abs(e)
        # on the mean over the draws, never by more than 1 dB in any band
        assert np.all(a.mean(axis=0)[ill] <= plain.mean(axis=0)[ill] + 1.0), key
        # band-draw by band-draw, now and then: 1 of 48 at most (the L-curve: none with
        # this seed, one with seed 4)
        assert np.sum((a > plain + 1.0)[:, ill]) <= 1, key
    # the L-curve and the default (GCV capped at the corner's lambda): never, over
    # random seeds 1-5 of both layouts (plain GCV: 1-9 % of band-draws, docs/benchmarks.md)
    for rule in ("lcurve", "gcv-lcurve"):
        a = np.abs(errors[("tikhonov", rule, "frequency")])
        assert not np.any((a > plain + 1.0)[:, ill]), rule


def test_the_chosen_parameter_is_within_a_db_of_the_best_in_hindsight(close_run):
    # "best in hindsight": per band and draw the one parameter (a relative Tikhonov lambda
    # of 25 and least squares, or a TSVD count) whose band power into the second
    # receiver is nearest the truth; within 1 dB: |error| <= |best's error| + 1 dB
    # (95-100 % over random seeds 1-5)
    errors, best = close_run["errors"], close_run["best"]
    shares = {transfer.name(k): float(np.mean(np.abs(e) <= np.abs(best[k[0] or "tikhonov"])
                                              + 1.0)) for k, e in errors.items()}
    print(f"close layout, share of band-draws within 1 dB of the best in hindsight: {shares}")
    assert all(v >= 0.9 for v in shares.values()), shares


def test_the_noise_correction_does_not_meet_the_well_conditioned_target_either(close_run):
    # the band power less what the forces' own estimated error adds on average
    # (BlockedForces.covariance() through the same map, clipped at zero per frequency).
    # It removes the upward bias of the force error's variance, but not the FRF noise's
    # attenuation (errors in variables, second order), which nearly cancelled it: every
    # rule moves about 0.3 dB low, and at 630 Hz the draws scatter about as widely as
    # before (least squares -1.5..+0.2 dB corrected, +0.3..+1.3 plain).  Within 1 dB
    # where cond < 10: least squares 97 % plain, 94 % corrected (this random seed;
    # with random seed 2 and 8 draws 94 %, 96 %), so the target is not met
    errors, corrected, cond = close_run["errors"], close_run["corrected"], close_run["cond"]
    good = cond < 10
    plain = errors[(None, None, "frequency")]
    shares = {transfer.name(k): float(np.mean(np.abs(c[:, good]) <= 1.0))
              for k, c in corrected.items()}
    print(f"close layout, noise-corrected, share within 1 dB where cond < 10: {shares}")
    for key, c in corrected.items():
        floor = 0.85 if key[0] == "tikhonov" and key[1] in ("gcv", "kfold") else 0.9
        assert shares[transfer.name(key)] >= floor, key
        assert np.mean(c) < np.mean(errors[key]) - 0.15, key  # it moves low
        # where ill-conditioned, worse than plain (uncorrected) least squares by more
        # than 1 dB in at most 10 % of band-draws (2-9 %)
        assert np.mean((np.abs(c) > np.abs(plain) + 1.0)[:, ~good]) <= 0.12, key
    c630 = corrected[(None, None, "frequency")][:, close_run["labels"].index("630")]
    assert np.any(np.abs(c630) > 1.0)  # not every band-draw within 1 dB


@pytest.fixture(scope="module")
def close_run_1hz():
    # the close layout on an FFT analyser's grid, 1 Hz lines (1981 over 20-2000 Hz, 146
    # in the 630 Hz band), least squares and the default rule, the noise variances also
    # known (as a coherence gives the FRFs')
    sys_ = transfer.system(transfer.grid("close", 0, df=1.0), "close")
    rules = [(None, None, "frequency"), ("tikhonov", "gcv-lcurve", "frequency")]
    errors, _, cond, _, labels, corrected, given = transfer.run(
        sys_, draws=4, seed=1, rules=rules, correct=True, known=True)
    return dict(errors=errors, cond=cond, labels=labels, corrected=corrected, given=given)


def test_with_1_hz_lines_the_noise_correction_takes_630_hz_to_within_a_db(close_run_1hz):
    # more lines a band do not take the noise's power out (the bias of the plain power
    # at 630 Hz grows from +0.8 dB with 20 lines to +1.1..+1.7 dB with 146, every draw
    # above +0.8), but they average its estimate: the band power less the forces'
    # estimated error power (BlockedForces.covariance() from the residual) is within 1
    # dB in 97-100 % of well-conditioned band-draws (worst 1.53 dB, 630 Hz, random seed
    # 3), at 630 Hz -0.7..+0.3 dB on the mean over random seeds 1-5.  Not every draw:
    # the error's power there is 40 % of the band's and concentrated in a few lines, a
    # scatter of about 0.45 dB (0.42-0.46 dB over 300 draws) no estimator removes
    r = close_run_1hz
    good, i = r["cond"] < 10, r["labels"].index("630")
    for key, e in r["errors"].items():
        assert np.all(e[:, i] > 0.8) and np.mean(e[:, i]) > 1.0, key
        c = r["corrected"][key]
        assert np.mean(np.abs(c[:, good]) <= 1.0) >= 0.97, key
        assert np.max(np.abs(c[:, good])) < 1.6 and abs(np.mean(c[:, i])) < 0.75, key
        # the FRF noise's attenuation compensated and the known variances subtracted:
        # the mean over all bands nearer the truth (-0.02..-0.17 dB against
        # -0.20..-0.33), as often within 1 dB where well conditioned
        k = r["given"][(key, True, True)]
        assert np.mean(k) > np.mean(c) + 0.05 and np.mean(np.abs(k[:, good]) <= 1.0) >= 0.97, key


def test_noise_power_is_the_installed_power_of_the_error_covariance(bench):
    # the correction through vp.sources is the benchmark's: the power of a random source
    # of cross-spectrum C through the same coupling, and correct_noise subtracts it
    rng = np.random.default_rng(2)
    noisy = [x + 0.1 * np.sqrt(np.mean(np.abs(x) ** 2)) * rng.normal(size=x.shape)
             for x in (bench["H"], bench["u"])]
    with _quiet():
        bf = vp.blocked_forces(vp.FRF(W, noisy[0], bench["ind"], bench["interface"]),
                               vp.Spectrum(W, noisy[1], bench["ind"]), None)
    src = vp.Source("src", bench["Ys"], bf)
    assert np.allclose(src.error_covariance, bf.covariance(), rtol=1e-14, atol=0)
    Yr = np.stack([np.eye(4) * (1e-6 + 2e-6j)] * W.size)  # any passive receiver will do
    N = vp.sources.noise_power(src, Yr)
    as_random = vp.Source("src", bench["Ys"], vp.CrossSpectrum(W, bf.covariance(),
                                                               bench["interface"], "force"))
    assert np.allclose(N, vp.sources.installed_power(as_random, Yr), rtol=1e-12, atol=0)
    assert np.all(N.sum(axis=1) >= 0)
    P, Pc = vp.sources.installed_power(src, Yr), vp.sources.installed_power(src, Yr, True)
    keep = (P - N).sum(axis=1) >= 0
    assert np.allclose(Pc[keep], (P - N)[keep], rtol=1e-12, atol=0)
    assert np.all(Pc[~keep] == 0)
    with pytest.raises(vp.InputError, match="no error covariance"):
        vp.sources.noise_power(as_random, Yr)


def test_with_the_variances_known_the_corrected_power_is_unbiased_in_the_mean(close_run):
    # E[P(f_hat) - N], summed over the lines, against the truth over 3000 seeded draws at
    # the close layout's 630 Hz lines (its well-conditioned band whose forces drive the
    # second receiver least, N a third of P there), the draws stacked along the frequency
    # axis (each draw's 20 lines on their own stretch of a placeholder grid), one inverse
    # for all.  The forces compensated for the FRF noise's attenuation (frf_noise) and N
    # from the known variances: the FRF term of covariance() weighs |f_j|^2, estimated by
    # |f_hat_j|^2 - C_jj (E|f_hat_j|^2 = |f_j|^2 + C_jj).  With |f_hat_j|^2 alone it
    # over-subtracts: -0.19..-0.23 dB (4-5 % of P) over random seeds 1-5, against
    # -0.05..-0.01 dB now (standard error 0.025 dB).  FRF noise at 17 dB, responses at 20
    # dB: at 20 dB on both the over-subtraction is 1 % of P (-0.04 dB), too small to
    # resolve quickly.
    s = transfer.band_lines(close_run["system"], "630")
    draws, lines = 3000, s["H"].shape[0]
    vh = np.tile(np.mean(np.abs(s["H"]) ** 2, axis=(1, 2)) * 10 ** -1.7, draws)
    vu = np.tile(np.mean(np.abs(s["u"]) ** 2, axis=1) * 10 ** -2.0, draws)
    rng = np.random.default_rng(1)

    def noisy(x, v):
        x = np.tile(x, (draws,) + (1,) * (x.ndim - 1))
        scale = np.sqrt(v).reshape((-1,) + (1,) * (x.ndim - 1)) / 2**0.5
        return x + scale * (rng.normal(size=x.shape) + 1j * rng.normal(size=x.shape))

    omega = np.arange(1.0, draws * lines + 1.0)
    frf = vp.FRF(omega, noisy(s["H"], vh), s["ind"], s["interface"])
    with _quiet():
        bf = vp.blocked_forces(frf, vp.Spectrum(omega, noisy(s["u"], vu), s["ind"]), None,
                               frf_noise=vh)
    C = bf.covariance(response_noise=vu, frf_noise=vh)
    rep = {k: np.tile(s[k], (draws, 1, 1)) for k in ("A", "B")}
    p = (transfer.power(rep, bf.values) - transfer.noise_power(rep, C)).reshape(draws, lines)
    ratio = p.sum(axis=1) / s["truth"].sum()
    mean_db, se_db = 10 * np.log10(ratio.mean()), 4.343 * ratio.std() / np.sqrt(draws)
    print(f"630 Hz lines, {draws} draws, known variances, compensated: E[P - N] / P "
          f"{mean_db:+.3f} dB (standard error {se_db:.3f} dB)")
    assert abs(mean_db) < 0.1
