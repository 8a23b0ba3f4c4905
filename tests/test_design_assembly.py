"""Assembly adjoint gradients against central differences of full solves; contributions."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest
from chains import spd
from test_design import CHAINS, RandomChain, assert_gradients_match, fd_gradient  # noqa: F401

import vibropower as vp
from vibropower import design

ROOT = Path(__file__).resolve().parents[1]


def _two_rafts():
    spec = importlib.util.spec_from_file_location("two_rafts", ROOT / "examples" / "two_rafts.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


two_rafts = _two_rafts()
OMEGA = vp.log_sweep(5.0, 3000.0, 300)


class TwoRafts:
    """``x -> examples/two_rafts.py``'s assembly with those parameters overridden."""

    def __init__(self, omega=OMEGA):
        self.omega = omega

    def __call__(self, x):
        return two_rafts.build(self.omega, **x)


TWO_RAFTS_X = {k: v for k, v in two_rafts.PARAMETERS.items()}


# -- (a) the two-rafts tree --------------------------------------------------------------------
@pytest.mark.parametrize(("target", "db"), [("hull", True), ("raft2", False),
                                            ("raft2_mounts.bottom1", False)])
def test_two_rafts_gradient_matches_finite_differences(target, db):
    build = TwoRafts()
    obj = design.MeanPower(target, band=(20.0, 500.0), db=db)
    value, grad = design.gradient(build, TWO_RAFTS_X, obj)
    assert len(grad) >= 8
    fd = fd_gradient(build, TWO_RAFTS_X, obj, {})
    worst = assert_gradients_match(grad, fd, TWO_RAFTS_X)
    print(f"two rafts, {target}, db={db}: worst relative error {worst:.2e}")
    assert value == pytest.approx(obj.value(build(TWO_RAFTS_X).solve()), rel=1e-12)


def test_interface_number_is_refused_for_an_assembly():
    obj = design.MeanPower(2)
    with pytest.raises(vp.InputError, match="interface number applies to a Chain only"):
        design.gradient(TwoRafts(OMEGA[:20]), {"raft1_omega1": 200.0}, obj)


def test_progressive_adjoint_is_refused_for_an_assembly():
    obj = design.MeanPower("hull")
    with pytest.raises(vp.InputError, match="for chains"):
        design.gradient(TwoRafts(OMEGA[:20]), {"raft1_omega1": 200.0}, obj,
                        adjoint="progressive")


def test_reduced_dense_and_sparse_adjoints_agree():
    """The three solves of the transposed system: the reduced N x N one (the default),
    the full 2N one batched, one sparse LU per frequency; on a tree with rigid bodies,
    beams and isolators, on random trees with series and impedance parts, on a loop."""
    from vibropower.design.assembly_adjoint import assembly_sensitivities

    cases = [(TwoRafts()(TWO_RAFTS_X), "raft1"), (Ring()(Ring().x0), "s1")]
    for seed in range(6):
        t = RandomTree(seed)
        cases.append((t(t.x0), t.specs[-1][0]))
    for asm, target in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = asm.solve()
        obj = design.MeanPower(target, band=(20.0, 300.0))
        va, a = assembly_sensitivities(res, obj, "dense")
        for method in ("reduced", "sparse"):
            vb, b = assembly_sensitivities(res, obj, method)
            assert va == vb
            scale = max(np.abs(s.kernel).max() for s in a)
            for sa, sb in zip(a, b, strict=True):
                assert np.abs(sa.kernel - sb.kernel).max() <= 1e-9 * scale, (target, method)


def test_chain_adjoint_of_a_path_assembly_equals_the_transposed_system():
    """A path-shaped assembly solved as a chain gets its kernels from the chain's
    progressive adjoint (the default): the same as the dense transposed system's to
    round-off, with parts reordered (the two rafts' generator side runs backwards), series
    and impedance parts, the four end cases, and weighted, dB and unit-weight targets."""
    from chains import boundary, random_chain

    from vibropower.design.assembly_adjoint import assembly_sensitivities
    from vibropower.uncertainty.first_order import objective_lines

    rng = np.random.default_rng(3)
    omega = np.geomspace(5.0, 500.0, 40)
    cases = [(TwoRafts()(TWO_RAFTS_X), ["hull", "raft1", "generator_mounts", "pump"])]
    for _ in range(10):
        n = int(rng.integers(2, 6))
        chain = random_chain(rng, omega, rng.integers(1, 4, size=n + 1),
                             rng.choice(["mobility", "impedance", "series"], size=n))
        kw = boundary(rng, chain, int(rng.integers(1, 5)))
        cases.append((chain.to_assembly(**kw), [s.name for s in chain.substructures]))
    ran = 0
    for asm, targets in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = asm.solve()
        for target in targets:
            for obj in (design.MeanPower(target, band=(20.0, 300.0)),
                        design.MeanPower(target, db=True), objective_lines(res, target, "into")):
                va, a = assembly_sensitivities(res, obj, "dense")
                try:
                    vb, b = assembly_sensitivities(res, obj, "chain")
                except vp.NotApplicableError:  # a series element at a force end
                    continue
                ran += 1
                _, c = assembly_sensitivities(res, obj)  # auto: the chain's
                assert va == vb
                scale = max(np.abs(s.kernel).max() for s in a)
                for sa, sb, sc in zip(a, b, c, strict=True):
                    assert sa.kernel.shape == sb.kernel.shape
                    assert np.abs(sa.kernel - sb.kernel).max() <= 1e-12 * scale, target
                    assert np.array_equal(sb.kernel, sc.kernel)
    assert ran >= 60


