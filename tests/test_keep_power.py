"""Chain.solve(keep="power"): the interface powers only, streamed, audited per chunk."""

import warnings

import numpy as np
import pytest
from chains import boundary, random_chain, random_model_chain

import vibropower as vp
from vibropower.solvers import OPTIONS
from vibropower.systems.system import restricted


def _pair(chain, bc, **kw):
    full = chain.solve(**bc, **kw)
    power = chain.solve(**bc, keep="power", **kw)
    return full, power


def _same_report(a, b):
    """Same findings; the numbers to round-off (the whole-sweep audit sums each interface
    array apart, a chunk's over the kernel's stacked outputs: another summation order).
    A keep="power" report ``a`` holds the per-frequency summaries of a full one."""
    if a.balance_residual.shape[1] == 1 and b.balance_residual.shape[1] != 1:
        b = vp.audit.checks.summarise(b)
    assert a.ok == b.ok and a.messages == b.messages
    np.testing.assert_allclose(a.balance_residual, b.balance_residual, rtol=0,
                               atol=1e-6 * vp.audit.checks.BALANCE_TOL)
    np.testing.assert_allclose(a.absorbed, b.absorbed, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(b.absorbed)))
    np.testing.assert_allclose(a.power_error, b.power_error, rtol=1e-6, atol=1e-15)


@pytest.mark.parametrize("numba", [True, False])
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_powers_and_audit_equal_the_full_solve(case, numba):
    rng = np.random.default_rng(10 + case)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 77), [3, 4, 2, 4, 3, 2],
                         ["mobility", "series", "impedance", "mobility", "mobility"])
    bc = boundary(rng, chain, case)
    with vp.options(numba=numba, chunk_size=20):  # several chunks
        full, power = _pair(chain, bc)
    assert power.kept == "power" and power.method == full.method
    np.testing.assert_allclose(power.interface_powers(), full.interface_powers(), rtol=1e-13,
                               atol=0)
    for k in range(1, chain.interface_sizes.__len__() + 1):
        np.testing.assert_array_equal(power.power(k), power.interface_powers()[:, k - 1])
    np.testing.assert_allclose(power.dissipated(2), full.dissipated(2), rtol=1e-12,
                               atol=1e-14 * np.max(np.abs(full.interface_powers())))
    np.testing.assert_array_equal(power.matrices["rcond"], full.matrices["rcond"])
    _same_report(power.check(), full.check())


def test_audit_findings_are_per_frequency_so_chunks_join_exactly():
    """Beams, rigid bodies and isolators (the robust velocity, doubtful frequencies):
    the chunked audit of a power-only solve is the audit of the whole sweep."""
    rng = np.random.default_rng(5)
    chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 40), 6, blocked=True)
    bc = boundary(rng, chain, 1)
    if chain.interface_sizes[-1] == 0:
        bc["velocity_out"] = 0
    full = chain.solve(**bc, check=False)
    power = chain.solve(**bc, keep="power", chunk_size=7, check=True)
    _same_report(power.check(), full.check())


def test_forces_and_velocities_say_they_were_not_kept():
    rng = np.random.default_rng(0)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2, 2], ["mobility"] * 2)
    res = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power")
    with pytest.raises(vp.InputError, match="forces were not kept.*keep='power'"):
        res.force(1)
    with pytest.raises(vp.InputError, match="velocities were not kept"):
        res.velocity(3)
    with pytest.raises(vp.InputError, match="interface must be in 1..3"):
        res.power(4)
    unchecked = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power", check=False)
    with pytest.raises(vp.InputError, match="check=False"):
        unchecked.check()
    with pytest.raises(vp.InputError, match="keep must be one of"):
        chain.solve(force_in=np.ones(2), velocity_out=0, keep="forces")
    with pytest.raises(vp.InputError, match="keep_matrices"):
        chain.solve(force_in=np.ones(2), velocity_out=0, keep="power", keep_matrices=True)


