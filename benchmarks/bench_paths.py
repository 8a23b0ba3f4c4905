"""Which path pays for small interfaces: numpy with frequency-last elimination, LAPACK, numba.

``python benchmarks/bench_paths.py``.  For chains of random mobilities with r = 1..3 DOFs
per interface (the paper's case 1, all F, V, P) it times, interleaved in one process:

* ``small``: the numpy backend with ``small_r = 3`` (pivot blocks up to 3x3 eliminated
  frequency-last by :func:`vibropower.solvers.kernels.eliminate`, no LAPACK call);
* ``lapack``: the numpy backend with ``small_r = 0`` (batched ``np.linalg.solve``);
* ``numba``: the compiled kernel (``-`` without numba).

The retired frequency-last EMM recursion (``solvers/emm_fl.py``) was measured by the
same cases before it was deleted; its numbers are in ``docs/benchmarks.md``.
"""

from __future__ import annotations

from _common import blas_threads, has_numba, machine, random_mobility_chain, table, timeit

from vibropower.core.conventions import power
from vibropower.solvers import options, solve_emm


def runner(chain, bc, backend, small_r):
    kind, start, kind_end, end = chain.boundary_values(**bc)
    subs = chain.substructures

    def run():
        with options(small_r=small_r):
            F, V, _ = solve_emm(subs, kind, start, kind_end, end, backend=backend)
        return [power(f, v) for f, v in zip(F, V, strict=True)]

    return run


def main() -> None:
    print(f"Machine: {machine()}\n")
    rows = []
    with blas_threads(1):
        for n, r, nf in [(20, 1, 1000), (200, 1, 1000), (20, 2, 1000), (20, 3, 1000),
                         (100, 3, 1000)]:
            chain, bc = random_mobility_chain(n, r, nf, seed=r)
            funcs = {"small": runner(chain, bc, "numpy", 3),
                     "lapack": runner(chain, bc, "numpy", 0)}
            if has_numba():
                funcs["numba"] = runner(chain, bc, "numba", 2)
            t = timeit(funcs, repeat=7)
            nb = t.get("numba")
            rows.append([n, r, nf, t["small"], t["lapack"], nb if nb else "-",
                         t["lapack"] / t["small"], t["small"] / nb if nb else "-"])
    print(table(rows, ["n", "r", "nf", "small s", "lapack s", "numba s", "lapack/small",
                       "small/numba"]))


if __name__ == "__main__":
    main()
