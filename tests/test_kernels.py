"""The frequency-last kernels, the chunked recursions and the rcond estimate."""

from __future__ import annotations

import numpy as np
import pytest
from chains import boundary, max_rel_diff, random_chain

import vibropower as vp
from vibropower.solvers import _linalg
from vibropower.solvers.kernels import eliminate, from_fl, matmul_fl, matvec_fl, solve_fl, to_fl


def _c(rng, *shape):
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


@pytest.mark.parametrize("r", [1, 2, 3, 6])
def test_eliminate_gives_solution_and_schur_complement(r):
    rng = np.random.default_rng(r)
    nf = 17
    A, B, C, D = _c(rng, nf, r, r), _c(rng, nf, r, 3), _c(rng, nf, 2, r), _c(rng, nf, 2, 3)
    M = to_fl(np.block([[A, B], [C, D]]))
    X, S, rc = eliminate(M, r)
    Xr = np.linalg.solve(A, B)
    assert np.allclose(from_fl(X), Xr, rtol=1e-11, atol=1e-11)
    assert np.allclose(from_fl(S), D - C @ Xr, rtol=1e-11, atol=1e-11)
    assert rc.shape == (nf,) and np.all((rc > 0) & (rc <= 1))


def test_eliminate_pivots_a_zero_leading_entry():
    # A[0, 0] = 0 at every frequency: no elimination without row exchanges.
    A = np.array([[0.0, 1.0], [1.0, 1.0]], dtype=complex)[None].repeat(4, axis=0)
    b = np.array([[1.0], [2.0]], dtype=complex)[None].repeat(4, axis=0)
    X, rc = solve_fl(to_fl(A), to_fl(b))
    assert np.allclose(from_fl(X)[:, :, 0], [1.0, 1.0])


def test_singular_block_reports_zero_rcond():
    A = np.zeros((3, 2, 2), dtype=complex)
    A[:, 0, 0] = 1.0
    A[0] = np.eye(2)
    with np.errstate(all="ignore"):
        X, rc = solve_fl(to_fl(A), to_fl(np.ones((3, 2, 1), complex)))
    assert rc[0] > 0.5 and np.all(rc[1:] == 0)


def test_frequency_last_products():
    rng = np.random.default_rng(0)
    A, B, x = _c(rng, 5, 3, 4), _c(rng, 5, 4, 2), _c(rng, 5, 4)
    assert np.allclose(from_fl(matmul_fl(to_fl(A), to_fl(B))), A @ B)
    assert np.allclose(from_fl(matvec_fl(to_fl(A), to_fl(x))), np.einsum("fij,fj->fi", A, x))


@pytest.fixture(
    params=[(0, None), (2, 5), (8, 3), (2, None), (0, 4)],
    ids=["lapack", "small-r-chunked", "fl-kernel", "small-r", "lapack-chunked"],
)
def options(request):
    small, chunk = request.param
    old = dict(_linalg.OPTIONS)
    _linalg.OPTIONS.update(small_r=small, chunk_size=chunk)
    yield
    _linalg.OPTIONS.clear()
    _linalg.OPTIONS.update(old)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("method", ["emm", "eim"])
def test_progressive_matches_direct_for_every_backend(options, case, method):
    rng = np.random.default_rng(100 + case)
    omega = np.linspace(5.0, 400.0, 23)
    for trial in range(6):
        n = int(rng.integers(1, 6))
        sizes = rng.integers(1, 5, size=n + 1)
        kinds = rng.choice(["mobility", "impedance", "series"], size=n)
        chain = random_chain(rng, omega, sizes, kinds, blocked=case in (1, 2) and trial % 2)
        bc = boundary(rng, chain, case)
        ref = chain.solve(**bc, method="direct")
        for keep in (False, True):
            try:
                res = chain.solve(**bc, method=method, keep_matrices=keep)
            except vp.NotApplicableError:
                continue
            assert max(max_rel_diff(res, ref).values()) < 1e-9
            rc = res.matrices["rcond"]
            assert rc.shape == omega.shape and np.all((rc > 0) & (rc <= 1))


def test_kept_matrices_satisfy_the_emm_relation():
    rng = np.random.default_rng(7)
    omega = np.linspace(5.0, 300.0, 11)
    chain = random_chain(rng, omega, [2, 3, 3, 2], ["mobility", "series", "impedance"])
    res = chain.solve(**boundary(rng, chain, 1), method="emm", keep_matrices=True)
    w = res.velocity(4)
    for k in range(1, 5):
        Me, N = res.equivalent_mobility(k), res.velocity_transmissibility(k)
        pred = np.einsum("fij,fj->fi", Me, res.force(k)) + np.einsum("fij,fj->fi", N, w)
        assert np.allclose(pred, res.velocity(k), rtol=1e-9, atol=1e-14)


def test_rcond_flags_a_near_singular_step():
    # Two 1-DOF springs in mobility form whose sum nearly cancels at one frequency.
    omega = np.array([1.0, 2.0, 3.0])
    y1 = np.array([[[1.0, 1.0], [1.0, 1.0]]]) * np.array([1.0, 1.0, 1.0])[:, None, None]
    a = vp.Substructure.from_mobility(omega, y1 + 0.1 * np.eye(2), 1)
    m22 = np.array([1.0, 1.0, -1.1 + 1e-12])  # next stage's EMM cancels m22 at f = 2
    b = vp.Substructure.from_mobility(omega, m22[:, None, None] * np.ones((1, 1)), 1)
    _, _, mats = vp.solvers.solve_emm((a, b), "force", np.ones((3, 1)), "force",
                                      np.zeros((3, 0)))
    assert mats["rcond"][2] < 1e-9 < mats["rcond"][0]


@pytest.mark.parametrize("small", [0, 3])
def test_exactly_singular_step_raises_singular_system_error(small):
    old = dict(_linalg.OPTIONS)
    _linalg.OPTIONS.update(small_r=small)
    try:
        omega = np.array([1.0, 2.0])
        a = vp.Substructure.from_mobility(omega, np.array([[1.0, 1.0], [1.0, 1.1]]), 1)
        b = vp.Substructure.from_mobility(omega, np.array([[-1.1]]), 1)
        with pytest.raises(vp.SingularSystemError):
            vp.Chain([a, b]).solve(force_in=1.0, velocity_out=0, method="emm")
    finally:
        _linalg.OPTIONS.clear()
        _linalg.OPTIONS.update(old)
