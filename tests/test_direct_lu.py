"""The dense direct solve: its LU's rcond estimate, the reduced assembly system, and an
``auto`` path that depends on the system and the options only."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from chains import boundary, random_model_chain

import vibropower as vp
from vibropower.solvers import direct
from vibropower.solvers.assembly_direct import assemble_system, solve_assembly_direct

W = vp.log_sweep(1.0, 100.0, 5)


def true_rcond1(A: np.ndarray) -> np.ndarray:
    """``1 / (||A||_1 ||A^-1||_1)`` per matrix, from the explicit inverse (tests only)."""
    inv = np.linalg.inv(A)
    return 1.0 / (np.abs(A).sum(axis=1).max(axis=1) * np.abs(inv).sum(axis=1).max(axis=1))


def with_singular_values(rng, nf: int, n: int, sv: np.ndarray) -> np.ndarray:
    """``U diag(sv) V^H`` with random unitary U, V per matrix: cond_2 = sv.max/sv.min."""
    def unitary():
        q, _ = np.linalg.qr(rng.normal(size=(nf, n, n)) + 1j * rng.normal(size=(nf, n, n)))
        return q
    return unitary() * sv[None, None, :] @ unitary().conj().transpose(0, 2, 1)


def lu_solve(A: np.ndarray, b: np.ndarray):
    return direct._dense(np.ascontiguousarray(A.transpose(0, 2, 1)), b)


@pytest.mark.parametrize("n", [1, 4, 17, 60])
def test_rcond_estimate_within_a_factor_of_the_true_one_on_random_matrices(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(40, n, n)) + 1j * rng.normal(size=(40, n, n))
    b = rng.normal(size=(40, n)) + 1j * rng.normal(size=(40, n))
    x, rc = lu_solve(A, b)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-9,
                               atol=1e-9 * np.abs(x).max())
    ratio = rc / true_rcond1(A)
    # zgecon's estimate of ||A^-1||_1 is a lower bound, almost always within a factor 3
    assert np.all(ratio >= 1 - 1e-9) and np.all(ratio < 10), ratio


@pytest.mark.parametrize("cond", [1e4, 1e10, 1e15])
def test_rcond_estimate_within_a_factor_on_ill_conditioned_matrices(cond):
    rng = np.random.default_rng(int(np.log10(cond)))
    n = 30
    for sv in (np.geomspace(1.0, 1.0 / cond, n),  # graded
               np.r_[np.ones(n - 1), 1.0 / cond]):  # one near-null direction
        A = with_singular_values(rng, 20, n, sv)
        _, rc = lu_solve(A, np.ones((20, n), complex))
        ratio = rc / true_rcond1(A)
        assert np.all(ratio > 0.5) and np.all(ratio < 10), ratio


def test_exactly_singular_raises_and_non_finite_gives_rcond_zero():
    A = np.ones((2, 3, 3), complex)
    with pytest.raises(np.linalg.LinAlgError):
        lu_solve(A, np.ones((2, 3), complex))
    A = np.broadcast_to(np.eye(3, dtype=complex), (2, 3, 3)).copy()
    A[1, 0, 0] = np.nan
    x, rc = lu_solve(A, np.ones((2, 3), complex))
    assert rc[0] == 1.0 and rc[1] == 0.0 and np.all(np.isnan(x[1]))


def test_solve_coo_sums_duplicates_and_equals_a_dense_solve():
    rng = np.random.default_rng(3)
    nf, N, nnz = 7, 12, 200
    rows, cols = rng.integers(0, N, nnz), rng.integers(0, N, nnz)
    rows[:N], cols[:N] = np.arange(N), np.arange(N)  # a full diagonal: not singular
    vals = rng.normal(size=(nf, nnz)) + 1j * rng.normal(size=(nf, nnz))
    vals[:, :N] += 10.0
    b = rng.normal(size=(nf, N)) + 0j
    A = np.zeros((nf, N, N), complex)
    np.add.at(A, (slice(None), rows, cols), vals)
    x, rc = direct.solve_coo(rows, cols, vals, b)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-10)
    assert rc.shape == (nf,) and np.all((rc > 0) & (rc <= 1))


def test_blas_thread_setting_restored():
    fns = direct._blas_set_threads()
    if not fns:
        pytest.skip("not OpenBLAS")
    before = [fn(3) for fn in fns]  # read by setting (OpenBLAS has no local getter)
    try:
        with direct._one_blas_thread(), direct._one_blas_thread():  # nested
            pass
        assert [fn(3) for fn in fns] == [3] * len(fns)
    finally:
        for fn, old in zip(fns, before, strict=True):
            fn(old)


# -- the reduced assembly system ------------------------------------------------------
def full_solve(system):
    (rows, cols, vals), b = assemble_system(system)
    x, _ = direct.solve_coo(rows, cols, vals, b)
    N = system.n_dofs
    return x[:, :N], x[:, N:]


def test_reduced_system_equals_the_full_one_with_every_form():
    """Mobility, impedance (a singular spring impedance) and series parts in a loop,
    with a force and a prescribed velocity: the N-unknown system solves the 2N one."""
    w = W[:, None, None]
    z_spring = (2e4 * (1 + 0.1j) / (1j * w)) * np.array([[1.0, -1.0], [-1.0, 1.0]])
    parts = [vp.Mass(2.0, ports=2, name="m0").substructure(W),
             vp.Substructure.from_impedance(W, z_spring, 1, name="kz"),
             vp.Mass(1.0, ports=2, name="m1").substructure(W),
             vp.Spring(5e4, 0.05, ports=2, name="ks").substructure(W),
             vp.Spring(3e4, 0.2, ports=1, name="mount").substructure(W)]
    asm = vp.Assembly(W)
    for p in parts:
        asm.add(p)
    asm.join("m0.out1", "kz.in1")
    asm.join("kz.out1", "m1.in1")
    asm.join("m1.out1", "ks.in1")
    asm.join("ks.out1", "m0.in1", "mount.in1")  # closes the loop
    asm.force("m1.in1", 1.0)
    system = asm.system()
    F, V, rc = solve_assembly_direct(system)
    F2, V2 = full_solve(system)
    np.testing.assert_allclose(F, F2, rtol=1e-9, atol=1e-12 * np.abs(F2).max())
    np.testing.assert_allclose(V, V2, rtol=1e-9, atol=1e-12 * np.abs(V2).max())
    res = asm.solve()
    assert res.method == "direct" and res.check().ok and rc is not None


def test_near_singular_assembly_is_still_flagged():
    """Three points of a rigid body 1e-7 m off a line, with prescribed velocities: the
    forces are all but indeterminate (exactly collinear: exactly singular, in both the
    full and the reduced system).  rcond 2.8e-15 (reduced system, 1-norm estimate;
    the full system's 2.0e-15): flagged as before."""
    body = vp.RigidBody(10.0, vp.inertia_tensor(1, 1, 1),
                        inputs=[((-1.0, 0, 0), "z"), ((0.0, 1e-7, 0), "z"),
                                ((1.0, 0, 0), "z")], outputs=[], name="body")
    asm = vp.Assembly(W)
    asm.add(body)
    for d in asm.system().parts[0].dofs:
        asm.velocity(("body", d), 1.0)
    res = asm.solve(method="direct", check=False)
    assert np.all(res.rcond < 1e-12)
    assert any("near-singular" in m for m in res.check().messages)


# -- the path of method="auto" --------------------------------------------------------
#: A model chain as an assembly (random_model_chain, seed 131, case 3) whose estimated
#: power error is 3.3e-4 on the numpy path and 2.5e-3 on the compiled one, around the
#: audit's 1e-3: once the chain cost model had switched to the kernel, "auto" fell back to
#: the direct solve, in a fresh process it did not.
CASE = """
import numpy as np, vibropower as vp
from chains import random_model_chain, boundary
rng = np.random.default_rng(131)
n, blocked = int(rng.integers(2, 11)), bool(rng.integers(0, 2))
chain = random_model_chain(rng, vp.log_sweep(10.0, 2000.0, 7), n, blocked)
asm = chain.to_assembly(**boundary(rng, chain, 3))
"""


def borderline():
    space: dict = {}
    exec(CASE, space)
    return space["asm"], space["chain"]


@pytest.mark.parametrize("work", [0.0, 2e6])  # the suite's (conftest), the default
def test_auto_takes_the_same_path_whatever_the_process_solved_before(monkeypatch, work):
    import warnings

    from vibropower.solvers import OPTIONS, backends, options
    from vibropower.solvers.backends import CostModel

    asm, chain = borderline()
    cost = CostModel()
    with warnings.catch_warnings(), options(numba_solve_work=work, cost_model=cost):
        warnings.simplefilter("ignore", vp.NumericalWarning)
        first = asm.solve()
        paths = [(first.method, first.notes)]
        # the state earlier solves leave: the cost model past its price, the kernel in
        cost.pay(1e30)
        if backends.get("numba").available():
            other = random_model_chain(np.random.default_rng(5), chain.omega, 4)
            other.solve(**boundary(np.random.default_rng(5), other, 1), backend="numba",
                        check=False)
        for _ in range(2):
            res = asm.solve()
            paths.append((res.method, res.notes))
        res = asm.solve(method="direct")
        res = asm.solve()
        paths.append((res.method, res.notes))
        opts = {k: v for k, v in OPTIONS.items() if k != "cost_model"}  # in a fresh process
    assert all(p == paths[0] for p in paths), paths
    if paths[0][0] == "direct":  # a fallback is always said
        assert paths[0][1]
    tests = str(Path(__file__).resolve().parent)
    code = (f"import sys, warnings; sys.path.insert(0, {tests!r}); "
            "warnings.simplefilter('ignore')\n"
            f"from vibropower.solvers import OPTIONS; OPTIONS.update({opts!r})\n") + CASE \
        + "res = asm.solve(); print(res.method, len(res.notes))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == [paths[0][0], str(len(paths[0][1]))]


def test_auto_backend_from_the_options_and_this_solve_alone():
    from vibropower.solvers.settings import OPTIONS, backend_for_work, options

    assert backend_for_work(1e30, OPTIONS.snapshot(numba=False)) == "numpy"
    from vibropower.solvers.backends import CostModel

    assert backend_for_work(1e6, OPTIONS.snapshot(numba="auto", numba_solve_work=2e6,
                                                  cost_model=CostModel(price=0))) == "numpy"
    with options(numba_solve_work=0.0):
        expect = "numba" if _has_numba() else "numpy"
        assert backend_for_work(1.0, OPTIONS.snapshot()) == expect


def _has_numba() -> bool:
    try:
        import vibropower.solvers._numba  # noqa: F401
    except ImportError:
        return False
    return True


def test_dense_solve_on_workers_equals_one_worker_bit_for_bit():
    from vibropower.solvers import options

    rng = np.random.default_rng(11)
    nf, N, nnz = 300, 20, 150
    rows = np.r_[np.arange(N), rng.integers(0, N, nnz)]
    cols = np.r_[np.arange(N), rng.integers(0, N, nnz)]
    vals = rng.normal(size=(nf, rows.size)) + 1j * rng.normal(size=(nf, rows.size))
    b = rng.normal(size=(nf, N)) + 0j
    with options(workers=1):
        one = direct.solve_coo(rows, cols, vals, b)
    with options(workers=2):
        two = direct.solve_coo(rows, cols, vals, b)
    assert np.array_equal(one[0], two[0]) and np.array_equal(one[1], two[1])


def test_the_sparse_path_estimates_the_condition_too():
    """Above DENSE_LIMIT unknowns the sparse LU reported no rcond at all, so a near-singular
    loop (23 % off at 1604 unknowns) went unflagged (issue 21, item 2)."""
    rng = np.random.default_rng(7)
    N, nf = direct.DENSE_LIMIT + 50, 3
    # a banded sparse matrix, then one frequency made nearly singular, one exactly
    offsets = (-2, -1, 0, 1, 2)
    rows = np.concatenate([np.arange(max(0, -k), N - max(0, k)) for k in offsets])
    cols = np.concatenate([np.arange(max(0, k), N - max(0, -k)) for k in offsets])
    vals = rng.normal(size=(nf, rows.size)) + 1j * rng.normal(size=(nf, rows.size))
    vals[:, rows == cols] += 8.0  # diagonally dominant: well conditioned
    A = np.zeros((nf, N, N), complex)
    for f in range(nf):
        np.add.at(A[f], (rows, cols), vals[f])
    # frequency 1: one row scaled to 1e-13 of the others (a near-null direction)
    near = rows == 5
    vals[1, near] *= 1e-13
    A[1, 5] *= 1e-13
    vals[2, (rows == 7) | (cols == 7)] = 0.0  # row and column 7 empty: exactly singular
    b = rng.normal(size=(nf, N)) + 1j * rng.normal(size=(nf, N))
    x, rc = direct._sparse_solves(rows, cols, vals, b, N)
    np.testing.assert_allclose(x[0], np.linalg.solve(A[0], b[0]), rtol=1e-10, atol=1e-12)
    ratio = rc[:2] / true_rcond1(A[:2])
    assert np.all(ratio > 0.5) and np.all(ratio < 10), ratio
    assert rc[0] > 1e-3 and rc[1] < 1e-12  # the near-singular one is flagged
    assert rc[2] == 0.0 and np.all(np.isnan(x[2]))  # the singular one: NaN, rcond 0
    # through solve_coo (equilibrated), the estimate is returned, not None
    _, rc_coo = direct.solve_coo(rows, cols, vals[:2], b[:2])
    assert rc_coo is not None and rc_coo.shape == (2,) and rc_coo[0] > 1e-3
