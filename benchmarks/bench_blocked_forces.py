"""Blocked forces of a plate source on a plate receiver, by every regularisation and rule:
the force error.

A source plate (0.6 x 0.4 m, 8 mm steel) driven at two internal points the inverse never
sees stands on four feet on a receiver plate (2 x 1.5 m, 12 mm); vibropower's own
assembly solve gives the responses at 8 indicators on the receiver and the FRFs from the
four interface DOFs to them.  Complex Gaussian noise at ``--snr`` dB (per frequency,
relative to the rms) goes on the FRFs and on the responses, ``--draws`` times (seeded).
Per third-octave band the force error is ``10 log10(band |f - f_bl|^2 / band |f_bl|^2)``;
the table gives, per rule, its mean over bands and draws, the share of bands within 1 dB
of the best Tikhonov ``lambda`` in hindsight (one relative ``lambda`` per band, 25 on a
log grid), and the share of bands with condition number above 10 where it is worse than
the plain least-squares inverse (by more than 0.1 dB); each rule choosing its parameter
per frequency and per third-octave band (``choose_per``).  What it measures is the error
of the forces themselves, with the best ``lambda`` in hindsight for that error; issue 22's
must-show is about the band power into a second receiver, which
``bench_source_transfer.py`` measures (there the best parameter in hindsight is the one
nearest the true band power).  A script, not a test: it asserts nothing.

    python benchmarks/bench_blocked_forces.py [--draws 5] [--snr 20]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import vibropower as vp

RULES = [(None, None, "frequency")] + [
    (reg, rule, per) for per in ("frequency", "third-octave") for reg in ("tikhonov", "tsvd")
    for rule in ("gcv-lcurve", "gcv", "rgcv", "lcurve", "kfold", "risk", "discrepancy")]


def system(w):
    """``(H, u, f_bl, interface, indicators)`` of the noiseless benchmark."""
    feet = [(0.1, 0.1), (0.5, 0.1), (0.1, 0.3), (0.5, 0.3)]
    src = vp.Plate(0.6, 0.4, 0.008, 2.1e11, 7850.0, 0.3, 0.02,
                   inputs=[(0.23, 0.17), (0.41, 0.26)], outputs=feet, name="src")
    ind_xy = [(0.62, 0.45), (1.2, 0.42), (0.8, 0.8), (1.0, 0.3), (0.55, 0.75), (1.3, 0.66),
              (0.9, 0.6), (0.75, 0.35)]
    recv = vp.Plate(2.0, 1.5, 0.012, 2.1e11, 7850.0, 0.3, 0.03,
                    inputs=[(0.7, 0.5), (1.1, 0.5), (0.7, 0.7), (1.1, 0.7), *ind_xy],
                    name="recv")
    s, r = src.substructure(w), recv.substructure(w)
    drives, interface, ind = s.dofs[:2], s.dofs[2:], r.dofs[4:]

    def responses(loads):
        asm = vp.Assembly(w)
        asm.add(src)
        asm.add(recv)
        asm.join([f"src.{d}" for d in interface], [f"recv.{d}" for d in r.dofs[:4]])
        for ref, value in loads:
            asm.force(ref, value)
        res = asm.solve(backend="numpy")
        return np.column_stack([res.velocity(f"recv.{d}") for d in ind])

    rng = np.random.default_rng(0)
    F = rng.normal(size=(w.size, 2)) + 1j * rng.normal(size=(w.size, 2))
    u = responses([(f"src.{d}", F[:, k]) for k, d in enumerate(drives)])
    H = np.stack([responses([(f"src.{c}", 1.0)]) for c in interface], axis=2)
    Y = s.mobility()
    f_bl = np.linalg.solve(Y[:, 2:, 2:], Y[:, 2:, :2] @ F[:, :, None])[..., 0]
    return H, u, f_bl, interface, ind


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--snr", type=float, default=20.0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", vp.NumericalWarning)
    w = vp.hz_to_rad(np.geomspace(20.0, 500.0, 300))
    H, u, f_bl, interface, ind = system(w)
    rng = np.random.default_rng(1)

    def noisy(x):
        axes = tuple(range(1, x.ndim))
        sigma = np.sqrt(np.mean(np.abs(x) ** 2, axis=axes, keepdims=True)) * 10 ** (-args.snr / 20)
        return x + sigma * (rng.normal(size=x.shape) + 1j * rng.normal(size=x.shape)) / 2**0.5

    def band_db(f):
        e = vp.band_power(w, np.sum(np.abs(f - f_bl) ** 2, axis=1), partial="keep")
        t = vp.band_power(w, np.sum(np.abs(f_bl) ** 2, axis=1), partial="keep")
        return 10 * np.log10(e.values / t.values)

    grid = np.geomspace(1e-4, 1.0, 25)
    errors: dict = {rule: [] for rule in RULES}
    best, conds = [], []
    for _ in range(args.draws):
        frf = vp.FRF(w, noisy(H), ind, interface)
        ops = vp.Spectrum(w, noisy(u), ind)
        for reg, rule, per in RULES:
            res = vp.blocked_forces(frf, ops, reg, rule, choose_per=per)
            errors[(reg, rule, per)].append(band_db(res.values))
            if reg is None:
                conds.append(res.condition)
        best.append(np.min([band_db(vp.blocked_forces(frf, ops, "tikhonov", p).values)
                            for p in grid], axis=0))
    bands = vp.band_power(w, np.ones(w.size), partial="keep")
    f = vp.rad_to_hz(w)
    cond = np.max(conds, axis=0)
    band_cond = np.array([cond[(f >= lo) & (f <= hi)].max()
                          for lo, hi in zip(bands.lower_hz, bands.upper_hz, strict=True)])
    ill = band_cond > 10
    best = np.array(best)
    plain = np.array(errors[(None, None, "frequency")])
    print(f"{args.draws} draws, {args.snr:g} dB SNR on FRFs and responses, {len(bands.labels)} "
          f"third-octave bands ({int(ill.sum())} with condition number > 10; overall "
          f"{cond.min():.3g}..{cond.max():.3g})\n")
    print("| regularisation / rule | chosen per | mean band error, dB | within 1 dB of best "
          "lambda | worse than plain where cond > 10 |")
    print("|---|---|---|---|---|")
    for (reg, rule, per), e in errors.items():
        e = np.array(e)
        worse = np.mean((e > plain + 0.1)[:, ill]) if ill.any() else float("nan")
        print(f"| {reg or 'none'} / {rule or '-'} | {per} | {e.mean():.1f} | "
              f"{np.mean(e <= best + 1):.0%} | {worse:.0%} |")
    print(f"| best Tikhonov lambda in hindsight | third-octave | {best.mean():.1f} | 100% | 0% |")


if __name__ == "__main__":
    main()
