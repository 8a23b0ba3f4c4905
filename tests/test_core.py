"""The one recursion core: the step records, interface sources, settings and backends."""

from __future__ import annotations

import numpy as np
import pytest
from chains import boundary, max_rel_diff, random_chain

import vibropower as vp
from vibropower.solvers import OPTIONS, emm, options, solve_emm
from vibropower.solvers.step import StepBlocks, condense

W = np.linspace(5.0, 400.0, 9)


def _c(rng, *shape):
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


# -- the step ---------------------------------------------------------------------------
def test_step_is_the_schur_complement_with_its_transmitted_terms():
    rng = np.random.default_rng(0)
    nf, ri, ro = 6, 2, 3
    Y = _c(rng, nf, ri + ro, ri + ro)
    Me, u = _c(rng, nf, ro, ro), _c(rng, nf, ro, 1)
    st = condense(StepBlocks.from_mobility(Y, ri, "S"), Me, u)
    m11, m12, m21, m22 = Y[:, :ri, :ri], Y[:, :ri, ri:], Y[:, ri:, :ri], Y[:, ri:, ri:]
    G = np.linalg.solve(m22 + Me, m21)
    h = np.linalg.solve(m22 + Me, u)
    np.testing.assert_allclose(st.transfer, G, rtol=1e-12)
    np.testing.assert_allclose(st.source, h, rtol=1e-12)
    np.testing.assert_allclose(st.equivalent_mobility, m11 - m12 @ G, rtol=1e-12)
    np.testing.assert_allclose(st.tail, m12 @ h, rtol=1e-12)
    assert st.rcond.shape == (nf,) and np.all((st.rcond > 0) & (st.rcond <= 1))


def test_shunt_step_is_the_dual_of_a_series_element():
    """Shunt: V' continues with a sign flip and F'_k + F'_(k+1) = C V'_k."""
    rng = np.random.default_rng(1)
    nf, r = 5, 3
    C, Me, u = _c(rng, nf, r, r), _c(rng, nf, r, r), _c(rng, nf, r, 1)
    st = condense(StepBlocks("shunt", "C", compliance=C), Me, u)
    F = _c(rng, nf, r)
    V = np.einsum("fij,fj->fi", st.equivalent_mobility, F) + st.tail[:, :, 0]
    F_next = st.forward(F, -np.ones((nf, 1)))
    V_next = np.einsum("fij,fj->fi", Me, F_next) + u[:, :, 0]  # the downstream relation
    np.testing.assert_allclose(V_next, -V, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(F + F_next, np.einsum("fij,fj->fi", C, V), rtol=1e-10,
                               atol=1e-12)


def test_schur_step_keeps_its_behaviour():
    """The primitive other solvers build on: X = A^-1 B, P = C X, rcond."""
    from vibropower.solvers._linalg import schur_step

    rng = np.random.default_rng(2)
    for r in (1, 2, 5):
        A, B, Cm = _c(rng, 4, r, r), _c(rng, 4, r, 2), _c(rng, 4, 3, r)
        X, P, rc = schur_step(A, B, Cm, 0.0)
        np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-10)
        np.testing.assert_allclose(P, Cm @ np.linalg.solve(A, B), rtol=1e-10)
        assert rc.shape == (4,)


