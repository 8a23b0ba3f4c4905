"""The default audit (``check=True``) against the solve it audits, in one process.

Run ``python benchmarks/bench_audit.py [--old PATH]``.  For each case it times the
default ``chain.solve(...)`` (check on, backend auto), the same with ``check=False``, and
``Result.check()`` alone on the solved result, interleaved, fastest of the rounds, and
prints ``default/unchecked`` and ``audit/unchecked`` (the audit of the default solve's
result, with the kernel's norms and own-matrix powers) and ``reads audit/unchecked``
(the audit of a ``check=False`` result, which reads every matrix itself).  With
``--old`` (a ``checks.py`` of another revision, e.g.
``git show main:src/vibropower/audit/checks.py > /tmp/old_checks.py``) that module's
``check_result`` is timed on the same result beside it (``old audit``), and both reports
are compared (messages and flags must be identical).

The solves run on the compiled kernel (``OPTIONS["numba"] = True``: the cost model of
``backend="auto"`` would switch to it part-way through the rounds, once the work adds
up), or on the numpy path with ``--numpy``.

Cases: a chain of 80 random 6x6 mobilities (3-DOF interfaces, 10^3 frequencies) and
the raft of the paper at its default sweep (2000 frequencies) and at 10^4 frequencies.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys

import numpy as np
from _common import build_audit_passes, random_mobility_chain, table, timeit

import vibropower as vp
from vibropower.audit import checks
from vibropower.studies.raft import raft_chain, raft_force


def _load_old(path: str):
    # as a module of the package, so that its relative imports resolve
    spec = importlib.util.spec_from_file_location("vibropower._old_checks", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def cases():
    chain, bc = random_mobility_chain(80, 3, 1000)
    yield "random n=80 r=3 nf=1000", chain, {"force_in": bc["force_in"], "velocity_out": 0}
    for nf in (2000, 10_000):
        omega = vp.log_sweep(1.0, 2000.0, nf)
        yield f"raft nf={nf}", raft_chain(omega), {"force_in": raft_force(),
                                                   "velocity_out": 0}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", help="checks.py of another revision, timed beside")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--numpy", action="store_true", help="solve on the numpy path")
    args = ap.parse_args(argv)
    build_audit_passes()
    from vibropower.solvers import OPTIONS

    OPTIONS["numba"] = not args.numpy
    old = _load_old(args.old) if args.old else None
    rows = []
    for label, chain, kw in cases():
        # the default solve's result carries the kernel's reads of the matrices (their
        # norms and own-matrix powers, res.terms.own); check=False's does not,
        # so its audit reads every matrix itself ("reads", as before issue 11 item 1)
        res = chain.solve(**kw)
        bare = chain.solve(**kw, check=False)
        funcs = {
            "default": lambda chain=chain, kw=kw: chain.solve(**kw),
            "unchecked": lambda chain=chain, kw=kw: chain.solve(**kw, check=False),
            "audit": lambda res=res: checks.check_result(res),
            "reads": lambda res=bare: checks.check_result(res),
        }
        a, b = checks.check_result(res), checks.check_result(bare)
        if not (a.messages == b.messages and a.ok == b.ok
                and np.array_equal(a.power_error > 0, b.power_error > 0)
                and np.allclose(a.balance_residual, b.balance_residual, rtol=1e-6,
                                atol=1e-3 * checks.BALANCE_TOL)):
            print(f"  {label}: the kernel's terms and the matrix reads give different "
                  "reports", flush=True)
        if old is not None:
            funcs["old"] = lambda res=res: old.check_result(res)
            a, b = checks.check_result(res), old.check_result(res)
            same = (a.messages == b.messages and a.ok == b.ok
                    and np.array_equal(a.power_error > 0, b.power_error > 0)
                    and np.allclose(a.balance_residual, b.balance_residual, rtol=1e-6,
                                    atol=1e-3 * checks.BALANCE_TOL))
            if not same:
                print(f"  {label}: old and new reports differ", flush=True)
        t = timeit(funcs, repeat=args.repeat)
        row = [label, t["default"], t["unchecked"], t["default"] / t["unchecked"],
               t["audit"] / t["unchecked"], t["reads"] / t["unchecked"]]
        row += [t["old"] / t["unchecked"], t["old"] / t["audit"]] if old else ["-", "-"]
        rows.append(row)
    print(table(rows, ["case", "default s", "check=False s", "default/unchecked",
                       "audit/unchecked", "reads audit/unchecked", "old audit/unchecked",
                       "old/new audit"]))


if __name__ == "__main__":
    main()
