"""Cost of the adjoint gradient against one solve and against finite differences.

The raft benchmark (2000 log-spaced frequencies, 1-2000 rad/s), objective the mean power
into the foundation over 20-500 rad/s, 13 parameters: upper stiffness and loss factor,
lower loss factor, raft omega1 and mass, the four lower stiffnesses and the four lower
positions.  "One solve" is the default ``Chain.solve(force_in=..., velocity_out=0)``.

    python benchmarks/bench_gradient.py [--repeat 5]

Prints the timings, the ratio (forward solve + adjoint + contraction) / one solve, the
model evaluations on top, and what central finite differences of full solves cost.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import machine, table, timeit

from vibropower import design
from vibropower.design.adjoint import _model_derivative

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
    }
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
    assert np.isfinite(ratio)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
