"""Cost of first-order uncertainty against one solve, and first order against Monte Carlo.

1. Cost: the two-rafts assembly (``examples/two_rafts.py``, 600 frequencies) with every one
   of its nine parts taken as measured (its matrix given a variance, 1 % of each entry),
   ``power_into_std(res, "hull")``: one adjoint of unit weight per line and the contraction
   with every matrix entry of every part, against one solve of the same evaluated parts.
   The default adjoint is the progressive one of the chain the assembly is solved as;
   ``adjoint="reduced"`` (the batched ``N x N`` node system) is timed beside it.
2. Accuracy, the must-show of the uncertainty issue, case by case: third-octave band power
   into the raft's foundation (``RaftBuild``, 400 lines 5-1000 rad/s) and into each part
   of the two-rafts assembly (600 lines 5-3000 rad/s), each under one-sigma tolerances of
   10 % on the isolators' stiffness (both sets of the raft, the four mount sets of the
   rafts) and under FRF noise at 20 dB SNR on one measured-style part (the raft's
   foundation, the rafts' hull: its mobility with ``V = |Y|^2 / 100`` per entry, circular
   complex, independent across entries and lines).  First order (``band_power_std``)
   against the spread of ``--samples`` Monte Carlo draws of exactly that model, and the
   share of the draws inside the nominal 95 % interval ``P_b +- 1.96 sigma_b`` (and the
   same interval in dB, ``L_b +- 1.96 sigma_L``, centred at the nominal level too); and
   second order (``second_order``: its standard deviation, and its interval ``mean +-
   1.96 sigma`` about the second-order mean; under FRF noise the mean shift of
   ``frf_mean_shift`` and first order's spread).

    python benchmarks/bench_uncertainty.py [--samples 10000] [--case raft-frf] [--bands]
    python benchmarks/bench_uncertainty.py --quick     # 500 draws, half the lines, no cost

Nothing here asserts a time; every ratio is between timings taken in one process.
"""

from __future__ import annotations

import argparse
import importlib.util
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from _common import machine, table, timeit

import vibropower as vp
from vibropower import design
from vibropower import uncertainty as vu

#: Signal-to-noise ratio of the measured-style parts, dB: E|dY|^2 = |Y|^2 / 100.
SNR_DB = 20.0


def cost(repeat: int) -> None:
    mod = _two_rafts_module()
    omega = vp.log_sweep(5.0, 3000.0, 600)
    system = mod.build(omega).system()
    measured = {p.name: p.with_variance((0.01 * np.abs(p.matrix)) ** 2) for p in system.parts}
    asm = mod.build(omega).replaced(measured)
    res = asm.solve()
    entries = sum(p.matrix.size for p in measured.values())
    funcs = {
        "one solve (asm.solve(), parts evaluated)": lambda: asm.solve(),
        "power_into_std(res, 'hull')": lambda: vu.power_into_std(res, "hull"),
        "power_into_std(res, 'hull', adjoint='reduced')":
            lambda: vu.power_into_std(res, "hull", adjoint="reduced"),
        "band_power_std(res, 'hull', 'third-octave')":
            lambda: vu.band_power_std(res, "hull", "third-octave"),
    }
    t = timeit(funcs, repeat=repeat)
    solve = t["one solve (asm.solve(), parts evaluated)"]
    print(f"two rafts, every part measured: {len(measured)} parts, {entries} matrix entries "
          f"over {omega.size} frequencies\n")
    print(table([[k, 1e3 * v, v / solve] for k, v in t.items()],
                ["step", "ms (fastest)", "/ one solve"]))
    total = (solve + t["power_into_std(res, 'hull')"]) / solve
    print(f"\nfirst-order std of the power into the hull, every entry of every part: "
          f"(solve + propagation) / solve = {total:.2f}")


