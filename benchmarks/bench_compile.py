"""First-use compile time of the compiled kernels, each in a fresh process.

``python benchmarks/bench_compile.py [--runs N] [--cases chain tree]``.  Per case and run
two fresh processes share one new, empty ``NUMBA_CACHE_DIR``: the first compiles (the
clean-cache time users see on first use), the second loads the cache (``warm``).  Each
time is from the child's start (before ``import vibropower``) to its first result:

* ``chain``: a 3-step random mobility chain (r = 3, nf = 64), ``Chain.solve`` with
  ``backend="numba"`` and the default audit: the chain kernel (issue 11's target: at most
  10 s from a clean cache);
* ``chain-all``: every step the chain kernel has: an EIM chain with a series element
  (the dual's shunt), ``V_1`` and ``F_(n+1)`` prescribed (the start solve and the
  end-force steps), which compiles the kernel's largest specialisation (a chain compiles
  only the steps it needs: ``_numba.variant``);
* ``tree``: a binary tree of 7 parts on the compiled tree path with its compiled audit
  (``tree_batch`` and ``audit_batch``).

Compile time is CPU-bound and single-threaded; the machine's load is printed with it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

T0 = time.perf_counter()  # the child's clock starts before any import

HERE = Path(__file__).resolve().parent


def child(case: str) -> dict:
    import warnings

    sys.path.insert(0, str(HERE))
    import numpy as np

    import vibropower  # noqa: F401 - the import is part of the time to the first result

    t_import = time.perf_counter() - T0
    sys.path.insert(0, str(HERE.parent / "tests"))
    if case == "chain":
        from _common import random_mobility_chain

        chain, bc = random_mobility_chain(3, 3, 64)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = chain.solve(**bc, backend="numba").power(1)
    elif case == "chain-all":
        from chains import boundary, random_chain

        rng = np.random.default_rng(1)
        chain = random_chain(rng, np.linspace(10.0, 1000.0, 64), [3, 3, 3, 3],
                             ["impedance", "series", "impedance"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = chain.solve(**boundary(rng, chain, 4), method="eim",
                            backend="numba").power(1)
    else:
        from _common import random_mobility_chain
        from bench_assembly import binary_tree

        chain, _ = random_mobility_chain(7, 3, 64)
        asm = binary_tree(list(chain.substructures), chain.omega)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = asm.solve(backend="numba")
        p = res.power_into("p0")
        from vibropower.solvers import _numba_small

        if not (_numba_small.tree_batch.signatures and _numba_small.audit_batch.signatures):
            raise SystemExit("the tree case did not run the compiled tree kernel and audit")
    return {"case": case, "seconds": time.perf_counter() - T0, "import": t_import,
            "finite": bool(np.all(np.isfinite(p)))}


def run(case: str, cache: str) -> dict:
    import resource

    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run([sys.executable, __file__, "--child", case], env=env,
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # the child's CPU time, whole process: less sensitive than wall time to other users
    r["cpu"] = after.ru_utime + after.ru_stime - ru.ru_utime - ru.ru_stime
    r["announced"] = "compiling" in out.stderr
    return r


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--cases", nargs="*", default=["chain", "chain-all", "tree"])
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child)))
        return
    sys.path.insert(0, str(HERE))
    from _common import machine, table

    rows = []
    for i in range(args.runs):
        for case in args.cases:
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory(prefix="vp-numba-") as cache:
                cold = run(case, cache)
                warm = run(case, cache)
            rows.append([case, i + 1, f"{load:.2f}", cold["seconds"], cold["cpu"],
                         warm["seconds"], cold["import"],
                         "yes" if cold["announced"] else "NO",
                         "YES" if warm["announced"] else "no", cold["finite"]])
            print(table(rows[-1:], HEADER).splitlines()[-1], flush=True)
    print(f"\nMachine: {machine()}\n")
    print(table(rows, HEADER))
    for case in args.cases:
        t = sorted(r[3] for r in rows if r[0] == case)
        print(f"{case}: clean cache, to the first result: fastest {t[0]:.1f} s, median "
              f"{t[len(t) // 2]:.1f} s of {len(t)}")


HEADER = ["case", "run", "load (1 min)", "clean cache s", "clean cache cpu s",
          "warm cache s", "import s", "announced", "warm announced", "finite"]


if __name__ == "__main__":
    main()
