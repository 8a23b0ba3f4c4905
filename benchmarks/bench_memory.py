"""Peak resident memory of long sweeps and long chains, each in a fresh process.

``python benchmarks/bench_memory.py [--quick]``.  Cases (target: below 1.5 GB each):

* ``raft``: the raft at 10^6 frequencies (10^5 with --quick), models evaluated and solved a
  frequency chunk at a time by :func:`vibropower.studies.variants.sweep` (one variant), keeping
  every interface power;
* ``chain``: n = 10^4 random substructures (16 distinct, cycled), r = 6, nf = 10^3, all
  interface powers by :func:`vibropower.studies.variants.chain_powers` (now ``keep="power",
  check=False``, as ``power``);
* ``power``: the same chain by ``chain.solve(..., keep="power", check=False)`` (target:
  below 300 MB; on the kernel the chain is solved in segments, ``solvers/emm.py:
  segment_chunks``), and ``power+check``: with the default audit (target: below 300 MB
  too; made chunk by chunk from the norms of each chunk's F and V, and kept as a
  per-frequency summary, ``audit.checks.AuditSummary``).

Peak RSS is ``ru_maxrss`` of the child process, so it includes the interpreter and numpy
(about 30 MB), numba and the loaded kernel (about 130 MB) and the inputs (about 45 MB).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _raft_variant(_):
    from vibropower.studies import raft
    return raft.raft_models()


def child(case: str, size: int, chunk: int | None) -> dict:
    import numpy as np

    sys.path.insert(0, str(HERE))
    from _common import random_mobility_chain

    import vibropower as vp
    from vibropower.studies.variants import chain_powers, sweep

    t0 = time.perf_counter()
    if case == "raft":
        from vibropower.studies import raft
        omega = vp.log_sweep(1.0, 2000.0, size)
        res = sweep(_raft_variant, [None], omega, force_in=raft.raft_force(), velocity_out=0,
                    frequency_chunk=chunk or 50_000, progress=False)
        p = res.powers[0]
    elif case == "chain":
        chain, bc = random_mobility_chain(size, 6, 1000, pool=16)
        p = chain_powers(chain, **bc, chunk_size=chunk)
    else:
        chain, bc = random_mobility_chain(size, 6, 1000, pool=16)
        t0 = time.perf_counter()  # the solve alone (the chain's build is in the peak)
        p = chain.solve(**bc, keep="power", check=case == "power+check",
                        chunk_size=chunk).interface_powers()
    dt = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB -> MiB
    return {"case": case, "size": size, "seconds": dt, "peak_mb": rss,
            "finite": bool(np.all(np.isfinite(p)))}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", nargs=3, metavar=("CASE", "SIZE", "CHUNK"))
    ap.add_argument("--cases", nargs="*", help="run only these (raft chain power "
                    "power+check)")
    args = ap.parse_args(argv)
    if args.child:
        case, size, chunk = args.child
        print(json.dumps(child(case, int(size), int(chunk) or None)))
        return
    sys.path.insert(0, str(HERE))
    from _common import machine, table

    cases = [("raft", 100_000 if args.quick else 1_000_000, 0),
             ("chain", 1000 if args.quick else 10_000, 0),
             ("power", 1000 if args.quick else 10_000, 0),
             ("power+check", 1000 if args.quick else 10_000, 0)]
    if args.cases:
        cases = [c for c in cases if c[0] in args.cases]
    rows = []
    for case, size, chunk in cases:
        out = subprocess.run([sys.executable, __file__, "--child", case, str(size), str(chunk)],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        label = f"raft, nf={size}" if case == "raft" else f"{case} n={size}, r=6, nf=1000"
        rows.append([label, r["seconds"], r["peak_mb"], "yes" if r["peak_mb"] < 1536 else "NO",
                     r["finite"]])
    print(f"Machine: {machine()}\n")
    print(table(rows, ["case", "time s", "peak RSS MB", "< 1.5 GB", "finite"]))


if __name__ == "__main__":
    main()
