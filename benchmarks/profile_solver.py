"""cProfile of the progressive EMM solve (case 1, n = 100, r = 6, nf = 1000).

``python benchmarks/profile_solver.py [--module path/to/emm.py]``; ``--module`` profiles
another implementation of ``solve_emm`` (e.g. an older revision extracted with
``git show <rev>:src/vibropower/solvers/emm.py``); ``--numpy`` profiles the numpy paths
when the compiled kernel (``vibropower[fast]``) is installed, whose time is otherwise
one opaque call.
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import pstats
import sys
import time

from _common import random_mobility_chain

from vibropower.solvers import solve_emm


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--module", help="file defining solve_emm to profile instead")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--r", type=int, default=6)
    ap.add_argument("--nf", type=int, default=1000)
    ap.add_argument("--lines", type=int, default=15)
    ap.add_argument("--numpy", action="store_true",
                    help="profile the numpy paths (OPTIONS['numba'] = False)")
    args = ap.parse_args(argv)
    if args.numpy:
        from vibropower.solvers import OPTIONS

        OPTIONS["numba"] = False
    fn = solve_emm
    if args.module:
        sys.path.insert(0, str(__import__("pathlib").Path(args.module).parent))
        spec = importlib.util.spec_from_file_location("alt_emm", args.module)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        fn = mod.solve_emm
    chain, bc = random_mobility_chain(args.n, args.r, args.nf)
    kind, start, kind_end, end = chain.boundary_values(**bc)
    subs = chain.substructures
    fn(subs, kind, start, kind_end, end)  # warm-up
    t0 = time.perf_counter()
    fn(subs, kind, start, kind_end, end)
    print(f"wall time {time.perf_counter() - t0:.3f} s")
    prof = cProfile.Profile()
    prof.enable()
    fn(subs, kind, start, kind_end, end)
    prof.disable()
    pstats.Stats(prof).sort_stats("tottime").print_stats(args.lines)


if __name__ == "__main__":
    main()
