"""Extension of a solved chain by one substructure, and periodic chains by doubling.

``python benchmarks/bench_extend_periodic.py [--quick]``.  Prints:

* ``extend / step``: time to add one substructure at the excitation end of a solved
  chain (n = 1000, r = 6, nf = 1000) and get its new input mobility, F_1, V_1 and P_1,
  over the time of one bare recursion step (target <= 2);
* ``periodic``: end quantities of ``count`` identical cells plus a receiver by doubling,
  time(count = 2^20) / time(count = 2^10) (target <= 3), and the largest relative
  difference from the plain progressive solve at count = 2^10 (target <= 1e-9).
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import blas_threads, machine, random_mobility_chain, table, timeit

import vibropower as vp
from vibropower.solvers.emm import emm_blocks
from vibropower.solvers.incremental import from_chain
from vibropower.solvers.step import condense
from vibropower.studies.periodic import solve_periodic


def extend_case(n: int, nf: int, reps: int) -> list:
    chain, bc = random_mobility_chain(n + 1, 6, nf, pool=16)
    head, tail = chain.substructures[0], vp.Chain(chain.substructures[1:])
    state = from_chain(tail, bc["velocity_out"])

    def extend():
        s = state.extend(head)
        return s.input_power(force_in=bc["force_in"])

    def one_step():
        # The bare recursion step on the same substructure: blocks, one condensation.
        st = condense(emm_blocks(head, slice(None)), state.equivalent_mobility,
                      state.u[:, :, None])
        return st.equivalent_mobility

    t = timeit({"extend": extend, "step": one_step}, repeat=reps)
    ref = chain.solve(**bc, method="emm")
    got = state.extend(head).input_power(force_in=bc["force_in"])
    err = float(np.max(np.abs(got - ref.power(1)) / np.abs(ref.power(1))))
    return [f"extend n={n}, r=6, nf={nf}", t["extend"], t["step"], t["extend"] / t["step"],
            err]


def _cell(omega):
    from chains import passive_impedance

    rng = np.random.default_rng(5)
    Z = passive_impedance(rng, omega, 4, mass=1.0, stiff=1e4, damp=0.05)
    return vp.Substructure.from_impedance(omega, Z, 2, name="cell")


def periodic_case(nf: int, reps: int) -> tuple[list, float]:
    from chains import passive_impedance

    omega = np.linspace(20.0, 200.0, nf)
    cell = _cell(omega)
    receiver = vp.Substructure.from_impedance(
        omega, passive_impedance(np.random.default_rng(9), omega, 2), 2, name="receiver")
    bc = {"force_in": [1.0, 0.5j], "velocity_out": 0}
    run = lambda c: (lambda: solve_periodic(cell, c, tail=[receiver], check=False, **bc))  # noqa: E731
    t = timeit({"2^10": run(2**10), "2^20": run(2**20)}, repeat=reps)
    per = run(2**10)()
    plain = vp.Chain([cell] * 2**10 + [receiver]).solve(**bc, method="emm", check=False)
    err = 0.0
    for kp, kq in ((1, 1), (2, 2**10 + 1)):
        for get in ("force", "velocity"):
            a, b = getattr(per, get)(kp), getattr(plain, get)(kq)
            den = np.maximum(np.linalg.norm(b, axis=1), 1e-300)  # both 0 where underflowed
            err = max(err, float(np.max(np.linalg.norm(a - b, axis=1) / den)))
    return [f"periodic, r=2, nf={nf}", t["2^10"], t["2^20"], t["2^20"] / t["2^10"], err], err


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    print(f"Machine: {machine()}\n")
    with blas_threads(1):
        rows = [extend_case(100 if args.quick else 1000, 1000, 7)]
        prow, _ = periodic_case(200 if args.quick else 1000, 3)
    print(table(rows, ["case", "extend s", "one step s", "extend/step", "rel. err P_1"]))
    print()
    print(table([prow], ["case", "count=2^10 s", "count=2^20 s", "ratio",
                         "max rel diff vs plain (2^10)"]))


if __name__ == "__main__":
    main()
