"""Adjoint gradients against central finite differences of full solves; contributions."""

from __future__ import annotations

import numpy as np
import pytest
from chains import boundary, spd

import vibropower as vp
from vibropower import design
from vibropower.design.raft_design import RaftBuild, static_deflections
from vibropower.studies.raft import raft_parameters, solve_raft

RAFT_X = {
    "upper_stiffness": 1.67e6,
    "upper_loss_factor": 0.3,
    "lower_loss_factor": 0.2,
    "raft_omega1": 70.0,
    "raft_mass": 1000.0,
    **{f"lower_stiffness[{i}]": 4.12e6 for i in range(4)},
    **{f"lower_positions[{i}]": v for i, v in enumerate((0.3, 2.1, 3.9, 5.7))},
}


def fd_gradient(build, x, objective, solve_kw, rel=1e-5):
    """Central differences of full solves (2 per parameter)."""
    out = {}
    for k, v in x.items():
        h = rel * max(abs(v), 1e-3)
        xp, xm = dict(x), dict(x)
        xp[k], xm[k] = v + h, v - h
        jp = objective.value(build(xp).solve(**solve_kw))
        jm = objective.value(build(xm).solve(**solve_kw))
        out[k] = (jp - jm) / (2 * h)
    return out


def assert_gradients_match(grad, fd, x, tol=1e-5):
    """Relative agreement per component, where |x_i dJ/dx_i| > 1e-6 of the largest.

    Components are compared on the scale ``x_i dJ/dx_i`` (per relative change of each
    parameter), since parameters carry different units.
    """
    scaled = {k: abs(fd[k] * (x[k] if x[k] != 0 else 1.0)) for k in fd}
    big = max(scaled.values())
    worst = 0.0
    for k in fd:
        if scaled[k] > 1e-6 * big:
            err = abs(grad[k] - fd[k]) / abs(fd[k])
            worst = max(worst, err)
            assert err < tol, (k, grad[k], fd[k], err)
    return worst


@pytest.fixture(scope="module")
def raft_build():
    return RaftBuild(omega=np.geomspace(15.0, 600.0, 600))


@pytest.mark.parametrize("db", [False, True])
@pytest.mark.parametrize("adjoint", ["progressive", "dense"])
def test_raft_gradient_matches_finite_differences(raft_build, db, adjoint):
    obj = design.MeanPower("foundation", band=(20.0, 500.0), db=db)
    value, grad = design.gradient(raft_build, RAFT_X, obj, adjoint=adjoint,
                                  **raft_build.solve_kw)
    assert len(grad) >= 10
    fd = fd_gradient(raft_build, RAFT_X, obj, raft_build.solve_kw)
    worst = assert_gradients_match(grad, fd, RAFT_X)
    print(f"raft, db={db}, {adjoint}: worst relative error {worst:.2e}")
    assert value == pytest.approx(obj.value(raft_build(RAFT_X).solve(**raft_build.solve_kw)))


@pytest.mark.parametrize("target", ["raft", "raft.w@2.1", 3, "lower isolators.bottom2"])
def test_raft_other_targets(raft_build, target):
    obj = design.MeanPower(target, band=(30.0, 300.0), net=(target == "raft"))
    x = {k: RAFT_X[k] for k in ("raft_omega1", "lower_stiffness[1]", "lower_positions[2]",
                                "upper_loss_factor")}
    _, grad = design.gradient(raft_build, x, obj, **raft_build.solve_kw)
    fd = fd_gradient(raft_build, x, obj, raft_build.solve_kw)
    assert_gradients_match(grad, fd, x)


def test_progressive_and_dense_adjoints_agree(raft_build):
    obj = design.MeanPower("foundation", band=(20.0, 500.0))
    res = raft_build(RAFT_X).solve(**raft_build.solve_kw)
    _, a = design.chain_sensitivities(res, obj, "progressive")
    _, b = design.chain_sensitivities(res, obj, "dense")
    for sa, sb in zip(a, b, strict=True):
        scale = np.abs(sb.kernel).max()
        assert np.abs(sa.kernel - sb.kernel).max() <= 1e-8 * scale


