"""Fuzz the command line with mutated model files and the Python API with random calls.

Not a benchmark and not run by CI (``tests/test_fuzz.py`` runs a small version); the
closing numbers of issue 10 come from::

    python benchmarks/fuzz.py --models 10000 --api 1000

For each mutated model file, ``vibropower run`` must exit 0 or 2 (never 1, never a
traceback), write only finite numbers, and leave no file but its results; for each random
API call the outcome must be a result or a :class:`vibropower.VibropowerError`.  The
counts are printed as a markdown table (tried / exit 0 / of which warned / clean error /
internal error).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import random
import re
import shutil
import sys
import tempfile
import time
import warnings
from collections import Counter
from pathlib import Path

import numpy as np

import vibropower as vp
from vibropower.app.cli import main

SWEEP = "[sweep]\nomega_min = 2.0\nomega_max = 200.0\npoints = 7\n"

#: Valid model files the mutations start from: every substructure type, all four cases.
BASES = [
    SWEEP + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    '[[substructure]]\ntype = "spring"\nstiffness = 1e4\nloss_factor = 0.1\nports = 1\n'
    "[boundary]\nforce_in = 1.0\nvelocity_out = []\n",
    SWEEP + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    '[[substructure]]\ntype = "isolators"\nstiffness = 1e4\nloss_factor = 0.1\n'
    '[[substructure]]\ntype = "beam"\nbc = "free-free"\nlength = 2.0\nmass = 5.0\n'
    "omega1 = 50.0\nn_modes = 4\ninputs = [0.5]\noutputs = [1.5]\n"
    '[boundary]\nforce_in = [1.0]\nvelocity_out = ["0"]\n',
    'title = "pump"\n' + SWEEP + '[[substructure]]\ntype = "rigid_body"\nmass = 10.0\n'
    "inertia = [1.0, 1.5, 2.0]\n"
    'inputs = [{position = [0.0, 0.0, 0.0], direction = "z"}]\n'
    'outputs = [{position = [-0.5, 0.0, 0.0], direction = "z"}, '
    '{position = [0.5, 0.0, 0.0], direction = "z"}]\n'
    '[[substructure]]\ntype = "isolators"\nstiffness = [1e5, 2e5]\nloss_factor = 0.2\n'
    "mass = 0.5\n"
    "[boundary]\nforce_in = [2.0]\nvelocity_out = [0.0, 0.0]\n",
    SWEEP + '[solve]\nmethod = "eim"\n[[substructure]]\ntype = "modal"\n'
    "shapes = [[1.0, 0.5], [0.8, -1.0]]\nnatural_frequencies = [30.0, 90.0]\n"
    "modal_masses = [1.0, 2.0]\nn_in = 1\nloss_factor = 0.05\n"
    '[[substructure]]\ntype = "damper"\ndamping = 5.0\nports = 1\n'
    '[boundary]\nvelocity_in = "0.01-0.02j"\nforce_out = []\n',
    "[sweep]\nhz_min = 1.0\nhz_max = 50.0\npoints = 6\nspacing = \"linear\"\n"
    '[[substructure]]\ntype = "group"\nname = "two"\n'
    '[[substructure.part]]\ntype = "mass"\nmass = 1.0\nports = 2\n'
    '[[substructure.part]]\ntype = "mass"\nmass = 3.0\nports = 2\n'
    '[[substructure]]\ntype = "isolators"\nstiffness = 2e3\nloss_factor = 0.1\ncount = 2\n'
    '[[substructure]]\ntype = "beam"\nbc = "clamped-clamped"\nlength = 3.0\n'
    "youngs_modulus = 2e11\ndensity = 7800.0\narea = 0.01\nsecond_moment = 1e-5\n"
    "n_modes = 5\ninputs = [1.0, {x = 2.0, kind = \"w\"}]\n"
    "[boundary]\nforce_in = [1.0, 0.5]\nvelocity_out = []\n",
    '[[substructure]]\ntype = "mobility"\nfile = "data.npz"\nn_in = 1\n'
    '[[substructure]]\ntype = "spring"\nstiffness = 1e3\nloss_factor = 0.3\nports = 1\n'
    "[boundary]\nforce_in = 1.0\nforce_out = 0\n",
]

#: Values a mutation may put in place of another.
VALUES = [
    "0", "-1", "1", "2", "0.5", "1e308", "-1e308", "1e-308", "1e400", "nan", "inf", "-inf",
    "true", "false", '"x"', '""', '"$x^$"', "[]", "[1, 2]", "[[1, 2], [3]]", "{}", "{a = 1}",
    "1000000", "3000", '"1+2j"', '"j"', "[nan]", "[1e308]", "[0.0, 0.0]", '"free-free"',
    '"mass"', '"data.npz"', '"nope.npz"', '"pipe"', "9999999999", "-0.0", "1e-200",
    "[" * 50 + "]" * 50, '"\\u0000"', "1979-05-27",
]
TOKENS = ["=", "[", "]", "{", "}", ",", '"', "\n", "[[substructure]]", "[boundary]", "[sweep]",
          "type", "mass", "ports", "count", "\ufeff", "#", "'''", "x = 1\n"]


def mutate(text: str, rng: random.Random) -> str:
    """One to three random edits: values replaced, lines dropped, doubled, swapped, cut."""
    for _ in range(rng.choice([1, 1, 1, 2, 3])):
        lines = text.split("\n")
        op = rng.random()
        i = rng.randrange(len(lines))
        nums = list(re.finditer(r"(?<![\w.])-?\d+\.?\d*(e-?\d+)?", lines[i]))
        if rng.random() < 0.4 and nums:
            # a value stays a number but moves by up to 300 decades (or changes sign)
            m = rng.choice(nums)
            v = float(m.group(0)) * 10.0 ** rng.randint(-300, 300) * rng.choice([1, 1, 1, -1])
            lines[i] = lines[i][: m.start()] + repr(v) + lines[i][m.end():]
        elif op < 0.45 and "=" in lines[i]:
            key = lines[i].split("=", 1)[0]
            lines[i] = f"{key}= {rng.choice(VALUES)}"
        elif op < 0.55:
            del lines[i]
        elif op < 0.65:
            lines.insert(i, lines[i])
        elif op < 0.72:
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op < 0.85:
            pos = rng.randrange(len(lines[i]) + 1)
            lines[i] = lines[i][:pos] + rng.choice(TOKENS) + lines[i][pos:]
        elif op < 0.92:
            text = text[: rng.randrange(len(text) + 1)]
            continue
        else:
            lines.insert(i, f"{rng.choice(['extra', 'mass', 'title', 'n_in'])} = "
                            f"{rng.choice(VALUES)}")
        text = "\n".join(lines)
    return text


def _write_data(d: Path) -> None:
    w = vp.log_sweep(2.0, 200.0, 7)
    y = 1 / (1j * w * 2.0)[:, None, None] * np.ones((7, 2, 2))
    np.savez(d / "data.npz", omega=w, matrix=y)


def _finite_outputs(out: Path) -> str | None:
    """None if every number written is finite, else what is not."""
    csv = out / "power.csv"
    if csv.exists():
        table = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
        if not np.all(np.isfinite(table)):
            return "power.csv holds a non-finite number"
    npz = out / "interfaces.npz"
    if npz.exists():
        with np.load(npz, allow_pickle=False) as z:
            for k in z.files:
                a = z[k]
                if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
                    return f"interfaces.npz: {k} holds a non-finite number"
    return None


#: Model files of the last fuzz_models run that took over 30 s (reported, not failures).
slow: list[str] = []


def fuzz_models(n: int, seed: int = 0, plots_every: int = 50) -> tuple[Counter, list[str]]:
    """Run ``vibropower run`` on ``n`` mutated model files; returns counts and failures."""
    import os

    rng = random.Random(seed)
    counts: Counter = Counter()
    failures: list[str] = []
    slow.clear()
    root = Path(tempfile.mkdtemp(prefix="vp-fuzz-"))
    try:
        for case in range(n):
            d = root / f"c{case}"
            d.mkdir()
            _write_data(d)
            os.mkfifo(d / "pipe")
            text = mutate(rng.choice(BASES), rng)
            (d / "m.toml").write_text(text)
            out = d / "out"
            argv = ["run", str(d / "m.toml"), "--out", str(out)]
            if case % plots_every:
                argv.append("--no-plot")
            err, std = io.StringIO(), io.StringIO()
            t0 = time.perf_counter()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
                try:
                    status = main(argv)
                except BaseException as exc:  # noqa: BLE001 - anything escaping main is a bug
                    status = f"raised {type(exc).__name__}: {exc}"
            dt = time.perf_counter() - t0
            e = err.getvalue()
            counts["tried"] += 1
            bad = None
            if status == 0:
                counts["exit 0"] += 1
                if "warning:" in e:
                    counts["exit 0 with a warning"] += 1
                bad = _finite_outputs(out)
            elif status == 2:
                counts["clean error (exit 2)"] += 1
                if len(e.strip().splitlines()) != 1:
                    bad = "exit 2 without exactly one error line"
            else:
                counts["internal error"] += 1
                bad = f"status {status}"
            if "Traceback" in e:
                bad = "traceback on stderr"
            left = sorted(p.name for p in d.iterdir())
            if left != sorted(["m.toml", "data.npz", "pipe", *(["out"] if out.exists() else [])]):
                bad = f"files left behind: {left}"
            if out.exists():
                extra = [p.name for p in out.iterdir()
                         if p.name not in ("power.csv", "interfaces.npz", "power.png")]
                if extra:
                    bad = f"unexpected files in the output: {extra}"
            if dt > 30:
                counts["slower than 30 s"] += 1
                slow.append(f"case {case}: {dt:.0f} s, exit {status}\n{text}")
            if bad:
                failures.append(f"case {case}: {bad}\n--- stderr: {e.strip()}\n--- model:\n{text}")
            shutil.rmtree(d)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return counts, failures


# -- random API calls --------------------------------------------------------------------------
def _value(rng: random.Random):
    pool = [
        0, 1, -1, 2.5, 1e308, -1e308, 1e-308, float("nan"), float("inf"), True, False, None,
        "x", "1", "", [], [1, 2], [[1, 2], [3, 4]], {}, {"a": 1}, (1, 2, 3), 1 + 2j,
        np.array([1.0, 2.0]), np.ones((2, 2)), np.ones((2, 2, 2)), np.array(["a"]),
        np.array([None], dtype=object), 10**6, 3, 0.0, -0.0, 7, [float("nan")], object(),
    ]
    return rng.choice(pool)


def _arg(rng: random.Random, good):
    return good if rng.random() < 0.9 else _value(rng)


def _random_model(rng: random.Random):
    kind = rng.randrange(9)
    a = lambda good: _arg(rng, good)  # noqa: E731
    if kind == 0:
        return vp.Mass(a(2.0), ports=a(2), name=a("m"))
    if kind == 1:
        return vp.Spring(a(1e4), loss_factor=a(0.1), damping=a(0.0), ports=a(2))
    if kind == 2:
        return vp.Damper(a(3.0), ports=a(1))
    if kind == 3:
        return vp.IsolatorSet(a(1e4), loss_factor=a(0.2), mass=a(0.0), count=a(None))
    if kind == 4:
        return vp.Beam(a("free-free"), a(2.0), inputs=a([0.5]), outputs=a([1.5]),
                       n_modes=a(4), mass=a(5.0), omega1=a(50.0), loss_factor=a(0.05))
    if kind == 5:
        return vp.RigidBody(a(10.0), a(vp.inertia_tensor(1.0, 1.5, 2.0)),
                            inputs=a([((0, 0, 0), "z")]), outputs=a([((0.5, 0, 0), "z")]))
    if kind == 6:
        return vp.ModalSubstructure(a(np.ones((2, 1))), a([30.0]), a(1.0), a(1),
                                    loss_factor=a(0.05))
    if kind == 7:
        return vp.Group(a([vp.Mass(1.0, ports=2), vp.Mass(2.0, ports=2)]))
    w = vp.log_sweep(2.0, 200.0, 7)
    return vp.Substructure.from_mobility(a(w), a(np.ones((7, 2, 2)) / (1j * w[:, None, None])),
                                         a(1))


def fuzz_api(n: int, seed: int = 0) -> tuple[Counter, list[str]]:
    """``n`` random model/chain/solve calls; anything but a result or VibropowerError fails."""
    rng = random.Random(seed)
    counts: Counter = Counter()
    failures: list[str] = []
    for case in range(n):
        counts["tried"] += 1
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                models = [_random_model(rng) for _ in range(rng.randint(1, 3))]
                omega = _arg(rng, vp.log_sweep(2.0, 200.0, 7))
                chain = vp.Chain(_arg(rng, models), omega=omega)
                start = rng.choice(["force_in", "velocity_in"])
                end = rng.choice(["velocity_out", "force_out"])
                res = chain.solve(**{start: _arg(rng, 1.0), end: _arg(rng, 0)},
                                  method=_arg(rng, "auto"))
                res.power(1)
                repr(res)
            counts["result"] += 1
            if caught:
                counts["result with a warning"] += 1
        except vp.VibropowerError:
            counts["clean error"] += 1
        except Exception as exc:  # noqa: BLE001
            counts["internal error"] += 1
            failures.append(f"call {case}: {type(exc).__name__}: {exc}")
    return counts, failures


def table(title: str, counts: Counter) -> str:
    rows = [f"| {title} | count |", "|---|---|"]
    rows += [f"| {k} | {v} |" for k, v in counts.items()]
    return "\n".join(rows)


def main_cli(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", type=int, default=10_000)
    p.add_argument("--api", type=int, default=1_000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    mc, mf = fuzz_models(args.models, args.seed)
    ac, af = fuzz_api(args.api, args.seed)
    print(table(f"mutated model files (seed {args.seed})", mc))
    print()
    print(table(f"random API calls (seed {args.seed})", ac))
    print(f"\n{time.perf_counter() - t0:.0f} s; {len(mf)} model failures, {len(af)} API failures")
    for f in (mf + af)[:20]:
        print("\n" + f)
    for f in slow:
        print("\nslow: " + f)
    return 1 if mf or af else 0


if __name__ == "__main__":
    sys.exit(main_cli())
