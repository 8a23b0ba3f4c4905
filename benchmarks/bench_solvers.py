"""Progressive solver against the direct solver, a hand-written LM-FBS and the LAPACK floor.

Run ``python benchmarks/bench_solvers.py [--quick] [--threads 1 2]``.  Prints one
markdown table per BLAS thread count; every ratio is between timings taken in this
process, interleaved.  Columns:

* ``default``: what a user's call costs, timed first: ``chain.solve(...)`` with the
  default audit (``check=True``) and ``backend="auto"``; ``unchecked`` beside it is the
  same call with ``check=False``.  Under ``backend="auto"`` the cost model
  (``OPTIONS["numba_work"]``) decides whether to import numba; once the ``numba``
  column below has loaded the kernel in this process, auto uses it for every case;
* ``prog``: the progressive (EMM) solve of case 1, all interface F, V and P, on the
  numpy paths (``OPTIONS["numba"] = False``);
* ``numba``: the same with the compiled kernel (``vibropower[fast]``; ``-`` without
  numba); its compile time is not counted (warm-up call, and the kernel is cached);
* ``floor``: n batched ``np.linalg.solve`` on (nf, r, r) with r right-hand sides plus n
  batched (nf, r, r) matmuls, on contiguous arrays;
* ``lmfbs``, ``direct``: the baselines; ``-`` where they would not fit in memory or time.

Some baselines are timed on part of the problem and scaled (marked ``*``): the floor for
n >= 1000 on 1000 iterations (it is linear in n by construction) and LM-FBS for large
assemblies on a subset of frequencies (its cost is linear in nf).
"""

from __future__ import annotations

import argparse
import sys

from _common import (
    blas_threads,
    build_audit_passes,
    direct,
    floor,
    has_numba,
    lmfbs,
    machine,
    progressive,
    raft,
    random_mobility_chain,
    table,
    timeit,
)


def run_case(label, chain, bc, n, r, nf, *, reps=3, with_direct=True, lm_freqs=None,
             floor_its=None, with_lmfbs=True):
    # the default call first (check on, backend auto), check=False beside it
    funcs = {"default": lambda: chain.solve(**bc),
             "unchecked": lambda: chain.solve(**bc, check=False),
             "prog": progressive(chain, bc, numba=False)}
    scale = {"default": 1.0, "unchecked": 1.0, "prog": 1.0}
    if has_numba():
        funcs["numba"] = progressive(chain, bc, numba=True)
        scale["numba"] = 1.0
    its = floor_its if floor_its is not None and floor_its < n else None
    funcs["floor"] = floor(n, r, nf, its)
    scale["floor"] = n / its if its else 1.0
    check = None
    if with_lmfbs:
        sl = slice(0, lm_freqs) if lm_freqs else None
        run_lm, check_lm = lmfbs(chain, bc, sl)
        funcs["lmfbs"] = run_lm
        scale["lmfbs"] = nf / lm_freqs if lm_freqs else 1.0
        check = check_lm
    if with_direct:
        funcs["direct"] = direct(chain, bc)
        scale["direct"] = 1.0
    t = timeit(funcs, repeat=reps)
    t = {k: v * scale[k] for k, v in t.items()}
    star = lambda k: "*" if scale.get(k, 1.0) != 1.0 else ""  # noqa: E731
    nb = "numba" in t
    row = [label, n, r, nf, t["default"], t["unchecked"], t["default"] / t["unchecked"],
           t["default"] / t["floor"], t["prog"], t["numba"] if nb else "-",
           f"{t['floor']:.3g}{star('floor')}", t["prog"] / t["floor"],
           t["numba"] / t["floor"] if nb else "-"]
    row += [f"{t['lmfbs'] / t['prog']:.3g}{star('lmfbs')}" if "lmfbs" in t else "-"]
    row += [f"{t['lmfbs'] / t['numba']:.3g}{star('lmfbs')}" if "lmfbs" in t and nb else "-"]
    row += [f"{t['direct'] / t['prog']:.3g}" if "direct" in t else "-"]
    if check is not None:
        err = check()
        if err > 1e-6:
            print(f"  warning: LM-FBS baseline differs from progressive by {err:.2g}",
                  file=sys.stderr)
    print("  " + " ".join(str(c) for c in row), file=sys.stderr, flush=True)
    return row, t


