"""The compiled kernel on 1 and on 2 (or more) worker threads: the speed-up.

Run ``python benchmarks/bench_workers.py [--n 100] [--r 6] [--nf 4000] [--rounds 7]``.
Times ``chain.solve(..., check=False, backend="numba", workers=w)`` (the kernel alone)
and the default call (audit on) with ``workers=1`` and ``workers=W`` (W: ``--workers``,
default ``OPTIONS["workers"]``, the usable cores), interleaved, fastest of the rounds,
in this one process; prints the times, the ratios, ``os.getloadavg()`` before and after
(other users' load only ever adds time, and on a shared 2-core machine it takes a core
away from the 2-worker run first), and that the results agree bit for bit.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
from _common import blas_threads, build_audit_passes, machine, random_mobility_chain, timeit

from vibropower.solvers import OPTIONS


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--r", type=int, default=6)
    ap.add_argument("--nf", type=int, default=4000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--workers", type=int, default=OPTIONS["workers"])
    args = ap.parse_args(argv)
    build_audit_passes()
    print(f"Machine: {machine()}")
    print(f"load before: {os.getloadavg()}")
    chain, bc = random_mobility_chain(args.n, args.r, args.nf)
    W = args.workers
    with blas_threads(1):
        one = chain.solve(**bc, check=False, backend="numba", workers=1)
        many = chain.solve(**bc, check=False, backend="numba", workers=W)
        same = all(np.array_equal(a, b) for a, b in
                   zip(one.interface_forces + one.interface_velocities,
                       many.interface_forces + many.interface_velocities,
                       strict=True))
        del one, many
        funcs = {
            "kernel w=1": lambda: chain.solve(**bc, check=False, backend="numba", workers=1),
            f"kernel w={W}": lambda: chain.solve(**bc, check=False, backend="numba",
                                                 workers=W),
            "default w=1": lambda: chain.solve(**bc, workers=1),
            f"default w={W}": lambda: chain.solve(**bc, workers=W),
        }
        t = timeit(funcs, repeat=args.rounds)
    print(f"load after: {os.getloadavg()}")
    print(f"n = {args.n}, r = {args.r}, nf = {args.nf}, fastest of {args.rounds} rounds")
    for k, v in t.items():
        print(f"  {k:>14}: {v:.3f} s")
    print(f"speed-up, kernel:       {t['kernel w=1'] / t[f'kernel w={W}']:.2f}x "
          f"({W} workers vs 1)")
    print(f"speed-up, default call: {t['default w=1'] / t[f'default w={W}']:.2f}x")
    print(f"results bit-identical between workers=1 and {W}: {same}")


if __name__ == "__main__":
    main()