def test_chain_adjoint_is_refused_where_the_assembly_is_no_chain():
    obj = design.MeanPower("s1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = Ring()(Ring().x0).solve()
    from vibropower.design.assembly_adjoint import assembly_sensitivities

    with pytest.raises(vp.NotApplicableError, match="path-shaped"):
        assembly_sensitivities(res, obj, "chain")


# -- (b) random trees --------------------------------------------------------------------------
class RandomTree:
    """A random passive tree of mobility, impedance and series parts.

    Part ``p`` is ``Z = j w m_p M + c_p C + k_p K / (j w)`` (SPD ``M, C, K``; a mobility
    part holds ``Z^-1``; a series element ``C = j w (k_p K (1 + j eta) + j w c_p C)^-1``),
    so ``m_p, c_p, k_p`` scale its mass, damping and stiffness.  Each new part hangs from
    one or two free DOFs of an earlier part, or from an existing joint (a joint of three);
    a series element hangs by its whole first side and its far side is grounded.
    """

    def __init__(self, seed, n_parts=5):
        rng = np.random.default_rng(seed)
        self.omega = np.geomspace(5.0, 500.0, 60)
        self.specs, self.forces, self.velocities = [], [], []
        free: list[str] = []
        joined: list[list[str]] = []  # the joints, as lists of DOFs (some grow to three)
        self.joins = joined
        for p in range(n_parts):
            n = int(rng.integers(1, 4))
            kind = str(rng.choice(["mobility", "impedance", "series"] if p else
                                  ["mobility", "impedance"]))
            if kind == "series":
                n = 1 if n < 2 else 2
                m = 2 * n
            else:
                m = n + int(rng.integers(1, 3))
            name = f"p{p}"
            n_in = n if kind == "series" else 1
            factors = (spd(rng, m if kind != "series" else n, 1.0),
                       spd(rng, m if kind != "series" else n, 20.0),
                       spd(rng, m if kind != "series" else n, 1e4), rng.uniform(0.05, 0.3))
            self.specs.append((name, kind, m, n_in, factors))
            labels = ([f"{name}.in{j + 1}" for j in range(n_in)]
                      + [f"{name}.out{j + 1}" for j in range(m - n_in)])
            if p:
                k = n if kind == "series" else int(rng.integers(1, 3))
                mine = labels[:k]
                if k == 1 and joined and rng.random() < 0.35:
                    j = joined[int(rng.integers(len(joined)))]
                    j.append(mine[0])
                else:
                    hosts_by = {}
                    for r in free:
                        hosts_by.setdefault(r.split(".")[0], []).append(r)
                    options = [v for v in hosts_by.values() if len(v) >= k]
                    host = options[int(rng.integers(len(options)))] if options else None
                    if host is None:
                        mine = []
                    for a, b in zip(mine, host or [], strict=False):
                        free.remove(b)
                        joined.append([b, a])
                labels = [r for r in labels if r not in mine]
                if kind == "series":  # the far side to ground: it carries a force
                    self.velocities += [(r, 0.0) for r in labels]
                    labels = []
            free.extend(labels)
        rng.shuffle(free)
        half = max(1, len(free) // 2)
        self.forces = [(r, complex(rng.standard_normal(), rng.standard_normal()))
                       for r in free[:half]]
        self.velocities += [(r, 0.0) for r in free[half:half + 1]]
        self.x0 = {}
        for name, *_ in self.specs:
            for q in "mck":
                self.x0[f"{q}_{name}"] = 1.0 + rng.uniform(0, 1)

    def _sub(self, x, name, kind, m, n_in, factors):
        w = self.omega[:, None, None]
        M, C, K, eta = factors
        m_, c_, k_ = x[f"m_{name}"], x[f"c_{name}"], x[f"k_{name}"]
        if kind == "series":
            Kr = k_ * K * (1 + 1j * eta) + 1j * w * c_ * C
            return vp.Substructure.series(self.omega, 1j * w * np.linalg.inv(Kr), name=name)
        Z = 1j * w * m_ * M + c_ * C + k_ * K / (1j * w)
        if kind == "impedance":
            return vp.Substructure.from_impedance(self.omega, Z, n_in, name=name)
        return vp.Substructure.from_mobility(self.omega, np.linalg.inv(Z), n_in, name=name)

    def __call__(self, x):
        asm = vp.Assembly(self.omega)
        for spec in self.specs:
            asm.add(self._sub(x, *spec))
        for j in self.joins:
            asm.join(*j)
        for r, v in self.forces:
            asm.force(r, v)
        for r, v in self.velocities:
            asm.velocity(r, v)
        return asm


@pytest.mark.parametrize("seed", range(6))
def test_random_tree_gradients(seed):
    build = RandomTree(seed)
    asm = build(build.x0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = asm.solve()
    names = [s[0] for s in build.specs]
    last = names[-1]
    dof = res.dofs[int(np.argmax(np.abs(res.dof_powers()).max(axis=0)))]
    for target in (names[0], last, dof):
        obj = design.MeanPower(target, band=(10.0, 300.0))
        _, grad = design.gradient(build, build.x0, obj)
        fd = fd_gradient(build, build.x0, obj, {})
        worst = assert_gradients_match(grad, fd, build.x0)
        print(f"random tree {seed} ({res.method}), {target}: worst relative error {worst:.2e}")


# -- (c) a loop --------------------------------------------------------------------------------
class Ring:
    """Four masses and four springs in a ring, held by a mount spring at m0, driven at m2:
    a loop, solved directly."""

    def __init__(self):
        self.omega = np.geomspace(5.0, 500.0, 80)
        self.x0 = {**{f"mass{i}": 1.0 + i for i in range(4)},
                   **{f"k{i}": 1e4 * (1 + i) for i in range(4)},
                   **{f"eta{i}": 0.1 + 0.02 * i for i in range(4)},
                   "k_mount": 3e4, "eta_mount": 0.2}

    def __call__(self, x):
        asm = vp.Assembly(self.omega)
        for i in range(4):
            asm.add(vp.Mass(x[f"mass{i}"], ports=2, name=f"m{i}"))
            asm.add(vp.Spring(x[f"k{i}"], x[f"eta{i}"], ports=2, name=f"s{i}"))
        asm.add(vp.Spring(x["k_mount"], x["eta_mount"], ports=1, name="mount"))
        for i in range(4):
            asm.join(f"m{i}.out1", f"s{i}.in1")
            asm.join(f"s{i}.out1", f"m{(i + 1) % 4}.in1")
        asm.join("m0.in1", "mount.in1")
        asm.force("m2.in1", 1.0)
        return asm


@pytest.mark.parametrize("target", ["mount", "s1", "m3.out1"])
def test_ring_gradient_matches_finite_differences(target):
    build = Ring()
    assert build(build.x0).solve().method == "direct"  # a loop
    obj = design.MeanPower(target, band=(20.0, 300.0), db=(target == "mount"))
    _, grad = design.gradient(build, build.x0, obj)
    fd = fd_gradient(build, build.x0, obj, {})
    worst = assert_gradients_match(grad, fd, build.x0)
    print(f"ring, {target}: worst relative error {worst:.2e}")


# -- a chain and the same chain as an assembly -------------------------------------------------
@pytest.mark.parametrize(("seed", "sizes", "kinds", "case"), CHAINS)
def test_chain_and_its_assembly_give_the_same_gradient(seed, sizes, kinds, case):
    from chains import boundary

    build = RandomChain(seed, sizes, kinds, tree=seed % 2 == 0)
    kw = boundary(np.random.default_rng(seed + 100), build(build.x0), case)
    n = len(kinds)
    last = build(build.x0).substructures[-1].name
    for target in (f"S{n - 1}", last):
        chain_obj = design.MeanPower(target, band=(10.0, 300.0), net=True)
        asm_obj = design.MeanPower(target, band=(10.0, 300.0))
        vc, gc = design.gradient(build, build.x0, chain_obj, **kw)
        va, ga = design.gradient(lambda x: build(x).to_assembly(**kw), build.x0, asm_obj)
        assert va == pytest.approx(vc, rel=1e-10)
        big = max(abs(g * build.x0[k]) for k, g in gc.items())
        for k in gc:
            assert abs(ga[k] - gc[k]) * build.x0[k] <= 1e-8 * big, k


def test_raft_chain_and_its_assembly_give_the_same_gradient():
    from test_design import RAFT_X

    raft = design.RaftBuild(omega=np.geomspace(15.0, 600.0, 300))
    kw = raft.solve_kw
    obj = design.MeanPower("foundation", band=(20.0, 500.0), db=True)
    vc, gc = design.gradient(raft, RAFT_X, obj, **kw)
    va, ga = design.gradient(lambda x: raft(x).to_assembly(**kw), RAFT_X, obj)
    assert va == pytest.approx(vc, abs=1e-10)
    big = max(abs(g * RAFT_X[k]) for k, g in gc.items())
    worst = max(abs(ga[k] - gc[k]) * RAFT_X[k] / big for k in gc)
    print(f"raft chain vs assembly: largest difference {worst:.2e} of the largest component")
    assert worst <= 1e-8


def test_gradient_is_one_assembly_solve(monkeypatch):
    calls = []
    real = vp.Assembly.solve

    def counting(self, *args, **kwargs):
        calls.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(vp.Assembly, "solve", counting)
    obj = design.MeanPower("hull", band=(20.0, 500.0))
    _, grad = design.gradient(TwoRafts(OMEGA[::3]), TWO_RAFTS_X, obj)
    assert len(grad) == len(TWO_RAFTS_X) and len(calls) == 1


def test_minimize_an_assembly():
    build = Ring()
    x0 = {"k_mount": 3e4, "eta_mount": 0.2}
    obj = design.MeanPower("mount", band=(20.0, 300.0), db=True)

    def rebuilt(x):
        return build({**build.x0, **x})

    opt = design.minimize(rebuilt, x0, obj, bounds={"k_mount": (1e3, 1e6),
                                                    "eta_mount": (0.05, 0.5)},
                          options={"maxiter": 20})
    assert opt.value < opt.value0
    assert opt.result.method == "direct"


# -- contributions -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_rafts_result():
    return TwoRafts()(TWO_RAFTS_X).solve()


@pytest.mark.parametrize("band", [None, (20.0, 500.0)])
def test_assembly_contributions_sum_to_the_power(two_rafts_result, band):
    res = two_rafts_result
    w = design.band_weights(res.omega, band)
    biggest = max(abs(float(w @ res.power_into(n))) for n in res.names)
    for name in res.names:
        table = res.contributions(name, band=band)
        total = float(w @ res.power_into(name))
        mean = np.asarray(table["mean_W"])
        scale = max(abs(total), np.abs(mean).max())
        assert abs(mean.sum() - total) <= 1e-12 * scale, name
        assert len(mean) == res.system.parts[res.system.part_index[name]].n_terminals
        assert np.all(np.diff(mean) <= 0)  # sorted, largest first
        if abs(total) > 1e-9 * biggest:  # a lossless machine absorbs round-off: no shares
            assert np.asarray(table["share"]).sum() == pytest.approx(1.0, rel=1e-10)
        assert table.attrs["total_in_W"] == pytest.approx(total, rel=1e-12)
    # the hull takes power in through the second raft's mounts and gives some back
    hull = res.contributions("hull", band=(20.0, 500.0))
    assert (np.asarray(hull["mean_W"]) < 0).any()


def test_chain_result_contributions_method(two_rafts_result):
    from vibropower.studies.raft import solve_raft

    res = solve_raft(points=200)
    a = res.contributions("foundation", band=(20.0, 500.0))
    b = design.contributions(res, "foundation", band=(20.0, 500.0))
    assert list(a["mean_W"]) == list(b["mean_W"])
    with pytest.raises(vp.InputError, match="part name"):
        two_rafts_result.contributions(3)


def test_cli_run_assembly_writes_contributions(tmp_path):
    from vibropower.app.cli import main

    model = ROOT / "examples" / "two_rafts.toml"
    status = main(["run", str(model), "--out", str(tmp_path), "--no-plot",
                   "--contributions", "hull", "--band", "20", "500"])
    assert status == 0
    lines = (tmp_path / "contributions-hull.csv").read_text().splitlines()
    assert lines[0] == "path,side,mean_W,share,min_W,max_W"
    rows = [line.split(",") for line in lines[1:]]
    assert sorted(r[0] for r in rows) == ["w@2", "w@3", "w@6.5", "w@7.5"]
    assert sum(float(r[3]) for r in rows) == pytest.approx(1.0, rel=1e-10)
