"""The compiled (numba) EMM kernel against the numpy paths and the direct solve."""

import warnings

import numpy as np
import pytest
from chains import boundary, max_rel_diff, random_chain, random_model_chain

import vibropower as vp
from vibropower.solvers import OPTIONS

pytest.importorskip("numba")

W = vp.log_sweep(0.5, 2000.0, 9)
TOL = 1e-9


def _solve(chain, bc, numba, **kw):
    old = OPTIONS["numba"]
    OPTIONS["numba"] = numba
    try:
        return chain.solve(**bc, method="emm", **kw)
    finally:
        OPTIONS["numba"] = old


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_numba_equals_numpy_and_direct(seed, case):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    sizes = list(rng.integers(1, 7, n + 1))
    kinds = list(rng.choice(["mobility", "impedance", "series"], n))
    chain = random_chain(rng, W, sizes, kinds, blocked=bool(seed % 3 == 0))
    bc = boundary(rng, chain, case)
    try:
        ref = chain.solve(**bc, method="direct")
    except vp.SingularSystemError:
        assert case in (3, 4)
        return
    try:
        fast = _solve(chain, bc, True)
    except vp.NotApplicableError:
        assert chain[-1].form == "series"
        return
    slow = _solve(chain, bc, False)
    for res in (fast, slow):
        err = max_rel_diff(res, ref)
        assert max(err.values()) < TOL, err
    assert max(max_rel_diff(fast, slow).values()) < TOL
    rc_fast, rc_slow = fast.matrices["rcond"], slow.matrices["rcond"]
    assert rc_fast.shape == rc_slow.shape and np.all((rc_fast > 0) & (rc_fast <= 1))
    # same estimate up to the small-block kernels' pivot-based one (within a few x)
    assert np.all(np.abs(np.log10(rc_fast / rc_slow)) < 2)


@pytest.mark.parametrize("seed", range(6))
def test_numba_on_model_chains_with_isolators(seed):
    """Beams, rigid bodies, isolators (series) and a blocked end; the robust velocity rule."""
    rng = np.random.default_rng(100 + seed)
    chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 7), 6, blocked=seed % 2 == 0)
    bc = boundary(rng, chain, 1)
    if chain.interface_sizes[-1] == 0:
        bc["velocity_out"] = 0
    fast, slow = _solve(chain, bc, True), _solve(chain, bc, False)
    assert max(max_rel_diff(fast, slow).values()) < 1e-8


def test_numba_is_used_and_chunks_agree():
    rng = np.random.default_rng(7)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 50), [4, 5, 5, 3, 4],
                         ["mobility", "series", "impedance", "mobility"])
    bc = boundary(rng, chain, 2)
    import sys

    whole = _solve(chain, bc, True)
    assert "vibropower.solvers._numba" in sys.modules
    parts = _solve(chain, bc, True, chunk_size=7)
    assert max(max_rel_diff(parts, whole).values()) < 1e-14


def test_numba_singular_step_names_the_substructure():
    omega = vp.log_sweep(1.0, 10.0, 4)
    Y = np.zeros((4, 4, 4), complex)  # all-zero mobility: m22 + M_e = 0 at a fixed end
    subs = [vp.Substructure.from_mobility(omega, Y + np.eye(4), 2, name="good"),
            vp.Substructure.from_mobility(omega, Y, 2, name="dead")]
    chain = vp.Chain(subs)
    for numba in (True, False):
        with pytest.raises(vp.SingularSystemError, match="'dead'"):
            _solve(chain, {"force_in": np.ones(2), "velocity_out": 0}, numba)


def test_a_kernel_that_fails_to_build_falls_back_to_numpy_once(monkeypatch, fresh_numba):
    """A numba/LLVM failure (say an incompatible release) warns once, never raises."""
    from vibropower.solvers import _numba

    rng = np.random.default_rng(3)
    chain = random_chain(rng, W, [2, 3, 2], ["mobility", "mobility"])
    bc = boundary(rng, chain, 1)
    ref = _solve(chain, bc, False)

    def broken(*args, **kwargs):
        raise RuntimeError("LLVM ERROR: no such intrinsic\nmore detail")

    monkeypatch.setattr(_numba, "emm_numba", broken)
    with pytest.warns(RuntimeWarning, match="failed to build here .*no such intrinsic"):
        got = _solve(chain, bc, True)
    assert max(max_rel_diff(got, ref).values()) == 0.0
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _solve(chain, bc, True)  # already on the numpy paths: no second warning