# -- sources at inner interfaces --------------------------------------------------------
def _residuals(subs, F, Fup, V, Q, kind, start, kind_end, end):
    """Largest relative residual of every substructure's own equations, the junction
    balances ``F_k - F_k^up = Q_k`` and the boundary conditions."""
    out = []
    mv = lambda a, x: np.einsum("fij,fj->fi", a, x)  # noqa: E731
    rel = lambda a, b: np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-30)  # noqa: E731
    for k, s in enumerate(subs):
        if s.form == "series":
            out += [rel(Fup[k + 1], F[k]), rel(V[k] - V[k + 1], mv(s.compliance(), F[k]))]
        else:
            m11, m12, m21, m22 = s.blocks("mobility")
            out.append(rel(V[k], mv(m11, F[k]) - mv(m12, Fup[k + 1])))
            if V[k + 1].shape[1]:
                out.append(rel(V[k + 1], mv(m21, F[k]) - mv(m22, Fup[k + 1])))
    for k, q in Q.items():
        out.append(rel(F[k - 1] - Fup[k - 1], np.broadcast_to(q, F[k - 1].shape)))
    out.append(rel((F if kind == "force" else V)[0], start))
    if end.shape[1]:
        out.append(rel((F if kind_end == "force" else V)[-1], end))
    return max(out)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_a_force_at_an_inner_interface(case):
    rng = np.random.default_rng(20 + case)
    for _ in range(6):
        n = int(rng.integers(2, 7))
        sizes = rng.integers(1, 5, size=n + 1)
        kinds = list(rng.choice(["mobility", "impedance", "series"], size=n))
        if case in (3, 4):
            kinds[-1] = "mobility"  # EMM has no series element at a force end
        chain = random_chain(rng, W, sizes, kinds)
        bc = boundary(rng, chain, case)
        kind, start, kind_end, end = chain.boundary_values(**bc)
        r = chain.interface_sizes
        ks = rng.choice(np.arange(2, n + 1), size=min(2, n - 1), replace=False)
        Q = {int(k): _c(rng, r[k - 1]) for k in ks}
        subs = chain.substructures
        F, V, mats = solve_emm(subs, kind, start, kind_end, end, interface_forces=Q)
        assert _residuals(subs, F, mats["upstream_forces"], V, Q, kind, start, kind_end,
                          end) < 1e-10
        # superposition: the chain's own solve plus the sources' solve with zero ends
        F0, V0, _ = solve_emm(subs, kind, start, kind_end, end)
        Fq, Vq, _ = solve_emm(subs, kind, 0 * start, kind_end, 0 * end, interface_forces=Q)
        for k in range(n + 1):
            np.testing.assert_allclose(F[k], F0[k] + Fq[k], rtol=1e-9, atol=1e-9 * np.max(
                np.abs(F[k])))
            np.testing.assert_allclose(V[k], V0[k] + Vq[k], rtol=1e-9, atol=1e-9 * np.max(
                np.abs(V[k])))