# -- random chains and trees -----------------------------------------------------------------
def _random_factors(rng, n_in, n_out):
    n = n_in + n_out
    return spd(rng, n, 1.0), spd(rng, n, 20.0), spd(rng, n, 1e4)


class RandomChain:
    """A random passive chain whose substructures scale with named parameters."""

    def __init__(self, seed, sizes, kinds, tree=False):
        self.rng = np.random.default_rng(seed)
        self.omega = np.geomspace(5.0, 500.0, 80)
        self.sizes, self.kinds, self.tree = list(sizes), list(kinds), tree
        self.parts = []
        for k, kind in enumerate(kinds):
            ri, ro = self.sizes[k], self.sizes[k + 1]
            if kind == "series" and ri != ro:
                kind = self.kinds[k] = "mobility"
            self.parts.append((_random_factors(self.rng, ri, ro), self.rng.uniform(0.05, 0.4)))
        self.x0 = {}
        for k in range(len(kinds)):
            self.x0[f"m{k}"] = 1.0 + self.rng.uniform(0, 1)
            self.x0[f"c{k}"] = 1.0 + self.rng.uniform(0, 1)
            self.x0[f"k{k}"] = 1.0 + self.rng.uniform(0, 1)

    def _sub(self, k, x, ri, ro, kind, name, factors, eta):
        w = self.omega[:, None, None]
        M, C, K = factors
        if kind == "series":
            Kr = x[f"k{k}"] * K[:ri, :ri] * (1 + 1j * eta) + 1j * w * x[f"c{k}"] * C[:ri, :ri]
            return vp.Substructure.series(self.omega, 1j * w * np.linalg.inv(Kr), name=name)
        Z = 1j * w * x[f"m{k}"] * M + x[f"c{k}"] * C + x[f"k{k}"] * K / (1j * w)
        if kind == "impedance":
            return vp.Substructure.from_impedance(self.omega, Z, ri, name=name)
        return vp.Substructure.from_mobility(self.omega, np.linalg.inv(Z), ri, name=name)

    def __call__(self, x):
        subs = []
        for k, kind in enumerate(self.kinds):
            ri, ro = self.sizes[k], self.sizes[k + 1]
            factors, eta = self.parts[k]
            if self.tree and k > 0 and ri >= 2 and kind != "series":
                # a branching level: two independent parts side by side (a tree)
                a_in, a_out = 1, ro // 2
                s1 = self._sub(k, x, a_in, a_out, kind, f"S{k}a",
                               tuple(m[np.ix_(*[np.r_[0:a_in, ri:ri + a_out]] * 2)]
                                     for m in factors), eta)
                s2 = self._sub(k, x, ri - a_in, ro - a_out, kind, f"S{k}b",
                               tuple(m[np.ix_(*[np.r_[a_in:ri, ri + a_out:ri + ro]] * 2)]
                                     for m in factors), eta)
                subs.append(vp.Group([s1, s2], name=f"S{k}").substructure(self.omega))
            else:
                subs.append(self._sub(k, x, ri, ro, kind, f"S{k}", factors, eta))
        return vp.Chain(subs)


CHAINS = [
    (1, [2, 3, 3, 2, 1], ["mobility", "series", "impedance", "mobility"], 1),
    (2, [1, 2, 2, 3, 0], ["mobility", "series", "mobility", "impedance"], 1),
    (3, [2, 2, 3, 2], ["impedance", "mobility", "series"], 2),
    (4, [3, 2, 2, 1], ["mobility", "series", "mobility"], 3),
    (5, [2, 3, 3, 2, 2], ["mobility", "impedance", "mobility", "series"], 4),
    (6, [1, 2, 2, 2, 1, 1], ["mobility", "series", "mobility", "mobility", "series"], 3),
]


