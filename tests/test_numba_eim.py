"""EIM chains with series elements (the dual's shunts) on the compiled kernel."""

import numpy as np
import pytest
from chains import boundary, max_rel_diff, random_chain, random_model_chain

import vibropower as vp
from vibropower.solvers import OPTIONS

pytest.importorskip("numba")

W = vp.log_sweep(0.5, 2000.0, 37)


def _eim(chain, bc, numba, **kw):
    with vp.options(numba=numba):
        return chain.solve(**bc, method="eim", **kw)


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_shunts_on_the_kernel_equal_numpy_and_direct(seed, case):
    import sys

    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(2, 10))
    sizes = list(rng.integers(1, 7, n + 1))
    kinds = list(rng.choice(["impedance", "series", "mobility"], n))
    kinds[int(rng.integers(0, n))] = "series"
    chain = random_chain(rng, W, sizes, kinds, blocked=bool(seed % 3 == 0))
    bc = boundary(rng, chain, case)
    try:
        ref = chain.solve(**bc, method="direct")
    except vp.SingularSystemError:
        return
    try:
        slow = _eim(chain, bc, False)
    except (vp.NotApplicableError, vp.SingularSystemError):
        return
    fast = _eim(chain, bc, True)
    assert "vibropower.solvers._numba" in sys.modules
    assert max(max_rel_diff(fast, ref).values()) < 1e-8
    assert max(max_rel_diff(fast, slow).values()) < 1e-9
    rc_fast, rc_slow = fast.matrices["rcond"], slow.matrices["rcond"]
    assert np.all((rc_fast > 0) & (rc_fast <= 1))
    assert np.all(np.abs(np.log10(rc_fast / rc_slow)) < 2)
    for w in (1, 2):  # and threads: bit for bit
        again = _eim(chain, bc, True, workers=w)
        for a, b in zip(fast.interface_forces + fast.interface_velocities,
                        again.interface_forces + again.interface_velocities, strict=True):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(4))
def test_shunts_on_model_chains_with_isolators(seed):
    rng = np.random.default_rng(400 + seed)
    chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 9), 6, blocked=seed % 2 == 0)
    bc = boundary(rng, chain, 3)
    try:
        slow = _eim(chain, bc, False)
    except (vp.NotApplicableError, vp.SingularSystemError):
        return
    fast = _eim(chain, bc, True)
    assert max(max_rel_diff(fast, slow).values()) < 1e-8
    assert OPTIONS["numba"] == "auto"
