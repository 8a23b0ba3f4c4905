"""The default chain call of the must-show cases, two (or more) source trees alternated.

Run ``python benchmarks/bench_default_call.py --tree old=/path/to/old --tree new=.``.
Two revisions of vibropower cannot be imported in one process, so each round starts one
fresh process per tree (A B A B ..., the order reversed every other round), each under
``flock`` on ``--lock`` (default ``/tmp/vp-heavy.lock``) so that no other locked timing
overlaps it.  Each process times, per case, the default call (``chain.solve(**bc)``:
``check=True``, ``backend="auto"``, the Result and its audit included) against the LAPACK
floor of ``bench_solvers.py`` (n batched ``np.linalg.solve`` plus n batched matmuls on
(nf, r, r)), interleaved, every timed call primed by an untimed one of its own (the
kernels load from numba's cache; compile time is not timed), and reports the fastest of
its ``--reps``.  The table gives, per tree and case, the min and median over the rounds
of the default call's time and of its ratio to the floor of the same process, with the
spread (max / min - 1) of the ratios and of the floor itself; the last column is each
tree's median ratio over the first tree's.

The cases (``bench_solvers.py --must-show``'s and its LM-FBS row's chain) are built here
from the public API of both revisions (``Substructure.from_mobility``, ``Chain``), with
the random numbers of ``_common.random_mobility_chain``, so every tree solves the same
chain (the table's last line: the sum of ``P_1`` agrees between trees).  BLAS runs on
``--threads`` threads (``OPENBLAS_NUM_THREADS`` and friends, set before numpy is
imported); the kernel on its default workers (the cores this process may use) unless
``--workers``.

On a shared two-core machine the default workers (2) make the default call's time
depend on whether the other core is free: the same tree's ratio varied by 28-112 %
between processes (2026-12-25, load 1.0-1.4, six rounds).  ``--workers 1`` compares the
code itself (3-25 % in eight rounds); the floor is single-threaded either way.  Two
trees of identical source (main and a branch of it) gave median ratios up to 5 % apart
in six rounds of four cases (pooled over the cases: 2.6 %): a difference of a few per
cent needs more rounds, or the pooled figure, to show.

Other modes: ``--pieces`` times ``check=False`` beside the default call; ``--split``
times the default call's pieces (boundary values, the solve, the kernel, Result, its
audit) by wrapping each tree's own functions (``PIECES``, both layouts);
``--lmfbs`` adds ``--must-show``'s LM-FBS row, timed as it is there; ``--profile CASE``
prints a cProfile of the default call in one process per tree; ``--from-json`` prints
the table of an earlier ``--json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: (n, r, nf, pool): bench_solvers.py --must-show's floor cases and its LM-FBS chain
CASES = {
    "60/4/1000": (60, 4, 1000, None),
    "60/6/1000": (60, 6, 1000, None),
    "60/4/3000": (60, 4, 3000, None),
    "60/6/3000": (60, 6, 3000, None),
    "20/12/1000": (20, 12, 1000, None),
    "20/50/1000": (20, 50, 1000, 2),
    "20/4/2000": (20, 4, 2000, None),
}


# -- the child: one tree, one process -----------------------------------------------
def _spd(rng, n, scale):
    import numpy as np

    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.5 * np.eye(n))


def _chain(n, r, nf, pool, seed):
    """``_common.random_mobility_chain`` (tests/chains.py's ``passive_impedance`` and
    ``boundary``, case 1), written out so that it runs on any revision."""
    import numpy as np

    import vibropower as vp

    rng = np.random.default_rng(seed)
    omega = np.linspace(10.0, 1000.0, nf)
    distinct = n if pool is None else min(pool, n)
    subs = []
    for k in range(distinct):
        M, C, K = _spd(rng, 2 * r, 1.0), _spd(rng, 2 * r, 20.0), _spd(rng, 2 * r, 1e4)
        w = omega[:, None, None]
        Z = 1j * w * M + C + K / (1j * w)
        Y = np.linalg.solve(Z, np.broadcast_to(np.eye(2 * r), Z.shape))
        subs.append(vp.Substructure.from_mobility(omega, Y, r, name=f"S{k + 1}"))
    chain = vp.Chain([subs[k % distinct] for k in range(n)])
    rs = chain.interface_sizes
    c = lambda m: rng.normal(size=m) + 1j * rng.normal(size=m)  # noqa: E731
    return chain, {"force_in": c(rs[0]), "velocity_out": 1e-3 * c(rs[-1])}


def _floor(n, r, nf):
    import numpy as np

    rng = np.random.default_rng(1)
    A = rng.normal(size=(nf, r, r)) + 1j * rng.normal(size=(nf, r, r)) + 4 * np.eye(r)
    B = rng.normal(size=(nf, r, r)) + 1j * rng.normal(size=(nf, r, r))

    def run():
        X = B
        for _ in range(n):
            X = np.linalg.solve(A, B)
            X = np.matmul(A, X)
        return X

    return run


def _audit_passes_up_front() -> None:
    """As ``_common.build_audit_passes`` on either side of the redesign: the compiled
    audit from the first solve (both load it from numba's cache anyway)."""
    from vibropower.solvers import OPTIONS

    if "cost_model" in list(OPTIONS):
        OPTIONS["cost_model"].audit_price = 0.0
        return
    try:
        from vibropower.solvers import _numba_audit

        _numba_audit.BUILD_WORK = 0.0
    except ImportError:
        pass


def _load_kernel() -> None:
    """The audit passes up front and the kernel loaded by one solve, as ``--must-show``
    does: no timed call runs on numpy while the cost model's rent adds up."""
    _audit_passes_up_front()
    warm, wbc = _chain(60, 6, 1000, None, 6)
    try:
        warm.solve(**wbc, backend="numba")
    except Exception:  # noqa: BLE001 - no numba here: every tree on numpy alike
        warm.solve(**wbc)


def _time(funcs: dict, reps: int) -> tuple[dict, dict]:
    """Wall and CPU seconds (all threads of the process) of each primed call."""
    wall: dict = {k: [] for k in funcs}
    cpu: dict = {k: [] for k in funcs}
    for f in funcs.values():
        f()
    for _ in range(reps):
        for k, f in funcs.items():
            f()  # prime: the timed call follows one of its own
            c0 = time.process_time()
            t0 = time.perf_counter()
            f()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return wall, cpu


def _one_case(name: str, reps: int, kw: dict, pieces: bool) -> dict:
    """Fastest default call (and floor, and ``check=False`` with ``pieces``) of one case."""
    import numpy as np

    n, r, nf, pool = CASES[name]
    chain, bc = _chain(n, r, nf, pool, r)
    funcs = {"default": lambda: chain.solve(**bc, **kw), "floor": _floor(n, r, nf)}
    if pieces:
        funcs["unchecked"] = lambda: chain.solve(**bc, check=False, **kw)
    t, c = _time(funcs, reps if r < 50 else max(2, reps // 2))
    res = chain.solve(**bc, **kw)
    got: dict = {k: min(v) for k, v in t.items()}
    got.update({f"cpu_{k}": min(v) for k, v in c.items()})
    got["backend"] = getattr(res, "backend", "?")
    got["P1"] = float(np.sum(res.power(1)))
    return got


def _lmfbs_row(kw: dict) -> dict:
    """``bench_solvers.py --must-show``'s LM-FBS row as it times it: the default call and
    the tree's own LM-FBS baseline (``benchmarks/_common.lmfbs``, the current directory's)
    interleaved, three rounds, unprimed (each default call follows an LM-FBS call)."""
    sys.path.insert(0, str(Path.cwd() / "benchmarks"))
    from _common import lmfbs

    chain, bc = _chain(20, 4, 2000, None, 4)
    run_lm, _ = lmfbs(chain, bc)
    funcs = {"default": lambda: chain.solve(**bc, **kw), "lmfbs": run_lm}
    wall: dict = {k: [] for k in funcs}
    cpu: dict = {k: [] for k in funcs}
    for f in funcs.values():
        f()
    for _ in range(3):
        for k, f in funcs.items():
            c0 = time.process_time()
            t0 = time.perf_counter()
            f()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    got = {k: min(v) for k, v in wall.items()}
    got.update({f"cpu_{k}": min(v) for k, v in cpu.items()})
    return got


def child(cases: list[str], reps: int, workers: int | None, pieces: bool,
          lmfbs_row: bool = False) -> None:
    import vibropower as vp

    _load_kernel()
    out: dict = {"load": os.getloadavg()[0], "version": getattr(vp, "__version__", "?"),
                 "cases": {}}
    kw = {} if workers is None else {"workers": workers}
    for name in cases:
        out["cases"][name] = _one_case(name, reps, kw, pieces)
    if lmfbs_row:
        out["lmfbs"] = _lmfbs_row(kw)
    out["load_end"] = os.getloadavg()[0]
    print(json.dumps(out))


def _wrap(acc: dict, name: str, f):
    def timed(*a, **k):
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            acc[name] = acc.get(name, 0.0) + time.perf_counter() - t0
    return timed


#: The pieces of a default call, per layout: (label, module, attribute); the layout
#: before the redesign (dc27d3c) and after it.  A piece missing from a tree is skipped.
PIECES = {
    "after": [("boundary values", "vibropower.systems.chain:Chain", "boundary_values"),
              ("solve_emm", "vibropower.engine.chain", "solve_emm"),
              ("  kernel (emm_numba)", "vibropower.solvers._numba", "emm_numba"),
              ("SolveTerms.take", "vibropower.systems.results:SolveTerms", "take"),
              ("Result()", "vibropower.systems.results:Result", "__init__"),
              ("Result.check", "vibropower.systems.results:Result", "check"),
              ("  compiled audit", "vibropower.audit.checks", "_compiled_audit")],
    "before": [("boundary values", "vibropower.chain:Chain", "boundary_values"),
               ("solve_emm", "vibropower.solvers", "solve_emm"),
               ("  kernel (emm_numba)", "vibropower.solvers._numba", "emm_numba"),
               ("Result()", "vibropower.results:Result", "__init__"),
               ("Result.check", "vibropower.results:Result", "check"),
               ("  compiled audit", "vibropower.checks", "_compiled_audit")],
}


def split_child(cases: list[str], calls: int, workers: int | None) -> None:
    """Per case: the default call's total and its pieces (wrapped module functions),
    medians over the five fastest of ``calls`` primed calls; JSON on stdout."""
    import importlib
    import importlib.util

    _load_kernel()
    acc: dict = {}
    layout = "after" if importlib.util.find_spec("vibropower.engine") else "before"
    for label, where, attr in PIECES[layout]:
        mod_name, _, cls = where.partition(":")
        owner = importlib.import_module(mod_name)
        owner = getattr(owner, cls) if cls else owner
        f = owner.__dict__[attr]
        if isinstance(f, (staticmethod, classmethod)):
            setattr(owner, attr, type(f)(_wrap(acc, label, f.__func__)))
        else:
            setattr(owner, attr, _wrap(acc, label, f))
    kw = {} if workers is None else {"workers": workers}
    out: dict = {"load": os.getloadavg()[0], "cases": {}}
    for case in cases:
        n, r, nf, pool = CASES[case]
        chain, bc = _chain(n, r, nf, pool, r)
        for _ in range(3):
            chain.solve(**bc, **kw)
        rows = []
        for _ in range(calls):
            chain.solve(**bc, **kw)  # prime
            acc.clear()
            t0 = time.perf_counter()
            chain.solve(**bc, **kw)
            rows.append((time.perf_counter() - t0, dict(acc)))
        best = sorted(rows, key=lambda x: x[0])[:5]
        got = {"total": statistics.median([t for t, _ in best])}
        for label, _, _ in PIECES[layout]:
            if label in best[0][1]:
                got[label] = statistics.median([d.get(label, 0.0) for _, d in best])
        top = [k for k in got if k != "total" and not k.startswith(" ")
               and k != "SolveTerms.take"]  # take runs inside Result's construction path
        got["rest"] = statistics.median(
            [t - sum(d.get(k, 0.0) for k in top) for t, d in best])
        out["cases"][case] = got
        del chain, bc
    out["load_end"] = os.getloadavg()[0]
    print(json.dumps(out))


def profile_child(case: str, calls: int, workers: int | None) -> None:
    import cProfile
    import pstats

    _load_kernel()
    n, r, nf, pool = CASES[case]
    chain, bc = _chain(n, r, nf, pool, r)
    kw = {} if workers is None else {"workers": workers}
    for _ in range(3):
        chain.solve(**bc, **kw)
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(calls):
        chain.solve(**bc, **kw)
    pr.disable()
    st = pstats.Stats(pr)
    st.sort_stats("cumulative").print_stats(45)
    st.sort_stats("tottime").print_stats(25)


# -- the parent: alternate processes, gather, tabulate ------------------------------
def _run(tree: Path, args, extra: list[str]) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree / "src")
    for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[v] = str(args.threads)
    cmd = [sys.executable, str(Path(__file__).resolve()), *extra]
    if args.workers is not None:
        cmd += ["--workers", str(args.workers)]
    if args.lock:
        cmd = ["flock", args.lock, *cmd]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, check=False,
                          cwd=str(tree))


def _fmt(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", action="append", default=[], metavar="LABEL=PATH",
                    help="a source tree (its src/ is put on PYTHONPATH); give two or more")
    ap.add_argument("--rounds", type=int, default=6, help="processes per tree (default 6)")
    ap.add_argument("--reps", type=int, default=5, help="timed calls per process and case")
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--threads", type=int, default=1, help="BLAS threads (default 1)")
    ap.add_argument("--workers", type=int, default=None,
                    help="the kernel's workers (default: the default call's)")
    ap.add_argument("--lock", default="/tmp/vp-heavy.lock",
                    help="flock file held by each process ('' for none)")
    ap.add_argument("--pieces", action="store_true", help="time check=False beside it")
    ap.add_argument("--profile", metavar="CASE", choices=list(CASES),
                    help="cProfile the default call of CASE in each tree instead")
    ap.add_argument("--calls", type=int, default=20, help="profiled calls (--profile)")
    ap.add_argument("--json", metavar="FILE", help="also write every process's timings")
    ap.add_argument("--lmfbs", action="store_true",
                    help="also time --must-show's LM-FBS row as it does (~20 s more per "
                         "process)")
    ap.add_argument("--split", action="store_true",
                    help="time the default call's pieces instead (boundary values, "
                         "solve, kernel, Result, audit; medians of the 5 fastest of "
                         "--calls calls), one process per tree and round")
    ap.add_argument("--split-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--from-json", metavar="FILE", help="print the table of a --json file")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--profile-child", metavar="CASE", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.cases, args.reps, args.workers, args.pieces, args.lmfbs)
        return
    if args.from_json:
        retable(args.from_json, args)
        return
    if args.split_child:
        split_child(args.cases, args.calls, args.workers)
        return
    if args.profile_child:
        profile_child(args.profile_child, args.calls, args.workers)
        return
    trees = []
    for spec in args.tree:
        label, _, path = spec.partition("=")
        if not path:
            ap.error(f"--tree wants LABEL=PATH, got {spec!r}")
        trees.append((label, Path(path).resolve()))
    if len(trees) < 1:
        ap.error("give at least one --tree")
    if args.profile:
        for label, tree in trees:
            p = _run(tree, args, ["--profile-child", args.profile, "--calls",
                                  str(args.calls)])
            print(f"## {label} ({tree}), case {args.profile}\n")
            print(p.stdout[-20000:] or p.stderr[-4000:])
        return
    if args.split:
        split(trees, args)
        return
    runs: dict = {label: [] for label, _ in trees}
    extra = ["--child", "--reps", str(args.reps), "--cases", *args.cases]
    if args.pieces:
        extra.append("--pieces")
    if args.lmfbs:
        extra.append("--lmfbs")
    for k in range(args.rounds):
        order = trees if k % 2 == 0 else trees[::-1]
        for label, tree in order:
            p = _run(tree, args, extra)
            if p.returncode != 0:
                sys.exit(f"{label}: the child failed:\n{p.stderr[-4000:]}")
            got = json.loads(p.stdout.strip().splitlines()[-1])
            runs[label].append(got)
            print(f"round {k + 1} {label}: load {got['load']:.2f}-{got['load_end']:.2f}  "
                  + "  ".join(f"{c} {v['default'] / v['floor']:.3f}"
                              + (f" (cpu {v['cpu_default'] / v['cpu_floor']:.3f})"
                                 if "cpu_default" in v else "")
                              for c, v in got["cases"].items()),
                  file=sys.stderr, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))
    print(table(runs, args))


