"""The audit's terms computed by the compiled kernel equal the audit's own reads."""

import numpy as np
import pytest
from chains import boundary, random_chain, random_model_chain

import vibropower as vp
from vibropower.audit import checks
from vibropower.systems.results import Result

pytest.importorskip("numba")

from types import SimpleNamespace  # noqa: E402

from vibropower.solvers import _numba_audit  # noqa: E402


@pytest.fixture(autouse=True)
def _compiled_passes(monkeypatch):
    """The compiled passes from the first audit on (a fresh process would audit in numpy
    until its work pays for their compile: NumbaBackend.audit_ready)."""
    from vibropower.solvers import OPTIONS
    from vibropower.solvers.backends import CostModel

    monkeypatch.setitem(OPTIONS._values, "cost_model", CostModel(price=0, audit_price=0))


def _bare(res):
    """The same result without the kernel's terms: the audit reads everything itself."""
    return Result(res.omega, res.interface_forces, res.interface_velocities, res.names,
                  res.case, res.method, res.matrices, res.notes, res.substructures)


def _compare(res):
    if res.terms is None or res.terms.own is None:  # EIM with series elements: numpy path (shunts)
        assert res.method == "eim" and any(s.form == "series" for s in res.substructures)
        return
    a, b = checks.check_result(res), checks.check_result(_bare(res))
    assert a.ok == b.ok and a.messages == b.messages
    np.testing.assert_allclose(a.balance_residual, b.balance_residual, rtol=0,
                               atol=1e-6 * checks.BALANCE_TOL)
    np.testing.assert_allclose(a.absorbed, b.absorbed, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(b.absorbed)))
    np.testing.assert_array_equal(a.power_error > 0, b.power_error > 0)
    Sz, Dq, valid, f2, v2, p = res.terms.own
    for k, s in enumerate(res.substructures):
        if valid[k]:
            np.testing.assert_allclose(Sz[k], np.linalg.norm(s.matrix, axis=(1, 2)),
                                       rtol=1e-13)
    for k in range(len(res.interface_forces)):
        np.testing.assert_allclose(np.sqrt(f2[k]), np.linalg.norm(res.interface_forces[k], axis=1),
                                   rtol=1e-13)
        np.testing.assert_allclose(np.sqrt(v2[k]),
                                   np.linalg.norm(res.interface_velocities[k], axis=1), rtol=1e-13)
        np.testing.assert_allclose(p[k], res.power(k + 1), rtol=1e-11,
                                   atol=1e-14 * np.max(np.abs(p)))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_kernel_terms_give_the_audit_of_the_matrix_reads(seed, case):
    """Mobility, impedance and series forms; EMM and EIM (the dual's terms)."""
    rng = np.random.default_rng(50 + seed)
    n = int(rng.integers(2, 9))
    sizes = list(rng.integers(1, 6, n + 1))
    kinds = list(rng.choice(["mobility", "impedance", "series"], n))
    chain = random_chain(rng, vp.log_sweep(0.5, 2000.0, 40), sizes, kinds)
    bc = boundary(rng, chain, case)
    for method in ("emm", "eim"):
        try:
            res = chain.solve(**bc, method=method, backend="numba", check=True)
        except (vp.NotApplicableError, vp.SingularSystemError):
            continue
        _compare(res)


@pytest.mark.parametrize("seed", range(4))
def test_kernel_terms_on_models_with_isolators_and_doubtful_frequencies(seed):
    rng = np.random.default_rng(200 + seed)
    chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 30), 6, blocked=seed % 2 == 0)
    bc = boundary(rng, chain, 1)
    if chain.interface_sizes[-1] == 0:
        bc["velocity_out"] = 0
    _compare(chain.solve(**bc, backend="numba"))


def test_huge_finite_values_are_finite_though_their_squares_overflow():
    omega = vp.log_sweep(1.0, 10.0, 20)
    Y = np.tile(np.eye(2, dtype=complex) * (1 + 1j), (20, 1, 1))
    chain = vp.Chain([vp.Substructure.from_mobility(omega, Y, 1, name="S")])
    res = chain.solve(force_in=1e200, velocity_out=0, backend="numba", check=False,
                      keep="all")
    res = chain.solve(force_in=1e200, velocity_out=0, backend="numba")
    assert np.all(np.isinf(res.terms.own[3][0]))  # |F_1|^2 overflows
    assert np.all(checks.finite_rows(res))
    _ = res.check()


#: The fields of an audit's Findings.
_FIELDS = ("finite", "resid", "absorbed", "bad", "gen", "err")