def _two_rafts_module():
    path = Path(__file__).resolve().parents[1] / "examples" / "two_rafts.py"
    spec = importlib.util.spec_from_file_location("two_rafts", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _measured(sub, snr_db: float = SNR_DB):
    """``sub`` as a measured mobility: its own matrix with the variance of noise at
    ``snr_db`` in every entry, ``V = |Y|^2 10^(-snr/10)`` (circular complex, independent
    across entries and lines, as ``from_mobility(..., variance=V)`` defines it)."""
    assert sub.form == "mobility"
    V = np.abs(sub.matrix) ** 2 * 10.0 ** (-snr_db / 10.0)
    return vp.Substructure.from_mobility(sub.omega, sub.matrix, sub.n_in, name=sub.name,
                                         dofs=sub.dofs, variance=V)


@dataclass
class Case:
    """One row of the must-show: a system, the powers asked for, the uncertain inputs."""

    title: str
    system: object
    refs: list
    solve_kw: dict
    tolerances: dict | None = None


def cases(quick: bool) -> dict[str, Case]:
    """The four cases: the raft and the two rafts, each under stiffness tolerances and
    under FRF noise on one measured-style part.

    Where a Monte Carlo draw needs no model (every part not toleranced), the part enters
    evaluated, so that the draws spend their time solving, not rebuilding the same modes;
    it is the same system."""
    raft_omega = vp.log_sweep(5.0, 1000.0, 200 if quick else 400)
    build = design.RaftBuild(omega=raft_omega)
    chain = build({})
    kw = build.solve_kw
    stiff = {"upper isolators.stiffness": 0.1 * 1.67e6,
             "lower isolators.stiffness": 0.1 * 4.12e6}
    toleranced = {k.partition(".")[0] for k in stiff}
    raft = vp.Chain([m if s.name in toleranced else s
                     for m, s in zip(chain.models, chain.substructures, strict=True)],
                    omega=raft_omega)
    subs = list(chain.substructures)
    subs[-1] = _measured(subs[-1])                       # the foundation, measured
    raft_frf = vp.Chain(subs, omega=raft_omega)
    mod = _two_rafts_module()
    rafts_omega = vp.log_sweep(5.0, 3000.0, 300 if quick else 600)
    asm = mod.build(rafts_omega)
    evaluated = {p.name: p for p in asm.system().parts}
    mounts = [n for n in asm.names if n.endswith("_mounts")]
    # a rigid machine absorbs nothing (its power is round-off): the other seven parts
    refs = [n for n in asm.names if n not in ("pump", "generator")]
    rafts_tol = asm.replaced({n: p for n, p in evaluated.items() if n not in mounts})
    tol = {f"{n}.stiffness": ("relative", 0.1) for n in mounts}
    rafts_frf = asm.replaced({**evaluated, "hull": _measured(evaluated["hull"])})
    return {
        "raft-stiffness": Case(
            "raft, power into the foundation, 10 % (1 sigma) on both isolator sets' "
            "stiffness", raft, ["foundation"], kw, stiff),
        "raft-frf": Case(
            f"raft, power into the foundation, the foundation a measured mobility at "
            f"{SNR_DB:g} dB SNR", raft_frf, ["foundation"], kw),
        "rafts-stiffness": Case(
            "two rafts, power into each part, 10 % (1 sigma) on the four mount sets' "
            "stiffness", rafts_tol, refs, {}, tol),
        "rafts-frf": Case(
            f"two rafts, power into each part, the hull a measured mobility at {SNR_DB:g} "
            "dB SNR", rafts_frf, refs, {}),
    }


def _within(r: np.ndarray) -> int:
    return int(np.sum(np.abs(r - 1) <= 0.1))


def _covered(c: np.ndarray) -> int:
    return int(np.sum((c >= 0.93) & (c <= 0.97)))


def _inside(drawn: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.mean((drawn >= lo[:, None]) & (drawn <= hi[:, None]), axis=1)


def accuracy(case: Case, samples: int, bands: bool) -> list:
    """First (and, under tolerances, second) order against ``samples`` Monte Carlo draws
    of ``case``, third-octave band power per reference; returns the summary rows."""
    sys_, kw, tol = case.system, case.solve_kw, case.tolerances
    first, second = {}, {}
    t0 = time.perf_counter()
    for ref in case.refs:
        first[ref] = vu.band_power_std(sys_, ref, "third-octave", tolerances=tol, **kw)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for ref in case.refs:
        second[ref] = vu.second_order(sys_, ref, tolerances=tol, bands="third-octave", **kw)
    t_second = time.perf_counter() - t0
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        mc = vu.monte_carlo(sys_, samples, seed=1, refs=case.refs, tolerances=tol, **kw)
        drawn = {ref: vp.band_power(mc.omega, mc.powers[ref].T, "third-octave").values
                 for ref in case.refs}
    elapsed = time.perf_counter() - t0
    print(f"\n{case.title}; third-octave bands, {samples} Monte Carlo draws ({elapsed:.0f} "
          f"s; first order {t_first:.2f} s, second order {t_second:.2f} s)")
    rows = []
    for ref in case.refs:
        bp, std = first[ref]
        d = drawn[ref]
        mc_std = d.std(axis=1, ddof=1)
        r1 = std / mc_std
        c1 = _inside(d, bp.values - 1.96 * std, bp.values + 1.96 * std)
        # the same nominal interval in dB: L0 -+ 1.96 sigma_L, sigma_L = (10/ln 10) sigma/P
        g = np.exp(1.96 * std / bp.values)
        c_db = _inside(d, bp.values / g, bp.values * g)
        row = [ref, len(r1), _within(r1), f"{r1.min():.2f}..{r1.max():.2f}",
               _covered(c1), f"{c1.min():.3f}..{c1.max():.3f}", _covered(c_db),
               f"{c_db.min():.3f}..{c_db.max():.3f}"]
        detail = [bp.labels, bp.values, std, mc_std, r1, c1, c_db]
        head = ["band Hz", "P_b W", "first-order std", "MC std", "ratio 1st",
                "in P+-1.96s", "in dB +-1.96s"]
        # second order: tolerances' Hessian and/or the FRF noise's mean shift
        so = second[ref]
        r2 = so.std / mc_std
        lo, hi = so.interval()
        c2 = _inside(d, lo, hi)
        # still centred at the nominal value, with second order's spread
        c20 = _inside(d, bp.values - 1.96 * so.std, bp.values + 1.96 * so.std)
        row += [_within(r2), f"{r2.min():.2f}..{r2.max():.2f}", _covered(c2),
                f"{c2.min():.3f}..{c2.max():.3f}", _covered(c20),
                f"{c20.min():.3f}..{c20.max():.3f}"]
        mc_mean = d.mean(axis=1)
        detail += [r2, c2, c20, (bp.values - mc_mean) / mc_mean,
                   (so.mean - mc_mean) / mc_mean]
        head += ["ratio 2nd", "in 2nd", "in P+-1.96s2", "mean err 1st", "mean err 2nd"]
        rows.append(row)
        if bands:
            print(f"\n  {ref}:\n")
            print(table(list(zip(*detail, strict=True)), head))
    head = ["power into", "bands", "1st within 10 %", "1st ratio", "P+-1.96s in 93-97 %",
            "P+-1.96s holds", "dB in 93-97 %", "dB holds"]
    head += ["2nd within 10 %", "2nd ratio", "2nd in 93-97 %", "2nd holds",
             "P+-1.96s2 in 93-97 %", "P+-1.96s2 holds"]
    print()
    print(table(rows, head))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=None,
                    help="Monte Carlo draws per case (default 10000, 500 with --quick)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--quick", action="store_true",
                    help="500 draws, half the lines, no cost timing: for trying")
    ap.add_argument("--case", action="append", default=None,
                    help="run only this case (repeatable): raft-stiffness, raft-frf, "
                         "rafts-stiffness, rafts-frf")
    ap.add_argument("--bands", action="store_true", help="print every band of every power")
    ap.add_argument("--no-cost", action="store_true", help="skip the cost timing")
    args = ap.parse_args(argv)
    samples = args.samples or (500 if args.quick else 10000)
    print(machine())
    if not (args.quick or args.no_cost):
        cost(args.repeat)
    all_cases = cases(args.quick)
    for name in args.case or list(all_cases):
        if name not in all_cases:
            ap.error(f"unknown case {name!r}; cases: {', '.join(all_cases)}")
        accuracy(all_cases[name], samples, args.bands)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