def test_zero_interface_force_changes_nothing_and_bad_ones_are_refused():
    rng = np.random.default_rng(5)
    chain = random_chain(rng, W, [2, 3, 3, 2], ["mobility", "series", "mobility"])
    kind, start, kind_end, end = chain.boundary_values(**boundary(rng, chain, 1))
    subs = chain.substructures
    F0, V0, _ = solve_emm(subs, kind, start, kind_end, end, backend="numpy")
    F, V, _ = solve_emm(subs, kind, start, kind_end, end, interface_forces={3: np.zeros(3)})
    for a, b in zip(F + V, F0 + V0, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    with pytest.raises(vp.InputError, match="interface 1 is not an inner interface"):
        solve_emm(subs, kind, start, kind_end, end, interface_forces={1: np.ones(2)})
    with pytest.raises(vp.InputError, match=r"interface_forces\[2\] must have shape \(3,\)"):
        solve_emm(subs, kind, start, kind_end, end, interface_forces={2: np.ones(2)})
    with pytest.raises(vp.InputError, match="keep=False"):
        solve_emm(subs, kind, start, kind_end, end, keep=True, interface_forces={2: 1.0})


# -- settings ---------------------------------------------------------------------------
def test_options_refuse_unknown_keys_and_bad_values():
    with pytest.raises(vp.InputError, match="unknown solver option 'numbaa'"):
        OPTIONS["numbaa"] = False
    with pytest.raises(vp.InputError, match="'numba' must be True or False"):
        OPTIONS["numba"] = "no"
    with pytest.raises(vp.InputError, match="'chunk_size' must be >= 1"):
        OPTIONS["chunk_size"] = 0
    with pytest.raises(vp.InputError, match="'memory_budget' must be a number > 0"):
        OPTIONS.update(small_r=3, memory_budget=-1)
    assert OPTIONS["small_r"] == 2  # a refused update changes nothing
    with pytest.raises(vp.InputError, match="unknown solver option 'fl_r'"):
        with options(fl_r=3):
            pass


def test_options_is_a_mapping_and_the_context_manager_restores():
    before = dict(OPTIONS)
    assert vp.options is options
    with options(numba=False, chunk_size=128) as opt:
        assert opt["numba"] is False and OPTIONS["chunk_size"] == 128
    assert dict(OPTIONS) == before
    with pytest.raises(RuntimeError), options(rcond=False):
        raise RuntimeError("restored on the way out too")
    assert dict(OPTIONS) == before
    saved = dict(OPTIONS)
    OPTIONS["max_chunk"] = 64
    OPTIONS.clear()  # restores the defaults; the keys stay
    assert set(OPTIONS) == set(saved) and OPTIONS["max_chunk"] == 512
    OPTIONS.update(saved)
    assert dict(OPTIONS) == before


def test_settings_are_read_once_per_solve():
    """A chunk size set in OPTIONS reaches the solver without being passed down."""
    rng = np.random.default_rng(6)
    chain = random_chain(rng, np.linspace(5.0, 400.0, 40), [2, 2, 2], ["mobility"] * 2)
    bc = boundary(rng, chain, 1)
    seen = []
    real = emm.emm_chunk

    def spy(blocks, *args, **kwargs):
        seen.append(blocks[0].m11.shape[0])
        return real(blocks, *args, **kwargs)

    emm.emm_chunk = spy
    try:
        with options(chunk_size=7):
            chain.solve(**bc, method="emm", backend="numpy")
    finally:
        emm.emm_chunk = real
    assert seen == [7, 7, 7, 7, 7, 5]


# -- backends ---------------------------------------------------------------------------
def test_bad_backend_names_the_argument():
    rng = np.random.default_rng(7)
    chain = random_chain(rng, W, [1, 1], ["mobility"])
    with pytest.raises(vp.InputError, match="backend must be one of auto, numpy, numba, "
                                            "got 'fast'"):
        chain.solve(force_in=1.0, velocity_out=0, backend="fast")


@pytest.mark.parametrize("method", ["emm", "eim"])
def test_backends_agree(method):
    pytest.importorskip("numba")
    rng = np.random.default_rng(8)
    chain = random_chain(rng, W, [3, 4, 4, 2], ["mobility", "impedance", "mobility"])
    bc = boundary(rng, chain, 1 if method == "emm" else 3)
    ref = chain.solve(**bc, method="direct")
    with options(numba=False):  # the explicit argument wins over the setting
        fast = chain.solve(**bc, method=method, backend="numba")
    slow = chain.solve(**bc, method=method, backend="numpy")
    for res in (fast, slow):
        assert max(max_rel_diff(res, ref).values()) < 1e-9


def test_numba_backend_without_a_kernel_is_an_error(monkeypatch, fresh_numba):
    monkeypatch.setattr(fresh_numba, "_broken", True)  # as if numba were missing
    rng = np.random.default_rng(9)
    chain = random_chain(rng, W, [2, 2], ["mobility"])
    with pytest.raises(vp.BackendError, match="backend='numba'.*not available"):
        chain.solve(force_in=np.ones(2), velocity_out=0, backend="numba")
    res = chain.solve(force_in=np.ones(2), velocity_out=0)  # auto: numpy, silently
    assert res.method == "emm"


def test_numba_backend_on_a_solve_the_kernel_does_not_cover_runs_numpy():
    pytest.importorskip("numba")
    rng = np.random.default_rng(10)
    chain = random_chain(rng, W, [2, 2, 2], ["mobility", "mobility"])
    bc = boundary(rng, chain, 1)
    kept = chain.solve(**bc, method="emm", backend="numba", keep_matrices=True)
    assert kept.equivalent_mobility(1).shape == (W.size, 2, 2)


def test_numba_option_takes_auto_and_a_work_threshold():
    from vibropower.solvers import OPTIONS, options
    from vibropower.solvers.backends import CostModel
    from vibropower.solvers.settings import Settings

    # the defaults (conftest sets a price of 0 for the suite)
    assert Settings().numba == "auto" and Settings().cost_model.price > 0
    with options(numba=True, cost_model=CostModel(price=0)):
        assert OPTIONS["numba"] is True and OPTIONS["cost_model"].price == 0.0
    with pytest.raises(vp.InputError, match="'numba_work' must be a number >= 0"), \
            pytest.warns(DeprecationWarning):
        OPTIONS["numba_work"] = -1
    with pytest.raises(vp.InputError, match="or 'auto'"):
        OPTIONS["numba"] = "yes"


def test_a_substructure_keeps_its_own_read_only_copy_of_the_callers_arrays():
    """Refilling one buffer in a loop (a common pattern) must not change the parts built
    from it; and a part's matrix cannot be changed behind its cached inverses."""
    w = np.array([10.0, 20.0, 30.0])
    buf = np.empty((3, 2, 2), complex)
    parts = []
    for m in (1.0, 2.0, 3.0):
        buf[:] = 1 / (1j * w[:, None, None] * m)
        parts.append(vp.Substructure.from_mobility(w, buf, 1, name=f"m{m:g}"))
    for m, s in zip((1.0, 2.0, 3.0), parts, strict=True):
        np.testing.assert_allclose(s.matrix[:, 0, 0], 1 / (1j * w * m))
    c = np.ones((3, 1, 1), complex)
    series = vp.Substructure.series(w, c, name="c")
    c[:] = 2.0
    assert np.all(series.matrix == 1.0)
    s = parts[0]
    w[0] = 5.0  # the caller's grid, too
    assert s.omega[0] == 10.0
    with pytest.raises(ValueError, match="read-only"):
        s.matrix[0, 0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        s.omega[0] = 1.0
    # an array-like read in place is copied too, and the caller's buffer stays theirs
    class Frf:
        def __init__(self, b):
            self.b = b

        def __array__(self, dtype=None, copy=None):
            return self.b

    mine = np.ones((3, 2, 2), complex)
    s = vp.Substructure.from_mobility(w, Frf(mine), 1)
    mine[0, 0, 0] = 5.0
    assert s.matrix[0, 0, 0] == 1.0 and mine.flags.writeable
    # memory nothing can change is shared: one read-only matrix, many parts
    frozen = np.ones((3, 2, 2), complex)
    frozen.flags.writeable = False
    parts = [vp.Substructure.from_mobility(w, frozen, 1, name=f"p{i}") for i in range(3)]
    assert all(np.shares_memory(p.matrix, frozen) for p in parts)


@pytest.mark.parametrize("scale", [1e-160, 1e160])
def test_the_numpy_path_flags_nothing_for_units(scale):
    """Mobilities scaled by 1e+-160: the same powers times the scale, and no warning
    (the rcond's norms were sums of squares, which under- or overflowed: 'near-singular
    solve, reciprocal condition down to 0' at every frequency)."""
    import warnings

    rng = np.random.default_rng(4)
    chain = random_chain(rng, vp.log_sweep(1.0, 1000.0, 40), [3, 4, 2, 4, 3],
                         ["mobility"] * 4)
    bc = {"force_in": boundary(rng, chain, 1)["force_in"], "velocity_out": 0}
    with options(numba=False):
        ref = chain.solve(**bc, method="emm").interface_powers()
        scaled = vp.Chain([vp.Substructure.from_mobility(s.omega, s.matrix * scale, s.n_in,
                                                         name=s.name)
                           for s in chain.substructures])
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            got = scaled.solve(**bc, method="emm")
    np.testing.assert_allclose(got.interface_powers() / scale, ref, rtol=1e-12,
                               atol=1e-14 * np.max(np.abs(ref)))


def test_power_csv_rows_of_the_wrong_width_are_refused(tmp_path):
    from vibropower.io.output import read_power_csv

    path = tmp_path / "p.csv"
    path.write_text("omega_rad_s,P1_W\n1,2,3\n4,5,6\n")
    with pytest.raises(vp.InputError, match="row 2 has 3 values for 2 columns"):
        read_power_csv(path)
    path.write_text("")
    with pytest.raises(vp.InputError, match="empty"):
        read_power_csv(path)


def test_a_complex_inertia_is_refused():
    body = vp.RigidBody(1.0, np.eye(3) * (1 + 0.1j), inputs=[((0, 0, 0), "z")], name="r")
    with pytest.raises(vp.InputError, match="inertia must be a finite 3x3 matrix"):
        body.substructure(np.array([1.0, 2.0]))


# -- one vocabulary on chain and assembly results (issue 20, item 2) -------------------
def _mass_on_spring():
    w = np.array([10.0, 100.0, 300.0])
    chain = vp.Chain([vp.Mass(2.0, ports=2, name="m"), vp.Spring(1e4, 0.1, ports=1, name="k")],
                     omega=w)
    return chain, w


def test_a_chain_result_speaks_the_assembly_results_words():
    chain, w = _mass_on_spring()
    res = chain.solve(force_in=1.0, velocity_out=[])
    asm = chain.to_assembly(force_in=1.0, velocity_out=[]).solve()
    for ref in ("m.in1", "m.out1", "k.in1"):
        np.testing.assert_allclose(res.force(ref), asm.force(ref), rtol=1e-12)
        np.testing.assert_allclose(res.velocity(ref), asm.velocity(ref), rtol=1e-12)
        np.testing.assert_allclose(res.power(ref), asm.power(ref), rtol=1e-12, atol=1e-18)
    for name in ("m", "k"):
        np.testing.assert_allclose(res.power_into(name), asm.power_into(name), rtol=1e-10,
                                   atol=1e-15)
    np.testing.assert_allclose(res.power_into(2), res.dissipated(2), rtol=0)
    # the output force on S_1 is minus the interface force S_1 exerts on S_2
    np.testing.assert_array_equal(res.force("m.out1"), -res.force(2)[:, 0])
    # input_power: called, as on the assembly result, or read as before
    np.testing.assert_allclose(res.input_power(), asm.input_power(), rtol=1e-12)
    assert type(res.input_power()) is np.ndarray
    np.testing.assert_array_equal(res.input_power, res.power(1))
    assert type(res.input_power * 2) is np.ndarray
    with pytest.raises(vp.InputError, match="no substructure named 'x'"):
        res.power("x.in1")
    with pytest.raises(vp.InputError, match="has no DOF 'in9'"):
        res.force("m.in9")
    with pytest.raises(vp.InputError, match="no substructure named 'q'"):
        res.power_into("q")


def test_a_chain_results_powers_is_deprecated_for_interface_powers():
    """``powers()`` is the power into each part on an assembly result and was the
    interface powers on a chain's: the chain's spelling is ``interface_powers()``, and
    ``powers()`` still returns it with a DeprecationWarning at the caller's line."""
    chain, w = _mass_on_spring()
    for keep in ("all", "power"):
        res = chain.solve(force_in=1.0, velocity_out=[], keep=keep)
        P = res.interface_powers()
        assert P.shape == (w.size, 3)
        np.testing.assert_array_equal(P[:, 0], res.power(1))
        with pytest.warns(DeprecationWarning, match=r"call res\.interface_powers\(\)") as got:
            old = res.powers()
        assert got[0].filename == __file__
        np.testing.assert_array_equal(old, P)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_chain_result_says_which_backend_ran(backend):
    chain, _ = _mass_on_spring()
    assert chain.solve(force_in=1.0, velocity_out=[], backend=backend).backend == backend
    kept = chain.solve(force_in=1.0, velocity_out=[], backend=backend, keep="power")
    assert kept.backend == backend
    direct = chain.solve(force_in=1.0, velocity_out=[], method="direct")
    assert direct.backend == "numpy" and "backend" not in direct.matrices


def test_a_missing_kernel_is_a_backend_error_on_assemblies_as_on_chains(monkeypatch,
                                                                       fresh_numba):
    """backend='numba' where the kernel cannot be imported: BackendError on both paths
    (the tree path raised InputError)."""
    import sys

    w = np.array([10.0, 100.0])
    asm = vp.Assembly(w)
    for part in (vp.Mass(1.0, name="m"), vp.Spring(1e4, 0.1, ports=1, name="k"),
                 vp.Spring(2e4, 0.02, ports=1, name="c")):
        asm.add(part)
    asm.join("m.in1", "k.in1", "c.in1")
    asm.force("m.in1", 1.0)
    import vibropower.solvers

    # as if numba were not installed: the module cannot be imported, even if it was
    monkeypatch.setitem(sys.modules, "vibropower.solvers._numba_small", None)
    monkeypatch.delattr(vibropower.solvers, "_numba_small", raising=False)
    with pytest.raises(vp.BackendError, match="backend='numba'"):
        asm.solve(method="progressive", backend="numba")


def test_a_nearly_rigid_parts_absorbed_power_is_its_own_not_a_difference():
    """A 1e14 N/m spring between masses: the power it absorbs is ~1e-14 of what passes
    through it, so P_k - P_(k+1) kept few digits (13 % off at 0.1 rad/s, unflagged; issue
    21, item 4).  The part's own 1/2 Re(f^H C f) is the closed form to round-off, in the
    chain and the assembly result alike."""
    w = np.geomspace(0.1, 1000.0, 6)
    k, eta = 1e14, 0.01
    chain = vp.Chain([vp.Mass(1.0, ports=2, name="m1"), vp.Spring(k, eta, ports=2, name="s"),
                      vp.Mass(2.0, ports=2, name="m2"), vp.Damper(100.0, name="d")], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=0)
    through = res.force(2)[:, 0]
    exact = 0.5 * np.real(1j * w / (k * (1 + 1j * eta))) * np.abs(through) ** 2
    difference = res.power(2) - res.power(3)
    assert np.max(np.abs(difference / exact - 1)) > 1e-2  # what it was
    np.testing.assert_allclose(res.dissipated(2), exact, rtol=1e-12)
    asm = chain.to_assembly(force_in=1.0, velocity_out=0).solve()
    np.testing.assert_allclose(asm.power_into("s"), exact, rtol=1e-12)
    np.testing.assert_allclose(asm.powers()[:, asm.names.index("s")], exact, rtol=1e-12)
    # the rest still balances: the damper takes what the source gives, less the spring's
    np.testing.assert_allclose(res.dissipated(4), res.power(1) - exact, rtol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_an_assembly_result_says_which_backend_ran(backend):
    """A tree (the two rafts), a path (solved as a chain) and the direct solve."""
    from pathlib import Path

    from vibropower.io import load_model

    tree = load_model(Path(__file__).parents[1] / "examples" / "two_rafts.toml").assembly
    assert tree.solve(backend=backend).backend == backend
    assert tree.solve(backend=backend, keep="power", chunk_size=200).backend == backend
    assert tree.solve(method="direct").backend == "numpy"
    chain, _ = _mass_on_spring()
    path = chain.to_assembly(force_in=1.0, velocity_out=[])
    assert path.solve(backend=backend).backend == backend
