"""The dense direct solve of a loop against the progressive solve of the same parts.

Run ``python benchmarks/bench_direct.py [--quick] [--old REV]``.  Every ratio is between
timings taken in this process, interleaved (fastest of the rounds).

* ``loop``: ``n`` random passive 6x6 mobilities (3-DOF interfaces) in a ring, a force
  on one part: ``method="direct"`` (a loop has no other); against the same parts joined
  as a path (its far end grounded; ``method="progressive"``: the chain solver) and as a
  binary tree (the tree solver), on the numpy path and on the compiled kernels.  n = 8
  is 48 DOFs (96 unknowns in the full system, 48 in the reduced one it now solves),
  n = 17 is 102 DOFs; 1000 frequencies.
* ``--old REV``: the same loop by ``REV``'s ``solvers/direct.py`` (``git show``) on
  the full system, as that revision solved it (its SVD condition estimate), in this
  process: the before/after ratio.
* ``BLAS threads``: the new solve with OpenBLAS left on its threads against one
  (:func:`vibropower.solvers.direct._one_blas_thread`); with ``--old``, the old solve
  under both (threadpoolctl).  On a shared machine the threaded calls are the slow
  outliers of issue 24; the load is printed.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import blas_threads, has_numba, machine, random_mobility_chain, timeit

import vibropower as vp
from vibropower.solvers import direct
from vibropower.solvers.assembly_direct import assemble_system


def parts(n: int, nf: int):
    chain, _ = random_mobility_chain(n, 3, nf)
    return chain.substructures, chain.omega


def build(subs, omega, shape: str) -> vp.Assembly:
    """``shape``: "loop" (a ring), "path" (grounded far end) or "tree" (binary)."""
    asm = vp.Assembly(omega)
    for k, s in enumerate(subs):
        asm.add(s, f"p{k}")
    n = len(subs)
    if shape == "tree":
        for k in range(n):
            kids = [c for c in (2 * k + 1, 2 * k + 2) if c < n]
            for j in range(3):
                if kids:
                    asm.join(f"p{k}.out{j + 1}", *(f"p{c}.in{j + 1}" for c in kids))
                else:
                    asm.velocity(f"p{k}.out{j + 1}", 0.0)
        for j in range(3):
            asm.force(f"p0.in{j + 1}", 1.0 + 0.5j * j)
        return asm
    for k in range(n - 1):
        for j in range(3):
            asm.join(f"p{k}.out{j + 1}", f"p{k + 1}.in{j + 1}")
    for j in range(3):
        if shape == "loop":
            asm.join(f"p{n - 1}.out{j + 1}", f"p0.in{j + 1}")
            asm.force(f"p{n // 2}.out{j + 1}", 1.0 + 0.5j * j)
        else:
            asm.velocity(f"p{n - 1}.out{j + 1}", 0.0)
            asm.force(f"p0.in{j + 1}", 1.0 + 0.5j * j)
    return asm


def old_module(rev: str):
    """``REV``'s ``solvers/direct.py`` as a module (its relative import patched)."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(root), "show",
                          f"{rev}:src/vibropower/solvers/direct.py"],
                         check=True, capture_output=True, text=True).stdout
    src = src.replace("from ..substructure import", "from vibropower.core.substructure import")
    path = Path(tempfile.mkdtemp()) / "old_direct.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("old_direct", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def old_solve(mod, system):
    """The assembly direct solve as the old revision ran it: the full 2N system."""
    (rows, cols, vals), b = assemble_system(system)
    x, rc = mod.solve_coo(rows, cols, vals, b)
    return x, rc


@contextlib.contextmanager
def blas_left_threaded():
    """The new solve without its one-thread setting."""
    saved = direct._one_blas_thread
    direct._one_blas_thread = contextlib.nullcontext
    try:
        yield
    finally:
        direct._one_blas_thread = saved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer rounds")
    ap.add_argument("--old", metavar="REV", help="also time REV's direct solve")
    args = ap.parse_args()
    nf = 1000
    reps = 3 if args.quick else 7
    print(machine())
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    old = old_module(args.old) if args.old else None
    for n in (8, 17):
        subs, omega = parts(n, nf)
        loop, path, tree = (build(subs, omega, s) for s in ("loop", "path", "tree"))
        sys_loop = loop.system()
        funcs = {
            "direct": lambda loop=loop: loop.solve(method="direct"),
            "path": lambda path=path: path.solve(method="progressive", backend="numpy"),
            "tree": lambda tree=tree: tree.solve(method="progressive", backend="numpy"),
            "direct_nc": lambda loop=loop: loop.solve(method="direct", check=False),
            "path_nc": lambda path=path: path.solve(method="progressive", check=False,
                                                    backend="numpy"),
            "tree_nc": lambda tree=tree: tree.solve(method="progressive", check=False,
                                                    backend="numpy"),
        }
        if has_numba():
            funcs["path_k"] = lambda path=path: path.solve(method="progressive",
                                                           backend="numba")
            funcs["tree_k"] = lambda tree=tree: tree.solve(method="progressive",
                                                           backend="numba")
        if old is not None:
            funcs["old"] = lambda s=sys_loop: old_solve(old, s)
        t = timeit(funcs, repeat=reps)
        N = sys_loop.n_dofs
        print(f"\nloop of {n} parts, {N} DOFs ({2 * N} unknowns full, {N} reduced), nf = {nf}: "
              f"direct {t['direct'] * 1e3:.0f} ms, path {t['path'] * 1e3:.1f} ms, "
              f"tree {t['tree'] * 1e3:.1f} ms"
              + (f", old direct (solve only) {t['old'] * 1e3:.0f} ms" if old else ""))
        print(f"  direct / path: {t['direct'] / t['path']:.1f} (check=False "
              f"{t['direct_nc'] / t['path_nc']:.1f});  direct / tree: "
              f"{t['direct'] / t['tree']:.1f} (check=False {t['direct_nc'] / t['tree_nc']:.1f})"
              "   (target <= 10; progressive on numpy)")
        if "path_k" in t:
            print(f"  on the compiled kernels: path {t['path_k'] * 1e3:.1f} ms, tree "
                  f"{t['tree_k'] * 1e3:.1f} ms; direct / path {t['direct'] / t['path_k']:.1f}, "
                  f"direct / tree {t['direct'] / t['tree_k']:.1f}")
        if old is not None:
            print(f"  old direct (solve only) / path check=False: {t['old'] / t['path_nc']:.0f};"
                  f"  old / new (check=False): {t['old'] / t['direct_nc']:.1f}")
        # BLAS threads: the same solves with OpenBLAS on its default threads
        with blas_left_threaded():
            thr = timeit({"new_threaded": funcs["direct_nc"]}, repeat=reps)
        one = timeit({"new_one": funcs["direct_nc"]}, repeat=reps)
        line = (f"  BLAS threads (check=False): new solve threaded / one thread "
                f"{thr['new_threaded'] / one['new_one']:.2f}")
        if old is not None:
            with blas_threads(1):
                o1 = timeit({"old1": funcs["old"]}, repeat=max(2, reps // 2))
            line += f";  old solve threaded / one thread {t['old'] / o1['old1']:.2f}"
        print(line + f"  (load {os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    sys.exit(main())
