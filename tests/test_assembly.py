"""Assemblies: trees, joints of three, loops, sources anywhere; against an independent solve."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from assembly_reference import reference_solve
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vibropower as vp
from vibropower.core.errors import InputError, NotApplicableError, SingularSystemError

W = np.geomspace(5.0, 3000.0, 17)


def passive_mobility(rng, n, nf=W.size, scale=1e-3):
    """Random strictly passive mobility: Hermitian part positive definite."""
    A = rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))
    B = rng.standard_normal((n, n))
    base = A @ A.conj().T / n + 0.2 * np.eye(n) + 1j * (B + B.T)
    vary = 1.0 + 0.3j * np.sin(np.arange(nf) / 3.0)[:, None, None]
    return scale * base[None] * vary


def passive_impedance(rng, n, nf=W.size, scale=1e3):
    return passive_mobility(rng, n, nf, scale)


def spring_impedance(k, eta, w=W):
    z = (k * (1 + 1j * eta) / (1j * w))[:, None, None]
    return z * np.array([[1.0, -1.0], [-1.0, 1.0]])


def compare(res, parts, joins, forces, velocities, tol=1e-8):
    ref = reference_solve(parts, joins, forces, velocities)
    fmax = max(np.max(np.abs(f)) for f, _ in ref.values())
    vmax = max(np.max(np.abs(v)) for _, v in ref.values())
    pmax = max(np.max(np.abs(0.5 * np.real(np.conj(f) * v))) for f, v in ref.values())
    for (name, dof), (f, v) in ref.items():
        r = f"{name}.{dof}"
        assert np.max(np.abs(res.force(r) - f)) <= tol * fmax, r
        assert np.max(np.abs(res.velocity(r) - v)) <= tol * vmax, r
        p = 0.5 * np.real(np.conj(f) * v)
        assert np.max(np.abs(res.power(r) - p)) <= tol * pmax, r
    for p in parts:
        into = sum(0.5 * np.real(np.conj(ref[(p.name, d)][0]) * ref[(p.name, d)][1])
                   for d in p.dofs)
        assert np.max(np.abs(res.power_into(p.name) - into)) <= tol * pmax, p.name
    return ref


def build(parts, joins, forces, velocities, order=None):
    asm = vp.Assembly()
    for p in (parts if order is None else [parts[i] for i in order]):
        asm.add(p)
    for j in joins:
        asm.join(*j)
    for ref, val in forces:
        asm.force(ref, val)
    for ref, val in velocities:
        asm.velocity(ref, val)
    return asm


def both(parts, joins, forces, velocities, methods=("progressive", "direct")):
    asm = build(parts, joins, forces, velocities)
    out = {}
    for m in methods:
        res = asm.solve(method=m)
        assert res.method == m
        compare(res, parts, joins, forces, velocities)
        out[m] = res
    return out


# -- the chain, as an assembly ------------------------------------------------------------
def raft_case(case: int):
    """The raft chain and end values for the paper's case 1-4 (cases 2-4 end at the raft's
    four lower mounting points, its outputs, so that both ends have DOFs)."""
    from vibropower.studies.raft import raft_chain

    full = raft_chain(W)
    chain = vp.Chain(full.substructures[:3]) if case > 1 else full
    kw = {1: dict(force_in=[1.0, 2.0], velocity_out=0),
          2: dict(velocity_in=[1e-3, 2e-3], velocity_out=[0, 1e-4, 0, 2e-4j]),
          3: dict(force_in=[1.0, 2.0], force_out=[0.0, 5.0, 0.0, 1.0j]),
          4: dict(velocity_in=[1e-3, 0.0], force_out=[0.0, 0.0, 1.0, 0.0])}[case]
    return chain, kw


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_chain_to_assembly_same_numbers(case):
    chain, kw = raft_case(case)
    cres = chain.solve(**kw, method="direct")
    asm = chain.to_assembly(**kw)
    for m in ("progressive", "direct", "auto"):
        res = asm.solve(method=m)
        scale = np.max(np.abs(cres.interface_powers()))
        for k, s in enumerate(chain.substructures):
            got = res.power_into(s.name)
            assert np.max(np.abs(got - cres.dissipated(k + 1))) <= 1e-12 * scale
        first = chain.substructures[0]
        p_in = sum(res.power(f"{first.name}.{d}") for d in first.dofs[: first.n_in])
        assert np.max(np.abs(p_in - cres.power(1))) <= 1e-12 * scale
        k3 = chain.substructures[2]
        f3 = np.column_stack([res.force(f"{k3.name}.{d}") for d in k3.dofs[: k3.n_in]])
        fs = np.max(np.abs(cres.force(3)))
        assert np.max(np.abs(f3 - cres.force(3))) <= 1e-12 * fs


# -- trees --------------------------------------------------------------------------------
def machines_on_rafts():
    """Two machines on their own mounts on two rafts on one grounded hull beam, and a
    fender spring on the hull: three branches at the hull, a tree (not a path)."""
    w = W
    parts = []
    for i in (1, 2):
        parts.append(vp.RigidBody(
            mass=800.0 * i, inertia=vp.inertia_tensor(90.0 * i, 90.0, 90.0),
            inputs=[vp.Terminal((0.0, 0.0, 0.0), "z", "drive")],
            outputs=[vp.Terminal((-0.5, 0.0, 0.0), "z", "foot1"),
                     vp.Terminal((0.5, 0.0, 0.0), "z", "foot2")],
            name=f"machine{i}").substructure(w))
        parts.append(vp.IsolatorSet(stiffness=2e6 * i, loss_factor=0.2, count=2,
                                    name=f"mounts{i}").substructure(w))
        parts.append(vp.Beam("free-free", length=2.0, mass=300.0, omega1=200.0 * i,
                             loss_factor=0.05, inputs=[0.5, 1.5], outputs=[0.2, 1.8],
                             n_modes=12, name=f"raft{i}").substructure(w))
        parts.append(vp.IsolatorSet(stiffness=5e6, loss_factor=0.3, count=2,
                                    name=f"lower{i}").substructure(w))
    parts.append(vp.Beam("clamped-clamped", length=10.0, mass=4000.0, omega1=150.0,
                         loss_factor=0.02, inputs=[2.0, 3.0, 6.5, 7.5, 5.0], n_modes=20,
                         name="hull").substructure(w))
    parts.append(vp.Spring(3e6, 0.1, ports=1, name="fender").substructure(w))
    joins = []
    hull = ["w@2", "w@3", "w@6.5", "w@7.5"]
    for i in (1, 2):
        joins += [[f"machine{i}.foot1", f"mounts{i}.top1"],
                  [f"machine{i}.foot2", f"mounts{i}.top2"],
                  [f"mounts{i}.bottom1", f"raft{i}.w@0.5"],
                  [f"mounts{i}.bottom2", f"raft{i}.w@1.5"],
                  [f"raft{i}.w@0.2", f"lower{i}.top1"], [f"raft{i}.w@1.8", f"lower{i}.top2"],
                  [f"lower{i}.bottom1", f"hull.{hull[2 * i - 2]}"],
                  [f"lower{i}.bottom2", f"hull.{hull[2 * i - 1]}"]]
    joins.append(["hull.w@5", "fender.in1"])
    forces = [("machine1.drive", np.full(W.size, 100.0 + 0j)),
              ("machine2.drive", np.full(W.size, 50.0j))]
    return parts, joins, forces


def test_tree_two_machines_two_rafts_one_hull():
    parts, joins, forces = machines_on_rafts()
    out = both(parts, joins, forces, [])
    res = out["progressive"]
    assert res.check().ok and not res.notes
    from vibropower.engine.assembly_chain import as_chain
    from vibropower.solvers.tree import topology

    system = build(parts, joins, forces, []).system()
    assert as_chain(system, topology(system)) is None  # the tree recursion, not a chain
    # power balance: sources deliver what the parts absorb; every part is passive
    total = sum(res.power_into(n) for n in res.names)
    assert np.allclose(total, res.input_power(), rtol=1e-10, atol=0)
    assert np.all(res.powers() > -1e-12 * np.max(res.input_power()))


def test_joint_of_three_with_force_at_the_joint_and_grounded_root():
    rng = np.random.default_rng(1)
    parts = [vp.Substructure.from_mobility(W, passive_mobility(rng, 2), 1, name="a"),
             vp.Substructure.from_mobility(W, passive_mobility(rng, 3), 1, name="b"),
             vp.Substructure.from_impedance(W, passive_impedance(rng, 2), 1, name="c"),
             vp.Substructure.from_mobility(W, passive_mobility(rng, 2), 1, name="root")]
    joins = [["a.out1", "b.in1", "c.in1", "root.in1"]]
    forces = [("b.in1", np.full(W.size, 2.0)), ("a.in1", np.full(W.size, 1.0j)),
              ("b.out2", np.full(W.size, -0.5))]
    velocities = [("root.out1", np.zeros(W.size)), ("c.out1", np.full(W.size, 1e-4))]
    both(parts, joins, forces, velocities)


def test_springs_held_as_singular_impedances():
    w = W
    parts = [vp.Mass(10.0, ports=2, name="m1").substructure(w),
             vp.Substructure.from_impedance(w, spring_impedance(1e5, 0.1), 1, name="k1"),
             vp.Mass(5.0, ports=2, name="m2").substructure(w),
             vp.Substructure.from_impedance(w, spring_impedance(4e5, 0.05), 1, name="k2"),
             vp.Substructure.from_impedance(w, spring_impedance(2e5, 0.02), 1, name="k3")]
    # m1 - k1 - m2, which sits on k2 and k3 (a joint of three) to ground
    joins = [["m1.out1", "k1.in1"], ["k1.out1", "m2.in1"],
             ["m2.out1", "k2.in1", "k3.in1"]]
    forces = [("m1.in1", np.ones(w.size))]
    velocities = [("k2.out1", np.zeros(w.size)), ("k3.out1", np.zeros(w.size))]
    out = both(parts, joins, forces, velocities)
    assert out["progressive"].check().ok


def test_series_elements_in_a_tree():
    w = W
    parts = [vp.Mass(2.0, ports=2, name="top").substructure(w),
             vp.Spring(3e4, 0.1, ports=2, name="s1").substructure(w),
             vp.Spring(5e4, 0.2, ports=2, name="s2").substructure(w),
             vp.Mass(7.0, ports=1, name="mid").substructure(w),
             vp.Spring(1e5, 0.05, ports=1, name="ground").substructure(w)]
    # two springs from one joint of three, to a mass and to a grounded spring (a tree; the
    # same springs side by side between two joints would be a loop)
    joins = [["top.out1", "s1.in1", "s2.in1"], ["s1.out1", "mid.in1"],
             ["s2.out1", "ground.in1"]]
    forces = [("top.in1", np.ones(w.size))]
    both(parts, joins, forces, [])


# -- loops --------------------------------------------------------------------------------
def ring(n_masses=4):
    w = W
    parts, joins = [], []
    for i in range(n_masses):
        parts.append(vp.Mass(1.0 + i, ports=2, name=f"m{i}").substructure(w))
        parts.append(vp.Spring(1e4 * (1 + i), 0.1, ports=2, name=f"k{i}").substructure(w))
    for i in range(n_masses):
        joins.append([f"m{i}.out1", f"k{i}.in1"])
        joins.append([f"k{i}.out1", f"m{(i + 1) % n_masses}.in1"])
    return parts, joins


def test_loop_direct_and_auto_and_progressive_refused():
    parts, joins = ring()
    parts.append(vp.Spring(3e4, 0.2, ports=1, name="mount").substructure(W))
    joins.append(["m0.in1", "mount.in1"])
    forces = [("m2.in1", np.ones(W.size))]
    asm = build(parts, joins, forces, [])
    with pytest.raises(NotApplicableError, match="loop through 'm0', 'k0', 'm1'"):
        asm.solve(method="progressive")
    res = asm.solve()
    assert res.method == "direct" and "loop" in res.notes[0]
    compare(res, parts, joins, forces, [])
    assert res.check().ok


def test_two_dofs_of_one_part_joined_is_a_loop():
    rng = np.random.default_rng(3)
    parts = [vp.Substructure.from_mobility(W, passive_mobility(rng, 3), 1, name="a")]
    joins = [["a.in1", "a.out2"]]
    forces = [("a.out1", np.ones(W.size))]
    res = build(parts, joins, forces, []).solve()
    assert res.method == "direct"
    compare(res, parts, joins, forces, [])


# -- random trees (hypothesis) -----------------------------------------------------------
@st.composite
def random_tree(draw):
    """A random tree: mobility, impedance and series parts; joints of 2 and more."""
    tree_seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(tree_seed)
    n_parts = draw(st.integers(2, 7))
    parts, joins = [], []
    fresh: list[str] = []  # DOFs in no joint yet
    shared: list[str] = []  # DOFs already joined (a new part may join them: 3 or more)
    loadable: list[str] = []  # DOFs of non-series parts (sources go there)
    velocities = []
    for p in range(n_parts):
        n = int(rng.integers(1, 5))
        # a series element hangs from its parent by one whole side (first part: none)
        kind = rng.choice(["mobility", "impedance", "series"] if n % 2 == 0 and p else
                          ["mobility", "impedance"])
        name = f"p{p}"
        if kind == "series":
            sub = vp.Substructure.series(W, passive_mobility(rng, n // 2), name=name)
        elif kind == "impedance":
            sub = vp.Substructure.from_impedance(W, passive_impedance(rng, n), 1, name=name)
        else:
            sub = vp.Substructure.from_mobility(W, passive_mobility(rng, n), 1, name=name)
        labels = [f"{name}.{d}" for d in sub.dofs]
        if p > 0:
            if kind == "series":
                mine = labels[: sub.n_in]
            else:
                k = int(rng.integers(1, min(2, len(labels)) + 1))
                mine = list(rng.choice(labels, size=k, replace=False))
            hosts = _pick_hosts(rng, fresh, shared, len(mine))
            if hosts is None:
                if kind == "series":  # nothing to hang from: ground its first side
                    velocities += [(r, np.zeros(W.size)) for r in mine]
                    labels = [x for x in labels if x not in mine]
                mine, hosts = [], []
            for a, b in zip(mine, hosts, strict=True):
                joins.append([a, b])
                if b in fresh:
                    fresh.remove(b)
                    shared.append(b)
                shared.append(a)
            labels = [x for x in labels if x not in mine]
            if kind == "series" and rng.random() < 0.5:
                velocities.append((labels[0], np.zeros(W.size)))  # ground one far DOF
                labels = labels[1:]
        parts.append(sub)
        fresh.extend(labels)
        if kind != "series":
            loadable.extend(labels)
    free = [r for r in fresh if r in loadable]
    rng.shuffle(free)
    half = max(1, len(free) // 2)
    forces = [(r, (rng.standard_normal() + 1j * rng.standard_normal()) * np.ones(W.size))
              for r in free[:half]]
    velocities += [(r, np.zeros(W.size)) for r in free[half : half + 1]]
    if shared and rng.random() < 0.5:  # a force on a joint too
        forces.append((shared[0], np.full(W.size, 0.3 + 0j)))
    return parts, joins, forces, velocities, tree_seed


def _pick_hosts(rng, fresh, shared, k):
    """k host DOFs of one part: one shared DOF (a joint of 3+) or k fresh ones."""
    if k == 1 and shared and rng.random() < 0.3:
        return [shared[int(rng.integers(len(shared)))]]
    by_part: dict[str, list[str]] = {}
    for ref in fresh:
        by_part.setdefault(ref.split(".")[0], []).append(ref)
    options = [v for v in by_part.values() if len(v) >= k]
    if not options:
        return None
    host = options[int(rng.integers(len(options)))]
    return list(rng.choice(host, size=k, replace=False))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_tree())
def test_random_trees_progressive_equals_reference(tree):
    parts, joins, forces, velocities, seed = tree
    asm = build(parts, joins, forces, velocities)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            res = asm.solve(method="progressive", check=False)
        except (NotApplicableError, SingularSystemError):
            # e.g. a series element whose far side is free: auto takes the direct solve
            res = asm.solve(method="auto", check=False)
            assert res.method == "direct"
    compare(res, parts, joins, forces, velocities)
    # order independence: parts added and joints given in another order
    rng = np.random.default_rng(seed + 1)
    order = rng.permutation(len(parts))
    asm2 = build(parts, [list(reversed(j)) for j in joins[::-1]], forces, velocities,
                 order=order)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res2 = asm2.solve(method=res.method, check=False)
    scale = max(np.max(np.abs(res.dof_powers())), 1e-300)
    for ref in res.dofs:
        assert np.max(np.abs(res2.power(ref) - res.power(ref))) <= 1e-8 * scale


# -- the contract and its errors ------------------------------------------------------------
def test_add_returns_name_and_refuses_clashes_and_dots():
    asm = vp.Assembly(omega=W)
    assert asm.add(vp.Mass(1.0, name="m")) == "m"
    with pytest.raises(InputError, match="already used"):
        asm.add(vp.Mass(2.0, name="m"))
    assert asm.add(vp.Mass(2.0, name="m"), name="m2") == "m2"
    with pytest.raises(InputError, match="contains '.'"):
        asm.add(vp.Mass(1.0, name="a.b"))
    with pytest.raises(InputError, match="not of the form"):
        asm.join("m", "m2.in1")
    with pytest.raises(InputError, match="no substructure named 'x'"):
        asm.force("x.in1", 1.0)
    asm.force("m.nope", 1.0)
    with pytest.raises(InputError, match="'m' has no DOF 'nope'"):
        asm.solve()


def test_join_lists_pairwise_and_conflicting_sources():
    asm = vp.Assembly(omega=W)
    asm.add(vp.Mass(1.0, ports=2, name="a"))
    asm.add(vp.Mass(1.0, ports=2, name="b"))
    with pytest.raises(InputError, match="2 and 1"):
        asm.join(["a.in1", "a.out1"], ["b.in1"])
    asm.join(["a.in1", "a.out1"], ["b.in1", "b.out1"])
    asm.force("a.in1", 1.0)
    asm.velocity("b.in1", 0.0)
    with pytest.raises(InputError, match="both a force and a prescribed velocity"):
        asm.solve()


def test_repr_is_short():
    parts, joins, forces = machines_on_rafts()
    res = build(parts, joins, forces, []).solve()
    assert len(repr(res)) < 200 and "progressive" in repr(res)


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_tree_recursion_on_a_chain_equals_the_chain(case):
    """The tree step itself (not the path shortcut to the chain solvers) on the raft."""
    from vibropower.solvers.tree import solve_tree, topology

    chain, kw = raft_case(case)
    cres = chain.solve(**kw, method="direct")
    system = chain.to_assembly(**kw).system()
    F, V, rc = solve_tree(system, topology(system))
    from vibropower.systems.assembly_result import AssemblyResult

    res = AssemblyResult(system, F, V, "progressive", rc)
    scale = np.max(np.abs(cres.interface_powers()))
    for k, s in enumerate(chain.substructures):
        assert np.max(np.abs(res.power_into(s.name) - cres.dissipated(k + 1))) <= 1e-10 * scale
    assert res.check().ok


def test_tree_backends_agree_and_bad_backend_refused():
    pytest.importorskip("numba")
    parts, joins, forces = machines_on_rafts()
    asm = build(parts, joins, forces, [])
    a = asm.solve(method="progressive", backend="numpy")
    b = asm.solve(method="progressive", backend="numba")
    scale = np.max(np.abs(a.dof_powers()))
    assert np.max(np.abs(a.dof_powers() - b.dof_powers())) <= 1e-12 * scale
    assert np.allclose(a.rcond, b.rcond, rtol=0.5)  # the same kind of estimate
    with pytest.raises(InputError, match="backend must be one of"):
        asm.solve(backend="gpu")


def test_singular_step_named_and_auto_falls_back():
    # a spring hanging from a mass with its far end free carries no force: the tree step for
    # it is singular (no equivalent mobility), auto solves directly
    w = W
    parts = [vp.Mass(2.0, ports=2, name="m").substructure(w),
             vp.Spring(1e4, 0.1, ports=2, name="dangling").substructure(w)]
    joins = [["m.out1", "dangling.in1"]]
    forces = [("m.in1", np.ones(w.size))]
    asm = build(parts, joins, forces, [])
    res = asm.solve()
    assert res.method == "direct"
    compare(res, parts, joins, forces, [])


def test_auto_falls_back_to_direct_when_the_audit_doubts(monkeypatch):
    import vibropower.solvers.tree as tree

    parts, joins, forces = machines_on_rafts()
    asm = build(parts, joins, forces, [])
    good = asm.solve()
    assert good.method == "progressive" and good.check().ok
    real = tree.solve_tree_own

    def corrupted(*args, **kwargs):
        F, V, rc, own, ran = real(*args, **kwargs)
        V = V.copy()
        V[3, 1] *= 1.01  # one DOF at one frequency 1 % off: its joint no longer agrees
        return F, V, rc, own, ran

    monkeypatch.setattr(tree, "solve_tree_own", corrupted)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = asm.solve()
    assert res.method == "direct" and "audit doubts" in res.notes[-1]
    compare(res, parts, joins, forces, [])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        bad = asm.solve(method="progressive")
    assert bad.method == "progressive"
    assert any("joint conditions do not hold" in str(w.message) for w in caught)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_an_exactly_singular_progressive_tree_solve_names_its_frequencies(backend):
    """method="progressive" on a tree exactly at an undamped resonance said "at some
    frequency" (issue 21, item 15); it names the grid point, found by bisection."""
    if backend == "numba":
        pytest.importorskip("numba")
    asm = vp.Assembly(np.array([10.0, 20.0, 30.0]))
    for part in (vp.Mass(1.0, name="c"), vp.Spring(300.0, ports=1, name="s1"),
                 vp.Spring(100.0, ports=1, name="s2")):  # 20^2 = 400: resonant at 20
        asm.add(part)
    asm.join("c.in1", "s1.in1", "s2.in1")
    asm.force("c.in1", 1.0)
    with pytest.raises(vp.SingularSystemError, match=r"exactly singular .* at 20 rad/s$"):
        asm.solve(method="progressive", backend=backend)