def test_power_only_warns_as_the_full_solve_and_falls_back_alike():
    """A non-passive substructure: the same warnings from both; and direct (method)."""
    omega = vp.log_sweep(1.0, 100.0, 30)
    Y = np.tile(np.array([[1.0, 0.5], [0.5, 1.0]], complex), (30, 1, 1))
    Y = Y * (-1.0 + 0.1j)  # negative real part: generates power
    chain = vp.Chain([vp.Substructure.from_mobility(omega, Y, 1, name="gen"),
                      vp.Substructure.from_mobility(omega, np.tile(np.eye(2, dtype=complex),
                                                                   (30, 1, 1)), 1, name="ok")])
    bc = {"force_in": 1.0, "velocity_out": 0}
    for method in ("auto", "direct"):
        with warnings.catch_warnings(record=True) as w_full:
            warnings.simplefilter("always")
            full = chain.solve(**bc, method=method)
        with warnings.catch_warnings(record=True) as w_pow:
            warnings.simplefilter("always")
            power = chain.solve(**bc, method=method, keep="power")
        assert [str(x.message) for x in w_full] == [str(x.message) for x in w_pow]
        assert any("non-passive" in str(x.message) for x in w_pow)
        assert power.method == full.method
        np.testing.assert_allclose(power.interface_powers(), full.interface_powers(), rtol=1e-12,
                                   atol=1e-300)


def test_workers_and_power_only_agree_bit_for_bit():
    pytest.importorskip("numba")
    rng = np.random.default_rng(2)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 300), [3, 3, 3, 3],
                         ["mobility"] * 3)
    bc = boundary(rng, chain, 1)
    with vp.options(numba=True):
        a = chain.solve(**bc, keep="power", workers=1)
        b = chain.solve(**bc, keep="power", workers=2)
    np.testing.assert_array_equal(a.interface_powers(), b.interface_powers())
    assert OPTIONS["numba"] == "auto"


def test_a_power_only_result_cannot_be_changed_through_its_accessors():
    rng = np.random.default_rng(1)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2, 2], ["mobility"] * 2)
    res = chain.solve(force_in=np.ones(2), velocity_out=0, keep="power")
    before = res.interface_powers().copy()
    p = res.power(2)
    p[:] = 1e9  # the caller's copy
    assert np.array_equal(res.interface_powers(), before)
    with pytest.raises(ValueError, match="read-only"):
        res.interface_powers()[0, 0] = 1.0


def _long_chain(rng, nf=77):
    """Mobilities, series elements and impedances (EIM's shunts), long enough to cut."""
    kinds = ["mobility", "series", "impedance", "mobility", "mobility", "mobility", "series",
             "mobility", "mobility", "impedance", "mobility", "mobility", "series",
             "mobility"]
    sizes = [3, 4, 2, 4, 3, 2, 3, 3, 2, 2, 3, 4, 3, 3, 2]
    return random_chain(rng, vp.log_sweep(1.0, 1000.0, nf), sizes, kinds)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["emm", "eim"])