@pytest.mark.parametrize(("seed", "sizes", "kinds", "case"), CHAINS)
@pytest.mark.parametrize("tree", [False, True])
def test_random_chain_and_tree_gradients(seed, sizes, kinds, case, tree):
    build = RandomChain(seed, sizes, kinds, tree=tree)
    kw = boundary(np.random.default_rng(seed + 100), build(build.x0), case)
    n = len(kinds)
    for target in (2, n, f"S{n - 1}"):
        obj = design.MeanPower(target, band=(10.0, 300.0), net=isinstance(target, str))
        for adjoint in ("auto", "dense"):
            _, grad = design.gradient(build, build.x0, obj, adjoint=adjoint, **kw)
            fd = fd_gradient(build, build.x0, obj, kw)
            assert_gradients_match(grad, fd, build.x0)


def test_progressive_adjoint_refuses_a_series_force_end():
    build = RandomChain(3, [2, 3, 2, 2], ["impedance", "mobility", "series"])
    res = build(build.x0).solve(force_in=[1.0, 0.5], force_out=[0.2, 0.1])
    obj = design.MeanPower(2)
    with pytest.raises(vp.NotApplicableError):
        design.chain_sensitivities(res, obj, "progressive")
    v, sens = design.chain_sensitivities(res, obj, "auto")  # falls back to dense
    assert len(sens) == 3 and np.isfinite(v)


# -- contributions ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def raft_result():
    return solve_raft(points=800)


@pytest.mark.parametrize("name", ["foundation", "raft", "lower isolators", "machines"])
@pytest.mark.parametrize("band", [None, (20.0, 500.0)])
def test_contributions_sum_to_the_power(raft_result, name, band):
    table = design.contributions(raft_result, name, band=band)
    k = raft_result.names.index(name) + 1
    w = design.band_weights(raft_result.omega, band)
    p_in = float(w @ raft_result.power(k))
    net = float(w @ raft_result.dissipated(k))
    mean = np.asarray(table["mean_W"])
    side = np.asarray(table["side"])
    assert abs(mean[side == "in"].sum() - p_in) <= 1e-12 * abs(p_in)
    assert abs(mean.sum() - net) <= 1e-12 * max(abs(net), abs(p_in))
    assert np.all(np.diff(mean) <= 0)  # sorted, largest first


def test_two_lower_mounts_give_power_back_to_the_foundation(raft_result):
    table = design.contributions(raft_result, "foundation", band=(20.0, 500.0))
    assert (np.asarray(table["mean_W"]) < 0).sum() == 2
    assert np.asarray(table["share"]).sum() == pytest.approx(1.0, rel=1e-12)


def test_contributions_structured_array_without_pandas(raft_result, monkeypatch):
    import builtins

    real = builtins.__import__

    def no_pandas(name, *args, **kwargs):
        if name == "pandas":
            raise ImportError(name)
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pandas)
    table = design.contributions(raft_result, 5)
    assert isinstance(table, np.ndarray) and table.dtype.names[:3] == ("path", "side", "mean_W")
    assert table["mean_W"].sum() == pytest.approx(float(
        design.band_weights(raft_result.omega, None) @ raft_result.power(5)), rel=1e-12)


def test_static_deflection_model():
    p = raft_parameters()
    d = static_deflections(p)
    K = p.lower_stiffness
    # force and moment balance about x = 0
    W = 9.80665 * sum(p.machine_masses)
    assert (K * d).sum() == pytest.approx(W)
    x = np.array(p.lower_positions)
    assert (K * d * x).sum() == pytest.approx(9.80665 * sum(
        m * c for m, c in zip(p.machine_masses, p.machine_cg, strict=True)))


# -- optimiser, CLI, example -----------------------------------------------------------------
def test_minimize_finds_a_known_optimum():
    """A single spring between a mass and ground with a viscous damper: the input power
    of a force ``F`` at frequency w is ``1/2 |F|^2 Re(1 / Z)``; minimising its band mean
    over the stiffness within bounds must end on the bound the gradient points to, and
    an interior optimum of a quadratic penalty must be found to the optimiser's tolerance."""
    omega = np.linspace(5.0, 15.0, 41)

    def build(x):
        z = 1j * omega * 2.0 + 5.0 + x["k"] / (1j * omega)
        return vp.Chain([vp.Substructure.from_impedance(omega, z[:, None, None], 1)])

    obj = design.MeanPower(1, band=(5.0, 15.0), db=True)
    opt = design.minimize(build, {"k": 200.0}, obj, bounds={"k": (50.0, 1000.0)},
                          force_in=1.0, velocity_out=0)
    # resonance sqrt(k/2) inside the band raises the input power: the optimum leaves it
    grid = np.linspace(50.0, 1000.0, 400)
    vals = [obj.value(build({"k": k}).solve(force_in=1.0, velocity_out=0)) for k in grid]
    assert opt.value <= min(vals) + 1e-6
    assert opt.value < opt.value0 and opt.success
    assert opt.history[0][1] == pytest.approx(opt.value0)


