"""The compiled kernel on several worker threads: the same results, bit for bit."""

import numpy as np
import pytest
from chains import boundary, random_chain

import vibropower as vp
from vibropower.solvers import OPTIONS

pytest.importorskip("numba")


def _same(a, b):
    for x, y in zip(a.interface_forces + a.interface_velocities,
                    b.interface_forces + b.interface_velocities, strict=True):
        assert np.array_equal(x, y, equal_nan=True)
    assert np.array_equal(a.matrices["rcond"], b.matrices["rcond"])


@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("nf", [203, 64 * 4 + 5])
def test_workers_give_bit_identical_results(case, nf):
    """Ranges start on lane blocks, so every frequency sits on the lane it has serially
    (odd nf: a partial last block; EIM chains run the same kernel on the dual)."""
    rng = np.random.default_rng(case)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, nf), [3, 4, 2, 4, 3],
                         ["mobility", "series", "impedance", "mobility"])
    bc = boundary(rng, chain, case)
    method = "emm" if case in (1, 2) else "auto"
    one = chain.solve(**bc, method=method, backend="numba", workers=1)
    for w in (2, 3):
        _same(one, chain.solve(**bc, method=method, backend="numba", workers=w))
    # chunked and threaded at once
    _same(one, chain.solve(**bc, method=method, backend="numba", workers=2, chunk_size=150))


def test_split_covers_the_sweep_in_whole_lane_blocks():
    from vibropower.solvers import _numba

    L = _numba.LANES
    for nf in (0, 1, L, 4 * L, 8 * L - 1, 8 * L, 1000, 4001):
        for w in (1, 2, 3, 8):
            parts = _numba.split(nf, w)
            assert parts[0][0] == 0 and parts[-1][1] == nf
            assert all(a % L == 0 for a, _ in parts)
            assert all(b == c for (_, b), (c, _) in zip(parts, parts[1:], strict=False))
            assert len(parts) <= w and (len(parts) == 1 or
                                        all(-(-(b - a) // L) >= _numba.MIN_BLOCKS
                                                for a, b in parts))
    assert len(_numba.split(4000, 2)) == 2


def test_workers_singular_step_is_reported_as_serially():
    omega = vp.log_sweep(1.0, 10.0, 300)
    Y = np.tile(np.eye(4, dtype=complex), (300, 1, 1))
    Y[250:, 2:, 2:] = 0  # m22 singular only in the second worker's range
    Y[250:, 2:, :2] = 0
    subs = [vp.Substructure.from_mobility(omega, np.tile(np.eye(4, dtype=complex),
                                                         (300, 1, 1)), 2, name="good"),
            vp.Substructure.from_mobility(omega, Y, 2, name="dead")]
    chain = vp.Chain(subs)
    for w in (1, 2):
        with pytest.raises(vp.SingularSystemError, match="'dead'"):
            chain.solve(force_in=np.ones(2), velocity_out=0, method="emm", backend="numba",
                        workers=w)


def test_workers_option_is_validated_and_defaults_to_the_usable_cores():
    import os

    from vibropower.solvers.settings import Settings, usable_cores

    assert OPTIONS["workers"] == usable_cores() == len(os.sched_getaffinity(0))
    assert Settings().workers == usable_cores()
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(vp.InputError, match="workers"):
            OPTIONS["workers"] = bad
    with vp.options(workers=1):
        assert OPTIONS["workers"] == 1
    assert OPTIONS["workers"] == usable_cores()
    rng = np.random.default_rng(0)
    chain = random_chain(rng, vp.log_sweep(1.0, 10.0, 5), [2, 2], ["mobility"])
    with pytest.raises(vp.InputError, match="workers"):
        chain.solve(force_in=np.ones(2), velocity_out=0, workers=0)


def test_workers_are_fewer_where_their_scratch_exceeds_the_memory_budget():
    from vibropower.solvers.emm import _workers
    from vibropower.solvers.settings import OPTIONS as OPTS

    opt = OPTS.snapshot(workers=2)
    assert _workers(opt, [6] * 101, 16) == 2  # n = 100, r = 6: 1.4 MB each
    assert _workers(opt, [6] * 10_001, 16) == 1  # n = 10^4: 139 MB each
    assert _workers(OPTS.snapshot(workers=2, memory_budget=1e12), [6] * 10_001, 16) == 2
    assert _workers(OPTS.snapshot(workers=1), [1, 1], 16) == 1


def test_a_forked_child_solves_on_its_own_threads():
    """The parent's kept thread pool does not exist in a forked child (no deadlock)."""
    import multiprocessing as mp
    import sys

    if sys.platform != "linux":
        pytest.skip("fork start method")
    rng = np.random.default_rng(9)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 300), [2, 3, 2], ["mobility"] * 2)
    bc = boundary(rng, chain, 1)
    ref = chain.solve(**bc, backend="numba", workers=2)  # the parent's pool now exists
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        got = pool.apply_async(_child_powers, (chain, bc)).get(timeout=120)
    np.testing.assert_array_equal(got, ref.interface_powers())


def _child_powers(chain, bc):
    return chain.solve(**bc, backend="numba", workers=2).interface_powers()
