"""Cost of the adjoint gradient against one solve and against finite differences.

The raft benchmark (2000 log-spaced frequencies, 1-2000 rad/s), objective the mean power
into the foundation over 20-500 rad/s, 13 parameters: upper stiffness and loss factor,
lower loss factor, raft omega1 and mass, the four lower stiffnesses and the four lower
positions.  "One solve" is the default ``Chain.solve(force_in=..., velocity_out=0)``.

    python benchmarks/bench_gradient.py [--repeat 5]

Prints the timings, the ratio (forward solve + adjoint + contraction) / one solve, the
model evaluations on top, and what central finite differences of full solves cost; then
``gradient()`` end to end with the models' analytic derivatives (the default now,
``RaftBuild.model_parameters``) against the models differenced as before (a build
without that hook: two model evaluations per parameter), for the 13 parameters and for
the first 10 of them, each as a ratio to one solve and as a speed-up.

Then the same for an assembly: ``examples/two_rafts.py`` (a tree of nine parts, 34 DOFs,
600 log-spaced frequencies 5-3000 rad/s), objective the mean power into the hull over
20-500 rad/s in dB, its 14 parameters (mount stiffnesses and loss factors, the rafts'
omega1, the hull positions of the raft mounts); "one solve" is the default
``asm.solve()`` (which evaluates the parts' models), and also the solve of the evaluated
system alone.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np
from _common import machine, table, timeit

from vibropower import design
from vibropower.design.adjoint import _model_derivative


class Differenced:
    """The raft build without ``model_parameters``: the gradient before the models'
    analytic derivatives (the isolator hook kept, every other parameter differenced)."""

    def __init__(self, build) -> None:
        self.build = build
        self.matrix_derivatives = build.matrix_derivatives

    def __call__(self, x):
        return self.build(x)


X = {
    "upper_stiffness": 1.67e6,
    "upper_loss_factor": 0.3,
    "lower_loss_factor": 0.2,
    "raft_omega1": 70.0,
    "raft_mass": 1000.0,
    **{f"lower_stiffness[{i}]": 4.12e6 for i in range(4)},
    **{f"lower_positions[{i}]": v for i, v in enumerate((0.3, 2.1, 3.9, 5.7))},
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    build = design.RaftBuild()
    kw = build.solve_kw
    obj = design.MeanPower("foundation", band=(20.0, 500.0))
    chain = build(X)
    result = chain.solve(**kw)
    _, sens = design.chain_sensitivities(result, obj)
    idx = sens[0].freq_index
    analytic = build.matrix_derivatives(X, chain, idx)
    # the model differences, once, to time the contraction on its own
    dms = {}
    for name in X:
        if name in analytic:
            dms[name] = analytic[name]
            continue
        dms[name] = _model_derivative(build, X, name, 1e-6 * abs(X[name]), chain, idx)

    def contract():
        return {n: sum(sens[k].contract(d) for k, d in per.items()) for n, per in dms.items()}

    def models():
        build.matrix_derivatives(X, chain, idx)
        for name in X:
            if name not in analytic:
                _model_derivative(build, X, name, 1e-6 * abs(X[name]), chain, idx)

    funcs = {
        "one solve (Chain.solve, default)": lambda: chain.solve(**kw),
        "adjoint (progressive)": lambda: design.chain_sensitivities(result, obj),
        "adjoint (dense)": lambda: design.chain_sensitivities(result, obj, "dense"),
        "contraction, 13 parameters": contract,
        "build(x): models evaluated": lambda: build(X),
        "model-only differences (6 of 13 parameters)": models,
        "gradient(), end to end": lambda: design.gradient(build, X, obj, **kw),
        "gradient(), models differenced": lambda: design.gradient(Differenced(build), X, obj,
                                                                  **kw),
        "gradient(), first 10, end to end": lambda: design.gradient(build, X10, obj, **kw),
        "gradient(), first 10, models differenced":
            lambda: design.gradient(Differenced(build), X10, obj, **kw),
    }
    X10 = dict(list(X.items())[:10])
    t = timeit(funcs, repeat=args.repeat)
    solve = t["one solve (Chain.solve, default)"]
    rows = [[k, 1e3 * v, v / solve] for k, v in t.items()]
    print(machine())
    print(f"raft, {chain.omega.size} frequencies, {idx.size} in the band, {len(X)} parameters\n")
    print(table(rows, ["step", "ms (fastest)", "/ one solve"]))
    ratio = (solve + t["adjoint (progressive)"] + t["contraction, 13 parameters"]) / solve
    print(f"\ngradient cost without model evaluations: (solve + adjoint + contraction) / solve "
          f"= {ratio:.2f}")
    t0 = time.perf_counter()
    for name in X:
        for sgn in (1, -1):
            x = dict(X)
            x[name] += sgn * 1e-5 * abs(X[name])
            build(x).solve(**kw)
    fd = time.perf_counter() - t0
    print(f"central finite differences of full solves: {2 * len(X)} builds + solves, "
          f"{1e3 * fd:.0f} ms = {fd / solve:.0f} solves' time "
          f"({fd / t['gradient(), end to end']:.1f} x the adjoint gradient end to end)")
    for label, n in (("", len(X)), ("first 10, ", 10)):
        new = t[f"gradient(), {label}end to end"]
        old = t[f"gradient(), {label}models differenced"]
        print(f"gradient of {n} parameters: {new / solve:.2f} solves' time with the models' "
              f"analytic derivatives, {old / solve:.2f} with the models differenced: "
              f"{old / new:.1f} x faster")
    g_new = design.gradient(build, X, obj, **kw)[1]
    g_old = design.gradient(Differenced(build), X, obj, **kw)[1]
    rel = max(abs(g_new[k] - g_old[k]) / abs(g_old[k]) for k in X)
    print(f"largest relative difference between the two gradients: {rel:.1e}")
    assert np.isfinite(ratio)
    assembly(args.repeat)
    return 0


def assembly(repeat: int) -> None:
    """The two-rafts assembly: gradient cost against one default ``asm.solve()``."""
    from vibropower import log_sweep
    from vibropower.design.adjoint import _parts
    from vibropower.design.assembly_adjoint import assembly_sensitivities
    from vibropower.engine.assembly import solve_system

    path = Path(__file__).resolve().parents[1] / "examples" / "two_rafts.py"
    spec = importlib.util.spec_from_file_location("two_rafts", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    omega = log_sweep(5.0, 3000.0, 600)
    x = dict(mod.PARAMETERS)

    def build(xs):
        return mod.build(omega, **xs)

    obj = design.MeanPower("hull", band=(20.0, 500.0), db=True)
    asm = build(x)
    system = asm.system()
    result = asm.solve()
    _, sens = assembly_sensitivities(result, obj)
    idx = sens[0].freq_index
    sl = slice(int(idx[0]), int(idx[-1]) + 1)
    dms = {n: _model_derivative(build, x, n, 1e-6 * abs(x[n]), result.system.parts, sl)
           for n in x}

    def contract():
        return {n: sum(sens[k].contract(d) for k, d in per.items()) for n, per in dms.items()}

    funcs = {
        "one solve (asm.solve(), default)": lambda: asm.solve(),
        "solve of the evaluated system": lambda: solve_system(system),
        "adjoint (default: the chain's progressive)": lambda: assembly_sensitivities(result, obj),
        "adjoint (reduced N x N)": lambda: assembly_sensitivities(result, obj, "reduced"),
        "adjoint (dense 2N)": lambda: assembly_sensitivities(result, obj, "dense"),
        "adjoint (sparse per frequency)": lambda: assembly_sensitivities(result, obj, "sparse"),
        f"contraction, {len(x)} parameters": contract,
        "build(x) + system(): models evaluated": lambda: _parts(build(x)),
        "gradient(), end to end": lambda: design.gradient(build, x, obj),
        "gradient(), models' analytic derivatives": lambda: design.gradient(fast, x, obj),
    }
    fast = mod.Build(omega)
    t = timeit(funcs, repeat=repeat)
    solve = t["one solve (asm.solve(), default)"]
    bare = t["solve of the evaluated system"]
    rows = [[k, 1e3 * v, v / solve] for k, v in t.items()]
    print(f"\ntwo rafts assembly: {len(system.parts)} parts, {system.n_dofs} DOFs, "
          f"{omega.size} frequencies, {idx.size} in the band, {len(x)} parameters, solver "
          f"{result.method}\n")
    print(table(rows, ["step", "ms (fastest)", "/ one solve"]))
    work = (t["adjoint (default: the chain's progressive)"]
            + t[f"contraction, {len(x)} parameters"])
    print(f"\ngradient cost without model evaluations: (solve + adjoint + contraction) / solve "
          f"= {(solve + work) / solve:.2f}; against the evaluated system's solve "
          f"(bare + adjoint + contraction) / bare = {(bare + work) / bare:.2f}")
    new = t["gradient(), models' analytic derivatives"]
    old = t["gradient(), end to end"]
    print(f"gradient of {len(x)} parameters: {new / solve:.2f} solves' time with the models' "
          f"analytic derivatives (examples/two_rafts.py model_parameters), {old / solve:.2f} "
          f"with the models differenced: {old / new:.1f} x faster")
    g_new = design.gradient(fast, x, obj)[1]
    g_old = design.gradient(build, x, obj)[1]
    rel = max(abs(g_new[k] - g_old[k]) / abs(g_old[k]) for k in x)
    print(f"largest relative difference between the two gradients: {rel:.1e}")


if __name__ == "__main__":
    raise SystemExit(main())
