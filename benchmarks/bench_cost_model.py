"""The cost model of ``backend="auto"``: its prediction, and its choice in hindsight.

1. **Prediction.**  ``CostModel.predict`` (seconds of the numpy recursion, with a per-step
   term) against the measured numpy recursion (``backend="numpy"``, ``check=False``,
   fastest of 3) at r = 3, 4, 6, 12: the ratio measured / predicted.
2. **Choice.**  A run of 10 default calls (``chain.solve(**bc)``: check on, backend auto)
   of one r = 4 sweep in a fresh process, against the same 10 calls with the backend
   fixed to numpy (``OPTIONS["numba"] = False``) and to the kernel (``True``), each in its
   own fresh process, timed from before the first solve (numba's import included) to
   after the last.  ``auto / best`` is the cost model's choice against the better fixed
   backend in hindsight; with ``--old SRC`` the same run of another checkout's ``src``
   (its own cost model) beside it.  Processes interleaved, median of ``--repeat``.

    python benchmarks/bench_cost_model.py [--quick] [--old /path/to/old/src]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _common import machine, random_mobility_chain, table

import vibropower as vp

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"

RUN = """
import sys, time
sys.path.insert(0, {bench!r})
from _common import random_mobility_chain
from vibropower.solvers import OPTIONS
mode = {mode!r}
if mode != "auto":
    OPTIONS["numba"] = mode == "numba"
chain, bc = random_mobility_chain({n}, 4, {nf}, pool=4)
t0 = time.perf_counter()
for _ in range(10):
    res = chain.solve(**bc)
print(time.perf_counter() - t0, res.backend)
"""


def prediction(quick: bool) -> None:
    cost = vp.solvers.backends.CostModel()
    rows = []
    cases = ((20, 500), (60, 1000)) if quick else ((20, 500), (60, 1000), (20, 4000))
    for r in (3, 4, 6, 12):
        for n, nf in cases:
            chain, bc = random_mobility_chain(n, r, nf, pool=4)
            chain.solve(**bc, backend="numpy", check=False)
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                chain.solve(**bc, backend="numpy", check=False)
                best = min(best, time.perf_counter() - t0)
            pred = cost.predict(nf, (2 * r,) * n)
            rows.append([r, n, nf, best, pred, best / pred])
    print(table(rows, ["r", "n", "nf", "numpy s", "predicted s", "measured/predicted"]))


def run(mode: str, n: int, nf: int, src: Path) -> tuple[float, str]:
    env = dict(os.environ, PYTHONPATH=str(src))
    code = RUN.format(bench=str(HERE), mode=mode, n=n, nf=nf)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    return float(out[0]), out[1]


def choice(quick: bool, repeat: int, old: Path | None) -> None:
    rows = []
    sizes = ((40, 1000),) if quick else ((10, 300), (40, 1000), (100, 2000))
    for src in (SRC, old):  # numba's cache filled (a first compile is not what is timed)
        if src is not None:
            run("numba", 10, 10, src)
    for n, nf in sizes:
        times: dict[str, list[float]] = {k: [] for k in ("auto", "numpy", "numba", "old")}
        ran = {}
        for _ in range(repeat):
            for mode in ("auto", "numpy", "numba"):
                t, ran[mode] = run(mode, n, nf, SRC)
                times[mode].append(t)
            if old is not None:
                t, ran["old"] = run("auto", n, nf, old)
                times["old"].append(t)
        med = {k: statistics.median(v) for k, v in times.items() if v}
        best = min(med["numpy"], med["numba"])
        row = [n, nf, med["numpy"], med["numba"], med["auto"], ran["auto"],
               med["auto"] / best]
        if old is not None:
            row += [med["old"], ran["old"], med["old"] / best]
        rows.append(row)
    head = ["n", "nf", "numpy s", "numba s", "auto s", "auto ended on", "auto / best"]
    if old is not None:
        head += ["old auto s", "old ended on", "old / best"]
    print(table(rows, head))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--old", type=Path, default=None,
                    help="another checkout's src directory, run beside")
    args = ap.parse_args()
    print(machine())
    print("\n1. prediction against the measured numpy recursion\n")
    prediction(args.quick)
    print("\n2. ten default r = 4 calls in a fresh process\n")
    choice(args.quick, args.repeat, args.old)


if __name__ == "__main__":
    main()