def test_an_empty_sweep_streams_nothing_and_keeps_the_kernel():
    """nf = 0 through the streaming API is no build failure: no warning, kernel kept."""
    import warnings

    from vibropower.solvers import backends, emm

    rng = np.random.default_rng(4)
    chain = random_chain(rng, W, [2, 2, 2], ["mobility", "mobility"])
    empty = np.zeros((0, 2), complex)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert list(emm.emm_chunks(chain.substructures, "force", empty, "velocity", empty)) == []
    assert backends.get("numba").available()


def test_rcond_sees_ill_conditioning_that_unit_pivots_hide():
    """A 12x12 unit triangular m22 (cond ~9e3, every LU pivot 1) with m21 in its range:
    the pivot ratio says 1 and ||B|| / (||A|| ||X||) is O(1); the probe right-hand side
    gives ~1 / cond on both paths (the kernel said 0.42 with the pivot ratio alone)."""
    nf, ri, ro = 20, 2, 12
    omega = vp.log_sweep(1.0, 10.0, nf)
    rng = np.random.default_rng(0)
    U = np.eye(ro) - np.triu(np.ones((ro, ro)), 1)
    Y = np.zeros((nf, ri + ro, ri + ro), complex)
    Y[:, ri:, ri:] = U
    Y[:, ri:, :ri] = U @ (rng.normal(size=(ro, ri)) + 1j * rng.normal(size=(ro, ri)))
    Y[:, :ri, :ri] = 3 * np.eye(ri)
    Y[:, :ri, ri:] = 0.01 * rng.normal(size=(ri, ro))
    chain = vp.Chain([vp.Substructure.from_mobility(omega, Y, ri, name="S")])
    bc = {"force_in": np.ones(ri), "velocity_out": 0}
    fast, slow = _solve(chain, bc, True), _solve(chain, bc, False)
    rc_fast, rc_slow = fast.matrices["rcond"], slow.matrices["rcond"]
    assert np.all(rc_fast < 10 / np.linalg.cond(U))
    assert np.all(np.abs(np.log10(rc_fast / rc_slow)) < 1)  # U^-1 p here, A^-1 p there


def test_cost_model_rents_measured_time_and_buys_once_it_pays(monkeypatch, fresh_numba):
    """Under numba="auto" a chain runs on numpy until the measured numpy time paid, with
    this solve's predicted time added, reaches the price; then (and once loaded) the
    kernel.  Forcing, numpy and numba=False bypass the model."""
    from vibropower.solvers import backends
    from vibropower.solvers.backends import CostModel, Job
    from vibropower.solvers.settings import OPTIONS as OPTS

    monkeypatch.setattr(fresh_numba, "loaded", lambda: False)
    cost = CostModel(price=1.0, per_cube=0.0, per_step=1e-3)  # 1 ms per step-frequency
    opt = OPTS.snapshot(numba="auto", cost_model=cost)
    job = Job("chain", 100, (4, 4))  # predicted 0.2 s
    assert backends.choose("auto", job, opt).name == "numpy"
    cost.pay(0.5)
    assert backends.choose("auto", job, opt).name == "numpy"  # 0.5 + 0.2 < 1
    cost.pay(0.35)
    assert cost.rent == pytest.approx(0.85)
    assert backends.choose("auto", job, opt).name == "numba"  # 0.85 + 0.2 >= 1: it pays
    assert "kernel" in cost.bought
    assert backends.choose("auto", Job("chain", 1, (2,)), opt).name == "numba"  # bought
    # a job predicted to cost more than the price buys at once; the state is the model's
    fresh = CostModel(price=1.0, per_cube=0.0, per_step=1e-3)
    big = OPTS.snapshot(numba="auto", cost_model=fresh)
    assert backends.choose("auto", Job("chain", 1000, (4,)), big).name == "numba"
    small = OPTS.snapshot(numba="auto", cost_model=CostModel(price=1.0))
    assert backends.choose("auto", Job("chain", 10, (4,)), small).name == "numpy"
    # forcing the kernel bypasses the model; numpy and False never use it
    assert backends.choose("auto", job, OPTS.snapshot(numba=True, cost_model=CostModel())
                           ).name == "numba"
    assert backends.choose("numba", job, small).name == "numba"
    assert backends.choose("numpy", Job("chain", 10**9, (16,)), small).name == "numpy"
    assert backends.choose("auto", Job("chain", 10**9, (16,)),
                           OPTS.snapshot(numba=False)).name == "numpy"


