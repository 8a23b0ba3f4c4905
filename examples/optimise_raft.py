"""Optimise the raft benchmark's four lower isolators (issue 13, item 5).

Choose the four lower isolators' stiffnesses and positions to minimise the mean power
into the foundation over 20-500 rad/s, with each lower isolator's static deflection
under the machines' weight at most 5 mm (rigid-raft load share, see
``vibropower.design.static_deflections``) and the isolators kept on the raft.  The
gradient is the adjoint one (one extra solve per iteration, whatever the number of
parameters); the optimum is checked by a coarse grid search around it.

    python examples/optimise_raft.py [--out DIR] [--no-grid] [--random N]

Writes ``DIR/optimised-raft.png`` (both spectra) and prints the reduction in dB.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from vibropower import design
from vibropower.core.conventions import power_db
from vibropower.studies.raft import raft_omega, raft_parameters

BAND = (20.0, 500.0)
MAX_DEFLECTION = 5e-3  # m
N_LOWER = 4
#: Least distance between neighbouring lower isolators, m.  Without it the optimum puts
#: them in pairs on the same spot at the raft's ends; 0.5 m keeps four distinct mounts.
MIN_SPACING = 0.5


def problem():
    """Build, start, bounds, constraint and objective of the raft design problem."""
    p = raft_parameters()
    w_all = raft_omega(p)
    # the optimisation only needs the benchmark's frequencies inside the band
    w = w_all[(w_all >= BAND[0]) & (w_all <= BAND[1])]
    build = design.RaftBuild(omega=w)
    x0 = {
        **{f"lower_stiffness[{i}]": float(p.lower_stiffness) for i in range(N_LOWER)},
        **{f"lower_positions[{i}]": float(v) for i, v in enumerate(p.lower_positions)},
    }
    bounds = {
        **{f"lower_stiffness[{i}]": (1e5, 1e8) for i in range(N_LOWER)},
        # on the raft, 0.1 m clear of its ends
        **{f"lower_positions[{i}]": (0.1, p.raft_length - 0.1) for i in range(N_LOWER)},
    }

    def margins(x):
        """>= 0 where feasible: 5 mm minus each deflection, then the spacings beyond 0.5 m."""
        pos = np.array([x[f"lower_positions[{i}]"] for i in range(N_LOWER)])
        return np.concatenate([MAX_DEFLECTION - build.deflections(x),
                               np.diff(pos) - MIN_SPACING])

    objective = design.MeanPower("foundation", band=BAND, db=True)
    return build, x0, bounds, margins, objective


def project(build, x):
    """The design ``x`` with every lower stiffness scaled by one factor so that the most
    deflected isolator sits at the 5 mm limit (deflections scale as 1/K), then clipped
    to the bounds: a feasible neighbour for the grid whenever the spacing allows."""
    factor = build.deflections(x).max() / MAX_DEFLECTION
    return {k: (v * factor if "stiffness" in k else v) for k, v in x.items()}


def grid_check(build, opt, bounds, margins, objective, points=5, rel_k=0.3, dx=0.3):
    """Coarse grid around the optimum, projected onto the deflection limit.

    Each parameter on ``points`` values (stiffness +-30 %, positions +-0.3 m), the others
    fixed, and every pair of stiffnesses and of positions on a 3 x 3 grid; each design is
    projected with :func:`project`, and kept if within the bounds and the spacing limit.
    Returns the lowest objective found, where, and how many designs were solved.
    """
    kw = build.solve_kw
    best_x, best = dict(opt.x), opt.value
    names = list(opt.x)

    def values(k, n):
        v = opt.x[k]
        span = rel_k * v if "stiffness" in k else dx
        return np.linspace(v - span, v + span, n)

    trials = [{**opt.x, k: float(v)} for k in names for v in values(k, points)]
    for group in ("stiffness", "positions"):
        ks = [k for k in names if group in k]
        for a in range(len(ks)):
            for b in range(a + 1, len(ks)):
                trials += [{**opt.x, ks[a]: float(va), ks[b]: float(vb)}
                           for va in values(ks[a], 3) for vb in values(ks[b], 3)]
    count = 0
    for x in trials:
        x = project(build, x)
        if any(not lo - 1e-9 <= x[k] <= hi + 1e-9 for k, (lo, hi) in bounds.items()):
            continue
        if np.any(margins(x) < -1e-9):
            continue
        count += 1
        j = objective.value(build(x).solve(**kw))
        if j < best - 1e-9:
            best, best_x = j, x
    return best, best_x, count


def random_check(build, opt, bounds, margins, objective, count=200, seed=0):
    """Random designs over the whole box (projected onto the 5 mm limit, spacing kept):
    the lowest objective among them, for a global sanity check of the local optimum."""
    rng = np.random.default_rng(seed)
    kw = build.solve_kw
    best, tried = np.inf, 0
    names = list(opt.x)
    while tried < count:
        x = {}
        for k in names:
            lo, hi = bounds[k]
            # stiffness log-uniform over its bounds, positions uniform
            x[k] = float(np.exp(rng.uniform(np.log(lo), np.log(hi))) if "stiffness" in k
                         else rng.uniform(lo, hi))
        pos = sorted(x[f"lower_positions[{i}]"] for i in range(N_LOWER))
        x.update({f"lower_positions[{i}]": v for i, v in enumerate(pos)})
        x = project(build, x)
        if any(not lo <= x[k] <= hi for k, (lo, hi) in bounds.items()):
            continue
        if np.any(margins(x) < 0):
            continue
        tried += 1
        best = min(best, objective.value(build(x).solve(**kw)))
    return best, tried


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("optimise-raft-results"))
    ap.add_argument("--no-grid", action="store_true", help="skip the grid-search check")
    ap.add_argument("--random", type=int, default=200, metavar="N",
                    help="random feasible designs for the global check (default 200; 0: none)")
    args = ap.parse_args(argv)

    build, x0, bounds, margin, objective = problem()
    t = time.perf_counter()
    opt = design.minimize(build, x0, objective, bounds=bounds, constraints=[margin],
                          optimizer="SLSQP", options={"maxiter": 200, "ftol": 1e-9},
                          **build.solve_kw)
    elapsed = time.perf_counter() - t
    print(f"SLSQP: {opt.message} after {len(opt.iterates) - 1} iterations, "
          f"{len(opt.history)} evaluations, {elapsed:.1f} s")
    print(f"mean power into the foundation, {BAND[0]:g}-{BAND[1]:g} rad/s:")
    print(f"  benchmark design {opt.value0:.2f} dB re 1e-12 W")
    print(f"  optimised        {opt.value:.2f} dB re 1e-12 W")
    print(f"  reduction        {opt.value0 - opt.value:.2f} dB")
    d0, d1 = build.deflections(opt.x0), build.deflections(opt.x)
    print("  parameter             start        optimum")
    for k in opt.x:
        print(f"  {k:<21} {opt.x0[k]:<12.5g} {opt.x[k]:.5g}")
    print("  static deflection (mm), start:   " + ", ".join(f"{1e3 * d:.3f}" for d in d0))
    print("  static deflection (mm), optimum: " + ", ".join(f"{1e3 * d:.3f}" for d in d1)
          + f"  (limit {1e3 * MAX_DEFLECTION:g})")
    pos = [opt.x[f"lower_positions[{i}]"] for i in range(N_LOWER)]
    print("  spacing of the lower isolators (m): " + ", ".join(f"{d:.3f}" for d in np.diff(pos))
          + f"  (at least {MIN_SPACING:g}); least constraint margin {opt.constraints.min():.2e}")
    if not args.no_grid:
        t = time.perf_counter()
        best, best_x, count = grid_check(build, opt, bounds, margin, objective)
        verdict = ("the optimum" if best_x == opt.x
                   else f"BELOW the optimum by {opt.value - best:.3g} dB at {best_x}")
        print(f"grid check: {count} feasible designs around the optimum in "
              f"{time.perf_counter() - t:.1f} s; lowest {best:.3f} dB ({verdict})")
    if args.random > 0:
        t = time.perf_counter()
        rbest, tried = random_check(build, opt, bounds, margin, objective, count=args.random)
        print(f"random check: {tried} feasible designs over the whole box in "
              f"{time.perf_counter() - t:.1f} s; lowest {rbest:.2f} dB "
              f"({opt.value - rbest:+.2f} dB against the optimum)")

    # both designs on the full benchmark sweep, for the figure
    from vibropower.design.raft_design import RaftBuild

    full = RaftBuild()
    r0 = full(opt.x0).solve(**full.solve_kw)
    r1 = full(opt.x).solve(**full.solve_kw)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib missing: no figure")
        return 0
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogx(r0.omega, power_db(r0.power(5)), label=f"benchmark design ({opt.value0:.1f} dB)")
    ax.semilogx(r1.omega, power_db(r1.power(5)), label=f"optimised ({opt.value:.1f} dB)")
    ax.axvspan(*BAND, color="0.92", zorder=0, label="band 20-500 rad/s")
    ax.set_xlabel("omega (rad/s)")
    ax.set_ylabel("P5, power into the foundation (dB re 1e-12 W)")
    ax.set_title(f"Lower isolators optimised: {opt.value0 - opt.value:.1f} dB lower band mean")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "optimised-raft.png"
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