def _numpy_arrays(res, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(checks, "_compiled_audit", lambda *a, **k: None)
        return checks.audit_arrays(res)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_passes_are_the_numpy_audit_bit_for_bit(seed, monkeypatch):
    """solvers._numba_audit repeats the numpy audit's arithmetic operation for operation
    on the same kernel terms: every array equal, series and impedance rows included."""
    rng = np.random.default_rng(400 + seed)
    n = int(rng.integers(2, 12))
    sizes = list(rng.integers(1, 6, n + 1))
    kinds = list(rng.choice(["mobility", "mobility", "impedance", "series"], n))
    chain = random_chain(rng, vp.log_sweep(0.5, 2000.0, 70), sizes, kinds)
    bc = boundary(rng, chain, 1 + seed % 4)
    try:
        res = chain.solve(**bc, method="emm", backend="numba", check=False)
        res = chain.solve(**bc, method="emm", backend="numba")
    except (vp.NotApplicableError, vp.SingularSystemError):
        pytest.skip("not an EMM chain")
    assert res.terms is not None and res.terms.own is not None
    fast = checks._compiled_audit(res, checks.BALANCE_TOL)
    assert fast is not None
    slow = _numpy_arrays(res, monkeypatch)
    for key in _FIELDS:
        np.testing.assert_array_equal(getattr(fast, key), getattr(slow, key), err_msg=key)


def test_compiled_passes_leave_overflowing_sums_to_the_numpy_audit():
    omega = vp.log_sweep(1.0, 10.0, 20)
    Y = np.tile(np.eye(2, dtype=complex) * (1 + 1j), (20, 1, 1))
    chain = vp.Chain([vp.Substructure.from_mobility(omega, Y, 1, name="S")])
    res = chain.solve(force_in=1e200, velocity_out=0, backend="numba")
    assert checks._compiled_audit(res, checks.BALANCE_TOL) is None
    res = chain.solve(force_in=1.0, velocity_out=0, backend="numba")
    assert checks._compiled_audit(res, checks.BALANCE_TOL) is not None


@pytest.mark.parametrize("scale", [1e-150, 1e-145])
def test_compiled_passes_rescale_underflowing_sums_as_the_numpy_audit(scale, monkeypatch):
    """Sums of squares below 1e-280 (tiny forces far down a damped chain): the norms are
    recomputed from the values, here as in the numpy code (to rounding: the compiled pass
    scales the parts by the largest, numpy the moduli), with the same findings."""
    rng = np.random.default_rng(3)
    chain = random_chain(rng, vp.log_sweep(0.5, 2000.0, 80), [2, 3, 1, 3, 2],
                         ["mobility", "series", "mobility", "mobility"])
    res = chain.solve(force_in=scale * np.ones(2), velocity_out=0, backend="numba")
    f2 = res.terms.own[3]
    assert np.any((f2 > 0) & (f2 < 1e-280))
    fast = checks._compiled_audit(res, checks.BALANCE_TOL)
    slow = _numpy_arrays(res, monkeypatch)
    for key in _FIELDS:
        f, w = getattr(fast, key), getattr(slow, key)
        if w.dtype == bool:
            np.testing.assert_array_equal(f, w, err_msg=key)
        else:
            np.testing.assert_allclose(f, w, rtol=1e-14, atol=0, err_msg=key)


def test_compiled_passes_flag_a_corrupted_balance(monkeypatch):
    """A wrong own-matrix power in one substructure at two frequencies: both audits
    report the same substructure and frequencies."""
    rng = np.random.default_rng(7)
    chain = random_chain(rng, vp.log_sweep(0.5, 2000.0, 50), [2, 3, 3, 2],
                         ["mobility"] * 3)
    res = chain.solve(force_in=np.ones(2), velocity_out=0, backend="numba")
    Dq = res.terms.own[1]
    Dq[1, [5, 30]] *= 1.01
    a = checks.check_result(res)
    with monkeypatch.context() as m:
        m.setattr(checks, "_compiled_audit", lambda *a, **k: None)
        b = checks.check_result(res)
    assert not a.ok and a.messages == b.messages
    assert "2 frequencies" in a.messages[0] and repr(res.names[1]) in a.messages[0]


def test_audit_passes_compile_once_the_audits_would_have_paid_for_it(monkeypatch, capsys):
    """Rent or buy: not compiled, not cached -> the numpy audit until the process's audit
    work reaches the cost model's audit price; then compiled, said once on stderr."""
    from vibropower.solvers.backends import CostModel, NumbaBackend

    cost = CostModel(audit_price=1e6)
    monkeypatch.setattr(_numba_audit, "_audit", SimpleNamespace(signatures=[]))
    numba = NumbaBackend()
    numba._audit_cached = False
    assert not numba.audit_ready(4e5, cost)
    assert not numba.audit_ready(4e5, cost)
    assert capsys.readouterr().err == ""
    assert numba.audit_ready(4e5, cost)
    assert "compiling the audit's passes" in capsys.readouterr().err
    numba = NumbaBackend()
    numba._audit_cached = True
    assert numba.audit_ready(1.0, CostModel())  # in the cache: loaded, not compiled
    assert capsys.readouterr().err == ""


def test_a_power_only_solve_counts_its_audit_work_once_up_front(monkeypatch):
    """A ``keep="power"`` solve audits chunk by chunk, where the numpy audit's fixed
    work per call (CALL_WORK per substructure) dominates: its whole audit work is
    counted before the first chunk, so a solve whose audits would pay for the passes
    builds them at once (not after half its chunks), and no chunk counts twice."""
    from vibropower.solvers import emm

    rng = np.random.default_rng(5)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 64), [3] * 9, ["mobility"] * 8)
    bc = boundary(rng, chain, 1)
    monkeypatch.setattr(emm, "SEGMENT_BYTES", 2e3)
    from vibropower.solvers.backends import CostModel

    monkeypatch.setattr(_numba_audit, "_audit", SimpleNamespace(signatures=[]))
    monkeypatch.setattr(vp.solvers.backends.get("numba"), "_audit_cached", False)
    cost = CostModel(price=0, audit_price=1e9)
    with vp.options(numba=True, cost_model=cost):
        chain.solve(**bc, keep="power", chunk_size=16)  # 4 chunks, not built
    assert cost.audit_rent == _numba_audit.work(8, 64, 4) == 8 * (64 + 4 * 160)
    assert _numba_audit.work(8, 64, 4) > 8 * 64 * 10  # the calls' work dominates here