def test_the_chain_pays_measured_numpy_time_as_rent(monkeypatch, fresh_numba):
    """A chain solved on numpy under auto adds its wall time to the cost model's rent;
    an explicit backend="numpy" pays none (it asked for numpy)."""
    from vibropower.solvers import options
    from vibropower.solvers.backends import CostModel

    monkeypatch.setattr(fresh_numba, "loaded", lambda: False)  # as in a fresh process
    rng = np.random.default_rng(7)
    chain = random_chain(rng, W, [2, 3, 2], ["mobility", "mobility"])
    bc = boundary(rng, chain, 1)
    cost = CostModel(price=1e9)
    with options(cost_model=cost):
        res = chain.solve(**bc, check=False)
        assert res.backend == "numpy" and cost.rent > 0
        paid = cost.rent
        chain.solve(**bc, check=False, backend="numpy")
        assert cost.rent == paid


def test_the_cost_model_refuses_bad_prices_and_options_refuse_other_objects():
    from vibropower.solvers import OPTIONS
    from vibropower.solvers.backends import CostModel

    with pytest.raises(vp.InputError, match="CostModel: price must be a number >= 0"):
        CostModel(price=-1)
    with pytest.raises(vp.InputError, match="'cost_model' must be a vibropower.solvers"):
        OPTIONS["cost_model"] = 4e8


def test_the_deprecated_work_threshold_becomes_a_price(monkeypatch):
    from vibropower.solvers import OPTIONS, options

    with pytest.warns(DeprecationWarning, match="numba_work"), options(numba_work=4e8):
        assert OPTIONS["cost_model"].price == pytest.approx(0.8)


