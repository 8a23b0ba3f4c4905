"""Assemblies against the chain solver on the same parts, and the cost of trees and loops.

Run ``python benchmarks/bench_assembly.py [--quick]``.  Every ratio is between timings
taken in this process, interleaved (fastest of the rounds).  All calls are the defaults
users make (``check`` on, ``method="auto"``, backend chosen automatically).

* ``path``: 80 random passive 6x6 mobilities (3-DOF interfaces) as a ``Chain`` and as
  ``chain.to_assembly(...)``; the assembly's time over the chain's.
* ``binary tree``: the same 80 parts as a binary tree (each part's three outputs joined to
  the inputs of two children: joints of three), over the chain's time; and the tree's
  default over ``Chain.solve(check=False)`` (the bound that holds however cheap the
  chain's audit becomes).
* ``O(n)``: a binary tree of 1000 and of 10^4 parts (nf = 50); the time ratio (10 means
  linear).
* ``loop``: a ring of 250 masses and 250 springs on a mount (1001 DOFs) at 1000
  frequencies, sparse direct; seconds and the peak memory the solve adds (tracemalloc).
"""

from __future__ import annotations

import argparse
import sys
import tracemalloc

import numpy as np
from _common import build_audit_passes, machine, random_mobility_chain, timeit

import vibropower as vp


def binary_tree(subs, omega):
    """Part k's outputs joined to the inputs of parts 2k+1 and 2k+2 (joints of three)."""
    asm = vp.Assembly(omega)
    names = [asm.add(s, f"p{k}") for k, s in enumerate(subs)]
    n = len(subs)
    r = subs[0].n_in
    for k in range(n):
        kids = [c for c in (2 * k + 1, 2 * k + 2) if c < n]
        for j in range(r):
            if kids:
                asm.join(f"{names[k]}.out{j + 1}", *(f"{names[c]}.in{j + 1}" for c in kids))
            else:
                asm.velocity(f"{names[k]}.out{j + 1}", 0.0)
    for j in range(r):
        asm.force(f"{names[0]}.in{j + 1}", 1.0 + 0.5j * j)
    return asm


def ring(n_parts: int, omega):
    """A closed ring of masses and springs: a loop of ``2 n_parts`` DOFs."""
    asm = vp.Assembly(omega)
    for i in range(n_parts // 2):
        asm.add(vp.Mass(1.0 + 0.01 * i, ports=2, name=f"m{i}"))
        asm.add(vp.Spring(1e5 * (1 + 0.02 * i), 0.05, ports=2, name=f"k{i}"))
    h = n_parts // 2
    for i in range(h):
        asm.join(f"m{i}.out1", f"k{i}.in1")
        asm.join(f"k{i}.out1", f"m{(i + 1) % h}.in1")
    asm.add(vp.Spring(1e4, 0.1, ports=1, name="mount"))
    asm.join("m0.in1", "mount.in1")
    asm.force(f"m{h // 2}.in1", 1.0)
    return asm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes, fewer rounds")
    args = ap.parse_args()
    build_audit_passes()
    nf = 300 if args.quick else 1000
    # fastest of 9 rounds in both modes: with 3 (the quick runs until now) the same code
    # gave tree / chain ratios from 1.28 to 1.59 on this shared machine at load 1.1
    reps = 9
    print(machine())
    chain, bc = random_mobility_chain(80, 3, nf)
    kw = dict(force_in=bc["force_in"], velocity_out=0)
    asm = chain.to_assembly(**kw)
    tree = binary_tree(chain.substructures, chain.omega)
    # steady state under the defaults: the backend's cost model imports numba once this
    # process has done enough work (about 25 of these solves), so the rounds before that
    # would time the numpy path for some calls and the kernel for others
    for _ in range(60):
        if "vibropower.solvers._numba" in sys.modules:
            break
        chain.solve(**kw, check=False)
    t = timeit({
        "chain": lambda: chain.solve(**kw),
        "path": lambda: asm.solve(),
        "tree": lambda: tree.solve(),
        "chain_nc": lambda: chain.solve(**kw, check=False),
        "path_nc": lambda: asm.solve(check=False),
        "tree_nc": lambda: tree.solve(check=False),
    }, repeat=reps)
    print(f"n = 80, r = 3, nf = {nf}: Chain.solve {t['chain'] * 1e3:.1f} ms "
          f"(check=False {t['chain_nc'] * 1e3:.1f} ms)")
    print(f"  path assembly / chain: {t['path'] / t['chain']:.2f}   (target <= 1.5); "
          f"check=False: {t['path_nc'] / t['chain_nc']:.2f}")
    print(f"  binary tree / chain:   {t['tree'] / t['chain']:.2f}   (target <= 1.5); "
          f"check=False: {t['tree_nc'] / t['chain_nc']:.2f}")
    print(f"  binary tree / chain check=False: {t['tree'] / t['chain_nc']:.2f}   (target <= 2: "
          "the tree's default against a chain whose audit costs nothing)")
    print(f"  (methods: path {asm.solve().method}, tree {tree.solve().method})")

    sizes = (300, 3000) if args.quick else (1000, 10000)
    times = {}
    for n in sizes:
        c, _ = random_mobility_chain(n, 3, 50, pool=20)
        a = binary_tree(c.substructures, c.omega)
        times[n] = timeit({"t": lambda a=a: a.solve()}, repeat=2 if n > 2000 else reps)["t"]
    print(f"binary tree, nf = 50: n = {sizes[0]} {times[sizes[0]]:.2f} s, n = {sizes[1]} "
          f"{times[sizes[1]]:.2f} s, ratio {times[sizes[1]] / times[sizes[0]]:.1f} "
          f"(linear: {sizes[1] / sizes[0]:.0f})")

    n_loop, nf_loop = (500, 200) if args.quick else (500, 1000)  # 1001 DOFs
    loop = ring(n_loop, np.geomspace(10.0, 1e4, nf_loop))
    system = loop.system()
    tracemalloc.start()
    res = timeit({"loop": lambda: loop.solve()}, repeat=1)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"loop of {system.n_dofs} DOFs at {nf_loop} frequencies ({loop.solve().method}): "
          f"{res['loop']:.2f} s, peak traced memory {peak / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