def test_the_chain_in_segments_gives_the_one_pass_powers_bit_for_bit(case, method,
                                                                      monkeypatch):
    """keep="power" on the kernel cuts the chain into segments (lane scratch of a
    segment, not of the chain): with segments of ~4 steps the powers, the rcond and the
    audit are those of one pass over the whole chain, bit for bit, and the powers those of
    the full solve to round-off."""
    pytest.importorskip("numba")
    from vibropower.solvers import emm

    rng = np.random.default_rng(40 + case)
    chain = _long_chain(rng)
    bc = boundary(rng, chain, case)
    out = {}
    for label, size in (("one", 1e12), ("cut", 2e3)):
        monkeypatch.setattr(emm, "SEGMENT_BYTES", size)
        with vp.options(numba=True), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out[label] = [chain.solve(**bc, method=method, keep="power", check=check)
                          for check in (False, True)]
    sizes = emm._sizes(emm.primal_links(chain.substructures))
    assert len(emm.segment_bounds(emm.primal_links(chain.substructures), sizes, 128,
                                  16)) > 3  # really cut
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = chain.solve(**bc, method=method)
    for one, cut in zip(out["one"], out["cut"], strict=True):
        np.testing.assert_array_equal(cut.interface_powers(), one.interface_powers())
        np.testing.assert_array_equal(cut.matrices["rcond"], one.matrices["rcond"])
        np.testing.assert_allclose(cut.interface_powers(), full.interface_powers(), rtol=1e-12,
                                   atol=1e-14 * np.max(np.abs(full.interface_powers())))
    a, b = out["one"][1].check(), out["cut"][1].check()
    assert a.messages == b.messages
    for name in ("balance_residual", "absorbed", "power_error"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    _same_report(b, full.check())


def test_segments_are_cut_after_mobilities_only(monkeypatch):
    from vibropower.solvers import emm
    from vibropower.solvers.step import Link

    monkeypatch.setattr(emm, "SEGMENT_BYTES", 2e4)
    y, c = np.zeros((4, 4, 4), complex), np.zeros((4, 2, 2), complex)
    kinds = ["mobility", "series", "series", "mobility", "shunt", "mobility"] * 20
    links = [Link(k, y if k == "mobility" else c, 2, f"s{i}") for i, k in enumerate(kinds)]
    bounds = emm.segment_bounds(links, [2] * (len(links) + 1), 16, 16)
    assert bounds[0] == 0 and bounds[-1] == len(links) and len(bounds) > 2
    assert all(a < b for a, b in zip(bounds, bounds[1:], strict=False))
    assert all(links[b - 1].kind == "mobility" for b in bounds[1:-1])


def test_the_backward_sweep_alone_gives_the_relation_at_interface_one():
    """emm_numba(back=True): V_1 = M_e F_1 + u with the full solve's F_1, V_1."""
    pytest.importorskip("numba")
    from vibropower.solvers import _linalg, _numba, emm

    rng = np.random.default_rng(3)
    chain = _long_chain(rng, nf=40)
    kind, start, kind_end, end = chain.boundary_values(**boundary(rng, chain, 3))
    links = emm.primal_links(chain.substructures)
    sizes = emm._sizes(links)
    F, V, _ = _numba.emm_numba(links, sizes, kind, start, kind_end, end, slice(None), True,
                               True, _linalg.CANCELLATION)
    Me, u = _numba.emm_numba(links, sizes, kind, start, kind_end, end, slice(None), True,
                             True, _linalg.CANCELLATION, back=True)
    np.testing.assert_allclose(np.einsum("fij,fj->fi", Me, F[0]) + u, V[0], rtol=1e-10,
                               atol=1e-12 * np.max(np.abs(V[0])))


def test_workers_and_segments_agree_bit_for_bit(monkeypatch):
    pytest.importorskip("numba")
    from vibropower.solvers import emm

    monkeypatch.setattr(emm, "SEGMENT_BYTES", 2e3)
    rng = np.random.default_rng(7)
    chain = _long_chain(rng, nf=300)
    bc = boundary(rng, chain, 2)
    with vp.options(numba=True), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = chain.solve(**bc, keep="power", workers=1, check=False)
        b = chain.solve(**bc, keep="power", workers=2, check=False)
    np.testing.assert_array_equal(a.interface_powers(), b.interface_powers())


@pytest.mark.parametrize("step", [7, 2, 3])  # 2 and 3: chunks as long as n and n + 1
def test_the_chunks_audit_summary_reports_as_the_whole_sweeps_audit(step):
    """Chunk by chunk, the summary holds no (n, nf) array (at n = 10^4, nf = 10^3 the
    residuals and absorbed powers were 160 MB of a keep="power" solve's 470 MB; issue 21,
    item 21), and its report says what the whole sweep's says, with the per-frequency
    summaries of its arrays."""
    from vibropower.audit import checks

    rng = np.random.default_rng(9)
    nf = 25
    chain = random_chain(rng, vp.log_sweep(1.0, 100.0, nf), [2, 3, 2, 2], ["mobility"] * 3)
    res = chain.solve(**boundary(rng, chain, 1), check=False)
    # corrupt a few values so that something is flagged (balance, passivity)
    forces = [f.copy() for f in res.interface_forces]
    forces[1][[3, 11, 20]] *= 1.05
    res = vp.systems.results.Result(res.omega, tuple(forces), res.interface_velocities, res.names,
                                    res.case, res.method, substructures=chain.substructures)
    summary = checks.AuditSummary(nf, 3)
    for lo in range(0, nf, step):
        idx = np.arange(lo, min(lo + step, nf))
        part = vp.systems.results.Result(res.omega[idx],
                                 tuple(f[idx] for f in res.interface_forces),
                                 tuple(v[idx] for v in res.interface_velocities), res.names,
                                 res.case,
                                 res.method, substructures=tuple(
                                     restricted(s, idx) for s in chain.substructures))
        summary.add(checks.audit_arrays(part), slice(lo, lo + idx.size))
    got = checks.report(res.omega, chain.substructures, res.method, summary, None)
    want = checks.summarise(checks.report(res.omega, chain.substructures, res.method,
                                          checks.audit_arrays(res), None))
    assert not want.ok and got.messages == want.messages
    for name in ("balance_residual", "absorbed", "power_error"):
        assert getattr(got, name).shape == (nf, 1)
        # each chunk's own sums: the whole sweep's to round-off
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12,
                                   atol=1e-30, err_msg=name)
    held = [v for v in vars(summary).values() if isinstance(v, np.ndarray)]
    assert max(a.size for a in held) <= nf  # nothing of n x nf