def test_the_raft_demo_never_imports_numba():
    import subprocess
    import sys

    code = ("import sys; from vibropower.studies.raft import solve_raft; solve_raft(); "
            "assert 'numba' not in sys.modules, 'numba imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_first_compile_is_announced_once_on_stderr(monkeypatch, capsys):
    from vibropower.solvers import backends

    class Fake:
        __name__ = "fake"
        COMPILE_SECONDS = (10, 60)

        @staticmethod
        def is_cached():
            return False

    numba = backends.NumbaBackend()
    numba.announce(Fake)
    numba.announce(Fake)
    err = capsys.readouterr().err
    assert err.count("vibropower: compiling the solver kernel (first use") == 1
    Fake.is_cached = staticmethod(lambda: True)
    backends.NumbaBackend().announce(Fake)  # cached: nothing to say
    assert capsys.readouterr().err == ""


def test_is_cached_answers_without_compiling():
    from vibropower.solvers import _numba

    assert _numba.is_cached() in (True, False, None)


def test_each_kernel_specialisation_is_announced_once(monkeypatch, capsys):
    """The kernel compiles only the steps a chain needs (start solve, end force, shunts):
    each such specialisation that is not cached is announced once, the cached not."""
    from vibropower.solvers import backends

    cached = {(False, False, False)}

    class Fake:
        __name__ = "fake"
        COMPILE_SECONDS = (10, 60)

        @staticmethod
        def is_cached(which):
            return which in cached

    numba = backends.NumbaBackend()
    for which in [(False, False, False), (True, False, False), (True, False, False),
                  (True, True, True)]:
        numba.announce(Fake, which)
    assert capsys.readouterr().err.count("compiling the solver kernel") == 2


def test_specialisations_follow_the_chain():
    from vibropower.solvers import _numba
    from vibropower.solvers.step import Link

    y = np.zeros((1, 2, 2), complex)
    mob, shunt = Link("mobility", y, 1, "a"), Link("shunt", y[:, :1, :1], 1, "b")
    assert _numba.variant([mob], "force", "velocity") == (False, False, False)
    assert _numba.variant([mob, shunt], "velocity", "force") == (True, True, True)
    for which in [(False, False, False), (True, True, True)]:
        assert _numba.is_cached(which) in (True, False, None)


def _damped_chain(n: int):
    """n identical one-DOF two-ports passing on a thousandth of the force each, so that
    the forces far down the chain leave the normal range (below 2.2e-308) and reach 0."""
    w = vp.log_sweep(10.0, 1000.0, 160)  # 10 lane blocks: two workers' ranges
    Y = np.tile(np.array([[1.0, 1e-3], [1e-3, 1.0]]) * (1 + 0.1j), (w.size, 1, 1))
    part = vp.Substructure.from_mobility(w, Y, 1, name="S")
    return vp.Chain([part] * n)


def test_the_kernel_flushes_subnormals_and_restores_the_fp_mode():
    """Inside the kernel subnormal numbers are flushed to zero (x86 handles them in
    microcode, ~60x slower): where the numpy path's interface forces are subnormal the
    kernel's are exactly zero, elsewhere the two agree; the calling thread's and the
    worker threads' MXCSR is as before, after a result and after an exactly singular
    step."""
    import platform

    from vibropower.solvers import _numba

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("MXCSR is x86's")
    chain = _damped_chain(120)
    bc = {"force_in": 1.0, "velocity_out": 0.0}
    before = _numba.fp_mode()
    pool_before = [_numba._pool(2).submit(_numba.fp_mode).result() for _ in range(4)]
    fast = _solve(chain, bc, True, backend="numba", workers=2, check=False)
    slow = _solve(chain, bc, False, check=False)
    f = np.concatenate([np.abs(fast.force(k)) for k in range(1, len(chain) + 2)], axis=1)
    s = np.concatenate([np.abs(slow.force(k)) for k in range(1, len(chain) + 2)], axis=1)
    tiny = (s > 0) & (s < np.finfo(float).tiny)
    assert np.any(tiny)
    assert np.all(f[tiny] == 0)
    normal = s > 1e-290
    np.testing.assert_allclose(f[normal], s[normal], rtol=1e-8)
    assert _numba.fp_mode() & _numba.FTZ_DAZ == before & _numba.FTZ_DAZ == 0
    pool_after = [_numba._pool(2).submit(_numba.fp_mode).result() for _ in range(4)]
    assert [m & _numba.FTZ_DAZ for m in pool_after] == [m & _numba.FTZ_DAZ
                                                         for m in pool_before]
    with pytest.raises(vp.SingularSystemError):
        w = chain.omega[:40]  # one range: on this thread
        zero = vp.Chain([vp.Substructure.from_mobility(w, np.zeros((40, 2, 2), complex), 1,
                                                       name="Z")])
        zero.solve(force_in=1.0, velocity_out=0.0, method="emm", backend="numba")
    assert _numba.fp_mode() & _numba.FTZ_DAZ == 0


@pytest.mark.parametrize("scale", [1e-160, 1e-250, 1e160, 1e250])
@pytest.mark.parametrize("method", ["emm", "eim"])
def test_the_kernel_solves_matrices_of_any_scale(scale, method):
    """Mobilities scaled by ``scale`` (the forces prescribed as before): every velocity
    and power scales by it.  The kernel's pivots are ranked and inverted without
    ``|pivot|^2``, which underflows (to an 'exactly singular' pivot, under flush to zero)
    or overflows beyond about 1e+-154; and one tiny frequency among normal ones."""
    pytest.importorskip("numba")
    rng = np.random.default_rng(4)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 40), [3, 4, 2, 4, 3],
                         ["mobility"] * 4)
    bc = {"force_in": boundary(rng, chain, 1)["force_in"], "velocity_out": 0}
    ref = chain.solve(**bc, backend="numpy", method="emm", check=False).interface_powers()
    scaled = vp.Chain([vp.Substructure.from_mobility(s.omega, s.matrix * scale, s.n_in,
                                                     name=s.name)
                       for s in chain.substructures])
    got = scaled.solve(**bc, backend="numba", method=method, check=False)
    assert got.method == method
    # the rcond's norm ratio is NaN there (sums of squares under- and overflow): the
    # pivot ratio stays, where the NaN made it 1 ("well conditioned") before
    assert np.all(got.matrices["rcond"] < 1.0)
    np.testing.assert_allclose(got.interface_powers() / scale, ref, rtol=1e-12,
                               atol=1e-14 * np.max(np.abs(ref)))
    # one frequency scaled: the reviewer's case, where F_1 = 0 came back unflagged
    w = np.array([10.0, 20.0, 30.0])
    Y = np.tile(np.array([[2.0, 0.5], [0.5, 1.0]]) * (0.3 - 1j), (3, 1, 1))
    Y[1] *= scale
    one = vp.Chain([vp.Substructure.from_mobility(w, Y, 1, name="A")])
    res = one.solve(force_in=1.0, velocity_out=0, backend="numba", method=method)
    np.testing.assert_allclose(res.force(1)[:, 0], 1.0, rtol=1e-14)
    y = Y[0]  # V_2 = 0: F_2 = Y21/Y22 F_1 (taken unscaled: Y12 Y21 would underflow)
    blocked = (y[0, 0] - y[0, 1] * y[1, 0] / y[1, 1]) * np.array([1.0, scale, 1.0])
    np.testing.assert_allclose(res.power(1), 0.5 * np.real(blocked), rtol=1e-13)


