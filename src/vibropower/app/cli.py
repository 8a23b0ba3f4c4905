"""The ``vibropower`` command: the raft benchmark demo and model-file runs.

::

    vibropower                         # the raft demo, as `vibropower raft`
    vibropower raft [--out DIR] [--points N] [--raft-omega1 W ...] [--set NAME=VALUE ...]
    vibropower run MODEL.toml [--out DIR] [--method M] [--contributions NAME [--band LO HI]]
    vibropower optimise MODEL.toml --objective TARGET [--band LO HI] --vary PATH[:LO:HI] ...
    vibropower blocked-forces CONFIG.toml [--out DIR] [--no-plot]

Exit status: 0 on success (also when stdout is closed early, ``| head``), 2 for bad
input or a model too large (one line ``vibropower: error: ...`` on stderr), 130 on Ctrl-C,
143 on SIGTERM, 1 for an internal failure; ``--debug`` shows the traceback instead.
Result files are written only after the solve succeeded, never with NaN or inf in them,
and the files of one run replace the previous set as a whole
(:func:`vibropower.io.atomic.atomic_write_set`).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import IO, Any, NoReturn

import numpy as np

from .. import __version__
from ..core.conventions import power_db
from ..core.errors import InputError, VibropowerError
from ..solvers import METHODS

__all__ = ["main", "build_parser"]

PROG = "vibropower"
_COMMANDS = ("raft", "run", "dofs", "optimise", "optimize", "blocked-forces")


class _UsageError(Exception):
    """A command-line usage error (argparse's own message)."""


class _Parser(argparse.ArgumentParser):
    # argparse prints the usage and exits; we want one line and our own exit path.
    def error(self, message: str) -> NoReturn:
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``vibropower`` command."""
    p = _Parser(
        prog=PROG,
        description="Vibrational power flow in coupled structures (progressive EMM/EIM).",
        epilog="With no command, runs the raft benchmark demo: 'vibropower [raft options]' is "
        "'vibropower raft [raft options]'.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    r = sub.add_parser(
        "raft",
        help="the floating raft benchmark of the paper, section 6 (figures 5-7)",
        description="Run the raft benchmark (docs/raft.md): power spectra CSVs, "
        "the paper's figures 5-7 and a summary.",
    )
    r.add_argument(
        "--out",
        type=Path,
        default=Path("raft-results"),
        metavar="DIR",
        help="output directory (default: ./raft-results)",
    )
    r.add_argument(
        "--points",
        type=int,
        default=None,
        metavar="N",
        help="number of log-spaced frequencies in 1..2000 rad/s (default 2000)",
    )
    r.add_argument(
        "--raft-omega1",
        type=float,
        nargs="+",
        default=None,
        metavar="W",
        help="raft first elastic natural frequencies, rad/s (default 70 169 1200)",
    )
    r.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a benchmark value, e.g. --set lower_stiffness=2e6 "
        "(comma-separated for tuples); see vibropower.studies.raft.RaftParameters",
    )
    r.add_argument("--method", choices=METHODS, default="auto", help="solver (default auto)")
    # both spellings on both commands: the names are a contract, the plural was a slip
    r.add_argument(
        "--no-plots", "--no-plot", dest="no_plots", action="store_true",
        help="do not draw figures 5-7",
    )
    r.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )

    m = sub.add_parser(
        "run",
        help="solve a chain described in a TOML model file",
        description="Solve a model file (docs/model-files.md); writes power.csv, "
        "interfaces.npz and power.png.",
    )
    m.add_argument("model", type=Path, metavar="MODEL.toml", help="the model file")
    m.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (default: ./<model name>-results)",
    )
    m.add_argument(
        "--method",
        choices=METHODS,
        default=None,
        help="solver (default: [solve] method of the file, else auto)",
    )
    m.add_argument(
        "--no-plot", "--no-plots", dest="no_plot", action="store_true",
        help="do not draw power.png",
    )
    m.add_argument(
        "--contributions",
        action="append",
        default=[],
        metavar="NAME",
        help="also write contributions-NAME.csv: the power into substructure NAME split by "
        "the DOFs it enters by (repeatable)",
    )
    m.add_argument(
        "--band",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="band of the contributions' means, in the run's unit: Hz in a Hz run "
        "(--unit hz or an hz_min/hz_max sweep), else rad/s (default: the whole sweep)",
    )
    m.add_argument(
        "--format",
        choices=("csv", "netcdf"),
        default="csv",
        help="csv (default): power.csv and interfaces.npz; netcdf: results.nc as well "
        "(xarray layout, docs/data.md; needs vibropower[data])",
    )
    m.add_argument(
        "--unit",
        choices=("rad/s", "hz"),
        default=None,
        help="frequency unit of the CSV files, plots and summary (default: [sweep] unit, "
        "else hz for an hz_min/hz_max sweep, else rad/s); hz adds a frequency_Hz column",
    )
    m.add_argument(
        "--bands",
        choices=("octave", "third-octave"),
        default=None,
        help="also write band-averaged powers (IEC 61260-1 base-10 bands) to bands.csv "
        "and a bar chart bands.png",
    )
    m.add_argument(
        "--lines",
        choices=("independent", "correlated", "bound"),
        default="independent",
        help="with --bands and measured parts' FRF noise: how the noise is correlated "
        "across a band's lines for its _std columns (vibropower.uncertainty.LINES; "
        "default independent)",
    )
    m.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )
    _add_optimise_parser(sub)
    d = sub.add_parser(
        "dofs",
        help="list every substructure's DOF labels in a model file",
        description="List the DOF labels of every substructure of a model file, inputs "
        "and outputs (and for a chain file the interfaces they make): the names that "
        "'name.dof' references, [[join]], [[force]], --objective and --contributions take.",
    )
    d.add_argument("model", type=Path, metavar="MODEL.toml", help="the model file")
    d.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )
    b = sub.add_parser(
        "blocked-forces",
        help="blocked forces (ISO 20270) or interface forces (TPA) from measured files",
        description="Invert measured FRFs for the forces that explain operational responses "
        "(vibropower.blocked_forces; the configuration's keys are in docs/sources.md); "
        "writes blocked-forces.csv, inverse.csv, validation.csv and blocked-forces.png.",
    )
    b.add_argument("config", type=Path, metavar="CONFIG.toml", help="the configuration")
    b.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: ./<config name>-results)")
    b.add_argument("--no-plot", "--no-plots", dest="no_plot", action="store_true",
                   help="do not draw blocked-forces.png")
    b.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )
    return p


def _run_blocked_forces(args) -> int:
    from ..io.atomic import atomic_write_set
    from .blocked_forces import load_config, run_config

    cfg = load_config(args.config)
    plt = None if args.no_plot else _matplotlib()
    note = ("matplotlib is not installed (pip install 'vibropower[plot]'): no plot"
            if not args.no_plot and plt is None else None)
    out: Path = args.out if args.out is not None else Path(f"{args.config.stem}-results")
    writers, summary, fig = run_config(cfg, plot=plt is not None)
    try:
        written = atomic_write_set(out, writers)
    finally:
        if fig is not None and plt is not None:
            plt.close(fig)
    _warnings_before_summary(args, note)
    print(f"{summary}\nwrote {', '.join(p.name for p in written)} to {out}/")
    return 0


def _run_dofs(args) -> int:
    from ..io.model_file import load_model

    spec = load_model(args.model)
    if spec.chain is not None:
        parts = spec.chain.substructures
        print(f"{spec.title}: chain of {_plural(len(parts), 'substructure')} "
              f"(interfaces 1..{len(parts) + 1})")
    else:
        assert spec.assembly is not None  # a model file is a chain or an assembly
        parts = spec.assembly.system().parts
        print(f"{spec.title}: assembly of {_plural(len(parts), 'substructure')}")
    for k, sub in enumerate(parts, start=1):
        ins, outs = sub.dofs[: sub.n_in], sub.dofs[sub.n_in :]
        where = (f" (interface {k})", f" (interface {k + 1})") if spec.chain else ("", "")
        print(f"  {sub.name}: inputs{where[0]}: {', '.join(ins) or '-'}; "
              f"outputs{where[1]}: {', '.join(outs) or '-'}")
    first = next((p for p in parts if p.dofs), None)
    if first is not None:
        print(f"a DOF is referenced as 'name.dof', e.g. '{first.name}.{first.dofs[0]}'")
    return 0


def _add_optimise_parser(sub) -> None:
    o = sub.add_parser(
        "optimise",
        aliases=["optimize"],
        help="minimise a band-mean power over named model-file parameters (adjoint gradient)",
        description="Minimise the mean power into a substructure (or through a DOF or an "
        "interface) over a band, varying model-file values; SLSQP / L-BFGS-B with the "
        "adjoint gradient (vibropower.design).",
    )
    o.add_argument("model", type=Path, metavar="MODEL.toml", help="the model file")
    o.add_argument(
        "--objective",
        required=True,
        metavar="TARGET",
        help="substructure name, 'name.dof' or interface number",
    )
    o.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="band, rad/s (default: the whole sweep)")
    o.add_argument("--watts", action="store_true",
                   help="minimise the mean power in W rather than its level in dB")
    o.add_argument(
        "--vary",
        action="append",
        required=True,
        metavar="PATH[+PATH...][:LO:HI]",
        help="a parameter: 'name.key' or 'name.key[i]' of a substructure table, paths "
        "joined by '+' moving together (e.g. 'raft.outputs[0]+foundation.inputs[0]:0.1:5.9')",
    )
    o.add_argument("--max-deflection", type=float, default=None, metavar="M",
                   help="static deflection limit of the varied isolator stiffnesses, m "
                   "(needs --weight): K >= weight / (isolators in the set * M)")
    o.add_argument("--weight", type=float, default=None, metavar="N",
                   help="static weight the varied isolator set carries, N, shared equally")
    o.add_argument("--maxiter", type=int, default=100, help="optimiser iterations (100)")
    o.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: ./<model name>-optimised)")
    o.add_argument("--no-plot", action="store_true", help="do not draw spectra.png")
    o.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``vibropower`` command; returns the exit status (0, 1 or 2).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name; default ``sys.argv[1:]``.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    rest = [a for a in argv if a != "--debug"]
    if rest and not rest[0].startswith("-") and rest[0] not in _COMMANDS:
        import difflib

        near = difflib.get_close_matches(rest[0], _COMMANDS, n=1, cutoff=0.5)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        return _fail(
            f"unknown command {rest[0]!r}{hint}; commands: {', '.join(_COMMANDS)} "
            f"(see '{PROG} --help')",
            2,
        )
    if not rest or rest[0] not in (*_COMMANDS, "-h", "--help", "--version"):
        # No command first: the raft demo, with any options given (`vibropower --points
        # 200`); a later word that happens to be 'run' is an option's value, not a command.
        argv = ["raft", *rest, *(["--debug"] if debug else [])]
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as exc:
        return _fail(f"{exc} (see '{PROG} --help')", 2)
    except SystemExit as exc:  # --help, --version
        return int(exc.code or 0)
    debug = bool(getattr(args, "debug", debug))
    try:
        with warnings.catch_warnings(record=True) as caught, _sigterm_as_interrupt():
            warnings.simplefilter("always")
            args._caught, args._seen = caught, set()  # for _warnings_before_summary
            run = {"raft": _run_raft, "run": _run_model, "dofs": _run_dofs,
                   "optimise": _run_optimise, "optimize": _run_optimise,
                   "blocked-forces": _run_blocked_forces}[args.command]
            status = run(args)
            sys.stdout.flush()  # a closed pipe (| head) shows here, not at interpreter exit
        _warnings_before_summary(args)  # those of the run's last steps
        return status
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM as _Terminated
        if debug:
            raise
        what = "terminated (SIGTERM)" if isinstance(exc, _Terminated) else "interrupted"
        done = getattr(exc, "vibropower_written", False)
        # the result set is replaced whole or not at all (io.atomic.atomic_write_set)
        news = "after the result files were written" if done else "no result file was replaced"
        return _fail(f"{what}; {news}", 143 if isinstance(exc, _Terminated) else 130)
    except VibropowerError as exc:
        if debug:
            raise
        return _fail(str(exc), 2)
    except MemoryError:
        # what the estimates of vibropower.core.limits did not foresee; still the input's size
        if debug:
            raise
        return _fail(
            "out of memory: the model or the sweep is too large for this machine (fewer "
            "points, or smaller models; see vibropower.core.limits)",
            2,
        )
    except BrokenPipeError:
        # `vibropower raft | head -2`: the reader has what it wanted; not an error
        _quiet_stdout()
        return 0
    except OSError as exc:
        if debug:
            raise
        where = f" {exc.filename}" if exc.filename else ""
        return _fail(f"cannot write{where}: {exc.strerror or exc}", 2)
    except Exception as exc:  # an internal failure: say so, briefly
        if debug:
            raise
        return _fail(
            f"internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)",
            1,
        )


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that temporaries are cleaned as for Ctrl-C."""


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """Handle SIGTERM like SIGINT for the duration (main thread only; else unchanged)."""

    def handler(signum, frame):
        raise _Terminated

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _warnings_before_summary(args, note: str | None = None) -> None:
    """Print the warnings caught so far (and ``note``, a warning of the CLI's own), then
    forget them: a run says what is in doubt before it says what it wrote."""
    caught = getattr(args, "_caught", None)
    if caught is not None:
        hz = args.command == "run" and getattr(args, "_unit", None) == "hz"
        _print_warnings(caught, in_hz if hz else None, args._seen)
        del caught[:]
    if note:
        print(f"{PROG}: warning: {note}", file=sys.stderr)


def _print_warnings(caught, restate=None, seen: set[str] | None = None) -> None:
    """One line per distinct warning; numpy's raw RuntimeWarnings are not the user's news.

    ``restate`` rewrites each message first (``in_hz`` for a run in Hz); ``seen`` holds
    the lines already printed.

    An overflow or 0/0 inside numpy either leaves a finite result (then it did no harm)
    or a non-finite one, which the result checks report and the writers refuse.
    """
    seen = set() if seen is None else seen
    for w in caught:
        if issubclass(w.category, RuntimeWarning):
            continue
        text = str(w.message)
        line = _one_line(restate(text) if restate is not None else text)
        if line not in seen:
            seen.add(line)
            print(f"{PROG}: warning: {line}", file=sys.stderr)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush does not fail."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def _plural(n: int, word: str, plural: str | None = None) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {plural or word + 's'}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _fail(message: str, status: int) -> int:
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr)
    return status


