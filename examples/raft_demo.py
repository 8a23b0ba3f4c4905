"""The floating raft of the paper's section 6 from Python: solve, check, plot.

Run ``python examples/raft_demo.py [--points N] [--out DIR]``; it writes figure7.png (input
power against power into the foundation) and prints the power levels at the peaks.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import vibropower as vp
from vibropower.studies.raft import dissipation_shares, raft_chain, raft_force, solve_raft


def main() -> None:
    """Solve the raft for Omega1 = 70 rad/s and draw figure 7."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=2000, help="frequencies in 1..2000 rad/s")
    parser.add_argument("--out", type=Path, default=Path("."), help="where to save figure7.png")
    args = parser.parse_args()

    # The benchmark with every default of docs/raft.md; any value can be overridden.
    result = solve_raft(raft_omega1=70.0, points=args.points)
    P = result.interface_powers()  # (nf, 6): P1..P6, W
    omega = result.omega

    # The same chain built by hand and solved by the direct (monolithic) solver.
    chain = raft_chain(omega, raft_omega1=70.0)
    direct = chain.solve(force_in=raft_force(), velocity_out=0, method="direct")
    err = np.max(np.abs(P - direct.interface_powers()) / P[:, [0]])
    print(f"solver {result.method}; largest |progressive - direct| / P1 = {err:.2e}")
    print(
        "P1 >= P3 >= P5 everywhere:",
        bool(np.all(P[:, 0] >= P[:, 2]) and np.all(P[:, 2] >= P[:, 4])),
    )
    for k in (1, 5):
        i = int(np.argmax(P[:, k - 1]))
        print(f"P{k} peak: {vp.power_db(P[i, k - 1]):.1f} dB re 1e-12 W at {omega[i]:.1f} rad/s")
    for name, share in zip(result.names, dissipation_shares(result), strict=True):
        print(f"  dissipated in {name}: {round(100 * share, 1) + 0.0:.1f}% of the input power")

    import matplotlib

    matplotlib.use("Agg")
    fig, ax, lines = result.plot_power(interfaces=[1, 5], title="Raft, Omega1 = 70 rad/s")
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "figure7.png", dpi=120)
    print(f"wrote {args.out / 'figure7.png'}")


if __name__ == "__main__":
    main()