def must_show(threads: int = 1) -> None:
    """Issue 11's must-show cases, the default call against what it is held to: the floor
    (n = 60, r = 4 and 6; n = 20, r = 12 and 50; nf = 1000), the ``check=False`` call,
    a numpy LM-FBS (n = 20, r = 4, 2000 frequencies) and its own time at n = 100 (r = 6,
    nf = 1000; n = 1000 cycles 16 distinct parts, as the table above).

    These ratios are of one process: to hold them against another revision's, alternate
    fresh processes (``bench_default_call.py``).  The LM-FBS row's ratio moves with the
    baseline's own 4-5 s, which varied by up to 25 % between processes of identical
    numpy code."""
    from vibropower.solvers import OPTIONS

    rows = []
    with blas_threads(threads):
        # the cost model loads the kernel for these sizes anyway; loaded first, so that
        # no round of the default call runs on numpy before the work adds up
        warm, wbc = random_mobility_chain(60, 6, 1000)
        warm.solve(**wbc, backend="numba" if has_numba() else "numpy")
        for n, r, nf in [(60, 4, 1000), (60, 6, 1000), (60, 4, 3000), (60, 6, 3000),
                         (20, 12, 1000), (20, 50, 1000)]:
            chain, bc = random_mobility_chain(n, r, nf, pool=2 if r >= 50 else None, seed=r)
            t = timeit({"default": lambda: chain.solve(**bc),  # noqa: B023
                        "unchecked": lambda: chain.solve(**bc, check=False),  # noqa: B023
                        "floor": floor(n, r, nf)}, repeat=5 if r < 50 else 3,
                       prime=True)
            rows.append([f"n={n} r={r} nf={nf}", "default/floor", t["default"] / t["floor"],
                         "default/unchecked", t["default"] / t["unchecked"],
                         f"{t['default']:.4g} s"])
        chain, bc = random_mobility_chain(20, 4, 2000)
        run_lm, _ = lmfbs(chain, bc)
        t = timeit({"default": lambda: chain.solve(**bc), "lmfbs": run_lm}, repeat=3)
        rows.append(["n=20 r=4 nf=2000", "lmfbs/default", t["lmfbs"] / t["default"],
                     "", "", f"{t['default']:.4g} s"])
        c100, b100 = random_mobility_chain(100, 6, 1000)
        c1000, b1000 = random_mobility_chain(1000, 6, 1000, pool=16)
        t = timeit({"100": lambda: c100.solve(**b100), "1000": lambda: c1000.solve(**b1000)},
                   repeat=5)
        rows.append(["r=6 nf=1000", "time(n=1000)/time(n=100)", t["1000"] / t["100"], "",
                     "", f"{t['1000']:.4g} s"])
    print(f"### must-show (issue 11), BLAS threads = {threads}, workers = "
          f"{OPTIONS['workers']}\n")
    print(table(rows, ["case", "ratio", "value", "ratio", "value", "default"]))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small cases only (about 1 min)")
    ap.add_argument("--must-show", action="store_true",
                    help="issue 11's cases only (the default call's ratios, ~1 min)")
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2],
                    help="BLAS thread counts to measure (default: 1 2)")
    args = ap.parse_args(argv)
    build_audit_passes()
    print(f"Machine: {machine()}\n")
    if args.must_show:
        for threads in args.threads:
            must_show(threads)
        return
    header = ["case", "n", "r", "nf", "default s", "check=False s", "default/unchecked",
              "default/floor", "prog s", "numba s", "floor s", "prog/floor",
              "numba/floor", "lmfbs/prog", "lmfbs/numba", "direct/prog"]
    linear = {}
    for threads in args.threads:
        rows = []
        with blas_threads(threads):
            nf_raft = 2000 if args.quick else 10_000
            chain, bc = raft(nf_raft)
            rows.append(run_case("raft", chain, bc, 5, 4, nf_raft, reps=5)[0])
            ns = [10, 100, 1000] if args.quick else [10, 100, 1000, 10_000]
            nf = 200 if args.quick else 1000
            times = {}
            for n in ns:
                pool = None if n <= 100 else 16
                chain, bc = random_mobility_chain(n, 6, nf, pool=pool)
                row, t = run_case(
                    "random", chain, bc, n, 6, nf, reps=5 if n <= 1000 else 1,
                    with_direct=n <= 100, with_lmfbs=n <= 100,
                    lm_freqs=None if n <= 10 else 10, floor_its=1000)
                rows.append(row)
                times[n] = t.get("numba", t["prog"])
                del chain
            linear[threads] = times
            rs = [1, 4, 12, 50] if args.quick else [1, 4, 12, 50, 200]
            for r in rs:
                nf_r = 100 if r >= 200 else nf
                pool = 2 if r >= 50 else None
                chain, bc = random_mobility_chain(20, r, nf_r, pool=pool, seed=r)
                rows.append(run_case(
                    "random", chain, bc, 20, r, nf_r, reps=3 if r < 200 else 1,
                    with_direct=r <= 4, with_lmfbs=r <= 12,
                    lm_freqs=None if r <= 4 else 50)[0])
                del chain
        print(f"### BLAS threads = {threads}\n")
        print(table(rows, header))
        t = linear[threads]
        big = max(t)
        if 1000 in t and big > 1000:
            which = "numba" if has_numba() else "prog"
            print(f"\nlinearity ({which}): time(n={big}) / time(n=1000) = "
                  f"{t[big] / t[1000]:.3g} (ideal {big // 1000})")
        print()


if __name__ == "__main__":
    main()