def _matplotlib():
    """pyplot on the Agg backend (the command never opens windows), or None if missing."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- raft ----------------------------------------------------------------------------------
def _parse_sets(items: Sequence[str]) -> dict:
    from ..studies.raft import RaftParameters

    defaults = {f.name: f.default for f in fields(RaftParameters)}
    out: dict = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep:
            raise InputError(f"--set needs NAME=VALUE, got {item!r}")
        if name not in defaults:
            from ..studies.raft import raft_parameters

            raft_parameters(**{name: None})  # raises, naming the nearest valid name
        default = defaults[name]
        try:
            if isinstance(default, tuple):
                out[name] = tuple(float(x) for x in value.split(","))
            elif isinstance(default, int):
                out[name] = int(value)
            else:
                out[name] = float(value)
        except ValueError:
            raise InputError(f"--set {name}: cannot read {value!r} as a number") from None
    return out


def _run_raft(args) -> int:
    from ..io.atomic import atomic_write_set
    from ..io.output import figure_writer, power_csv_writer
    from ..studies.raft import RAFT_OMEGA1_VALUES, dissipation_shares, raft_parameters, solve_raft

    overrides = _parse_sets(args.set)
    if args.points is not None:
        if args.points < 1:
            raise InputError(f"--points must be a positive integer, got {args.points}")
        overrides["points"] = args.points
    omega1s = tuple(args.raft_omega1) if args.raft_omega1 else RAFT_OMEGA1_VALUES
    if "raft_omega1" in overrides:
        raise InputError("give raft stiffnesses with --raft-omega1 W ..., not --set raft_omega1")
    raft_parameters(**overrides)  # validate names before the first solve
    results = {w1: solve_raft(raft_omega1=w1, method=args.method, **overrides) for w1 in omega1s}

    out: Path = args.out
    writers = {}
    for w1, res in results.items():
        writers[f"raft-{w1:g}.csv"] = power_csv_writer(res, n_interfaces=5)
    figs, plot_note = [], None
    if not args.no_plots:
        plt = _matplotlib()
        if plt is None:
            plot_note = "matplotlib is not installed (pip install 'vibropower[plot]'): no figures"
        else:
            from .plotting import RAFT_FIGURES, raft_figure

            for number, (_, curves) in RAFT_FIGURES.items():
                if all(c[0] in results for c in curves):
                    fig, _, _ = raft_figure(number, results)
                    figs.append(fig)
                    writers[f"figure{number}.png"] = figure_writer(fig)
    try:
        written = atomic_write_set(out, writers)
    finally:
        for fig in figs:
            plt.close(fig)
    _warnings_before_summary(args, plot_note)
    print(_raft_summary(results, dissipation_shares, out, written))
    return 0


def _raft_summary(results: dict, shares_of, out: Path, written: list[Path]) -> str:
    first = next(iter(results.values()))
    w = first.omega
    lines = [
        f"raft benchmark (the paper's section 6): {_plural(w.size, 'frequency', 'frequencies')}, "
        f"{w[0]:g} to {w[-1]:g} rad/s",
    ]
    for w1, res in results.items():
        P = res.interface_powers()
        i1, i5 = int(np.argmax(P[:, 0])), int(np.argmax(P[:, 4]))
        ordered = bool(np.all(P[:, 0] >= P[:, 2]) and np.all(P[:, 2] >= P[:, 4]))
        shares = shares_of(res)
        lines += [
            f"Omega1 = {w1:g} rad/s (solver {res.method}):",
            f"  input power P1 peak       {P[i1, 0]:.4g} W ({power_db(P[i1, 0]):.1f} dB re 1e-12 W)"
            f" at {w[i1]:.4g} rad/s",
            f"  transmitted power P5 peak {P[i5, 4]:.4g} W ({power_db(P[i5, 4]):.1f} dB re 1e-12 W)"
            f" at {w[i5]:.4g} rad/s",
            "  share of input power dissipated (over the sweep): "
            + ", ".join(
                f"{n} {round(100 * s, 1) + 0.0:.1f}%"
                for n, s in zip(res.names, shares, strict=True)
            ),
            f"  P1 >= P3 >= P5 at every frequency: {'yes' if ordered else 'NO'}",
        ]
    lines.append(f"wrote {', '.join(p.name for p in written)} to {out}/")
    return "\n".join(lines)


# -- run -----------------------------------------------------------------------------------
def _run_model(args) -> int:
    from ..io.atomic import atomic_write_set
    from ..io.model_file import load_model
    from ..io.output import interfaces_npz_writer, power_csv_writer

    if getattr(args, "lines", "independent") != "independent" and args.bands is None:
        raise InputError(f"--lines {args.lines} sets the band table's std columns: give "
                         "--bands too")
    spec = load_model(args.model)
    unit = args.unit or spec.unit
    args._unit = unit  # for the warnings main() prints after the run
    out: Path = args.out if args.out is not None else Path(f"{args.model.stem}-results")
    if spec.random is not None:
        return _run_random(args, spec, out, unit)
    result = spec.solve(method=args.method)
    if spec.assembly is not None:
        return _run_assembly(args, spec, result, out, unit)
    from ..systems.results import Result

    chain = spec.chain
    assert chain is not None and isinstance(result, Result)  # a chain file solves to a Result
    std = _tolerance_std(spec, args.method)
    writers = {
        "power.csv": power_csv_writer(result, unit=unit,
                                      std=None if std is None else std["interface"]),
        "interfaces.npz": interfaces_npz_writer(result),
    }
    for name, file in _contribution_files(args.contributions).items():
        writers[file] = _contributions_writer(
            result, name, _band_rad(args.band, unit)
        )
    if args.format == "netcdf":
        from ..io.export import netcdf_writer

        writers["results.nc"] = netcdf_writer(result)
    fig, plt, plot_note = _power_plot(args, result, writers, title=spec.title, unit=unit)
    band_fig = None
    try:
        band_fig = _band_writers(args, result, spec.title, writers, plt)
        written = atomic_write_set(out, writers)
    finally:
        if fig is not None:
            plt.close(fig)
        if band_fig is not None:
            plt.close(band_fig)
    P = result.interface_powers()
    i1 = int(np.argmax(P[:, 0]))
    n = len(chain)
    iN = int(np.argmax(P[:, n - 1]))
    w, u = (result.frequency_hz, "Hz") if unit == "hz" else (result.omega, "rad/s")
    last = (
        f"  power into the last substructure, P{n} into {chain.names[-1]!r}, peak "
        f"{P[iN, n - 1]:.4g} W ({power_db(P[iN, n - 1]):.1f} dB re 1e-12 W) at "
        f"{w[iN]:.4g} {u}\n"
        if n > 1
        else ""
    )
    _warnings_before_summary(args, plot_note)
    print(
        f"{spec.title}: {_plural(n, 'substructure')}, "
        f"{_plural(w.size, 'frequency', 'frequencies')} {w[0]:g} to {w[-1]:g} {u}, "
        f"case {result.case}, solver {result.method}\n"
        f"  input power P1 peak {P[i1, 0]:.4g} W ({power_db(P[i1, 0]):.1f} dB re 1e-12 W) "
        f"at {w[i1]:.4g} {u}\n"
        + last
        + _band_note(args, unit)
        + _tolerance_note(spec)
        + f"wrote {', '.join(p.name for p in written)} to {out}/"
    )
    return 0


def _tolerance_std(spec, method) -> dict | None:
    """The writers' ``std=`` under the model file's tolerances (and any FRF noise), or None.

    Keys ``"interface"`` (a chain's ``std(k)``), ``"part"`` (an assembly's ``std("input")``
    or ``std(name)``) and ``"dof"`` (``std("name.dof")``); each is a first-order standard
    deviation in W: one nominal solve (:func:`vibropower.uncertainty.nominal`: a result
    alone cannot give them, the tolerances need the models) and one adjoint per column.
    """
    if not spec.tolerances:
        return None
    from .. import uncertainty as vu

    tol, kw = spec.tolerances, spec.solve_kw(method)
    system = spec.assembly if spec.assembly is not None else spec.chain
    held: list = []

    def once():  # one nominal solve for every column (each was a solve of its own)
        if not held:
            held.append(vu.nominal(system, **kw))
        return held[0]

    if spec.assembly is not None:
        def part(ref: str):
            if ref == "input":
                return vu.input_power_std(once(), tolerances=tol)
            return vu.power_into_std(once(), ref, tolerances=tol)

        return {"part": part, "dof": lambda ref: vu.power_std(once(), ref, tolerances=tol)}
    return {"interface": lambda k: vu.power_std(once(), k, tolerances=tol)}


def _band_std(spec, args, result):
    """``name -> (nb,)`` standard deviations of an assembly part's band powers, first order
    (tolerances and FRF noise), for ``--bands``; None when nothing is uncertain."""
    if getattr(args, "bands", None) is None:
        return None
    from .. import uncertainty as vu
    from ..io.output import has_variance

    if spec.tolerances:  # solved once for every part's column
        system = vu.nominal(spec.assembly, **spec.solve_kw(args.method))
        kw = {"tolerances": spec.tolerances}
    elif has_variance(result):
        system, kw = result, {}
    else:
        return None
    lines = getattr(args, "lines", "independent")
    return lambda name: vu.band_power_std(system, name, args.bands, "mean", lines=lines,
                                          **kw)[1]


def _tolerance_note(spec) -> str:
    """The summary's line on the tolerances' ``_std`` columns ('' without tolerances)."""
    if not spec.tolerances:
        return ""
    return (f"  {_plural(len(spec.tolerances), 'parameter tolerance')} (and any FRF noise): "
            "first-order standard deviations in the _std columns, W\n")


def _power_plot(args, result, writers: dict, **kwargs):
    """``power.png`` into ``writers`` unless ``--no-plot``: ``(fig, plt, note)``."""
    from ..io.output import figure_writer

    if args.no_plot:
        return None, None, None
    plt = _matplotlib()
    if plt is None:
        return None, None, "matplotlib is not installed (pip install 'vibropower[plot]'): no plot"
    fig, _, _ = result.plot_power(**kwargs)
    writers["power.png"] = figure_writer(fig)
    return fig, plt, None


def _run_assembly(args, spec, result, out: Path, unit: str = "rad/s") -> int:
    from ..io.atomic import atomic_write_set
    from ..io.output import (
        dofs_npz_writer,
        dofs_power_csv_writer,
        parts_power_csv_writer,
    )

    std = _tolerance_std(spec, args.method)
    writers = {
        "power.csv": parts_power_csv_writer(result, unit=unit,
                                            std=None if std is None else std["part"]),
        "dofs.csv": dofs_power_csv_writer(result, unit=unit,
                                          std=None if std is None else std["dof"]),
        "dofs.npz": dofs_npz_writer(result),
    }
    if args.format == "netcdf":
        from ..io.export import netcdf_writer

        writers["results.nc"] = netcdf_writer(result)
    # the same table as a chain's, one row per DOF of the part
    for name, file in _contribution_files(args.contributions).items():
        writers[file] = _contributions_writer(
            result, name, _band_rad(args.band, unit)
        )
    fig, plt, plot_note = _power_plot(args, result, writers, title=spec.title, unit=unit)
    band_fig = None
    try:
        band_fig = _band_writers(args, result, spec.title, writers, plt, labels=result.names,
                                 band_std=_band_std(spec, args, result))
        written = atomic_write_set(out, writers)
    finally:
        if fig is not None:
            plt.close(fig)
        if band_fig is not None:
            plt.close(band_fig)
    w, u = (result.frequency_hz, "Hz") if unit == "hz" else (result.omega, "rad/s")
    p_in = result.input_power()
    i1 = int(np.argmax(p_in))
    absorbed = result.part_powers()
    top = int(np.argmax(np.max(absorbed, axis=0)))
    it = int(np.argmax(absorbed[:, top]))
    n = len(result.names)
    _warnings_before_summary(args, plot_note)
    print(
        f"{spec.title}: assembly of {_plural(n, 'substructure')}, "
        f"{_plural(w.size, 'frequency', 'frequencies')} {w[0]:g} to {w[-1]:g} {u}, "
        f"solver {result.method}\n"
        f"  input power at its peak over the sweep: {p_in[i1]:.4g} W "
        f"({power_db(p_in[i1]):.1f} dB re 1e-12 W) at {w[i1]:.4g} {u}\n"
        f"  most power absorbed by one part at its peak over the sweep: "
        f"{result.names[top]!r}, {absorbed[it, top]:.4g} W "
        f"({power_db(absorbed[it, top]):.1f} dB re 1e-12 W) at {w[it]:.4g} {u}\n"
        + _band_note(args, unit)
        + _tolerance_note(spec)
        + f"wrote {', '.join(p.name for p in written)} to {out}/"
    )
    return 0


def _run_random(args, spec, out: Path, unit: str) -> int:
    """An assembly file with random sources: mean power densities by part, power.csv."""
    from ..io.atomic import atomic_write_set
    from ..io.output import csv_writer
    from ..studies.random_excitation import AssemblyRandomResult, random_power

    for flag, given in (("--contributions", args.contributions), ("--bands", args.bands),
                        ("--format netcdf", args.format == "netcdf")):
        if given:
            raise InputError(f"{flag} is for deterministic runs; {spec.path.name} has random "
                             "sources (cross_spectrum): their run writes power.csv of mean "
                             "power densities")
    method = args.method or spec.method
    if method in ("emm", "eim"):
        raise InputError(f"{spec.path.name}: method {method!r} is a chain solver; an assembly "
                         "file takes 'auto', 'progressive' or 'direct'")
    rr = random_power(spec.assembly, spec.random.csd, at=list(spec.random.at),
                      method="direct" if method == "direct" else "auto")
    assert isinstance(rr, AssemblyRandomResult)  # an assembly's random result
    psd, p_in = rr.powers(), rr.input_power()
    if not (np.all(np.isfinite(psd)) and np.all(np.isfinite(p_in))):
        raise InputError(f"{spec.path.name}: the mean power densities are not finite: "
                         "nothing written")
    cols = ["omega_rad_s", *(["frequency_Hz"] if unit == "hz" else []), "input_psd",
            *(f"{n}_psd" for n in rr.names)]
    freq = [rr.omega, *([rr.omega / (2 * np.pi)] if unit == "hz" else [])]
    written = atomic_write_set(out, {"power.csv": csv_writer(
        cols, np.column_stack([*freq, p_in, psd]))})
    w, u = (rr.omega / (2 * np.pi), "Hz") if unit == "hz" else (rr.omega, "rad/s")
    top = int(np.argmax(np.max(psd, axis=0)))
    i1, it = int(np.argmax(p_in)), int(np.argmax(psd[:, top]))
    _warnings_before_summary(args)
    print(
        f"{spec.title}: assembly of {_plural(len(rr.names), 'substructure')}, random sources "
        f"{', '.join(spec.random.names)}, {_plural(w.size, 'frequency', 'frequencies')} "
        f"{w[0]:g} to {w[-1]:g} {u}\n"
        f"  mean input power density at its peak: {p_in[i1]:.4g} W per unit bandwidth at "
        f"{w[i1]:.4g} {u}\n"
        f"  most absorbed by one part: {rr.names[top]!r}, {psd[it, top]:.4g} W per unit "
        f"bandwidth at {w[it]:.4g} {u}\n"
        f"wrote {', '.join(p.name for p in written)} to {out}/"
    )
    return 0


def _file_part(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _contribution_files(names) -> dict[str, str]:
    """``--contributions`` name -> ``contributions-<name>.csv``; two names whose file
    names coincide (``'a b'`` and ``'a_b'``) are refused: one file would be lost."""
    files: dict[str, str] = {}
    for name in names:
        file = f"contributions-{_file_part(name)}.csv"
        other = next((n for n, f in files.items() if f == file and n != name), None)
        if other is not None:
            raise InputError(
                f"--contributions {other!r} and {name!r} would both be written to {file}: "
                "give one of them per run (or --out another directory)")
        files[name] = file
    return files


def _band_rad(band, unit: str) -> tuple[float, float] | None:
    """``--band LO HI`` of ``run``, given in the run's unit, as rad/s (None: the sweep)."""
    if band is None:
        return None
    lo, hi = (float(b) for b in band)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 <= lo < hi):
        raise InputError(f"--band {band[0]:g} {band[1]:g}: give 0 <= LO < HI, finite")
    scale = 2 * np.pi if unit == "hz" else 1.0
    return lo * scale, hi * scale