def split(trees, args) -> None:
    """``--split``: the pieces of each tree's default call, alternated processes."""
    got: dict = {label: [] for label, _ in trees}
    for k in range(args.rounds):
        for label, tree in (trees if k % 2 == 0 else trees[::-1]):
            p = _run(tree, args, ["--split-child", "--calls", str(args.calls), "--cases",
                                  *args.cases])
            if p.returncode != 0:
                sys.exit(f"{label}: the child failed:\n{p.stderr[-4000:]}")
            got[label].append(json.loads(p.stdout.strip().splitlines()[-1]))
            print(f"round {k + 1} {label} done", file=sys.stderr, flush=True)
    loads = [x for v in got.values() for r in v for x in (r["load"], r["load_end"])]
    print(f"pieces of the default call, ms: per process the median of its 5 fastest of "
          f"{args.calls} primed calls, then min / median over {args.rounds} processes per "
          f"tree; workers {'default' if args.workers is None else args.workers}, load "
          f"{min(loads):.2f}-{max(loads):.2f}\n")
    for case in args.cases:
        labels = list(got)
        pieces = list(dict.fromkeys(k for lab in labels for k in got[lab][0]["cases"][case]))
        print(f"| {case} | " + " | ".join(labels) + " |")
        print("|---|" + "---|" * len(labels))
        for piece in pieces:
            cells = []
            for lab in labels:
                v = [r["cases"][case][piece] for r in got[lab] if piece in r["cases"][case]]
                cells.append(f"{1e3 * min(v):.3f} / {1e3 * statistics.median(v):.3f}"
                             if v else "-")
            print(f"| {piece.strip()} | " + " | ".join(cells) + " |")
        print()


