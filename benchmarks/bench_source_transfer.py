"""A source characterised in situ on one receiver, predicted on another: band power error.

A source plate (0.6 x 0.4 m, 8 mm steel) driven at two internal points the inverse never
sees stands on four mounts (springs, 1e7 N/m, loss factor 0.1) on a receiver plate
(2 x 1.5 m, 12 mm); vibropower's own assembly solve gives the responses at 8 indicators
on that receiver (2x the 4 interface forces) and the FRFs from the mount tops to them.
The blocked forces found from them, with the source's free mobility, make a
``vp.Source``; on a second receiver (a 1.4 x 1.1 m, 10 mm plate on its own four mounts)
it gives the power into that plate, against the full model's (driven at the internal
points).  Complex Gaussian noise at ``--snr`` dB (per frequency, relative to the rms)
goes on the FRFs and on the responses, ``--draws`` times (seeded).

Per third-octave band the error is ``10 log10(P_predicted / P_true)`` of the band power
into the second receiver.  The summary gives per rule (each choosing per frequency and
per third-octave band): the mean ``|error|``, the share of bands within 1 dB of the truth
where the noiseless indicator FRF matrix has condition number below 10, within 1 dB of
the best Tikhonov ``lambda`` in hindsight (one relative ``lambda`` per band and draw, 25 on
a log grid, the one nearest the truth), and worse than the plain least-squares inverse
(by more than 0.1 dB, and by more than 1 dB) where the condition number is 10 or more (a
band's condition number is its largest).  Then the band-by-band
table of the mean ``|error|``, with the condition number beside it.  A script, not a test:
it asserts nothing.

    python benchmarks/bench_source_transfer.py [--draws 5] [--snr 20] [--nf 300]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import vibropower as vp

FEET = [(0.1, 0.1), (0.5, 0.1), (0.1, 0.3), (0.5, 0.3)]
INDICATORS = [(0.62, 0.45), (1.2, 0.42), (0.8, 0.8), (1.0, 0.3), (0.55, 0.75), (1.3, 0.66),
              (0.9, 0.6), (0.75, 0.35)]
RULES = [(None, None, "frequency")] + [
    (reg, rule, per) for per in ("frequency", "third-octave") for reg in ("tikhonov", "tsvd")
    for rule in ("gcv", "rgcv", "lcurve", "kfold")]


def parts():
    """The source plate, the mounts and the two receivers."""
    src = vp.Plate(0.6, 0.4, 0.008, 2.1e11, 7850.0, 0.3, 0.02,
                   inputs=[(0.23, 0.17), (0.41, 0.26)], outputs=FEET, name="src")
    mounts = [vp.Spring(1e7, 0.1, ports=2, name=f"mount{k}") for k in range(4)]
    recv = vp.Plate(2.0, 1.5, 0.012, 2.1e11, 7850.0, 0.3, 0.03,
                    inputs=[(0.7, 0.5), (1.1, 0.5), (0.7, 0.7), (1.1, 0.7), *INDICATORS],
                    name="recv")
    recv2 = vp.Plate(1.4, 1.1, 0.010, 2.1e11, 7850.0, 0.3, 0.015,
                     inputs=[(0.3, 0.35), (0.7, 0.35), (0.3, 0.55), (0.7, 0.55)],
                     name="recv2")
    return src, mounts, recv, recv2


def installed(w, source, interface, mounts, receiver, loads=()):
    """``source`` (named "src") on the mounts on ``receiver``, with ``loads``."""
    asm = vp.Assembly(w)
    asm.add(source)
    for m in mounts:
        asm.add(m)
    asm.add(receiver)
    tops = receiver.substructure(w).dofs[:4]
    for k, m in enumerate(mounts):
        asm.join(f"src.{interface[k]}", f"{m.name}.in1")
        asm.join(f"{m.name}.out1", f"{receiver.name}.{tops[k]}")
    for ref, value in loads:
        asm.force(ref, value)
    return asm


def system(w):
    """Noiseless data: ``H``, ``u``, the free mobility, the transfer to the second
    receiver, the true power into it and the labels."""
    src, mounts, recv, recv2 = parts()
    s = src.substructure(w)
    drives, interface = s.dofs[:2], s.dofs[2:]
    ind = recv.substructure(w).dofs[4:]
    rng = np.random.default_rng(0)
    F = rng.normal(size=(w.size, 2)) + 1j * rng.normal(size=(w.size, 2))
    drive = [(f"src.{d}", F[:, k]) for k, d in enumerate(drives)]

    def at_indicators(loads):
        res = installed(w, src, interface, mounts, recv, loads).solve()
        return np.column_stack([res.velocity(f"recv.{d}") for d in ind])

    u = at_indicators(drive)
    H = np.stack([at_indicators([(f"src.{c}", 1.0)]) for c in interface], axis=2)
    Ys = vp.Substructure.from_mobility(w, s.mobility()[:, 2:, 2:], 4, name="src",
                                       dofs=interface)
    truth = installed(w, src, interface, mounts, recv2, drive).solve().power_into("recv2")
    # the second receiver's forces and velocities for a unit force at each interface DOF
    # of the source's free mobility: the power of any blocked forces, by superposition
    A, B = [], []
    for c in interface:
        res = installed(w, Ys, interface, mounts, recv2, [(f"src.{c}", 1.0)]).solve()
        sl = res.part_slice("recv2")
        A.append(res.forces[:, sl])
        B.append(res.velocities[:, sl])
    return dict(H=H, u=u, Ys=Ys, A=np.stack(A, axis=2), B=np.stack(B, axis=2), truth=truth,
                interface=interface, ind=ind)


def power(sys_, f):
    """Power into the second receiver, W ``(nf,)``, of blocked forces ``f`` ``(nf, 4)``."""
    Fr = np.einsum("fdj,fj->fd", sys_["A"], f)
    Vr = np.einsum("fdj,fj->fd", sys_["B"], f)
    return 0.5 * np.sum(np.real(np.conj(Fr) * Vr), axis=1)


def run(w, draws, snr, seed=1):
    """Band errors, dB, per rule ``(draws, nb)``, the best ``lambda``'s, the band
    condition numbers and the band labels."""
    warnings.simplefilter("ignore", vp.NumericalWarning)
    sys_ = system(w)
    rng = np.random.default_rng(seed)

    def noisy(x):
        axes = tuple(range(1, x.ndim))
        sigma = np.sqrt(np.mean(np.abs(x) ** 2, axis=axes, keepdims=True)) * 10 ** (-snr / 20)
        return x + sigma * (rng.normal(size=x.shape) + 1j * rng.normal(size=x.shape)) / 2**0.5

    true_band = vp.band_power(w, sys_["truth"], partial="keep")

    def band_db(f):
        return 10 * np.log10(vp.band_power(w, power(sys_, f), partial="keep").values
                             / true_band.values)

    grid = np.geomspace(1e-4, 1.0, 25)
    errors: dict = {rule: [] for rule in RULES}
    best = []
    for _ in range(draws):
        frf = vp.FRF(w, noisy(sys_["H"]), sys_["ind"], sys_["interface"])
        ops = vp.Spectrum(w, noisy(sys_["u"]), sys_["ind"])
        for reg, rule, per in RULES:
            res = vp.blocked_forces(frf, ops, reg, rule, choose_per=per)
            errors[(reg, rule, per)].append(band_db(res.values))
        cand = np.array([band_db(vp.blocked_forces(frf, ops, "tikhonov", p).values)
                         for p in grid])
        best.append(cand[np.argmin(np.abs(cand), axis=0), np.arange(cand.shape[1])])
    clean = vp.blocked_forces(vp.FRF(w, sys_["H"], sys_["ind"], sys_["interface"]),
                              vp.Spectrum(w, sys_["u"], sys_["ind"]), None)
    f = vp.rad_to_hz(w)
    band_cond = np.array([clean.condition[(f >= lo) & (f <= hi)].max()
                          for lo, hi in zip(true_band.lower_hz, true_band.upper_hz, strict=True)])
    band_min = np.array([clean.condition[(f >= lo) & (f <= hi)].min()
                         for lo, hi in zip(true_band.lower_hz, true_band.upper_hz, strict=True)])
    return ({k: np.array(v) for k, v in errors.items()}, np.array(best), band_cond, band_min,
            true_band.labels)


def name(key) -> str:
    reg, rule, per = key
    return f"{reg or 'none'} / {rule or '-'}" + (" / band" if per == "third-octave" else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--snr", type=float, default=20.0)
    ap.add_argument("--nf", type=int, default=300)
    args = ap.parse_args()
    w = vp.hz_to_rad(np.geomspace(20.0, 500.0, args.nf))
    errors, best, cond, cond_min, labels = run(w, args.draws, args.snr)
    good, ill = cond < 10, cond >= 10
    plain = np.abs(errors[(None, None, "frequency")])
    print(f"{args.draws} draws, {args.snr:g} dB SNR on FRFs and responses, {len(labels)} "
          f"third-octave bands ({int(good.sum())} with condition number < 10; "
          f"{cond.min():.3g}..{cond.max():.3g})\n")
    print("| regularisation / rule | mean error, dB | mean abs error, dB | within 1 dB of truth "
          "| within 1 dB of truth, cond < 10 | within 1 dB of best lambda "
          "| worse than plain (> 0.1 dB / > 1 dB), cond >= 10 |")
    print("|---|---|---|---|---|---|---|")

    def row(label, signed):
        a = np.abs(signed)
        ok = f"{np.mean(a[:, good] <= 1):.0%}" if good.any() else "no such band"
        worse = (f"{np.mean((a > plain + 0.1)[:, ill]):.0%} / "
                 f"{np.mean((a > plain + 1)[:, ill]):.0%}" if ill.any() else "-")
        print(f"| {label} | {signed.mean():+.2f} | {a.mean():.2f} | {np.mean(a <= 1):.0%} | {ok} | "
              f"{np.mean(a <= np.abs(best) + 1):.0%} | {worse} |")

    for key, e in errors.items():
        row(name(key), e)
    row("best Tikhonov lambda in hindsight", best)
    print()
    keys = list(errors)
    print("| band, Hz | cond, min..max | " + " | ".join(name(k) for k in keys) + " | best |")
    print("|---|---:|" + "---:|" * (len(keys) + 1))
    for i, lab in enumerate(labels):
        cells = " | ".join(f"{np.mean(np.abs(errors[k][:, i])):.2f}" for k in keys)
        print(f"| {lab} | {cond_min[i]:.3g}..{cond[i]:.3g} | {cells} | "
              f"{np.mean(np.abs(best[:, i])):.2f} |")


if __name__ == "__main__":
    main()