def test_the_start_solve_keeps_its_rcond_at_any_scale():
    """A prescribed V_1 (the start solve): a nearly singular part flags the same rcond at
    scale 1e160 as at 1 (a NaN norm ratio made it 1.0 there)."""
    w = np.array([10.0, 20.0, 30.0, 40.0])
    base = np.array([[1, 1, 0], [1, 1 + 1e-13, 0], [0, 0, 1]]) * (0.3 - 1j)
    rc = []
    for scale in (1.0, 1e160):
        chain = vp.Chain([vp.Substructure.from_mobility(w, np.tile(base * scale, (4, 1, 1)),
                                                        2, name="A")])
        res = chain.solve(velocity_in=np.array([1.0, 2.0]) * scale, velocity_out=0,
                          backend="numba", method="emm", check=False)
        rc.append(res.matrices["rcond"].min())
    assert rc[0] < 1e-10 and rc[1] < 1e-6


def test_the_deprecated_key_warns_at_the_line_that_set_it_and_settings_hash():
    """Each way of setting numba_work names the caller's line; a snapshot hashes (its
    cost model is not compared); clear() starts a fresh cost model."""
    from vibropower.solvers import OPTIONS, options

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        saved = OPTIONS["cost_model"]
        try:
            OPTIONS["numba_work"] = 4e8
            OPTIONS.update(numba_work=4e8)
            OPTIONS.snapshot(numba_work=4e8)
            with options(numba_work=4e8):
                pass
        finally:
            OPTIONS["cost_model"] = saved
    deps = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    assert len(deps) == 4 and {w.filename for w in deps} == {__file__}
    assert hash(OPTIONS.snapshot()) == hash(OPTIONS.snapshot())
    from vibropower.solvers.settings import Options

    fresh = Options()
    fresh["cost_model"].pay(5.0)
    fresh.clear()
    assert fresh["cost_model"].rent == 0.0


def test_the_cost_model_is_shared_safely_between_threads_and_pickles():
    """The process's model is shared by every thread that solves (a user's pool, Dask's):
    its rent adds up exactly; it pickles (a settings snapshot sent to a worker), lock and
    all, with its state."""
    import pickle
    import threading

    from vibropower.solvers.backends import CostModel

    cost = CostModel(price=1e9)
    threads = [threading.Thread(target=lambda: [cost.pay(1.0) for _ in range(20000)])
               for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert cost.rent == 80000.0
    back = pickle.loads(pickle.dumps(cost))
    assert back.rent == cost.rent and back.price == cost.price
    back.pay(1.0)  # its own lock
    assert back.rent == 80001.0 and cost.rent == 80000.0