def retable(path: str, args) -> None:
    """Print the table of a ``--json`` file (``--from-json``)."""
    runs = json.loads(Path(path).read_text())
    first = next(iter(runs.values()))[0]["cases"]
    args.cases = [c for c in args.cases if c in first]
    print(table(runs, args))


def _ratios(runs: list, case: str, key: str = "") -> list[float]:
    """Per process: its fastest default call over its fastest floor (wall, or ``cpu_``)."""
    return [r["cases"][case][f"{key}default"] / r["cases"][case][f"{key}floor"]
            for r in runs if f"{key}default" in r["cases"][case]]


def table(runs: dict, args) -> str:
    """The markdown table of every tree's processes, case by case."""
    labels = list(runs)
    loads = [x for lab in labels for r in runs[lab] for x in (r["load"], r["load_end"])]
    head = (f"default call / floor, {len(runs[labels[0]])} rounds x {len(labels)} trees "
            f"(fresh process each, alternated), best of {args.reps} primed calls per "
            f"process; BLAS threads {args.threads}, workers "
            f"{'default' if args.workers is None else args.workers}; load "
            f"{min(loads):.2f}-{max(loads):.2f}.  Wall: the ratio of each process's "
            "fastest wall times; CPU: of its CPU times (all threads), which load from "
            "other processes disturbs less; fastest / fastest: the best default call over "
            "the best floor of all the tree's processes.\n")
    rows = ["| case | tree | backend | default ms min / med | wall ratio min / med "
            "(spread) | CPU ratio min / med (spread) | floor ms min (spread) | fastest "
            "default / fastest floor | med wall, "
            f"CPU ratio / {labels[0]}'s |", "|---|---|---|---|---|---|---|---|---|"]
    for case in args.cases:
        base: dict = {}
        for lab in labels:
            d = [r["cases"][case]["default"] for r in runs[lab]]
            f = [r["cases"][case]["floor"] for r in runs[lab]]
            cells = []
            for key in ("", "cpu_"):
                q = _ratios(runs[lab], case, key)
                if not q:
                    cells.append(("-", None))
                    continue
                med = statistics.median(q)
                base.setdefault(key, med)
                cells.append((f"{min(q):.3f} / {med:.3f} ({100 * (max(q) / min(q) - 1):.0f} %)",
                              med / base[key]))
            back = ",".join(sorted({r["cases"][case]["backend"] for r in runs[lab]}))
            rel = ", ".join("-" if x is None else f"{x:.3f}" for _, x in cells)
            rows.append(
                f"| {case} | {lab} | {back} | {1e3 * min(d):.4g} / "
                f"{1e3 * statistics.median(d):.4g} | {cells[0][0]} | {cells[1][0]} | "
                f"{1e3 * min(f):.4g} ({100 * (max(f) / min(f) - 1):.0f} %) | "
                f"{min(d) / min(f):.3f} | {rel} |")
    if args.cases and len(labels) > 1:
        rows.append("")
        for lab in labels[1:]:
            pooled = []
            for key in ("", "cpu_"):
                logs = [math.log(statistics.median(_ratios(runs[lab], c, key))
                                 / statistics.median(_ratios(runs[labels[0]], c, key)))
                        for c in args.cases if _ratios(runs[lab], c, key)]
                pooled.append(f"{math.exp(sum(logs) / len(logs)):.3f}" if logs else "-")
            rows.append(f"{lab} / {labels[0]}, geometric mean over the {len(args.cases)} "
                        f"cases of the median ratio: wall {pooled[0]}, CPU {pooled[1]}")
    if args.pieces:
        rows.append("")
        rows.append("| case | tree | check=False ms min / med | default - check=False ms |")
        rows.append("|---|---|---|---|")
        for case in args.cases:
            for lab in labels:
                u = [r["cases"][case]["unchecked"] for r in runs[lab]]
                d = [r["cases"][case]["default"] for r in runs[lab]]
                rows.append(f"| {case} | {lab} | {1e3 * min(u):.4g} / "
                            f"{1e3 * statistics.median(u):.4g} | "
                            f"{1e3 * (min(d) - min(u)):.3g} |")
    if "lmfbs" in runs[labels[0]][0]:
        rows += ["", "--must-show's LM-FBS row (n = 20, r = 4, nf = 2000), timed as there: "
                 "unprimed, each default call after an LM-FBS call, best of 3", "",
                 "| tree | default ms min / med | lmfbs / default min / med (spread) | "
                 "CPU lmfbs / default min / med |", "|---|---|---|---|"]
        for lab in labels:
            d = [r["lmfbs"]["default"] for r in runs[lab]]
            q = [r["lmfbs"]["lmfbs"] / r["lmfbs"]["default"] for r in runs[lab]]
            c = [r["lmfbs"]["cpu_lmfbs"] / r["lmfbs"]["cpu_default"] for r in runs[lab]]
            rows.append(f"| {lab} | {1e3 * min(d):.4g} / {1e3 * statistics.median(d):.4g} | "
                        f"{min(q):.1f} / {statistics.median(q):.1f} "
                        f"({100 * (max(q) / min(q) - 1):.0f} %) | {min(c):.1f} / "
                        f"{statistics.median(c):.1f} |")
    worst = 0.0
    for case in args.cases:
        ref = runs[labels[0]][0]["cases"][case]["P1"]
        for lab in labels:
            for r in runs[lab]:
                worst = max(worst, abs(r["cases"][case]["P1"] - ref) / max(abs(ref), 1e-300))
    rows.append(f"\nsum of P_1 over the sweep, largest relative difference between trees "
                f"and processes: {worst:.2g}")
    return head + "\n" + "\n".join(rows)


if __name__ == "__main__":
    main()
