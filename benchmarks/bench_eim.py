"""EIM on the compiled kernel against EMM on it, both against the LAPACK floor.

Run ``python benchmarks/bench_eim.py [--n 100] [--r 6] [--nf 1000]``.  Two chains of
the same sizes: ``emm``, n random passive mobilities with a series element (a diagonal
spring) after every 10th; ``eim``, the same substructures given as impedances (EIM's own
form) with the same series elements, which the dual chain reads as shunts.  Each is
solved by its recursion on the kernel (``check=False``, ``backend="numba"``, case 1: force
in, blocked end), interleaved with the floor of ``_common.floor`` (n batched solves and
matmuls); fastest of the rounds, one process, ratios printed.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from _common import blas_threads, floor, machine, timeit

import vibropower as vp


def chains(n: int, r: int, nf: int, seed: int = 0):
    from chains import passive_impedance

    rng = np.random.default_rng(seed)
    omega = np.linspace(10.0, 1000.0, nf)
    mob, imp = [], []
    for k in range(n):
        if k % 10 == 9:
            C = 1j * omega[:, None] / (1e4 * (1 + 0.1j) * (1 + rng.random(r)))
            s = vp.Substructure.series(omega, C, name=f"iso{k}")
            mob.append(s)
            imp.append(s)
            continue
        Z = passive_impedance(rng, omega, 2 * r)
        Y = np.linalg.solve(Z, np.broadcast_to(np.eye(2 * r), Z.shape))
        mob.append(vp.Substructure.from_mobility(omega, Y, r, name=f"S{k}"))
        imp.append(vp.Substructure.from_impedance(omega, Z, r, name=f"S{k}"))
    return vp.Chain(mob), vp.Chain(imp), {"force_in": np.ones(r), "velocity_out": 0}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--r", type=int, default=6)
    ap.add_argument("--nf", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    print(f"Machine: {machine()}\nload before: {os.getloadavg()}")
    mob, imp, bc = chains(args.n, args.r, args.nf)
    kw = {"check": False, "backend": "numba", "workers": 1}
    with blas_threads(1):
        a = mob.solve(**bc, method="emm", **kw)
        b = imp.solve(**bc, method="eim", **kw)
        pa, pb = a.interface_powers(), b.interface_powers()
        diff = np.max(np.abs(pa - pb)) / np.max(np.abs(pa))
        print(f"EIM vs EMM powers: max difference {diff:.2g} of the largest")
        t = timeit({"emm": lambda: mob.solve(**bc, method="emm", **kw),
                    "eim": lambda: imp.solve(**bc, method="eim", **kw),
                    "floor": floor(args.n, args.r, args.nf)}, repeat=args.rounds)
    print(f"load after: {os.getloadavg()}")
    print(f"n = {args.n}, r = {args.r}, nf = {args.nf} (series every 10th), 1 worker")
    for k, v in t.items():
        print(f"  {k:>5}: {v:.4f} s")
    print(f"emm/floor = {t['emm'] / t['floor']:.3g}, eim/floor = {t['eim'] / t['floor']:.3g},"
          f" eim/emm = {t['eim'] / t['emm']:.3g}")


if __name__ == "__main__":
    main()