def _mobility_chain(rng, nf=77, n=14):
    sizes = [3, 4, 2, 4, 3, 2, 3, 3, 2, 2, 3, 4, 3, 3, 2, 3, 4, 2, 3, 3, 2][:n + 1]
    return random_chain(rng, vp.log_sweep(1.0, 1000.0, nf), sizes, ["mobility"] * n)


def _power_solves(chain, bc, monkeypatch, **kw):
    """``keep="power"`` with the audit from the norms of the values (a chain of
    mobilities, the default), and with the values themselves (``mode="fv"``), on chains
    cut into segments of ~4 steps; and how many chunks the first audited from norms."""
    from vibropower.audit import checks
    from vibropower.solvers import OPTIONS, emm
    from vibropower.solvers.backends import CostModel

    # the passes, built
    monkeypatch.setitem(OPTIONS._values, "cost_model", CostModel(price=0, audit_price=0))
    monkeypatch.setattr(emm, "SEGMENT_BYTES", 2e3)
    seen = []
    real = checks.audit_from_norms

    def spy(part, *a):
        out = real(part, *a)
        seen.append(out is not None)
        return out

    monkeypatch.setattr(checks, "audit_from_norms", spy)
    segments = emm.segment_chunks
    with vp.options(numba=True, chunk_size=20), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        by_norms = chain.solve(**bc, keep="power", **kw)
        monkeypatch.setattr(emm, "segment_chunks", lambda *a: segments(
            *a[:13], "fv" if a[13] == "norms" else a[13], *a[14:]))
        by_values = chain.solve(**bc, keep="power", **kw)
    return by_norms, by_values, seen


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_a_chain_of_mobilities_is_audited_from_norms_as_from_its_values(case, monkeypatch):
    """The kernel's chunks of a chain of mobilities carry the norms of their F and V, not
    the values (less memory): the audit is the one from the values bit for bit, and the
    full solve's to round-off.  Tiny boundary values: every sum of squares underflows,
    so every norm is taken from the values while a segment's are at hand."""
    pytest.importorskip("numba")
    rng = np.random.default_rng(60 + case)
    chain = _mobility_chain(rng)
    bc = {k: v * (1e-150 if k in ("force_in", "velocity_in") else 0.0)
          for k, v in boundary(rng, chain, case).items()} if case == 1 else \
        boundary(rng, chain, case)
    by_norms, by_values, seen = _power_solves(chain, bc, monkeypatch)
    assert seen and all(seen)  # every chunk audited from its norms
    a, b = by_norms.check(), by_values.check()
    assert a.messages == b.messages
    for name in ("balance_residual", "absorbed", "power_error"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(by_norms.interface_powers(), by_values.interface_powers())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = chain.solve(**bc)
    _same_report(a, full.check())


def test_an_audit_that_needs_the_values_solves_the_chunk_again(monkeypatch):
    """A chunk whose audit needs its F and V after all (here: values so large that their
    sums of squares overflow) is solved again with them: the report of the values."""
    pytest.importorskip("numba")
    rng = np.random.default_rng(8)
    chain = _mobility_chain(rng, nf=50)
    bc = {"force_in": 3e154 * boundary(rng, chain, 1)["force_in"], "velocity_out": 0}
    by_norms, by_values, seen = _power_solves(chain, bc, monkeypatch)
    assert not seen  # no chunk had its norms
    a, b = by_norms.check(), by_values.check()
    assert a.messages == b.messages
    for name in ("balance_residual", "absorbed", "power_error"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(by_norms.interface_powers(), by_values.interface_powers())
    assert by_norms.method == "emm" and np.all(np.isfinite(by_norms.interface_powers()))


def test_a_doubtful_frequency_is_estimated_from_the_values(monkeypatch):
    """Where the audit from norms declines (as at a doubtful frequency, whose error
    estimate re-solves from the values), the chunk is solved again with them."""
    pytest.importorskip("numba")
    from vibropower.audit import checks
    rng = np.random.default_rng(9)
    chain = _mobility_chain(rng, nf=45)
    bc = boundary(rng, chain, 2)
    ref, _, _ = _power_solves(chain, bc, monkeypatch)
    monkeypatch.undo()
    monkeypatch.setattr(checks, "audit_from_norms", lambda part, *a: None)
    again, _, seen = _power_solves(chain, bc, monkeypatch)
    assert seen and not any(seen)
    a, b = again.check(), ref.check()
    assert a.messages == b.messages
    for name in ("balance_residual", "absorbed", "power_error"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("bad", ["3", 0, -5, 2.5, True])
def test_a_bad_chunk_size_is_refused_in_one_line(bad):
    rng = np.random.default_rng(1)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2, 2], ["mobility"] * 2)
    for kw in ({}, {"keep": "power"}, {"keep": "power", "check": False}):
        with pytest.raises(vp.InputError, match="chunk_size must be an integer >= 1"):
            chain.solve(force_in=np.ones(2), velocity_out=0, chunk_size=bad, **kw)


@pytest.mark.parametrize("numba", [True, False])
@pytest.mark.parametrize("check", [True, False])
def test_power_only_chunks_are_the_callers_or_within_the_budget(numba, check, monkeypatch):
    """The caller's ``chunk_size`` is the chunk on every path; without it the numpy path
    chunks a power-only solve as the full one, within ``memory_budget`` (its recursion
    storage, not only its outputs, sets the chunk)."""
    if numba:
        pytest.importorskip("numba")
    from vibropower.solvers import emm

    rng = np.random.default_rng(2)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 300), [4, 4, 4, 4],
                         ["mobility"] * 3)
    bc = boundary(rng, chain, 1)
    real = emm.chunk_slices
    seen = []

    def spy(*a, **kw):
        out = real(*a, **kw)
        seen.append([s.stop - s.start for s in out])
        return out

    monkeypatch.setattr(emm, "chunk_slices", spy)
    with vp.options(numba=numba):
        chain.solve(**bc, keep="power", check=check, chunk_size=17)
        assert seen[-1][:-1] == [17] * 17
        if not numba:
            with vp.options(memory_budget=2e4):
                chain.solve(**bc, keep="power", check=check)
                power = seen[-1]
                chain.solve(**bc, check=check)
                assert power == seen[-1] and len(power) > 1


