"""Fuzz the command line with mutated model and data files, and the Python API with random calls.

Not a benchmark and not run by CI (``tests/test_fuzz.py`` runs a small version); the
closing numbers of issues 10 and 21 come from::

    python benchmarks/fuzz.py --models 10000 --api 1000
    python benchmarks/fuzz.py --quick            # 300 files, 100 calls: seconds

The model files start from valid chains (every substructure type, all four cases), then
assemblies (trees, a loop, joints of three, forces and prescribed velocities anywhere),
FE models read from Matrix Market files and measured FRFs from a universal file; for the
FE and UFF bases the mutation may hit the data file instead of the model file.  For each,
``vibropower run`` must exit 0 or 2 (never 1, never a traceback), write only finite
numbers, and leave no file but its results; for each random API call (chains,
assemblies, FE models, universal files read and written) the outcome must be a result or
a :class:`vibropower.VibropowerError`, and a result holding NaN or inf must fail its own
``check()``.  The counts are printed as markdown tables, one row per outcome, one table
per family (``--family`` runs one of them).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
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
    # uncertainty: parameter tolerances, and a measured part's noise from its coherence
    SWEEP + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    "tolerance.mass = 0.1\n"
    '[[substructure]]\ntype = "isolators"\nstiffness = [1e4]\nloss_factor = 0.1\n'
    "tolerance.stiffness = { spread = 0.1, relative = true }\n"
    "tolerance.loss_factor = { spread = 0.02, distribution = 'uniform' }\n"
    "[boundary]\nforce_in = 1.0\nvelocity_out = [0.0]\n",
    '[[substructure]]\ntype = "mobility"\nfile = "data.npz"\nn_in = 1\n'
    "coherence = 0.95\naverages = 10\n"
    '[[substructure]]\nname = "k"\ntype = "spring"\nstiffness = 1e3\nloss_factor = 0.3\n'
    "ports = 1\ntolerance.stiffness = 50.0\n"
    "[boundary]\nforce_in = 1.0\nforce_out = 0\n",
]

#: Valid assembly files: a tree with a joint of three, a loop, a prescribed velocity.
ASSEMBLY_BASES = [
    SWEEP + '[[substructure]]\nname = "pump"\ntype = "rigid_body"\nmass = 80.0\n'
    "inertia = [9.0, 12.0, 9.0]\n"
    'inputs = [{position = [0.0, 0.0, 0.2], direction = "z", label = "drive"}]\n'
    'outputs = [{position = [-0.5, 0.0, 0.0], label = "f1"}, '
    '{position = [0.5, 0.0, 0.0], label = "f2"}]\n'
    '[[substructure]]\nname = "mounts"\ntype = "isolators"\nstiffness = 2e5\n'
    "loss_factor = 0.2\ncount = 2\n"
    '[[substructure]]\nname = "deck"\ntype = "beam"\nbc = "clamped-clamped"\nlength = 4.0\n'
    "mass = 400.0\nomega1 = 60.0\nloss_factor = 0.02\nn_modes = 6\ninputs = [1.0, 2.0, 3.0]\n"
    '[[substructure]]\nname = "gen"\ntype = "mass"\nmass = 40.0\n'
    '[[substructure]]\nname = "k"\ntype = "spring"\nstiffness = 1e5\nloss_factor = 0.1\n'
    '[[join]]\ndofs = ["pump.f1", "mounts.top1"]\n'
    '[[join]]\ndofs = ["pump.f2", "mounts.top2"]\n'
    '[[join]]\ndofs = ["mounts.bottom1", "deck.w@1"]\n'
    '[[join]]\ndofs = ["mounts.bottom2", "deck.w@2", "k.out1"]\n'
    '[[join]]\ndofs = ["gen.in1", "k.in1"]\n'
    '[[force]]\ndof = "pump.drive"\nvalue = 10.0\n'
    '[[force]]\ndof = "gen.in1"\nvalue = "0+5j"\n',
    SWEEP + '[solve]\nmethod = "direct"\n'
    '[[substructure]]\nname = "a"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    '[[substructure]]\nname = "b"\ntype = "spring"\nstiffness = 1e4\nloss_factor = 0.1\n'
    "ports = 2\n"
    '[[substructure]]\nname = "c"\ntype = "damper"\ndamping = 3.0\nports = 2\n'
    '[[substructure]]\nname = "d"\ntype = "spring"\nstiffness = 3e4\nloss_factor = 0.05\n'
    "ports = 1\n"
    '[[join]]\ndofs = ["a.out1", "b.in1", "c.in1"]\n'
    '[[join]]\ndofs = ["b.out1", "c.out1", "d.in1"]\n'
    '[[force]]\ndof = "a.in1"\nvalue = 1.0\n',
    SWEEP + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 5.0\nports = 2\n'
    '[[substructure]]\nname = "s"\ntype = "spring"\nstiffness = 2e4\nloss_factor = 0.2\n'
    "ports = 2\n"
    '[[substructure]]\nname = "g"\ntype = "group"\n'
    '[[substructure.part]]\nname = "p"\ntype = "mass"\nmass = 1.0\nports = 2\n'
    '[[join]]\ndofs = ["m.out1", "s.in1"]\n'
    '[[join]]\ndofs = ["s.out1", "g.p/in1"]\n'
    '[[velocity]]\ndof = "m.in1"\nvalue = 0.01\n'
    '[[force]]\ndof = "g.p/out1"\nvalue = "1-1j"\n',
]

#: Valid FE model files (the matrices in fe_M.mtx, fe_K.mtx, labels in fe_dofs.txt).
FE_BASES = [
    SWEEP + '[[substructure]]\nname = "m"\ntype = "mass"\nmass = 2.0\nports = 2\n'
    '[[substructure]]\nname = "beam"\ntype = "fe"\nmass = "fe_M.mtx"\n'
    'stiffness = "fe_K.mtx"\ndofs = "fe_dofs.txt"\nloss_factor = 0.02\n'
    'inputs = ["w@0"]\noutputs = ["w@2"]\nn_modes = 6\n'
    '[[substructure]]\ntype = "spring"\nstiffness = 1e4\nloss_factor = 0.1\nports = 1\n'
    "[boundary]\nforce_in = 1.0\nvelocity_out = []\n",
    SWEEP + '[[substructure]]\nname = "beam"\ntype = "fe"\nmass = "fe_M.mtx"\n'
    'stiffness = "fe_K.mtx"\ndofs = "fe_dofs.txt"\ndamping_ratio = 0.02\n'
    'inputs = ["w@0", "w@1"]\noutputs = ["w@2"]\nresidual = "static"\n'
    '[[substructure]]\nname = "k"\ntype = "spring"\nstiffness = 1e5\nloss_factor = 0.1\n'
    '[[join]]\ndofs = ["beam.w@2", "k.in1"]\n'
    '[[force]]\ndof = "beam.w@0"\nvalue = 1.0\n'
    '[[force]]\ndof = "beam.w@1"\nvalue = "0-1j"\n',
    SWEEP + '[[substructure]]\nname = "beam"\ntype = "fe"\nmass = "fe_M.mtx"\n'
    'stiffness = "fe_K.mtx"\nloss_factor = 0.05\nmethod = "exact"\ninputs = [0]\n'
    "outputs = [6]\n"
    '[[substructure]]\ntype = "damper"\ndamping = 5.0\nports = 1\n'
    "[boundary]\nforce_in = [1.0]\nvelocity_out = []\n",
]

#: Valid model files on a universal file of a 3-DOF mobility (s.uff, 10..60 rad/s).
UFF_BASES = [
    SWEEP.replace("omega_min = 2.0", "omega_min = 12.0").replace("omega_max = 200.0",
                                                                 "omega_max = 55.0")
    + '[[substructure]]\nname = "machine"\ntype = "uff"\nfile = "s.uff"\n'
    'inputs = ["1:z"]\noutputs = ["2:z", "7:x"]\n'
    '[[substructure]]\ntype = "isolators"\nstiffness = 1e5\nloss_factor = 0.1\ncount = 2\n'
    "[boundary]\nforce_in = [1.0]\nvelocity_out = 0\n",
    '[[substructure]]\nname = "machine"\ntype = "uff"\nfile = "s.uff"\n'
    'inputs = ["1:z"]\noutputs = ["2:z"]\nreciprocity = true\n'
    'interpolation = "cartesian"\n'
    '[[substructure]]\nname = "k"\ntype = "spring"\nstiffness = 1e4\nloss_factor = 0.1\n'
    '[[join]]\ndofs = ["machine.2:z", "k.in1"]\n'
    '[[force]]\ndof = "machine.1:z"\nvalue = 1.0\n',
    '[[substructure]]\nname = "machine"\ntype = "uff"\nfile = "s.uff"\n'
    'inputs = ["1:z"]\noutputs = ["2:z"]\ncoherence = 0.9\naverages = 5\n'
    '[[substructure]]\nname = "k"\ntype = "spring"\nstiffness = 1e4\nloss_factor = 0.1\n'
    "tolerance.stiffness = { spread = 0.1, relative = true }\n"
    '[[join]]\ndofs = ["machine.2:z", "k.in1"]\n'
    '[[force]]\ndof = "machine.1:z"\nvalue = 1.0\n',
]

#: The families of model files: their bases and the data files a mutation may hit.
FAMILIES = {
    "chain": (BASES, ()),
    "assembly": (ASSEMBLY_BASES, ()),
    "fe": (FE_BASES, ("fe_M.mtx", "fe_K.mtx", "fe_dofs.txt")),
    "uff": (UFF_BASES, ("s.uff",)),
}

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


DATA_FILES = ("data.npz", "fe_M.mtx", "fe_K.mtx", "fe_dofs.txt", "s.uff")


def _write_data(d: Path) -> None:
    """The data files the bases name, written once into ``d`` (copied for each case)."""
    import scipy.io

    from vibropower.io.uff import write_uff
    from vibropower.models.fe import euler_bernoulli_beam

    w = vp.log_sweep(2.0, 200.0, 7)
    y = 1 / (1j * w * 2.0)[:, None, None] * np.ones((7, 2, 2))
    np.savez(d / "data.npz", omega=w, matrix=y)
    M, K, labels = euler_bernoulli_beam(4, 2.0, 2.1e11, 2e-6, 7850.0, 2e-3)
    scipy.io.mmwrite(d / "fe_M.mtx", M)
    scipy.io.mmwrite(d / "fe_K.mtx", K)
    (d / "fe_dofs.txt").write_text("\n".join(labels) + "\n")
    wu = np.linspace(10.0, 60.0, 26)
    k, m, c = np.array([2e3, 3e3, 1e3]), np.array([1.0, 2.0, 0.5]), 4.0
    Z = np.zeros((wu.size, 3, 3), complex)  # three masses on springs, coupled by dampers
    for i in range(3):
        Z[:, i, i] = 1j * wu * m[i] + k[i] / (1j * wu) + 2 * c
    for i, j in ((0, 1), (1, 2)):
        Z[:, i, j] = Z[:, j, i] = -c
    sub = vp.Substructure.from_impedance(wu, Z, 1, name="machine", dofs=["1:z", "2:z", "7:x"])
    write_uff(d / "s.uff", sub, binary=False)


def _copy_data(src: Path, d: Path) -> None:
    for name in DATA_FILES:
        shutil.copyfile(src / name, d / name)


def mutate_data(path: Path, rng: random.Random) -> None:
    """One to three edits of a data file's text (a matrix file, labels, a universal file):
    numbers moved or replaced, lines dropped, doubled or swapped, the file cut short."""
    text = path.read_text(errors="replace")
    for _ in range(rng.choice([1, 1, 2, 3])):
        lines = text.split("\n")
        i = rng.randrange(len(lines))
        nums = list(re.finditer(r"-?\d+\.?\d*([eE][-+]?\d+)?", lines[i]))
        op = rng.random()
        if op < 0.45 and nums:
            m = rng.choice(nums)
            new = rng.choice([repr(float(m.group(0)) * 10.0 ** rng.randint(-300, 300)),
                              "nan", "inf", "-1", "0", "1e999", "x", "", "99999999",
                              str(-float(m.group(0)))])
            lines[i] = lines[i][: m.start()] + new + lines[i][m.end():]
        elif op < 0.6:
            del lines[i]
        elif op < 0.7:
            lines.insert(i, lines[i])
        elif op < 0.78:
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op < 0.9:
            text = text[: rng.randrange(len(text) + 1)]
            continue
        else:
            pos = rng.randrange(len(lines[i]) + 1)
            lines[i] = lines[i][:pos] + rng.choice(["%", " ", "-1", "\t", "1e308", "#"]) \
                + lines[i][pos:]
        text = "\n".join(lines)
    path.write_text(text)


#: What ``vibropower run`` may write into ``--out``.
OUTPUTS = ("power.csv", "interfaces.npz", "power.png", "dofs.csv", "dofs.npz", "bands.csv",
           "bands.png")


def _finite_outputs(out: Path) -> str | None:
    """None if every number written is finite, else what is not."""
    from vibropower.io.output import read_power_csv

    for name in ("power.csv", "dofs.csv", "bands.csv"):
        if (out / name).exists():
            _, table = read_power_csv(out / name)
            if not np.all(np.isfinite(table)):
                return f"{name} holds a non-finite number"
    for name in ("interfaces.npz", "dofs.npz"):
        if (out / name).exists():
            with np.load(out / name, allow_pickle=False) as z:
                for k in z.files:
                    a = z[k]
                    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
                        return f"{name}: {k} holds a non-finite number"
    return None


#: A case running longer than this is a hang (a FIFO read, a loop): a failure, seconds.
HANG_SECONDS = 300


class Hang(BaseException):
    """Raised by the alarm of :func:`_time_limit` (not an Exception: main does not catch it)."""


@contextlib.contextmanager
def _time_limit(seconds: int):
    import signal

    def alarm(signum, frame):
        raise Hang(f"no answer after {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


#: Model files of the last fuzz_models run that took over 30 s (reported, not failures).
slow: list[str] = []


def fuzz_models(n: int, seed: int = 0, plots_every: int = 50,
                family: str = "chain") -> tuple[Counter, list[str]]:
    """Run ``vibropower run`` on ``n`` mutated files of ``family``; returns counts and failures.

    ``family`` is a key of :data:`FAMILIES`: the model files' bases and the data files
    they name; in the FE and UFF families a third of the cases mutate a data file
    instead of the model file.  Every few cases add ``--bands`` or ``--unit hz``.
    """
    bases, data = FAMILIES[family]
    rng = random.Random(seed if family == "chain" else f"{family}-{seed}")  # chain: as before
    opts = random.Random(f"options-{family}-{seed}")
    counts: Counter = Counter()
    failures: list[str] = []
    slow.clear()
    root = Path(tempfile.mkdtemp(prefix="vp-fuzz-"))
    try:
        src = root / "data"
        src.mkdir()
        _write_data(src)
        for case in range(n):
            d = root / f"c{case}"
            d.mkdir()
            _copy_data(src, d)
            os.mkfifo(d / "pipe")
            text = rng.choice(bases)
            hit = None
            if data and rng.random() < 1 / 3:
                hit = rng.choice(data)
                mutate_data(d / hit, rng)
            else:
                text = mutate(text, rng)
            (d / "m.toml").write_text(text)
            out = d / "out"
            argv = ["run", str(d / "m.toml"), "--out", str(out)]
            if case % plots_every:
                argv.append("--no-plot")
            extra_args = opts.random()  # its own stream: the files stay those of before
            if extra_args < 0.1:
                argv += ["--bands", opts.choice(["octave", "third-octave"])]
            elif extra_args < 0.2:
                argv += ["--unit", "hz"]
            argv_text = " ".join(argv[1:2] + argv[3:])
            err, std = io.StringIO(), io.StringIO()
            t0 = time.perf_counter()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
                try:
                    with _time_limit(HANG_SECONDS):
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
            if ".tmp" in e or ".vp" in e:
                bad = "a message names a hidden temporary"
            left = sorted(p.name for p in d.iterdir())
            if left != sorted(["m.toml", *DATA_FILES, "pipe", *(["out"] if out.exists() else [])]):
                bad = f"files left behind: {left}"
            if out.exists():
                extra = [p.name for p in out.iterdir() if p.name not in OUTPUTS]
                if extra:
                    bad = f"unexpected files in the output: {extra}"
            if dt > 30:
                counts["slower than 30 s"] += 1
                slow.append(f"case {case}: {dt:.0f} s, exit {status}\n{text}")
            if bad:
                what = f"--- {hit} (mutated):\n{(d / hit).read_text(errors='replace')[:3000]}" \
                    if hit else f"--- model:\n{text}"
                failures.append(f"{family} case {case}: {bad}\n--- run {argv_text}\n"
                                f"--- stderr: {e.strip()}\n{what}")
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


def _arg(rng: random.Random, good, bad: float = 0.1):
    """``good``, or one time in ``1 / bad`` a value from the pool."""
    return good if rng.random() >= bad else _value(rng)


def _random_model(rng: random.Random, bad: float = 0.1):
    """One model (or a Substructure) of a random kind, each argument wrong with
    probability ``bad``."""
    kind = rng.randrange(9)
    a = lambda good: _arg(rng, good, bad)  # noqa: E731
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


W7 = vp.log_sweep(2.0, 200.0, 7)


def _api_chain(rng: random.Random, scratch: Path):
    models = [_random_model(rng) for _ in range(rng.randint(1, 3))]
    omega = _arg(rng, W7)
    chain = vp.Chain(_arg(rng, models), omega=omega)
    start = rng.choice(["force_in", "velocity_in"])
    end = rng.choice(["velocity_out", "force_out"])
    res = chain.solve(**{start: _arg(rng, 1.0), end: _arg(rng, 0)}, method=_arg(rng, "auto"))
    res.power(1)
    repr(res)
    return res, res.interface_powers()


def _labels(part, name: str) -> list[str]:
    """``name.dof`` of every DOF of ``part`` (a model evaluated on W7), or guesses."""
    from vibropower.core.limits import check_model_memory

    try:
        if hasattr(part, "substructure"):
            check_model_memory(part, W7.size, name)  # as Assembly does before evaluating
        sub = part.substructure(W7) if hasattr(part, "substructure") else part
        return [f"{name}.{d}" for d in sub.dofs]
    except vp.VibropowerError:
        return [f"{name}.in1", f"{name}.out1"]


def _api_assembly(rng: random.Random, scratch: Path):
    # a wrong value one time in 30 per argument: an assembly call has dozens of them
    a = lambda good: _arg(rng, good, 1 / 30)  # noqa: E731
    asm = vp.Assembly(a(W7))
    refs: list[str] = []
    for i in range(rng.randint(1, 4)):
        part = _random_model(rng, 1 / 30)
        name = asm.add(part, name=a(f"p{i}"))
        refs += _labels(part, str(name))
    for _ in range(rng.randint(0, 4)):
        k = min(len(refs), rng.choice([2, 2, 3]))
        asm.join(*(a(r) for r in rng.sample(refs, k)))  # distinct, mostly
    for _ in range(rng.randint(1, 2)):
        getattr(asm, rng.choice(["force", "force", "velocity"]))(
            a(rng.choice(refs)), a(rng.choice([1.0, 2 - 1j, 0.0])))
    res = asm.solve(method=a(rng.choice(["auto", "progressive", "direct"])),
                    keep=a(rng.choice(["all", "all", "power"])))
    p = res.powers()
    res.input_power()
    repr(res)
    return res, p


def _api_fe(rng: random.Random, scratch: Path):
    from vibropower.models.fe import euler_bernoulli_beam

    ne = rng.choice([1, 2, 3, 4, 6])
    M, K, labels = euler_bernoulli_beam(ne, 2.0, 2.1e11, 2e-6, 7850.0, 2e-3)
    M, K = M.toarray(), K.toarray()
    if rng.random() < 0.2:  # a matrix no FE program should give: it must be refused
        A = rng.choice([M, K])
        i, j = rng.randrange(A.shape[0]), rng.randrange(A.shape[0])
        A[i, j] = rng.choice([-A[i, j], A[i, j] * 1e12, float("nan"), -1e9, 0.0])
    damping = {
        0: {}, 1: {"loss_factor": _arg(rng, 0.02)}, 2: {"damping": _arg(rng, 1e-4 * K)},
        3: {"damping_ratio": _arg(rng, 0.02)},
    }[rng.randrange(4)]
    fe = vp.FEModel(
        _arg(rng, M), _arg(rng, K), dofs=_arg(rng, labels),
        inputs=_arg(rng, [labels[0]]), outputs=_arg(rng, rng.choice([[], [labels[-2]]])),
        n_modes=_arg(rng, rng.choice([None, 2, 3, 4])),
        residual=_arg(rng, rng.choice([True, False, "static"])),
        method=_arg(rng, rng.choice(["modal", "modal", "exact"])), shift=_arg(rng, None),
        name="fe", **damping)
    sub = fe.substructure(_arg(rng, W7))
    repr(fe)
    res = None
    if sub.n_out == 1 and sub.n_in == 1:  # on a grounded spring, solved as a chain
        res = vp.Chain([fe, vp.Spring(1e4, 0.1, ports=1)], omega=W7).solve(
            force_in=_arg(rng, [1.0]), velocity_out=_arg(rng, []))
    if res is None:
        return None, sub.matrix
    return res, res.interface_powers()


def _api_uff(rng: random.Random, scratch: Path):
    from vibropower.io.uff import read_uff, write_uff

    path = scratch / "s.uff"
    shutil.copyfile(scratch / "data" / "s.uff", path)
    if rng.random() < 0.5:
        mutate_data(path, rng)
    what = rng.randrange(3)
    if what == 0:
        frf = read_uff(_arg(rng, path))
        return None, frf.matrix(_arg(rng, list(frf.labels)))
    if what == 1:
        sub = vp.Substructure.from_uff(
            _arg(rng, path), _arg(rng, ["1:z"]), _arg(rng, rng.choice([["2:z"], ["2:z", "7:x"]])),
            omega=_arg(rng, rng.choice([None, vp.log_sweep(12.0, 55.0, 9)])),
            reciprocity=_arg(rng, False), interpolation=_arg(rng, "polar"))
        return None, sub.matrix
    sub = _random_model(rng)
    if hasattr(sub, "substructure"):
        from vibropower.core.limits import check_model_memory

        check_model_memory(sub, W7.size, "the model")  # as a chain does before evaluating
        sub = sub.substructure(W7)
    out = write_uff(_arg(rng, scratch / "w.uff"), sub, binary=_arg(rng, True),
                    kind=_arg(rng, rng.choice(["mobility", "accelerance", "receptance"])))
    back = read_uff(out)
    return None, back.matrix(list(back.labels))


#: The families of API calls.
API = {"chain": _api_chain, "assembly": _api_assembly, "fe": _api_fe, "uff": _api_uff}


def fuzz_api(n: int, seed: int = 0, family: str = "chain") -> tuple[Counter, list[str]]:
    """``n`` random calls of ``family`` (a key of :data:`API`): models, a chain or an
    assembly, an FE model, universal files read and written.  A call fails if anything
    but a result or a VibropowerError comes out, if a result holding NaN or inf passes
    its own ``check()``, or if a file is left in its scratch directory."""
    call = API[family]
    rng = random.Random(seed if family == "chain" else f"{family}-{seed}")  # chain: as before
    counts: Counter = Counter()
    failures: list[str] = []
    scratch = Path(tempfile.mkdtemp(prefix="vp-fuzz-api-"))
    (scratch / "data").mkdir()
    _write_data(scratch / "data")
    cwd = os.getcwd()
    os.chdir(scratch)  # a file name drawn from the pool ("x", "1") lands here, counted
    try:
        for case in range(n):
            counts["tried"] += 1
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    res, values = call(rng, scratch)
                counts["result"] += 1
                if caught:
                    counts["result with a warning"] += 1
                finite = bool(np.all(np.isfinite(np.asarray(values))))
                if not finite:
                    counts["result with NaN or inf"] += 1
                    if res is not None and res.check().ok:
                        failures.append(f"{family} call {case}: a non-finite result passes "
                                        "its check()")
                    elif res is None:
                        failures.append(f"{family} call {case}: non-finite values returned")
            except vp.VibropowerError:
                counts["clean error"] += 1
            except Exception as exc:  # noqa: BLE001
                counts["internal error"] += 1
                failures.append(f"{family} call {case}: {type(exc).__name__}: {exc}")
            for p in scratch.iterdir():  # what a writer was asked for may stay; no more
                if p.name in ("data", "s.uff"):
                    continue
                if p.name.startswith("."):
                    failures.append(f"{family} call {case}: a temporary left behind: {p.name}")
                if p.is_dir():
                    shutil.rmtree(p)
                else:
                    p.unlink()
    finally:
        os.chdir(cwd)
        shutil.rmtree(scratch, ignore_errors=True)
    return counts, failures


def table(title: str, counts: Counter) -> str:
    rows = [f"| {title} | count |", "|---|---|"]
    rows += [f"| {k} | {v} |" for k, v in counts.items()]
    return "\n".join(rows)


def _share(total: int, parts: int, i: int) -> int:
    return total // parts + (i < total % parts)


def main_cli(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--models", type=int, default=10_000,
                   help="mutated files, shared out over the families (default 10000)")
    p.add_argument("--api", type=int, default=1_000,
                   help="random API calls, shared out over the families (default 1000)")
    p.add_argument("--quick", action="store_true", help="300 files and 100 calls")
    p.add_argument("--family", choices=[*FAMILIES, "all"], default="all")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.quick:
        args.models, args.api = 300, 100
    families = list(FAMILIES) if args.family == "all" else [args.family]
    t0 = time.perf_counter()
    failures: list[str] = []
    slow_all: list[str] = []
    for i, family in enumerate(families):
        t1 = time.perf_counter()
        mc, mf = fuzz_models(_share(args.models, len(families), i), args.seed, family=family)
        slow_all += slow
        ac, af = fuzz_api(_share(args.api, len(families), i), args.seed, family=family)
        failures += mf + af
        print(table(f"{family}: mutated files (seed {args.seed})", mc))
        print()
        print(table(f"{family}: random API calls (seed {args.seed})", ac))
        print(f"\n{time.perf_counter() - t1:.0f} s; {len(mf)} file failures, "
              f"{len(af)} API failures\n", flush=True)
    print(f"{time.perf_counter() - t0:.0f} s in all; {len(failures)} failures")
    for f in failures[:20]:
        print("\n" + f)
    for f in slow_all:
        print("\nslow: " + f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main_cli())
