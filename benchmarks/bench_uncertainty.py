"""Cost of first-order uncertainty against one solve, and first order against Monte Carlo.

1. Cost: the two-rafts assembly (``examples/two_rafts.py``, 600 frequencies) with every one
   of its nine parts taken as measured (its matrix given a variance, 1 % of each entry),
   ``power_into_std(res, "hull")``: one adjoint of unit weight per line and the contraction
   with every matrix entry of every part, against one solve of the same evaluated parts.
   The default adjoint is the progressive one of the chain the assembly is solved as;
   ``adjoint="reduced"`` (the batched ``N x N`` node system) is timed beside it.
2. Accuracy: the raft (``RaftBuild``, 400 frequencies 5-1000 rad/s), third-octave band
   power into the foundation under one-sigma tolerances of 10 % on the upper and lower
   isolators' stiffness: first order (``band_power_std``) against the spread of
   ``--samples`` Monte Carlo draws, and how many draws fall inside the nominal 95 %
   interval (``P_b +- 1.96 sigma_b``); then the same for second order in the two
   tolerances (``second_order``: its mean and standard deviation, its interval
   ``mean +- 1.96 sigma``), and its cost against first order's.

    python benchmarks/bench_uncertainty.py [--samples 10000] [--repeat 5]

Nothing here asserts a time; every ratio is between timings taken in one process.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
import warnings
from pathlib import Path

import numpy as np
from _common import machine, table, timeit

import vibropower as vp
from vibropower import design
from vibropower import uncertainty as vu


def cost(repeat: int) -> None:
    path = Path(__file__).resolve().parents[1] / "examples" / "two_rafts.py"
    spec = importlib.util.spec_from_file_location("two_rafts", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    omega = vp.log_sweep(5.0, 3000.0, 600)
    system = mod.build(omega).system()
    measured = {p.name: p.with_variance((0.01 * np.abs(p.matrix)) ** 2) for p in system.parts}
    asm = mod.build(omega).replaced(measured)
    res = asm.solve()
    entries = sum(p.matrix.size for p in measured.values())
    funcs = {
        "one solve (asm.solve(), parts evaluated)": lambda: asm.solve(),
        "power_into_std(res, 'hull')": lambda: vu.power_into_std(res, "hull"),
        "power_into_std(res, 'hull', adjoint='reduced')":
            lambda: vu.power_into_std(res, "hull", adjoint="reduced"),
        "band_power_std(res, 'hull', 'third-octave')":
            lambda: vu.band_power_std(res, "hull", "third-octave"),
    }
    t = timeit(funcs, repeat=repeat)
    solve = t["one solve (asm.solve(), parts evaluated)"]
    print(f"two rafts, every part measured: {len(measured)} parts, {entries} matrix entries "
          f"over {omega.size} frequencies\n")
    print(table([[k, 1e3 * v, v / solve] for k, v in t.items()],
                ["step", "ms (fastest)", "/ one solve"]))
    total = (solve + t["power_into_std(res, 'hull')"]) / solve
    print(f"\nfirst-order std of the power into the hull, every entry of every part: "
          f"(solve + propagation) / solve = {total:.2f}")


def accuracy(samples: int) -> None:
    build = design.RaftBuild(omega=vp.log_sweep(5.0, 1000.0, 400))
    chain = build({})
    kw = build.solve_kw
    tol = {"upper isolators.stiffness": 0.1 * 1.67e6, "lower isolators.stiffness": 0.1 * 4.12e6}
    t0 = time.perf_counter()
    bp, std = vu.band_power_std(chain, "foundation", "third-octave", tolerances=tol, **kw)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    so = vu.second_order(chain, "foundation", tolerances=tol, bands="third-octave", **kw)
    t_second = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = vu.monte_carlo(chain, samples, seed=1, refs=["foundation"], tolerances=tol, **kw)
        drawn = vp.band_power(mc.omega, mc.powers["foundation"].T, "third-octave").values
    elapsed = time.perf_counter() - t0
    mc_std = drawn.std(axis=1, ddof=1)
    inside = np.mean(np.abs(drawn - bp.values[:, None]) <= 1.96 * std[:, None], axis=1)
    rows = [[lab, v, s, m, s / m, c] for lab, v, s, m, c in
            zip(bp.labels, bp.values, std, mc_std, inside, strict=True)]
    print(f"\nraft, power into the foundation, third-octave bands, 10 % (1 sigma) on both "
          f"isolator stiffnesses, {samples} Monte Carlo draws ({elapsed:.0f} s)\n")
    print(table(rows, ["band Hz", "P_b W", "first-order std", "MC std", "ratio",
                       "in 95 % interval"]))
    ratio = std / mc_std
    print(f"\nratio first order / Monte Carlo: median {np.median(ratio):.3f}, range "
          f"{ratio.min():.3f}..{ratio.max():.3f}; draws inside the nominal 95 % interval: "
          f"{inside.min():.3f}..{inside.max():.3f} (median {np.median(inside):.3f})")
    mc_mean = drawn.mean(axis=1)
    lo, hi = so.interval()
    inside2 = np.mean((drawn >= lo[:, None]) & (drawn <= hi[:, None]), axis=1)
    ratio2 = so.std / mc_std
    rows = [[lab, s1 / m, s2 / m, c1, c2, (v - mm) / mm, (u - mm) / mm] for
            lab, s1, s2, m, c1, c2, v, u, mm in
            zip(bp.labels, std, so.std, mc_std, inside, inside2, bp.values, so.mean, mc_mean,
                strict=True)]
    print(f"\nsecond order in the two tolerances (second_order, {t_second:.2f} s against "
          f"{t_first:.2f} s for first order), against the same draws\n")
    print(table(rows, ["band Hz", "std ratio 1st", "std ratio 2nd", "in 95 % 1st",
                       "in 95 % 2nd", "mean error 1st", "mean error 2nd"]))

    def within(r):
        return int(np.sum(np.abs(r - 1) <= 0.1))

    def covered(c):
        return int(np.sum((c >= 0.93) & (c <= 0.97)))

    n = ratio.size
    print(f"\nwithin 10 % of Monte Carlo: first order {within(ratio)}/{n}, second order "
          f"{within(ratio2)}/{n} (ratio {ratio2.min():.3f}..{ratio2.max():.3f}, median "
          f"{np.median(ratio2):.3f}); 95 % intervals holding 93-97 % of the draws: first "
          f"{covered(inside)}/{n}, second {covered(inside2)}/{n} "
          f"({inside2.min():.3f}..{inside2.max():.3f})")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(machine())
    cost(args.repeat)
    accuracy(args.samples)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