def test_a_power_only_result_plots_as_the_full_one_and_refuses_bad_interfaces():
    import matplotlib

    matplotlib.use("Agg")
    rng = np.random.default_rng(3)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 30), [3, 3, 3, 0],
                         ["mobility"] * 3)
    bc = {"force_in": np.ones(3), "velocity_out": np.zeros(0)}
    full, power = _pair(chain, bc)
    assert power.interface_sizes() == full.interface_sizes() == (3, 3, 3, 0)
    got, want = power.plot_power()[2], full.plot_power()[2]
    assert [x.get_label() for x in got] == [x.get_label() for x in want]
    for a, b in zip(got, want, strict=True):
        np.testing.assert_allclose(a.get_ydata(), b.get_ydata(), rtol=1e-12)
    for bad in ("a", True, 1.5, 0, 5):
        with pytest.raises(vp.InputError, match=r"interface must be in 1\.\.4"):
            power.power(bad)
        with pytest.raises(vp.InputError, match=r"substructure must be in 1\.\.3"):
            full.dissipated(bad if bad != 5 else 4)


def test_the_audit_of_a_long_keep_power_solve_holds_few_chunk_arrays(monkeypatch):
    """At n = 10^4, r = 6, nf = 10^3 the audit of a keep="power" solve may add only a
    few MB to its peak (issue 21, item 21: under 300 MB in all): each (n, chunk) array
    the audit holds is 1.3 MB there.  Traced peak of the audited solve less the
    unaudited one, in such arrays: 15.7 before the sums of squares were dropped with the
    norms (and the error estimate's zeros with them), 11.7 since."""
    import tracemalloc

    from vibropower.solvers.backends import CostModel

    pytest.importorskip("numba")
    monkeypatch.setitem(OPTIONS._values, "cost_model", CostModel(price=0, audit_price=0))
    rng = np.random.default_rng(21)
    nf, chunk, n = 32, 16, 3000
    pool = random_chain(rng, vp.log_sweep(1.0, 1000.0, nf), [3] * 5,
                        ["mobility"] * 4).substructures
    chain = vp.Chain([pool[k % 4] for k in range(n)])
    bc = boundary(rng, chain, 2)
    peak = {}
    with vp.options(numba=True, chunk_size=chunk), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        chain.solve(**bc, keep="power")  # the kernel and the audit's passes, loaded
        for check in (False, True):
            tracemalloc.start()
            res = chain.solve(**bc, keep="power", check=check)
            peak[check] = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
    assert res.check().ok
    held = (peak[True] - peak[False]) / (8.0 * n * chunk)
    assert 4 < held < 13, held