def _band_note(args, unit: str) -> str:
    if args.band is None or not args.contributions:
        return ""
    u = "Hz" if unit == "hz" else "rad/s"
    return f"  contributions: band means over {args.band[0]:g}-{args.band[1]:g} {u}\n"


def _contributions_writer(result, name: str, band):
    """CSV of :func:`vibropower.design.contributions` (validated now, written later)."""
    from ..design import contributions

    table = contributions(result, name, band=band)
    cols = ["path", "side", "mean_W", "share", "min_W", "max_W"]
    rows = [[str(table[c][i]) if c in ("path", "side") else f"{float(table[c][i]):.17g}"
             for c in cols] for i in range(len(table["path"]))]

    def write(fh) -> None:
        import csv
        import io

        text = io.StringIO()
        w = csv.writer(text, lineterminator="\n")
        w.writerow(cols)
        w.writerows(rows)
        fh.write(text.getvalue().encode("utf-8"))

    return write


# -- optimise ------------------------------------------------------------------------------
def _parse_vary(spec: str) -> tuple[str, tuple[float | None, float | None]]:
    parts = spec.split(":")
    if len(parts) == 1:
        return parts[0].strip(), (None, None)
    if len(parts) != 3:
        raise InputError(f"--vary {spec!r}: give PATH or PATH:LO:HI")
    try:
        lo, hi = (None if p.strip() == "" else float(p) for p in parts[1:])
    except ValueError:
        raise InputError(f"--vary {spec!r}: bounds must be numbers") from None
    if any(b is not None and not np.isfinite(b) for b in (lo, hi)):
        raise InputError(f"--vary {spec!r}: bounds must be finite numbers (leave one "
                         "empty for no bound)")
    if lo is not None and hi is not None and not lo <= hi:
        raise InputError(f"--vary {spec!r}: the lower bound must not exceed the upper")
    return parts[0].strip(), (lo, hi)


