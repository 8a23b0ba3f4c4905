"""A source characterised in situ on one receiver, predicted on another: band power error.

A source plate (0.6 x 0.4 m, 8 mm steel) driven at two internal points the inverse never
sees stands on four mounts (springs, loss factor 0.1) on a receiver plate (2 x 1.5 m,
12 mm); vibropower's own assembly solve gives the responses at 8 indicators on that
receiver (2x the 4 interface forces) and the FRFs from the mount tops to them.  The
blocked forces found from them, with the source's free mobility, make a ``vp.Source``; on
a second receiver (a 1.4 x 1.1 m, 10 mm plate on its own four mounts) it gives the power
into that plate, against the full model's (driven at the internal points).  Complex
Gaussian noise at ``--snr`` dB (per frequency, relative to the rms) goes on the FRFs and
on the responses, ``--draws`` times (seeded).

Two layouts (``--layout``):

- ``spread``: 1e7 N/m mounts, receiver loss factor 0.03, the 8 indicators spread over the
  receiver 0.1-0.5 m from the mounts, 20-500 Hz.  No band has a condition number below 10.
- ``close`` (ISO 20270's advice: indicators close to each contact): 1e8 N/m mounts, a
  damped receiver (loss factor 0.1), two indicators beside each mount (2 cm to its side
  and 5 cm diagonally off), 20-2000 Hz.  About half the bands are well conditioned.

The quantity of interest is the third-octave band power into the second receiver: per
band the error is ``10 log10(P_predicted / P_true)``.  The summary gives per rule: the
mean and mean absolute error; the share of band-draws within 1 dB of the truth where the
noiseless indicator FRF matrix has condition number below 10 at every frequency of the
band (a band's condition number is its largest); the share of band-draws where the
rule's ``|error|`` is more than 1 dB (and 0.1 dB) above plain least squares', where the
condition number is 10 or more; and the share of band-draws within 1 dB of the best
parameter in hindsight: ``|error| <= |error of the best| + 1 dB``, the best being the
parameter, one per band and draw, that puts the band power nearest the truth (Tikhonov:
one relative ``lambda`` of 25 log-spaced from 1e-4 to 1 and 0, which is least squares;
TSVD: one count of singular values kept).  Then the band-by-band table of the mean
``|error|`` with the condition number beside it and the blocked forces' efficiency on
the second receiver (:func:`efficiency`).  The last columns: the same with the power
less what the forces' own estimated error adds on average (:func:`noise_power` of
``BlockedForces.covariance()``, clipped at zero per frequency).  Last, for least squares
and the default rule with the noise variances known (as a coherence gives the FRFs'):
the forces compensated for the FRF noise's attenuation (``blocked_forces(...,
frf_noise=...)``) or not, the power less the noise's from the known variances or not,
with the mean, spread and worst error of the well-conditioned band whose forces drive
the second receiver least, and the same band by band where well conditioned (mean and
worst draw).  ``--expect DRAWS`` adds, at that band's lines, the means over many
draws (stacked along the frequency axis, fast) of what the noise adds to the band
power and what the correction subtracts, its response and FRF terms apart
(:func:`expectation`): a few draws' mean error there is mostly their scatter.
``--df 1`` puts the lines 1 Hz apart, as an analyser gives them (1981 over 20-2000 Hz),
instead of ``--nf`` log-spaced ones.  A script, not
a test: it asserts nothing (``tests/test_source_assembly.py`` asserts on shorter runs
of it).

    python benchmarks/bench_source_transfer.py [--layout close] [--draws 5] [--snr 20] [--nf 400]
        [--df 1] [--seed 1] [--expect 4000]
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

import vibropower as vp

FEET = [(0.1, 0.1), (0.5, 0.1), (0.1, 0.3), (0.5, 0.3)]
#: Where the mounts stand on the first receiver.
TOPS = [(0.7, 0.5), (1.1, 0.5), (0.7, 0.7), (1.1, 0.7)]
LAYOUTS = {
    "spread": dict(stiffness=1e7, receiver_loss=0.03, f=(20.0, 500.0),
                   indicators=[(0.62, 0.45), (1.2, 0.42), (0.8, 0.8), (1.0, 0.3),
                               (0.55, 0.75), (1.3, 0.66), (0.9, 0.6), (0.75, 0.35)]),
    "close": dict(stiffness=1e8, receiver_loss=0.1, f=(20.0, 2000.0),
                  indicators=[*((x + 0.02, y) for x, y in TOPS),
                              *((x + 0.05, y + 0.05) for x, y in TOPS)]),
}
RULES = [(None, None, "frequency")] + [
    (reg, rule, per) for per in ("frequency", "third-octave") for reg in ("tikhonov", "tsvd")
    for rule in ("gcv-lcurve", "gcv", "rgcv", "lcurve", "kfold", "risk", "discrepancy")]
#: The rules also run with the FRF noise variance known (``--known``): least squares and
#: the default.
KNOWN_RULES = [(None, None, "frequency"), ("tikhonov", "gcv-lcurve", "frequency")]
#: Relative Tikhonov lambdas of the best in hindsight; 0 is least squares.
GRID = np.concatenate([[0.0], np.geomspace(1e-4, 1.0, 25)])


def grid(layout: str, nf: int, df: float | None = None) -> np.ndarray:
    """The layout's sweep, rad/s: ``nf`` log-spaced lines, or with ``df`` lines ``df`` Hz
    apart (an FFT analyser's, e.g. 1 Hz: 1981 lines over 20-2000 Hz)."""
    lo, hi = LAYOUTS[layout]["f"]
    if df is not None:
        return vp.hz_to_rad(np.arange(lo, hi + 0.5 * df, df))
    return vp.hz_to_rad(np.geomspace(lo, hi, nf))


def parts(layout: str):
    """The source plate, the mounts and the two receivers of ``layout``."""
    spec = LAYOUTS[layout]
    src = vp.Plate(0.6, 0.4, 0.008, 2.1e11, 7850.0, 0.3, 0.02,
                   inputs=[(0.23, 0.17), (0.41, 0.26)], outputs=FEET, name="src")
    mounts = [vp.Spring(spec["stiffness"], 0.1, ports=2, name=f"mount{k}") for k in range(4)]
    recv = vp.Plate(2.0, 1.5, 0.012, 2.1e11, 7850.0, 0.3, spec["receiver_loss"],
                    inputs=[*TOPS, *spec["indicators"]], name="recv")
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


def system(w, layout: str = "spread"):
    """Noiseless data: ``H``, ``u``, the free mobility, the transfer to the second
    receiver, the true power into it, the direct blocked forces and the labels."""
    src, mounts, recv, recv2 = parts(layout)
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
    Y = s.mobility()
    f_bl = np.linalg.solve(Y[:, 2:, 2:], Y[:, 2:, :2] @ F[:, :, None])[..., 0]
    Ys = vp.Substructure.from_mobility(w, Y[:, 2:, 2:], 4, name="src", dofs=interface)
    truth = installed(w, src, interface, mounts, recv2, drive).solve().power_into("recv2")
    # the second receiver's forces and velocities for a unit force at each interface DOF
    # of the source's free mobility: the power of any blocked forces, by superposition
    A, B = [], []
    for c in interface:
        res = installed(w, Ys, interface, mounts, recv2, [(f"src.{c}", 1.0)]).solve()
        sl = res.part_slice("recv2")
        A.append(res.forces[:, sl])
        B.append(res.velocities[:, sl])
    return dict(w=w, H=H, u=u, Ys=Ys, A=np.stack(A, axis=2), B=np.stack(B, axis=2),
                truth=truth, f_bl=f_bl, interface=interface, ind=ind, mounts=mounts,
                recv2=recv2, src=src, drive=drive)


def efficiency(sys_) -> np.ndarray:
    """Per band, how well the true blocked forces drive the second receiver: the band
    power over what forces of the same size would put in on average over their
    directions, ``sum f^H Q f / sum |f|^2 mean(eig Q)`` (``P = f^H Q f``).  Small where
    the forces' pattern is one the receiver hardly takes: any error of the forces then
    adds relatively much power.  A diagnosis from the truth; no estimator sees it."""
    A, B, f, w = sys_["A"], sys_["B"], sys_["f_bl"], sys_["w"]
    Q = 0.25 * (A.conj().transpose(0, 2, 1) @ B + B.conj().transpose(0, 2, 1) @ A)
    p = np.real(np.einsum("fi,fij,fj->f", f.conj(), Q, f))
    generic = np.sum(np.abs(f) ** 2, axis=1) * np.mean(np.linalg.eigvalsh(Q), axis=1)
    return (vp.band_power(w, p, partial="keep").values
            / vp.band_power(w, generic, partial="keep").values)


def power(sys_, f):
    """Power into the second receiver, W ``(nf,)``, of blocked forces ``f`` ``(nf, 4)``."""
    Fr = np.einsum("fdj,fj->fd", sys_["A"], f)
    Vr = np.einsum("fdj,fj->fd", sys_["B"], f)
    return 0.5 * np.sum(np.real(np.conj(Fr) * Vr), axis=1)


def noise_power(sys_, C):
    """What forces with error covariance ``C`` ``(nf, 4, 4)`` add on average to
    :func:`power`, W ``(nf,)``: ``E[1/2 Re (A df)^H (B df)] = 1/2 Re tr(B C A^H)``, the
    same linear map as the forces' (``vp.sources.noise_power`` on the receiver's mobility
    gives it per contact)."""
    return 0.5 * np.real(np.einsum("fdj,fjk,fdk->f", sys_["B"], C, sys_["A"].conj()))


def band_lines(sys_, label: str) -> dict:
    """``sys_`` at the lines of the third-octave band ``label`` (e.g. "630") only: the
    same forces, FRFs, responses, truth and transfer to the second receiver there."""
    w = sys_["w"]
    bands = vp.band_power(w, sys_["truth"], partial="keep")
    i, f = bands.labels.index(label), vp.rad_to_hz(w)
    at = (f >= bands.lower_hz[i]) & (f <= bands.upper_hz[i])
    out = {k: v[at] for k, v in sys_.items() if isinstance(v, np.ndarray) and v.shape[:1]
           == w.shape}
    return {**sys_, **out}


def expectation(sys_, label: str, draws: int, snr=20.0, seed=1, chunk=500) -> dict:
    """The mean over ``draws`` seeded draws, at the lines of band ``label``, of what the
    noise adds to the band power and of what the correction from the known variances
    subtracts, term by term: least squares plain and compensated for the FRF noise's
    attenuation (``frf_noise``).  The draws are stacked along the frequency axis (each
    draw's lines on their own stretch of a placeholder grid), ``chunk`` draws an inverse.
    Per variant, relative to the true band power ``P``: ``added`` ``E[P_hat] - P``,
    ``N_response`` and ``N_frf`` (the noise power of ``covariance(response_noise)`` and
    the rest of ``covariance(response_noise, frf_noise)``'s), ``bias`` ``E[P_hat - N] -
    P`` with its standard error ``se``; per draw the band errors in dB, ``plain_db`` and
    ``corrected_db`` (the corrected band power clipped at zero per line, as the run's)."""
    s = band_lines(sys_, label)
    L = s["w"].size
    P = float(np.sum(s["truth"]))
    vh = np.mean(np.abs(s["H"]) ** 2, axis=(1, 2)) * 10 ** (-snr / 10)
    vu = np.mean(np.abs(s["u"]) ** 2, axis=1) * 10 ** (-snr / 10)
    rng = np.random.default_rng(seed)
    acc: dict = {}
    for start in range(0, draws, chunk):
        d = min(chunk, draws - start)
        omega = np.arange(1.0, d * L + 1.0)
        tile = {k: np.tile(s[k], (d, 1, 1)) for k in ("A", "B")}
        H, u = np.tile(s["H"], (d, 1, 1)), np.tile(s["u"], (d, 1))
        vh_d, vu_d = np.tile(vh, d), np.tile(vu, d)
        H = H + np.sqrt(vh_d / 2)[:, None, None] * (rng.normal(size=H.shape)
                                                    + 1j * rng.normal(size=H.shape))
        u = u + np.sqrt(vu_d / 2)[:, None] * (rng.normal(size=u.shape)
                                              + 1j * rng.normal(size=u.shape))
        frf = vp.FRF(omega, H, s["ind"], s["interface"])
        ops = vp.Spectrum(omega, u, s["ind"])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", vp.NumericalWarning)
            for comp in (False, True):
                r = vp.blocked_forces(frf, ops, None, frf_noise=vh_d if comp else None)
                p = power(tile, r.values).reshape(d, L)
                n_all = noise_power(tile, r.covariance(vu_d, vh_d)).reshape(d, L)
                n_u = noise_power(tile, r.covariance(vu_d)).reshape(d, L)
                for key, x in (("P_hat", p.sum(axis=1)), ("N_response", n_u.sum(axis=1)),
                               ("N", n_all.sum(axis=1)),
                               ("clipped", np.maximum(p - n_all, 0.0).sum(axis=1))):
                    acc.setdefault((comp, key), []).append(x / P)
    out = {}
    for comp in (False, True):
        a = {k: np.concatenate(acc[(comp, k)]) for k in ("P_hat", "N_response", "N", "clipped")}
        est = a["P_hat"] - a["N"]
        out[comp] = dict(added=a["P_hat"].mean() - 1, N_response=a["N_response"].mean(),
                         N_frf=(a["N"] - a["N_response"]).mean(), N=a["N"].mean(),
                         bias=est.mean() - 1, se=est.std() / np.sqrt(draws),
                         added_se=a["P_hat"].std() / np.sqrt(draws),
                         plain_db=10 * np.log10(a["P_hat"]),
                         corrected_db=10 * np.log10(a["clipped"]))
    return out


def run(sys_, draws, snr=20.0, seed=1, rules=RULES, correct=False, known=False):
    """Per rule the band errors ``(draws, nb)``, dB (signed); the best parameter's in
    hindsight per regularisation; the band condition numbers (largest, smallest) and the
    band labels.  With ``correct``, a sixth item: per rule the band errors of the power
    less :func:`noise_power` of the forces' own error covariance estimate
    (``BlockedForces.covariance()``, from the residual), clipped at zero per frequency
    where the noise explains all of it (as ``installed_power(..., correct_noise=True)``
    does).  With ``known``, a last item: for the rules of :data:`KNOWN_RULES` among
    ``rules``, the noise variances known (as a coherence gives the FRFs'), band errors
    under ``(key, compensated, corrected)``: the inverse compensated for the FRF noise's
    attenuation (``blocked_forces(..., frf_noise=...)``) or not, the power less
    :func:`noise_power` of ``covariance(response_noise, frf_noise)`` or not."""
    w = sys_["w"]
    rng = np.random.default_rng(seed)

    def noisy(x):  # the noisy data and the noise's variance per entry, (nf,)
        axes = tuple(range(1, x.ndim))
        sigma = np.sqrt(np.mean(np.abs(x) ** 2, axis=axes, keepdims=True)) * 10 ** (-snr / 20)
        return (x + sigma * (rng.normal(size=x.shape) + 1j * rng.normal(size=x.shape)) / 2**0.5,
                sigma.reshape(-1) ** 2)

    true_band = vp.band_power(w, sys_["truth"], partial="keep")

    def band_db(f):
        return 10 * np.log10(vp.band_power(w, power(sys_, f), partial="keep").values
                             / true_band.values)

    def nearest(cand):  # (G, nb) -> (nb,): per band the candidate nearest the truth
        return cand[np.argmin(np.abs(cand), axis=0), np.arange(cand.shape[1])]

    def band_db_corrected(res, C=None):
        C = res.covariance() if C is None else C
        p = power(sys_, res.values) - noise_power(sys_, C)
        return 10 * np.log10(vp.band_power(w, np.maximum(p, 0.0), partial="keep").values
                             / true_band.values)

    errors: dict = {rule: [] for rule in rules}
    corrected: dict = {rule: [] for rule in rules}
    best: dict = {"tikhonov": [], "tsvd": []}
    given: dict = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", vp.NumericalWarning)
        for _ in range(draws):
            H, var_h = noisy(sys_["H"])
            u, var_u = noisy(sys_["u"])
            frf = vp.FRF(w, H, sys_["ind"], sys_["interface"])
            ops = vp.Spectrum(w, u, sys_["ind"])
            for reg, rule, per in rules:
                res = vp.blocked_forces(frf, ops, reg, rule, choose_per=per)
                errors[(reg, rule, per)].append(band_db(res.values))
                if correct:
                    corrected[(reg, rule, per)].append(band_db_corrected(res))
                if not (known and (reg, rule, per) in KNOWN_RULES):
                    continue
                for comp in (False, True):
                    r = vp.blocked_forces(frf, ops, reg, rule, choose_per=per,
                                          frf_noise=var_h if comp else None)
                    C = r.covariance(response_noise=var_u, frf_noise=var_h)
                    given.setdefault(((reg, rule, per), comp, False), []).append(
                        band_db(r.values))
                    given.setdefault(((reg, rule, per), comp, True), []).append(
                        band_db_corrected(r, C))
            best["tikhonov"].append(nearest(np.array([band_db(vp.blocked_forces(
                frf, ops, *(("tikhonov", p) if p > 0 else (None, None))).values)
                for p in GRID])))
            best["tsvd"].append(nearest(np.array([band_db(vp.blocked_forces(
                frf, ops, "tsvd", r).values) for r in range(1, 5)])))
        clean = vp.blocked_forces(vp.FRF(w, sys_["H"], sys_["ind"], sys_["interface"]),
                                  vp.Spectrum(w, sys_["u"], sys_["ind"]), None)
    f = vp.rad_to_hz(w)
    within = [(f >= lo) & (f <= hi) for lo, hi in zip(true_band.lower_hz, true_band.upper_hz,
                                                          strict=True)]
    cond = np.array([clean.condition[b].max() for b in within])
    cond_min = np.array([clean.condition[b].min() for b in within])
    out = ({k: np.array(v) for k, v in errors.items()}, {k: np.array(v) for k, v in best.items()},
           cond, cond_min, true_band.labels)
    if correct:
        out = (*out, {k: np.array(v) for k, v in corrected.items()})
    return (*out, {k: np.array(v) for k, v in given.items()}) if known else out


def scores(errors, best, cond):
    """Per rule: ``(within 1 dB of the truth where cond < 10, worse than least squares by
    more than 1 dB where cond >= 10, worse by more than 0.1 dB there, within 1 dB of the
    best in hindsight)``, shares of band-draws (NaN where no band qualifies), and the
    number of bands with cond >= 10 whose mean ``|error|`` over the draws is more than
    1 dB above least squares'."""
    good, ill = cond < 10, cond >= 10
    plain = np.abs(errors[(None, None, "frequency")])
    out = {}
    for key, e in errors.items():
        a = np.abs(e)
        ref = np.abs(best[key[0] or "tikhonov"])
        out[key] = (np.mean(a[:, good] <= 1) if good.any() else np.nan,
                    np.mean((a > plain + 1)[:, ill]) if ill.any() else np.nan,
                    np.mean((a > plain + 0.1)[:, ill]) if ill.any() else np.nan,
                    np.mean(a <= ref + 1),
                    int(np.sum((a.mean(axis=0) > plain.mean(axis=0) + 1)[ill])))
    return out


def name(key) -> str:
    reg, rule, per = key
    return f"{reg or 'none'} / {rule or '-'}" + (" / band" if per == "third-octave" else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", choices=sorted(LAYOUTS), default="close")
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--snr", type=float, default=20.0)
    ap.add_argument("--nf", type=int, default=400, help="log-spaced lines")
    ap.add_argument("--df", type=float, default=None,
                    help="instead, lines this many Hz apart (1: an FFT analyser's 1 Hz)")
    ap.add_argument("--seed", type=int, default=1, help="random seed of the noise")
    ap.add_argument("--expect", type=int, default=0, metavar="DRAWS",
                    help="also the noise's and the correction's means over this many draws "
                         "at the lines of the well-conditioned band of least efficiency")
    args = ap.parse_args()
    w = grid(args.layout, args.nf, args.df)
    sys_ = system(w, args.layout)
    errors, best, cond, cond_min, labels, corrected, given = run(
        sys_, args.draws, args.snr, seed=args.seed, correct=True, known=True)
    good = cond < 10
    lines = f"{w.size} lines {args.df:g} Hz apart" if args.df else f"{w.size} log-spaced lines"
    print(f"layout {args.layout!r}: {args.draws} draws, {args.snr:g} dB SNR on FRFs and "
          f"responses, {lines}, {len(labels)} third-octave bands ({int(good.sum())} "
          f"with condition number < 10; {cond.min():.3g}..{cond.max():.3g})\n")
    print("| regularisation / rule | mean error, dB | mean abs error, dB "
          "| within 1 dB of truth, cond < 10 | worse than plain by > 1 dB (> 0.1 dB), cond >= 10 "
          "| bands worse than plain by > 1 dB on the mean | within 1 dB of the best in hindsight "
          "| noise-corrected: mean error, dB | within 1 dB, cond < 10 | worse than plain by > 1 dB,"
          " cond >= 10 |")
    print("|---|---|---|---|---|---|---|---|---|---|")

    def pct(x):
        return "no such band" if np.isnan(x) else f"{x:.0%}"

    plain = np.abs(errors[(None, None, "frequency")])  # uncorrected least squares
    for key, (ok, worse, worse01, near, mean_worse) in scores(errors, best, cond).items():
        e, c = errors[key], corrected[key]
        ok_c = np.mean(np.abs(c[:, good]) <= 1) if good.any() else np.nan
        worse_c = np.mean((np.abs(c) > plain + 1)[:, ~good]) if (~good).any() else np.nan
        print(f"| {name(key)} | {e.mean():+.2f} | {np.abs(e).mean():.2f} | {pct(ok)} | "
              f"{pct(worse)} ({pct(worse01)}) | {mean_worse} of {int((~good).sum())} | "
              f"{pct(near)} | {c.mean():+.2f} | {pct(ok_c)} | {pct(worse_c)} |")
    for reg, e in best.items():
        print(f"| best {reg} parameter in hindsight | {e.mean():+.2f} | {np.abs(e).mean():.2f} "
              f"| {pct(np.mean(np.abs(e[:, good]) <= 1) if good.any() else np.nan)} | - | - "
              "| - | - | - | - |")
    print()
    keys = list(errors)
    eff = efficiency(sys_)
    print("| band, Hz | cond, min..max | efficiency | " + " | ".join(name(k) for k in keys)
          + " | best tikhonov | best tsvd | none / - noise-corrected |")
    print("|---|---:|---:|" + "---:|" * (len(keys) + 3))
    plain_c = corrected[(None, None, "frequency")]
    for i, lab in enumerate(labels):
        cells = " | ".join(f"{np.mean(np.abs(errors[k][:, i])):.2f}" for k in keys)
        print(f"| {lab} | {cond_min[i]:.3g}..{cond[i]:.3g} | {eff[i]:.3f} | {cells} | "
              f"{np.mean(np.abs(best['tikhonov'][:, i])):.2f} | "
              f"{np.mean(np.abs(best['tsvd'][:, i])):.2f} | {np.mean(np.abs(plain_c[:, i])):.2f} |")
    # the noise variances known (a coherence gives the FRFs'): compensated or not for the
    # FRF noise's attenuation, the power less the noise's (from the known variances) or not
    quiet = int(np.argmin(np.where(good, eff, np.inf))) if good.any() else None
    spot = f"{labels[quiet]} Hz (cond < 10, efficiency {eff[quiet]:.3f})" if quiet is not None \
        else "no band with cond < 10"
    print(f"\nThe noise variances known; the last columns: the well-conditioned band whose "
          f"forces drive the second receiver least, {spot}\n")
    print("| rule | compensated (frf_noise) | noise-corrected (known) | mean error, dB "
          "| within 1 dB of truth, cond < 10 | worse than plain by > 1 dB, cond >= 10 "
          "| band: mean, dB | band: sd, dB | band: worst abs, dB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (key, comp, corr), e in given.items():
        ok = np.mean(np.abs(e[:, good]) <= 1) if good.any() else np.nan
        worse = np.mean((np.abs(e) > plain + 1)[:, ~good]) if (~good).any() else np.nan
        band = "- | - | -" if quiet is None else (
            f"{e[:, quiet].mean():+.2f} | {e[:, quiet].std():.2f} | "
            f"{np.abs(e[:, quiet]).max():.2f}")
        print(f"| {name(key)} | {'yes' if comp else 'no'} | {'yes' if corr else 'no'} | "
              f"{e.mean():+.2f} | {pct(ok)} | {pct(worse)} | {band} |")
    if not good.any():
        return
    # band by band where well conditioned: each variant's mean error and worst draw
    print("\nThe noise variances known, band by band where cond < 10: mean error / worst "
          "|error| over the draws, dB (* where a draw is more than 1 dB off)\n")
    variants = [(k, c, r) for k in KNOWN_RULES for c, r in
                ((False, False), (False, True), (True, True))]
    print("| band, Hz | cond, min..max | efficiency | " + " | ".join(
        f"{name(k)}: " + ("compensated, corrected" if c else "corrected" if r else "plain")
        for k, c, r in variants) + " |")
    print("|---|---:|---:|" + "---:|" * len(variants))
    for i in np.flatnonzero(good):
        cells = []
        for v in variants:
            e = given[v][:, i]
            worst = np.abs(e).max()
            cells.append(f"{e.mean():+.2f} / {worst:.2f}{'*' if worst > 1 else ''}")
        print(f"| {labels[i]} | {cond_min[i]:.3g}..{cond[i]:.3g} | {eff[i]:.3f} | "
              + " | ".join(cells) + " |")
    if args.expect and quiet is not None:
        ex = expectation(sys_, labels[quiet], args.expect, args.snr, args.seed)
        print(f"\nMeans over {args.expect} draws at the {labels[quiet]} Hz lines, least "
              "squares, the variances known, relative to the true band power P (standard "
              "error in brackets)\n")
        print("| compensated | E[P_hat] - P | N: response term | N: FRF term | E[P_hat - N] - P "
              "| plain: mean, sd, within 1 dB | corrected: mean, sd, within 1 dB |")
        print("|---|---:|---:|---:|---:|---|---|")
        for comp, x in ex.items():
            pl, co = x["plain_db"], x["corrected_db"]
            print(f"| {'yes' if comp else 'no'} | {x['added']:+.4f} ({x['added_se']:.4f}) | "
                  f"{x['N_response']:.4f} | {x['N_frf']:.4f} | {x['bias']:+.4f} ({x['se']:.4f}) "
                  f"| {pl.mean():+.2f}, {pl.std():.2f}, {np.mean(np.abs(pl) <= 1):.0%} | "
                  f"{co.mean():+.2f}, {co.std():.2f}, {np.mean(np.abs(co) <= 1):.0%} |")


if __name__ == "__main__":
    main()