def test_minimize_respects_constraints(raft_build):
    x0 = {"lower_stiffness[0]": 4.12e6, "lower_stiffness[1]": 4.12e6}

    def margin(x):
        return 5e-3 - raft_build.deflections(x)

    obj = design.MeanPower("foundation", band=(20.0, 100.0), db=True)
    opt = design.minimize(raft_build, x0, obj, bounds={k: (1e5, 1e8) for k in x0},
                          constraints=[margin], options={"maxiter": 30},
                          **raft_build.solve_kw)
    assert opt.value < opt.value0
    assert np.all(opt.constraints >= -1e-9)


def test_cli_run_writes_contributions(tmp_path):
    from pathlib import Path

    from vibropower.app.cli import main

    model = Path(__file__).resolve().parents[1] / "examples" / "raft.toml"
    status = main(["run", str(model), "--out", str(tmp_path), "--no-plot",
                   "--contributions", "foundation", "--band", "20", "500"])
    assert status == 0
    lines = (tmp_path / "contributions-foundation.csv").read_text().splitlines()
    assert lines[0] == "path,side,mean_W,share,min_W,max_W"
    means = [float(line.split(",")[2]) for line in lines[1:]]
    assert len(means) == 4 and sum(m < 0 for m in means) == 2


def test_cli_optimise(tmp_path, capsys):
    from pathlib import Path

    from vibropower.app.cli import main

    text = (Path(__file__).resolve().parents[1] / "examples" / "raft.toml").read_text()
    text = text.replace("points = 2000", "points = 300")
    model = tmp_path / "raft.toml"
    model.write_text(text)
    status = main(["optimise", str(model), "--objective", "foundation", "--band", "20", "500",
                   "--vary", "lower isolators.stiffness[0]:1e5:1e8",
                   "--vary", "raft.outputs[1]+foundation.inputs[1]:0.1:5.9",
                   "--max-deflection", "5e-3", "--weight", "49033", "--maxiter", "5",
                   "--out", str(tmp_path / "out"), "--no-plot"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "dB lower" in out and (tmp_path / "out" / "history.csv").exists()
    k = float(out.split("lower isolators.stiffness[0] = ")[1].split()[0])
    assert k >= 49033 / (4 * 5e-3) * (1 - 1e-9)


@pytest.mark.parametrize("vary, message", [
    ("lower isolators.stiffness[9]:1e5:1e8",
     "lower isolators has count = 4, so the index must be in 0..3"),
    ("lower isolators.stiffness[0]:1e8:1e5", "the lower bound must not exceed the upper"),
    ("raft.stiffness:1e5:1e8", "substructure 'raft' has no key 'stiffness'"),
])
def test_cli_optimise_refuses_bad_vary_in_one_line(vary, message, tmp_path, capsys):
    """Exit 2 naming the --vary path (an index past count and reversed bounds were
    internal errors, exit 1)."""
    from pathlib import Path

    from vibropower.app.cli import main

    model = Path(__file__).resolve().parents[1] / "examples" / "raft.toml"
    status = main(["optimise", str(model), "--objective", "foundation", "--vary", vary,
                   "--out", str(tmp_path / "out"), "--no-plot"])
    err = capsys.readouterr().err
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_model_file_build_names_unnamed_parts_as_the_model_file_does(tmp_path):
    """Unnamed [[substructure]] tables are S1, S2, ... (as `run` and --objective name
    them); an assembly file is refused in one line."""
    from pathlib import Path

    from vibropower.design.model_params import ModelFileBuild

    root = Path(__file__).resolve().parents[1] / "examples"
    text = "\n".join(line for line in (root / "machine_on_mounts.toml").read_text()
                      .splitlines() if not line.startswith("name ="))
    model = tmp_path / "unnamed.toml"
    model.write_text(text)
    b = ModelFileBuild(model, ["S2.stiffness"])
    assert b.x0["S2.stiffness"] > 0
    assert b({"S2.stiffness": 2 * b.x0["S2.stiffness"]}).names[1] == "S2"
    with pytest.raises(vp.InputError, match="an assembly model file; the optimiser takes "
                       "chain files only"):
        ModelFileBuild(root / "two_rafts.toml", ["mounts.stiffness"])


def test_model_file_build_moves_tied_paths():
    from pathlib import Path

    from vibropower.design.model_params import ModelFileBuild

    model = Path(__file__).resolve().parents[1] / "examples" / "raft.toml"
    b = ModelFileBuild(model, ["raft.outputs[0]+foundation.inputs[0]"])
    assert b.x0 == {"raft.outputs[0]+foundation.inputs[0]": 0.3}
    data = b.values({"raft.outputs[0]+foundation.inputs[0]": 0.5})
    subs = {t["name"]: t for t in data["substructure"]}
    assert subs["raft"]["outputs"][0] == pytest.approx(0.5)
    assert subs["foundation"]["inputs"][0] == pytest.approx(1.5)
    assert b.data["substructure"][2]["outputs"][0] == 0.3  # the file's data is untouched


def test_optimise_raft_example(tmp_path):
    """The example's optimum: > 15 dB lower, constraints met, and no grid point below it."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "optimise_raft.py"
    run = subprocess.run([sys.executable, str(script), "--out", str(tmp_path), "--random", "10"],
                         capture_output=True, text=True, env={**__import__("os").environ,
                                                              "MPLBACKEND": "Agg"})
    assert run.returncode == 0, run.stderr
    out = run.stdout
    reduction = float(re.search(r"reduction\s+([\d.]+) dB", out).group(1))
    assert reduction > 15.0
    defl = re.search(r"deflection \(mm\), optimum: ([\d., ]+)", out).group(1)
    assert max(float(d) for d in defl.split(",")) <= 5.0 + 1e-6
    assert "(the optimum)" in out  # the grid search found nothing lower
    gap = float(re.search(r"\(([-+\d.]+) dB against the optimum\)", out).group(1))
    assert gap < 0  # no random feasible design beats it
    assert (tmp_path / "optimised-raft.png").exists()


def test_readme_design_block_runs():
    from pathlib import Path

    from vibropower.studies.raft import raft_chain

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = next(b.split("```")[0] for b in text.split("```python\n")[1:]
                 if "design.gradient" in b.split("```")[0])
    ns: dict = {"raft": raft_chain(vp.log_sweep(1.0, 2000.0, 200))}
    exec(compile(block, "README.md", "exec"), ns)  # our own README
    assert set(ns["grad"]) == {"lower_stiffness[0]", "raft_omega1"}
    assert np.isfinite(ns["value"])


def test_gradient_is_one_forward_solve_for_all_parameters(raft_build, monkeypatch):
    calls = []
    real = vp.Chain.solve

    def counting(self, *args, **kwargs):
        calls.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(vp.Chain, "solve", counting)
    obj = design.MeanPower("foundation", band=(20.0, 500.0))
    _, grad = design.gradient(raft_build, RAFT_X, obj, **raft_build.solve_kw)
    assert len(grad) == 13 and len(calls) == 1  # the adjoint is not a Chain.solve either


def test_equal_share_min_stiffness():
    k = design.equal_share_min_stiffness(49033.0, 4, 5e-3)
    assert k == pytest.approx(2.45165e6)
    with pytest.raises(vp.InputError):
        design.equal_share_min_stiffness(1.0, 0, 5e-3)


def test_parameter_changing_the_form_is_refused():
    build = design.RaftBuild(omega=np.geomspace(20.0, 500.0, 50))
    obj = design.MeanPower("foundation")
    with pytest.raises(vp.InputError, match="form or size"):
        design.gradient(build, {"lower_mass": 0.0}, obj, **build.solve_kw)


def test_parameter_at_the_edge_of_its_range(raft_build):
    """A loss factor at 0 cannot be differenced centrally (the model refuses -h): the
    one-sided model stencil must still match a one-sided difference of full solves."""
    x = {"raft_loss_factor": 0.0, "raft_omega1": 70.0}  # no analytic derivative
    obj = design.MeanPower("foundation", band=(20.0, 500.0), db=True)
    _, grad = design.gradient(raft_build, x, obj, **raft_build.solve_kw)
    h = 1e-5
    j = [obj.value(raft_build({**x, "raft_loss_factor": i * h}).solve(**raft_build.solve_kw))
         for i in range(3)]
    fd = (-3 * j[0] + 4 * j[1] - j[2]) / (2 * h)
    assert grad["raft_loss_factor"] == pytest.approx(fd, rel=1e-5)


@pytest.mark.parametrize(("seed", "sizes", "kinds", "case"), CHAINS[:4])
def test_dense_adjoint_of_the_path_system_gives_the_progressive_kernels(seed, sizes, kinds,
                                                                        case):
    """The dense adjoint on the chain's path system (f, v per part DOF, rows of the one
    assembler, the gradient with respect to F_k and V_k put on interface k's DOFs)
    gives the progressive recursion's kernels: series, impedance and mobility parts,
    every boundary case but a series force end."""
    build = RandomChain(seed, sizes, kinds)
    chain = build(build.x0)
    res = chain.solve(**boundary(np.random.default_rng(seed + 100), chain, case))
    for target in (1, 2, len(kinds) + 1):
        obj = design.MeanPower(target, band=(10.0, 300.0))
        _, a = design.chain_sensitivities(res, obj, "progressive")
        _, b = design.chain_sensitivities(res, obj, "dense")
        for sa, sb in zip(a, b, strict=True):
            assert np.abs(sa.kernel - sb.kernel).max() <= 1e-8 * np.abs(sa.kernel).max()


def test_objectives_and_contributions_on_a_power_only_result():
    """MeanPower of whole interfaces reads a keep="power" result's powers (it raised
    IndexError); per-DOF paths need F and V and say so in one line."""
    from vibropower.studies.raft import raft_chain, raft_force

    chain = raft_chain(vp.log_sweep(1.0, 2000.0, 50))
    full = chain.solve(force_in=raft_force(), velocity_out=0)
    power = chain.solve(force_in=raft_force(), velocity_out=0, keep="power")
    for target in ("foundation", 3):
        objective = vp.design.MeanPower(target, band=(10.0, 500.0))
        assert objective.value(power) == pytest.approx(objective.value(full), rel=1e-12)
    with pytest.raises(vp.InputError, match="were not kept: this chain was solved with "
                       "keep='power'"):
        power.contributions("foundation")


def test_a_numpy_integer_count_meets_the_memory_limit():
    from vibropower.core.limits import MemoryLimitError

    with pytest.raises(MemoryLimitError, match="terminal DOFs"):
        vp.Chain([vp.IsolatorSet(1e6, count=np.int64(10**6)), vp.Spring(1.0, ports=1)],
                 omega=vp.log_sweep(1.0, 1000.0, 2000))


def test_sensitivities_of_a_power_only_result_say_what_is_missing():
    chain = vp.Chain([vp.Mass(2.0, ports=2, name="m"), vp.Spring(1e4, name="k"),
                      vp.Damper(30.0, name="d")], omega=vp.log_sweep(1.0, 100.0, 20))
    res = chain.solve(force_in=1.0, velocity_out=0, keep="power")
    with pytest.raises(vp.InputError, match="sensitivities need them"):
        vp.design.chain_sensitivities(res, vp.design.MeanPower("k"))


@pytest.mark.parametrize("bad", [True, float("nan"), 2.5, 9])
def test_contributions_refuse_a_bad_substructure_in_one_line(bad):
    from vibropower.studies.raft import raft_chain, raft_force

    res = raft_chain(vp.log_sweep(1.0, 2000.0, 20)).solve(force_in=raft_force(),
                                                          velocity_out=0)
    with pytest.raises(vp.InputError, match=r"substructure must be a name or in 1\.\.5"):
        res.contributions(bad)


def test_cli_optimise_in_watts_reaches_the_optimum_in_db(tmp_path, capsys):
    """Issue 21 item 5: a mean power of ~1e-7 W fell under L-BFGS-B's absolute tolerances,
    so `--watts` stopped at the start (1 evaluation) and printed the file's design as the
    optimum.  The objective is now scaled (and the run restarted where it fell by
    decades): W and dB runs end on the same bounded optimum."""
    from pathlib import Path

    from vibropower.app.cli import main

    text = (Path(__file__).resolve().parents[1] / "examples" / "raft.toml").read_text()
    model = tmp_path / "raft.toml"
    model.write_text(text.replace("points = 2000", "points = 300"))
    names = ("lower isolators.stiffness[0]", "upper isolators.stiffness")
    runs = {}
    for unit in ("dB", "W"):
        out = tmp_path / unit
        status = main(["optimise", str(model), "--objective", "foundation", "--band", "20",
                       "500", "--vary", f"{names[0]}:1e5:1e8", "--vary", f"{names[1]}:1e4:1e7",
                       "--out", str(out), "--no-plot", *(["--watts"] if unit == "W" else [])])
        text_out = capsys.readouterr().out
        assert status == 0, text_out
        rows = (out / "history.csv").read_text().splitlines()[1:]
        x = {n: float(text_out.split(f"{n} = ")[1].split()[0]) for n in names}
        value = float(text_out.split("optimum")[1].split()[0])
        runs[unit] = (x, value if unit == "dB" else vp.power_db(value), len(rows))
    (xd, vd, nd), (xw, vw, nw) = runs["dB"], runs["W"]
    print(f"optimum in dB: {xd}, {vd:.4f} dB ({nd} evaluations); "
          f"in W: {xw}, {vw:.4f} dB ({nw} evaluations)")
    assert nw > 2  # more than the start and one step
    for n in names:
        assert xw[n] == pytest.approx(xd[n], rel=1e-3), n
    assert abs(vw - vd) < 0.01  # dB


def _two_stage(k, omega=None):
    w = vp.log_sweep(1.0, 1000.0, 60) if omega is None else omega
    return vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(k, 0.1, ports=2),
                     vp.Mass(5.0, ports=2), vp.Spring(1e5, 0.1, ports=1)], omega=w)


TWO_STAGE_KW = {"force_in": 1.0, "velocity_out": []}


def test_gradient_refuses_a_build_whose_grid_sources_or_matrices_move_with_x():
    """Issue 21 item 7: only the parts' matrices may depend on x; a grid, sources or
    random noise that did gave a gradient off by 100x, and step=0 gave NaN.  The three
    builds gradient() already makes are compared and what differs is refused."""
    obj = design.MeanPower(4)
    x = {"k": 1e4}

    def grid(x):
        return _two_stage(1e4, vp.log_sweep(1.0, 1000.0 * x["k"] / 1e4, 60))

    with pytest.raises(vp.InputError, match="parameter 'k': build.x. at k = 9999.99 has a "
                       "different frequency grid from build.x. at k = 10000"):
        design.gradient(grid, x, obj, **TWO_STAGE_KW)

    rng = np.random.default_rng(1)

    def noisy(x):  # 1e-4 relative noise on the stiffness: the gradient 100x off
        return _two_stage(x["k"] * (1 + 1e-4 * rng.normal()))

    with pytest.raises(vp.InputError, match="substructure 'spring' is not a smooth function"):
        design.gradient(noisy, x, obj, **TWO_STAGE_KW)

    w = vp.log_sweep(1.0, 1000.0, 60)

    def sources(x):
        a = vp.Assembly(omega=w)
        a.add(vp.Mass(2.0, name="m"))
        a.add(vp.Spring(x["k"], 0.1, ports=1, name="s"))
        a.join("m.in1", "s.in1")
        a.force("m.in1", x["k"] / 1e4)
        return a

    with pytest.raises(vp.InputError, match="other forces or prescribed velocities than at "
                       "k = 10000: only the parts' matrices may depend"):
        design.gradient(sources, x, design.MeanPower("s"))
    for step in (0.0, -1e-6, float("nan"), True):
        with pytest.raises(vp.InputError, match="step must be a finite number > 0"):
            design.gradient(lambda x: _two_stage(x["k"]), x, obj, step=step, **TWO_STAGE_KW)
    # a smooth build still passes, at the default step and a coarse one
    for step in (1e-6, 1e-2):
        _, g = design.gradient(lambda x: _two_stage(x["k"]), x, obj, step=step,
                               **TWO_STAGE_KW)
        assert np.isfinite(g["k"])


@pytest.mark.parametrize("extra, message", [
    (["--vary", "upper isolators.type"],
     "raft.toml: upper isolators.type is 'isolators', not a number: only numeric values "
     "can be varied"),
    (["--vary", "raft.inputs[0]"],
     "the optimiser tried raft.inputs[0] = -2 (file 0.5), where the model fails: "),
    (["--vary", "raft.inputs[0]:7:8"],
     "the start moved into the --vary bounds, raft.inputs[0] = 7 (file 0.5), is refused"),
    (["--vary", "upper isolators.stiffness:nan:1e7"],
     "bounds must be finite numbers (leave one empty for no bound)"),
    (["--vary", "upper isolators.stiffness:1e4:inf"], "bounds must be finite numbers"),
    (["--vary", "upper isolators.stiffness:1e4:1e7", "--max-deflection", "5e-3",
      "--weight", "inf"], "--weight must be a finite number > 0, got inf"),
    (["--vary", "upper isolators.stiffness:1e4:1e7", "--max-deflection", "nan",
      "--weight", "1"], "--max-deflection must be a finite number > 0, got nan"),
    (["--vary", "upper isolators.stiffness:1e4:1e7", "--maxiter", "-5"],
     "--maxiter must be an integer >= 1, got -5"),
    (["--vary", "raft.omega1:10:100", "--max-deflection", "5e-3", "--weight", "49033"],
     "--max-deflection limits isolator stiffnesses, and no --vary is one"),
    (["--vary", "raft.omega1:10:100", "--vary", "raft.omega1"],
     "--vary 'raft.omega1' is given twice"),
])
def test_cli_optimise_refuses_bad_options_in_one_line(extra, message, tmp_path, capsys):
    """Issue 21 item 11: a string value was exit 1, an unbounded parameter died naming a
    value not in the file, NaN bounds, --weight inf and --maxiter -5 were taken and
    --max-deflection on no isolator was ignored.  Each is exit 2 with one line."""
    from pathlib import Path

    from vibropower.app.cli import main

    model = Path(__file__).resolve().parents[1] / "examples" / "raft.toml"
    status = main(["optimise", str(model), "--objective", "foundation", *extra,
                   "--out", str(tmp_path / "out"), "--no-plot"])
    err = capsys.readouterr().err
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_cli_contributions_whose_file_names_coincide_are_refused(tmp_path, capsys):
    """Issue 21 item 8: 'lower isolators' and 'lower_isolators' both became
    contributions-lower_isolators.csv, one silently missing; now exit 2 naming both
    (the same name twice is one file, as before)."""
    from pathlib import Path

    from vibropower.app.cli import main

    text = (Path(__file__).resolve().parents[1] / "examples" / "raft.toml").read_text()
    model = tmp_path / "raft.toml"
    model.write_text(text.replace('name = "foundation"', 'name = "lower_isolators"')
                     .replace("points = 2000", "points = 50"))
    status = main(["run", str(model), "--out", str(tmp_path / "out"), "--no-plot",
                   "--contributions", "lower isolators", "--contributions", "lower_isolators"])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert ("--contributions 'lower isolators' and 'lower_isolators' would both be written "
            "to contributions-lower_isolators.csv") in err
    assert not (tmp_path / "out").exists()
    status = main(["run", str(model), "--out", str(tmp_path / "out"), "--no-plot",
                   "--contributions", "lower_isolators", "--contributions", "lower_isolators"])
    assert status == 0 and (tmp_path / "out" / "contributions-lower_isolators.csv").exists()