def _run_optimise(args) -> int:
    from ..design import MeanPower, minimize
    from ..design.model_params import ModelFileBuild
    from ..design.optimize import OutsideModelError
    from ..design.raft_design import equal_share_min_stiffness
    from ..io.atomic import atomic_write_all
    from ..io.output import figure_writer

    if args.maxiter < 1:
        raise InputError(f"--maxiter must be an integer >= 1, got {args.maxiter}")
    varied = [_parse_vary(v) for v in args.vary]
    seen: set[str] = set()
    for name, _ in varied:
        if name in seen:
            raise InputError(f"--vary {name!r} is given twice")
        seen.add(name)
    build = ModelFileBuild(args.model, [name for name, _ in varied])
    bounds = dict(varied)
    if (args.max_deflection is None) != (args.weight is None):
        raise InputError("--max-deflection and --weight go together")
    if args.max_deflection is not None:
        for opt_name, v in (("--max-deflection", args.max_deflection),
                            ("--weight", args.weight)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{opt_name} must be a finite number > 0, got {v:g}")
        counts = {name: build.isolator_count(name) for name in bounds}
        if all(c is None for c in counts.values()):
            raise InputError(
                "--max-deflection limits isolator stiffnesses, and no --vary is one "
                f"('<isolator set>.stiffness' or '.stiffness[i]'; varied: "
                f"{', '.join(bounds)})")
        for name in list(bounds):
            count = counts[name]
            if count is None:
                continue
            k_min = equal_share_min_stiffness(args.weight, count, args.max_deflection)
            lo, hi = bounds[name]
            lo = k_min if lo is None else max(lo, k_min)
            bounds[name] = (lo, hi)
            if hi is not None and lo > hi:
                raise InputError(f"--vary {name}: --max-deflection needs a stiffness of at "
                                 f"least {k_min:.6g}, above the upper bound {hi:g}")
    x0 = dict(build.x0)
    for name, (lo, hi) in bounds.items():  # a start outside its bounds: move it in
        if lo is not None and x0[name] < lo:
            x0[name] = lo
        if hi is not None and x0[name] > hi:
            x0[name] = hi
    target: int | str = args.objective
    if isinstance(target, str) and target.isdigit():
        target = int(target)
    band = None if args.band is None else tuple(args.band)
    objective = MeanPower(target, band=band, db=not args.watts)
    try:
        opt = minimize(build, x0, objective, bounds=bounds, options={"maxiter": args.maxiter},
                       **build.solve_kw)
    except OutsideModelError as exc:  # say it in --vary terms, naming the file's values
        moved = {k: v for k, v in exc.x.items() if v != build.x0[k]} or exc.x
        at = ", ".join(f"{k} = {v:.6g} (file {build.x0[k]:.6g})" for k, v in moved.items())
        loose = [k for k in moved if None in bounds.get(k, (None, None))] or list(moved)
        hint = " or ".join(f"'{k}:LO:HI'" for k in loose)
        raise InputError(f"the optimiser tried {at}, where the model fails: "
                         f"{exc.reason}; give --vary {hint} bounds within what the model "
                         "accepts") from None
    except InputError as exc:
        clipped = {k: v for k, v in x0.items() if v != build.x0[k]}
        if not clipped:
            raise
        at = ", ".join(f"{k} = {v:.6g} (file {build.x0[k]:.6g})" for k, v in clipped.items())
        raise InputError(f"the start moved into the --vary bounds, {at}, is refused by the "
                         f"model: {exc}") from None
    unit = "W" if args.watts else "dB re 1e-12 W"
    start = objective.value(build(build.x0).solve(**build.solve_kw))
    lines = [
        f"{build.title}: mean power into {args.objective!s} over "
        + ("the sweep" if band is None else f"{band[0]:g}-{band[1]:g} rad/s")
        + f", {len(x0)} parameters, {opt.message} ({len(opt.history)} evaluations)",
        f"  model file's design {start:.6g} {unit}",
        f"  optimum             {opt.value:.6g} {unit}"
        + (f"  ({start - opt.value:.2f} dB lower)" if not args.watts else ""),
    ]
    lines += [f"  {k} = {opt.x[k]:.6g} (file {build.x0[k]:.6g})" for k in opt.x]
    out: Path = args.out if args.out is not None else Path(f"{args.model.stem}-optimised")
    names = list(opt.x)
    header = "evaluation," + ",".join(f'"{n}"' for n in names) + ",objective\n"
    body = "".join(f"{i}," + ",".join(f"{x[n]:.17g}" for n in names) + f",{v:.17g}\n"
                   for i, (x, v) in enumerate(opt.history))
    def history(fh: IO[bytes]) -> None:
        fh.write((header + body).encode("utf-8"))

    writers: dict[str | os.PathLike, Callable[[IO[bytes]], None]] = {out / "history.csv": history}
    fig = plt = None
    if not args.no_plot:
        plt = _matplotlib()
        if plt is not None:
            fig, ax = plt.subplots(figsize=(8, 4.5))
            curves: list[tuple[Any, str]] = [
                (build(build.x0).solve(**build.solve_kw), "model file"),
                (opt.result, "optimised"),
            ]
            for res, label in curves:
                k = objective.terms(res.substructures)[0].interface + 1
                ax.semilogx(res.omega, power_db(res.power(k)), label=f"{label}: P{k}")
            if band is not None:
                ax.axvspan(*band, color="0.92", zorder=0)
            ax.set_xlabel("omega (rad/s)")
            ax.set_ylabel("power (dB re 1e-12 W)")
            ax.legend()
            writers[out / "spectra.png"] = figure_writer(fig)
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = atomic_write_all(writers)
    finally:
        if fig is not None and plt is not None:
            plt.close(fig)
    lines.append(f"wrote {', '.join(p.name for p in written)} to {out}/")
    _warnings_before_summary(args)
    print("\n".join(lines))
    return 0


_NUM = r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?"
_RAD_S = re.compile(rf"({_NUM}(?:(?:, | to |\.\.){_NUM})*) rad/s")


def in_hz(message: str) -> str:
    """``message`` with every ``<numbers> rad/s`` restated in Hz (``--unit hz`` warnings).

    >>> in_hz("non-passive at 2 frequencies (6.28319, 12.5664 rad/s)")
    'non-passive at 2 frequencies (1, 2 Hz)'
    """

    def convert(m: re.Match) -> str:
        return re.sub(
            _NUM,
            lambda n: f"{float(n.group()) / (2 * np.pi):.6g}",
            m.group(1),
        ) + " Hz"

    return _RAD_S.sub(convert, message)


def _band_writers(args, result, title: str, writers: dict, plt, labels=None,
                  band_std=None):
    """Add bands.csv (and bands.png when plotting) for ``--bands``; returns the figure.

    Columns: the chain's ``P1_W..`` or, with ``labels`` (an assembly's part names), the
    power into each part, ``<name>_W``; with ``band_std`` (``label -> (nb,)``) their
    ``_std`` columns and the bars' error bars.
    """
    if getattr(args, "bands", None) is None:
        return None
    from ..io.output import figure_writer, power_header
    from ..studies.bands import band_power, bands_csv_writer, plot_bands

    # the chain's interface powers, or the power into each of the assembly's parts
    P = result.interface_powers() if labels is None else result.part_powers()
    bp = band_power(result.omega, P, args.bands, how="mean")
    if bp.centres_hz.size == 0:
        raise InputError(f"--bands {args.bands}: the sweep covers no whole band")
    names = power_header(P.shape[1])[1:] if labels is None else [f"{n}_W" for n in labels]
    if band_std is not None and labels is not None:
        import dataclasses

        bp = dataclasses.replace(bp, std=np.column_stack([band_std(n) for n in labels]))
    writers["bands.csv"] = bands_csv_writer(bp, names)
    if plt is None:
        return None
    # Interfaces that carry no power (a blocked end) would be bars at -inf dB, lossless
    # parts of an assembly bars of round-off down to -3000 dB: as power.png, not drawn
    if labels is None:
        live = [j for j in range(P.shape[1]) if np.any(P[:, j] != 0)]
    else:
        from .plotting import absorbing_parts

        shown_parts = set(absorbing_parts(result))
        live = [j for j, n in enumerate(labels) if n in shown_parts]
    if not live:
        return None
    from ..studies.bands import BandPower

    sub = BandPower(bp.centres_hz, bp.lower_hz, bp.upper_hz, bp.values[:, live],
                    bp.coverage, bp.how, bp.labels,
                    None if bp.std is None else bp.std[:, live])
    shown = [f"P{j + 1}" if labels is None else labels[j] for j in live]
    fig, _, _ = plot_bands(sub, names=shown,
                           title=f"{title}: {args.bands} band mean power")
    writers["bands.png"] = figure_writer(fig)
    return fig


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
