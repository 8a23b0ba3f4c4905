"""The robust raft: a nominal and a robust optimum side by side, each judged by Monte Carlo.

The raft's first elastic frequency ``Omega1`` (40-400 rad/s) is chosen to minimise the mean
power into the foundation over 100-500 rad/s (120 lines, dB re 1e-12 W), while both isolator
sets' stiffness is uniform within +-20 % of the benchmark's values (standard deviation
11.5 %).  The nominal optimum minimises ``J`` at the nominal stiffnesses; the robust one
``J + 2 sigma_J`` (``design.Robust``, ``sigma_J`` to first order).  Each optimum is then
evaluated over the +-20 % box: Monte Carlo draws (``vp.uncertainty.monte_carlo``) give the
mean, standard deviation and 97.5 % point of ``J``, and ``design.WorstCase`` the worst of 32
box points (its centre, its 4 corners and uniform draws).  docs/design.md shows the table.

    python examples/robust_raft.py [--samples 200] [--seed 11]

The default 200 draws take about ten seconds; the table in docs/design.md has 1000.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import vibropower as vp
from vibropower import design
from vibropower import uncertainty as vu

#: The benchmark's isolator stiffnesses (what ``RaftBuild`` builds by default), N/m.
STIFFNESS = {"lower_stiffness": 4.12e6, "upper_stiffness": 1.67e6}
BAND = (100.0, 500.0)  # rad/s
BOUNDS = {"raft_omega1": (40.0, 400.0)}
START = {"raft_omega1": 70.0}
K = 2.0  # standard deviations added by the robust objective


def problem():
    """``(build, objective, box)``: the raft on 120 lines, ``J`` in dB and the +-20 % box."""
    build = design.RaftBuild(omega=vp.log_sweep(BAND[0], BAND[1], 120))
    objective = design.MeanPower("foundation", band=BAND, db=True)
    box = {k: ("uniform relative", 0.2) for k in STIFFNESS}
    return build, objective, box


def evaluate_design(build, objective, box, x, samples: int, seed: int) -> dict:
    """``J``, its first-order sigma, Monte Carlo statistics and the worst box point at ``x``.

    Parameters
    ----------
    build : vibropower.design.RaftBuild
    objective : vibropower.design.MeanPower
    box : mapping of str to tolerance
        The stiffness tolerances.
    x : mapping of str to float
        The design (``raft_omega1``).
    samples : int
        Monte Carlo draws.
    seed : int
        Of the draws; the same for both designs, so that they meet the same stiffnesses.
    """
    robust = design.Robust(objective, box, k=K, fixed=STIFFNESS)
    J, sigma = robust.std(build, x, **build.solve_kw)
    with warnings.catch_warnings():
        # a draw's audit notes (a lightly damped raft) say nothing about the statistics
        warnings.simplefilter("ignore", vp.NumericalWarning)
        draws = vu.monte_carlo(build, samples, seed=seed, x={**STIFFNESS, **x}, sigma=box,
                               objective=objective, **build.solve_kw).values
    worst, _ = design.WorstCase(objective, box, samples=32, fixed=STIFFNESS).worst(
        build, x, **build.solve_kw)
    return {"omega1": x["raft_omega1"], "J": J, "sigma": sigma, "robust": J + K * sigma,
            "mc_mean": float(np.mean(draws)), "mc_std": float(np.std(draws, ddof=1)),
            "mc_975": float(np.quantile(draws, 0.975)), "worst": worst}


def optimise(samples: int = 200, seed: int = 11) -> dict[str, dict]:
    """Both optima, each evaluated by :func:`evaluate_design`: ``{"nominal": .., "robust": ..}``.

    Parameters
    ----------
    samples : int
        Monte Carlo draws per design.
    seed : int
        Of the draws.
    """
    build, objective, box = problem()
    robust = design.Robust(objective, box, k=K, fixed=STIFFNESS)
    out = {}
    for name, obj in (("nominal", objective), ("robust", robust)):
        t0 = time.perf_counter()
        opt = design.minimize(build, START, obj, bounds=BOUNDS, **build.solve_kw)
        out[name] = evaluate_design(build, objective, box, opt.x, samples, seed)
        out[name]["evaluations"] = len(opt.history)
        out[name]["seconds"] = time.perf_counter() - t0
    return out


ROWS = [
    ("Omega1, rad/s", "omega1", "{:.2f}"),
    ("J at the nominal stiffnesses, dB", "J", "{:.2f}"),
    ("sigma_J, first order, dB", "sigma", "{:.2f}"),
    (f"J + {K:g} sigma_J, dB", "robust", "{:.2f}"),
    ("Monte Carlo mean, dB", "mc_mean", "{:.2f}"),
    ("Monte Carlo standard deviation, dB", "mc_std", "{:.2f}"),
    ("Monte Carlo 97.5 % point, dB", "mc_975", "{:.2f}"),
    ("worst case of 32 box points, dB", "worst", "{:.2f}"),
]


def report(out: dict[str, dict], samples: int, seed: int) -> str:
    """The table of docs/design.md, as text."""
    width = max(len(r[0]) for r in ROWS)
    lines = [f"robust raft: mean power into the foundation over {BAND[0]:g}-{BAND[1]:g} "
             f"rad/s, both isolator stiffnesses uniform within +-20 %, {samples} Monte Carlo "
             f"draws (seed {seed})", "",
             f"{'':{width}}  {'nominal optimum':>16}  {'robust optimum':>16}"]
    for label, key, fmt in ROWS:
        a, b = (fmt.format(out[n][key]) for n in ("nominal", "robust"))
        lines.append(f"{label:{width}}  {a:>16}  {b:>16}")
    n, r = out["nominal"], out["robust"]
    lines += ["",
              f"robust against nominal: {r['mc_mean'] - n['mc_mean']:+.2f} dB of Monte Carlo "
              f"mean, {100 * (1 - r['mc_std'] / n['mc_std']):.0f} % less spread; first order "
              f"gives {100 * n['sigma'] / n['mc_std']:.0f} % and "
              f"{100 * r['sigma'] / r['mc_std']:.0f} % of the Monte Carlo sigmas",
              f"({n['evaluations']} and {r['evaluations']} evaluations, {n['seconds']:.1f} s "
              f"and {r['seconds']:.1f} s with their Monte Carlo)"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=200, help="Monte Carlo draws per design")
    ap.add_argument("--seed", type=int, default=11, help="random seed of the draws")
    args = ap.parse_args(argv)
    if args.samples < 2:
        ap.error(f"--samples must be at least 2 (a standard deviation), got {args.samples}")
    print(report(optimise(args.samples, args.seed), args.samples, args.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