def test_the_lost_digits_estimate_is_the_error_a_refinement_removes():
    """Where a progressive tree result's rcond is low, one refinement step with the
    pivoting direct solve estimates the DOF powers' error (issue 21, item 2; the chain
    has its own, power_error). On a well-conditioned tree whose velocities are made 1 %
    wrong at one frequency the estimate is that error; untouched, it is round-off."""
    from vibropower.audit import assembly_checks
    from vibropower.systems.assembly_result import AssemblyResult

    parts, joins, forces = machines_on_rafts()
    asm = build(parts, joins, forces, [])
    good = asm.solve(method="progressive", check=False)
    nf = good.omega.size
    low = np.full(nf, 1.0)
    low[2] = 1e-9  # as if that frequency were ill-conditioned: it is refined
    clean = AssemblyResult(good.system, good.forces, good.velocities, "progressive", low)
    err = assembly_checks.lost_digits(clean, np.ones(nf, bool))
    assert err is not None and err[2] < 1e-10 and np.all(np.delete(err, 2) == 0)
    V = good.velocities.copy()
    V[2] *= 1.01
    bad = AssemblyResult(good.system, good.forces, V, "progressive", low)
    err = assembly_checks.lost_digits(bad, np.ones(nf, bool))
    p_true, p_bad = good.dof_powers()[2], bad.dof_powers()[2]
    scale = 0.5 * np.abs(good.forces[2]) * np.abs(good.velocities[2])
    floor = max(1e-12 * scale.sum(), np.finfo(float).tiny)
    want = np.max(np.abs(p_bad - p_true) / np.maximum(np.abs(p_true), floor))
    assert err[2] == pytest.approx(want, rel=1e-6)
    assert any("lost digits: DOF powers in doubt (off by up to 1 %" in m
               for m in bad.check().messages)
    assert assembly_checks.lost_digits(
        AssemblyResult(good.system, good.forces, V, "direct", low), np.ones(nf, bool)) is None
