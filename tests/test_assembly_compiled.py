"""The compiled tree kernel (all-mobility trees) and the compiled audit passes.

Each is held to the numpy path and to the independent reference solve: the same forces,
velocities and powers to 1e-10, the same rcond estimate as the compiled small solve it
replaces, the same warnings, errors and fallbacks, and the same audit (residuals and
messages) as the numpy audit, clean or corrupted.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_assembly import W, build, compare, passive_mobility

import vibropower as vp
from vibropower.audit.checks import own_power
from vibropower.core.errors import NumericalWarning, SingularSystemError
from vibropower.systems.assembly_result import AssemblyResult

pytest.importorskip("numba")


def mob(rng, n, n_in, name):
    return vp.Substructure.from_mobility(W, passive_mobility(rng, n), n_in, name=name)


def binary(n_parts=11, r=2, seed=3, forced_joint=True):
    """Part k's outputs joined to the inputs of parts 2k+1, 2k+2 (joints of three); the
    leaves' outputs grounded, one with a nonzero prescribed velocity; forces at the root,
    at a joint and at an extra DOF of part 1 (a forced DOF inside the tree)."""
    rng = np.random.default_rng(seed)
    parts = [mob(rng, 2 * r + (1 if k == 1 else 0), r, f"p{k}") for k in range(n_parts)]
    joins, velocities = [], []
    for k in range(n_parts):
        kids = [c for c in (2 * k + 1, 2 * k + 2) if c < n_parts]
        for j in range(r):
            if kids:
                joins.append([f"p{k}.out{j + 1}", *(f"p{c}.in{j + 1}" for c in kids)])
            else:
                v = np.full(W.size, 1e-4j) if (k, j) == (n_parts - 1, 0) else np.zeros(W.size)
                velocities.append((f"p{k}.out{j + 1}", v))
    forces = [(f"p0.in{j + 1}", np.full(W.size, 1.0 + 0.5j * j)) for j in range(r)]
    forces.append((f"p1.out{r + 1}", np.full(W.size, -0.3 + 0j)))
    if forced_joint:
        forces.append(("p1.out1", np.full(W.size, 0.2j)))
    return parts, joins, forces, velocities


def solve_both(asm, **kw):
    a = asm.solve(backend="numba", **kw)
    b = asm.solve(backend="numpy", **kw)
    return a, b


def _no_plan(monkeypatch):
    import vibropower.solvers.tree as tree

    monkeypatch.setattr(tree, "_plan", lambda *args: None)


def test_binary_tree_compiled_equals_numpy_and_reference(monkeypatch):
    parts, joins, forces, velocities = binary()
    asm = build(parts, joins, forces, velocities)
    a, b = solve_both(asm, method="progressive")
    assert a.own_power is not None and b.own_power is None  # the compiled kernel ran
    compare(a, parts, joins, forces, velocities, tol=1e-10)
    for x, y in ((a.forces, b.forces), (a.velocities, b.velocities)):
        assert np.max(np.abs(x - y)) <= 1e-10 * np.max(np.abs(y))
    assert a.check().ok and b.check().ok
    # the rcond estimate is the compiled small solve's (per step, the same formula)
    _no_plan(monkeypatch)
    c = asm.solve(method="progressive", backend="numba")
    assert c.own_power is None
    assert np.allclose(a.rcond, c.rcond, rtol=1e-10, atol=0)
    assert np.max(np.abs(a.forces - c.forces)) <= 1e-12 * np.max(np.abs(c.forces))


def test_own_power_is_the_audits_own_matrix_power():
    parts, joins, forces, velocities = binary()
    res = build(parts, joins, forces, velocities).solve(backend="numba")
    sysm = res.system
    for p, (sub, off) in enumerate(zip(sysm.parts, sysm.offsets, strict=True)):
        sl = slice(off, off + sub.n_terminals)
        ref = own_power(sub, res.forces[:, sl], res.velocities[:, sl])
        assert np.max(np.abs(res.own_power[:, p] - ref)) <= 1e-12 * np.max(np.abs(ref))


def _own(system, F, V):
    out = np.zeros((F.shape[0], len(system.parts)))
    for p, (sub, off) in enumerate(zip(system.parts, system.offsets, strict=True)):
        sl = slice(off, off + sub.n_terminals)
        out[:, p] = own_power(sub, F[:, sl], V[:, sl])
    return out


@pytest.mark.parametrize("corrupt", [None, "v_joint", "f_joint", "v_free", "nan", "sign"])
def test_compiled_audit_equals_numpy_audit(corrupt):
    parts, joins, forces, velocities = binary()
    res = build(parts, joins, forces, velocities).solve(backend="numba")
    F, V = res.forces.copy(), res.velocities.copy()
    sysm = res.system
    if corrupt == "v_joint":
        V[3, res.index("p2.in1")] *= 1.01
    elif corrupt == "f_joint":
        F[5, res.index("p3.in2")] *= 1.01
    elif corrupt == "v_free":
        V[2, res.index("p0.in1")] *= 1.001
    elif corrupt == "nan":
        V[4, 0] = np.nan
    elif corrupt == "sign":  # a part that generates power
        F[6, sysm.offsets[4]: sysm.offsets[5]] *= -1
    own = _own(sysm, F, V)
    # backend: the compiled passes run for a result of the backend that has them
    fast = AssemblyResult(sysm, F, V, "progressive", res.rcond, (), own,
                          backend=res.backend).check()
    assert res.backend == "numba"
    slow = AssemblyResult(sysm, F, V, "progressive", res.rcond, (), None).check()
    assert fast.messages == slow.messages
    assert fast.ok == (corrupt is None)
    fin = np.isfinite(slow.balance_residual)
    assert np.array_equal(fin, np.isfinite(fast.balance_residual))
    assert np.max(np.abs(fast.balance_residual[fin] - slow.balance_residual[fin])) <= 1e-12
    assert np.array_equal(fast.absorbed, own)


def test_compiled_audit_flags_a_joint_whose_external_force_is_subnormal():
    """The compiled audit's |z| of a joint's external force stays finite for a subnormal
    force (1/|z| overflows there): a broken force balance at that frequency is reported,
    as the numpy audit reports it."""
    nf, f = 40, 5
    w = np.geomspace(5.0, 3000.0, nf)
    rng = np.random.default_rng(11)
    parts = [vp.Substructure.from_mobility(w, passive_mobility(rng, 4, nf), 2, name=f"p{k}")
             for k in range(3)]
    ext = np.full(nf, 0.1 + 0j)
    ext[f] = 1e-310
    asm = vp.Assembly(w)
    for p in parts:
        asm.add(p)
    asm.join("p0.out1", "p1.in1", "p2.in1")
    asm.join("p0.out2", "p1.in2", "p2.in2")
    for k in (1, 2):
        asm.velocity(f"p{k}.out1", 0.0)
        asm.velocity(f"p{k}.out2", 0.0)
    asm.force("p0.in1", 1.0)
    asm.force("p0.out1", ext)
    res = asm.solve(method="progressive", backend="numba")
    assert res.own_power is not None  # the compiled tree kernel ran: its audit passes
    F = res.forces.copy()
    F[f, res.index("p1.in1")] *= 1.05  # the joint's forces no longer sum to its force
    fast = AssemblyResult(res.system, F, res.velocities, "progressive", res.rcond, (),
                          _own(res.system, F, res.velocities), backend=res.backend).check()
    slow = AssemblyResult(res.system, F, res.velocities, "progressive", res.rcond, (),
                          None).check()
    assert not slow.ok and any("joint" in m for m in slow.messages)
    assert fast.messages == slow.messages


def test_compiled_audit_doubt_falls_back_to_direct(monkeypatch):
    import vibropower.solvers.tree as tree

    parts, joins, forces, velocities = binary()
    asm = build(parts, joins, forces, velocities)
    real = tree.solve_tree_own

    def corrupted(*args, **kwargs):
        F, V, rc, own, ran = real(*args, **kwargs)
        assert own is not None
        V = V.copy()
        V[3, 4] *= 1.01
        return F, V, rc, own, ran

    monkeypatch.setattr(tree, "solve_tree_own", corrupted)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = asm.solve(backend="numba")
    assert res.method == "direct" and "audit doubts" in res.notes[-1]
    compare(res, parts, joins, forces, velocities)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        asm.solve(method="progressive", backend="numba")
    assert any("joint conditions do not hold" in str(w.message) for w in caught)


def near_singular(eps):
    """A leaf whose grounded block ``Y_LL`` is singular but for ``eps``."""
    parts, joins, forces, velocities = binary(n_parts=5)
    leaf = parts[4]
    Y = leaf.matrix.copy()
    u = np.array([1.0, 1.0j])
    Y[:, 2:, 2:] = 1e-3 * (np.outer(u, u.conj())[None] + eps * np.eye(2))
    parts[4] = vp.Substructure.from_mobility(W, Y, 2, name="p4")
    return parts, joins, forces, velocities


def test_near_singular_warns_as_the_numpy_path():
    parts, joins, forces, velocities = near_singular(1e-15)
    asm = build(parts, joins, forces, velocities)
    seen = []
    for backend in ("numba", "numpy"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = asm.solve(method="progressive", backend=backend)
        assert res.rcond.min() < 1e-12
        msgs = [str(w.message) for w in caught if issubclass(w.category, NumericalWarning)]
        assert any("near-singular solve" in m for m in msgs)
        seen.append([m.split(" (")[0] for m in msgs if "near-singular" not in m])
    assert seen[0] == seen[1]  # the same parts and joints in doubt
    ok = near_singular(1e-2)
    a, b = solve_both(build(*ok), method="progressive")
    assert a.own_power is not None
    compare(a, *ok, tol=1e-10)


def test_exactly_singular_named_as_numpy_and_auto_goes_direct():
    rng = np.random.default_rng(5)
    # a leaf with a zero mobility at its grounded DOF: its condensation is singular
    parts, joins, forces, velocities = binary(n_parts=5)
    Y = parts[3].matrix.copy()
    Y[:, 2:, :] = 0.0
    Y[:, :, 2:] = 0.0
    parts[3] = vp.Substructure.from_mobility(W, Y, 2, name="p3")
    asm = build(parts, joins, forces, velocities)
    msgs = []
    for backend in ("numba", "numpy"):
        with pytest.raises(SingularSystemError, match="'p3': its condensation") as exc:
            asm.solve(method="progressive", backend=backend)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]
    # auto tries the direct solve next, which finds the whole system singular (the force
    # at that grounded DOF is undetermined: for mobility parts the recursion is singular
    # only where the system is; the fallback itself is tested with the audit above)
    with pytest.raises(SingularSystemError, match="(?s)progressive: part 'p3'.*direct:"):
        asm.solve(backend="numba")
    # two subtrees at one joint whose equivalent mobilities sum to zero
    a = mob(rng, 2, 1, "a0")  # the root (roots are picked by name among equals)
    z = np.zeros((W.size, 1, 1), complex)
    kids = [vp.Substructure.from_mobility(W, z, 1, name=f"k{i}") for i in (1, 2)]
    asm = build([a, *kids], [["a0.out1", "k1.in1", "k2.in1"]],
                [("a0.in1", np.ones(W.size))], [])
    msgs = []
    for backend in ("numba", "numpy"):
        with pytest.raises(SingularSystemError, match="sum of their equivalent") as exc:
            asm.solve(method="progressive", backend=backend)
        msgs.append(str(exc.value))
    assert msgs[0] == msgs[1]


@st.composite
def mobility_tree(draw):
    """A random tree of mobility parts: joints of two and more, forces at free DOFs and
    at joints, prescribed velocities (zero and not), several roots' worth of branching."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n_parts = draw(st.integers(2, 9))
    parts, joins, fresh, shared = [], [], [], []
    for p in range(n_parts):
        n = int(rng.integers(1, 6))
        sub = mob(rng, n, 1, f"p{p}")
        labels = [f"p{p}.{d}" for d in sub.dofs]
        if p:
            k = int(rng.integers(1, min(3, n) + 1))
            mine = list(rng.choice(labels, size=k, replace=False))
            if k == 1 and shared and rng.random() < 0.4:
                hosts = [shared[int(rng.integers(len(shared)))]]
            else:
                by: dict[str, list[str]] = {}
                for ref in fresh:
                    by.setdefault(ref.split(".")[0], []).append(ref)
                opts = [v for v in by.values() if len(v) >= k]
                hosts = list(rng.choice(opts[int(rng.integers(len(opts)))], size=k,
                                        replace=False)) if opts else []
                mine = mine if hosts else []
            for a, b in zip(mine, hosts, strict=True):
                joins.append([a, b])
                if b in fresh:
                    fresh.remove(b)
                    shared.append(b)
                shared.append(a)
            labels = [x for x in labels if x not in mine]
        parts.append(sub)
        fresh.extend(labels)
    rng.shuffle(fresh)
    nfz = len(fresh)
    forces = [(r, (rng.standard_normal() + 1j * rng.standard_normal()) * np.ones(W.size))
              for r in fresh[: max(1, nfz // 2)]]
    velocities = [(r, np.full(W.size, 1e-4 * rng.standard_normal() + 0j) if rng.random() < 0.5
                   else np.zeros(W.size)) for r in fresh[max(1, nfz // 2): max(1, nfz // 2) + 2]]
    if shared and rng.random() < 0.5:
        forces.append((shared[-1], np.full(W.size, 0.3 - 0.1j)))
    return parts, joins, forces, velocities


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mobility_tree())
def test_random_mobility_trees_compiled_equals_numpy_and_reference(tree):
    parts, joins, forces, velocities = tree
    asm = build(parts, joins, forces, velocities)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = solve_both(asm, method="auto")
    if b.method == "direct":  # nothing for the recursion to compare
        return
    assert a.method == "progressive"
    compare(a, parts, joins, forces, velocities, tol=1e-10)
    for x, y in ((a.forces, b.forces), (a.velocities, b.velocities)):
        assert np.max(np.abs(x - y)) <= 1e-10 * max(np.max(np.abs(y)), 1e-300)
    assert a.check().messages == AssemblyResult(
        a.system, a.forces, a.velocities, a.method, a.rcond).check().messages


def test_a_kernel_that_cannot_be_built_falls_back_to_the_numpy_steps(monkeypatch,
                                                                     fresh_numba):
    """Under backend="auto" a tree kernel that cannot be built warns once and the numpy
    steps run (the backend marked broken, as the chain's); backend="numba" insists: a
    BackendError, as on the chain path (it warned and ran numpy)."""
    from numba.core.errors import NumbaError

    import vibropower.solvers._numba_small as small

    parts, joins, forces, velocities = binary()
    asm = build(parts, joins, forces, velocities)
    good = asm.solve(backend="numba")

    def broken(*args, **kwargs):
        raise NumbaError("no LLVM here")

    monkeypatch.setattr(small, "audit_batch", broken)
    assert good.check().messages == ()  # the numpy audit passes instead
    monkeypatch.setattr(small, "tree_batch", broken)
    with pytest.raises(vp.BackendError, match="backend='numba': the compiled tree kernel"):
        asm.solve(backend="numba")
    with vp.options(numba=True), pytest.warns(RuntimeWarning, match="failed to build here"):
        res = asm.solve()
    assert res.own_power is None and res.method == "progressive" and res.backend == "numpy"
    compare(res, parts, joins, forces, velocities, tol=1e-10)


def test_first_compile_of_the_tree_kernel_is_announced_once(monkeypatch, capsys,
                                                           fresh_numba):
    """The chain kernel's message, once, when the tree kernel is not cached yet; not when
    it is; and its flag is its own (the chain's announcement does not silence it)."""
    import vibropower.solvers._numba as chain_kernel
    import vibropower.solvers._numba_small as small

    asm = build(*binary())
    monkeypatch.setattr(small, "is_cached", lambda: False)
    fresh_numba.announce(chain_kernel)  # the chain kernel has spoken already (cached)
    capsys.readouterr()
    first = asm.solve(method="progressive", backend="numba")
    asm.solve(method="progressive", backend="numba")
    err = capsys.readouterr().err
    assert first.own_power is not None  # the compiled kernel ran
    lo, hi = small.COMPILE_SECONDS  # the tree kernel's own estimate
    assert err.count(f"vibropower: compiling the solver kernel (first use, about {lo}-{hi} s") == 1
    monkeypatch.setattr(small, "is_cached", lambda: True)
    monkeypatch.setitem(vp.solvers.backends._REGISTRY, "numba", type(fresh_numba)())
    asm.solve(method="progressive", backend="numba")  # cached: nothing to say
    assert capsys.readouterr().err == ""


def test_workers_split_the_frequencies_and_agree_bit_for_bit():
    """Two threads on disjoint lane blocks (every frequency in the same lane as serially),
    an odd frequency count."""
    from vibropower.solvers.tree import _ranges

    nf = 203
    w = np.geomspace(5.0, 3000.0, nf)
    rng = np.random.default_rng(11)
    vary = (1.0 + 0.3 * np.sin(np.arange(nf) / 3.0))[:, None, None]  # real: stays passive
    parts = [vp.Substructure.from_mobility(w, passive_mobility(rng, 4, 1) * vary, 2,
                                           name=f"p{k}") for k in range(7)]
    asm = vp.Assembly(w)
    for p in parts:
        asm.add(p)
    for k in range(7):
        kids = [c for c in (2 * k + 1, 2 * k + 2) if c < 7]
        for j in (1, 2):
            if kids:
                asm.join(f"p{k}.out{j}", *(f"p{c}.in{j}" for c in kids))
            else:
                asm.velocity(f"p{k}.out{j}", 0.0)
    asm.force("p0.in1", 1.0)
    asm.force("p2.out2", np.linspace(0.1, 1.0, nf) * 1j)
    runs = {}
    for workers in (1, 2):
        with vp.options(workers=workers):
            runs[workers] = asm.solve(method="progressive", backend="numba")
    a, b = runs[1], runs[2]
    assert a.own_power is not None and b.own_power is not None  # the kernel ran both
    with vp.options(workers=2):
        kernel = vp.solvers.backends.get("numba").chain()
        assert len(_ranges(kernel, nf, {"stotal": 100})) == 2  # the split really happened
    for x, y in ((a.forces, b.forces), (a.velocities, b.velocities),
                 (a.own_power, b.own_power)):
        assert np.array_equal(x, y)
    assert a.check().ok and b.check().ok
    # the compiled audit on threads finds what it finds on one: a joint velocity 1 % off
    # at frequencies in both ranges
    b.velocities[[5, 150], asm.system().offsets[3]] *= 1.01
    reports = {}
    for workers in (1, 2):
        with vp.options(workers=workers):
            reports[workers] = b.check()
    assert not reports[1].ok and reports[1].messages == reports[2].messages
    assert "joint conditions" in " ".join(reports[1].messages)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("ulps", [3, 70])
def test_a_tree_near_an_undamped_resonance_is_flagged_not_silently_wrong(backend, ulps):
    """A mass and two grounded springs at one joint (a tree, not a path), driven a few
    ulp off sqrt((k1 + k2) / m): the root's Y_LL + Y_c cancels.  Its solve reported
    rcond 1 (a 1x1 block is perfectly conditioned relative to itself) and the velocity
    was 18 % off with no warning (issue 21, item 2); the rcond now carries ||Y_c|| in
    its scale, as the chain's steps do, so the audit flags it and auto falls back."""
    from fractions import Fraction

    if backend == "numba":
        pytest.importorskip("numba")
    m, k1, k2 = 1.0, 1e4, 3e3
    w0 = np.sqrt((k1 + k2) / m)
    omega = np.array([10.0, w0 + ulps * np.spacing(w0)])
    wq = Fraction(float(omega[1]))  # the exact velocity at the grid's float omega
    exact = 1.0 / (1j * float((wq * wq * Fraction(m) - Fraction(k1) - Fraction(k2)) / wq))
    asm = vp.Assembly(omega)
    for part in (vp.Mass(m, name="c"), vp.Spring(k1, ports=1, name="s1"),
                 vp.Spring(k2, ports=1, name="s2")):
        asm.add(part)
    asm.join("c.in1", "s1.in1", "s2.in1")
    asm.force("c.in1", 1.0)
    with pytest.warns(NumericalWarning, match="near-singular solve"):
        res = asm.solve(method="progressive", backend=backend)
    assert res.backend == backend
    err = abs(res.velocity("c.in1")[1] / exact - 1)
    assert res.rcond[1] < 1e-12 and res.rcond[0] > 1e-3  # only the resonance
    assert np.finfo(float).eps / res.rcond[1] > min(err, 1e-3)  # the bound covers it
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumericalWarning)
        auto = asm.solve(backend=backend)
    assert auto.method == "direct" and "near-singular" in auto.notes[0]


def test_assembly_solve_takes_any_registered_backend_that_provides_the_small_solves(
        monkeypatch):
    """Issue 20, item 5: ``Assembly.solve(backend=...)`` accepts every registered backend,
    not a fixed list: one that provides the compiled modules runs them (and the result
    says its name), one that provides no small solves is refused naming it, and an
    unknown name lists the registered ones."""
    from vibropower.core.errors import BackendError, InputError
    from vibropower.solvers import backends

    class Copy(type(backends.get("numba"))):
        name = "numba-copy"

    class Empty(backends.Backend):
        name = "empty"

        def available(self) -> bool:
            return True

    monkeypatch.setitem(backends._REGISTRY, "numba-copy", Copy())
    monkeypatch.setitem(backends._REGISTRY, "empty", Empty())
    parts, joins, forces, velocities = binary()
    asm = build(parts, joins, forces, velocities)
    a = asm.solve(method="progressive", backend="numba")
    b = asm.solve(method="progressive", backend="numba-copy")
    assert (a.backend, b.backend) == ("numba", "numba-copy")
    np.testing.assert_array_equal(a.forces, b.forces)
    np.testing.assert_array_equal(a.velocities, b.velocities)
    with pytest.raises(BackendError, match="backend='empty' provides no batched small"):
        asm.solve(method="progressive", backend="empty")

    class SmallOnly(type(backends.get("numba"))):  # small solves, no chain library
        name = "small-only"

        def chain(self):
            return None

    monkeypatch.setitem(backends._REGISTRY, "small-only", SmallOnly())
    c = asm.solve(method="progressive", backend="small-only")  # the steps, its solves
    assert c.backend == "small-only" and c.own_power is None
    np.testing.assert_allclose(c.forces, a.forces, rtol=0, atol=1e-10 * np.abs(a.forces).max())
    with pytest.raises(InputError, match="got 'cupy'") as err:
        asm.solve(backend="cupy")
    assert "numba-copy" in str(err.value) and "\n" not in str(err.value)
