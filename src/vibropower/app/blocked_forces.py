"""``vibropower blocked-forces CONFIG.toml``: blocked forces from measured files.

The configuration names the measured FRFs (indicator responses over interface forces)
and the operational responses, and how to invert (docs/sources.md, "From files: the
``blocked-forces`` command")::

    title = "pump on the test bench"   # optional
    [frf]
    file = "bench-frf.uff"             # UFF 58 FRFs, or a CSV with <rsp>|<ref>_re/_im columns
    responses = ["5:z", "6:z", ...]    # indicators and validation DOFs (rows)
    references = ["1:z", ...]          # the force DOFs (columns)
    [operational]
    spectrum = "running.csv"           # or cross_spectrum = "running-csd.csv" (random)
    [inverse]
    regularisation = "tikhonov"        # "tikhonov", "tsvd" or "none"
    parameter = "gcv-lcurve"           # the default; "gcv", "rgcv", "lcurve", "kfold",
                                       # "risk", "discrepancy" or a number
    validate = ["11:z"]                # held out, predicted from the forces
    frf_noise = 1e-12                  # optional: the FRFs' noise variance, (m/(N s))^2,
                                       # or {coherence = 0.98, averages = 40}

:func:`load_config` reads and checks it (every problem a one-line
:class:`~vibropower.core.errors.ModelFileError` naming the file, the table and the key);
:func:`run_config` inverts and returns the result files' writers and the summary, so
that the command writes nothing unless every step succeeded.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..core.errors import InputError, ModelFileError, VibropowerError
from ..core.files import special_kind
from ..core.frequency import rad_to_hz
from ..core.measured import FRF, FRF_QUANTITIES, CrossSpectrum, Spectrum, check_grids
from ..core.spectra import read_labelled_spectrum
from ..io._fields import REQUIRED, Table, type_name
from ..sources.inverse import (
    CONDITION_LIMIT,
    DEFAULT_RULE,
    RULES,
    BlockedForces,
    blocked_forces,
)

__all__ = ["BlockedForcesConfig", "load_config", "read_frf_csv", "run_config",
           "forces_csv_writer", "inverse_csv_writer", "plot_blocked_forces", "KEYS"]

Writer = Callable[[IO[bytes]], None]

#: Keys of each table of a blocked-forces configuration.
KEYS: dict[str, tuple[str, ...]] = {
    "": ("title", "frf", "operational", "inverse"),
    "frf": ("file", "responses", "references", "quantity"),
    "operational": ("spectrum", "cross_spectrum", "quantity", "amplitude", "convention"),
    "inverse": ("regularisation", "parameter", "validate", "choose_per", "condition_limit",
                "frf_noise"),
    "inverse.frf_noise": ("coherence", "averages"),
}
_UFF = (".uff", ".unv")


@dataclass(frozen=True)
class BlockedForcesConfig:
    """A blocked-forces configuration, read and checked: ready to invert.

    Attributes
    ----------
    path : pathlib.Path
        The configuration file.
    title : str
        Its ``title`` (default the file name).
    frf : vibropower.FRF
        Indicator (and validation) responses over the force DOFs, as mobility.
    responses : vibropower.Spectrum or vibropower.CrossSpectrum
        The operational responses (velocity).
    options : dict
        Keyword arguments of :func:`vibropower.blocked_forces` (``regularisation``,
        ``parameter``, ``validate``, ``choose_per``, ``condition_limit``, and
        ``frf_noise`` when the configuration gives it: a variance array ``(nf, M, n)``).
    """

    path: Path
    title: str
    frf: FRF
    responses: Spectrum | CrossSpectrum
    options: dict


def read_frf_csv(path: str | Path, responses, references, quantity: str = "mobility",
                 name: str | None = None) -> FRF:
    """FRFs from a CSV file: ``omega_rad_s`` or ``frequency_Hz``, then one pair of
    columns ``<response>|<reference>_re,<response>|<reference>_im`` per FRF.

    Parameters
    ----------
    path : path-like
        The file (or an ``.npz`` read as a spectrum file, its ``dofs`` the entries).
    responses, references : sequence of str
        The rows and columns to take, in this order; every pair must be in the file.
    quantity : {"mobility", "accelerance", "receptance"}
        What the file's values are.
    name : str, optional
        Default the file's stem.

    Raises
    ------
    InputError
        A column that is not an entry ``<response>|<reference>``, an entry missing or
        given twice, or what :func:`vibropower.core.spectra.read_labelled_spectrum`
        refuses (NaN, a bad grid, half a pair).
    """
    path = Path(path)
    w, v, cols = read_labelled_spectrum(path)
    entries: dict[tuple[str, str], np.ndarray] = {}
    for col, values in zip(cols, v.T, strict=True):
        rsp, bar, ref = col.partition("|")
        if not bar or not rsp or not ref:
            raise InputError(f"FRF file {path.name!r}: column {col!r} is not an FRF "
                             "'<response>|<reference>' (give pairs "
                             "'<response>|<reference>_re,<response>|<reference>_im')")
        if (rsp, ref) in entries:
            raise InputError(f"FRF file {path.name!r}: FRF {col!r} is given twice")
        entries[(rsp, ref)] = values
    rsp_l, ref_l = list(responses), list(references)
    missing = [f"{a}|{b}" for a in rsp_l for b in ref_l if (a, b) not in entries]
    if missing:
        raise InputError(f"FRF file {path.name!r}: {len(missing)} FRFs missing, first "
                         f"{missing[0]!r} (the file has {', '.join(cols)})"[:300])
    H = np.empty((w.size, len(rsp_l), len(ref_l)), dtype=complex)
    for i, a in enumerate(rsp_l):
        for j, b in enumerate(ref_l):
            H[:, i, j] = entries[(a, b)]
    return FRF(w, H, rsp_l, ref_l, quantity, path.stem if name is None else name)


def _labels(t: Table, key: str, default: Any = REQUIRED) -> list[str]:
    v = t.raw(key, default)  # a missing required key: "missing required key ..."
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v) or (
            not v and key != "validate"):
        raise ModelFileError(f"{t.where}: {key} must be an array of DOF labels (strings), "
                             f"got {type_name(v)} {v!r}"[:300])
    return list(v)


def _file(t: Table, key: str, base: Path) -> Path:
    rel = t.string(key)
    path = base / rel
    try:
        kind = special_kind(path)
    except OSError:
        raise ModelFileError(f"{t.where}: {key}: file {rel!r} not found (looked in "
                             f"{base})") from None
    if kind is not None:
        raise ModelFileError(f"{t.where}: {key}: {rel!r} is {kind}, not a regular file")
    return path


def _frf(top: Table, fname: str, base: Path) -> FRF:
    t = Table(top.raw("frf"), f"{fname}: [frf]", KEYS["frf"])
    path = _file(t, "file", base)
    responses, references = _labels(t, "responses"), _labels(t, "references")
    uff = path.suffix.lower() in _UFF
    if uff and "quantity" in t:
        raise ModelFileError(f"{t.where}: quantity is for a CSV file; a universal file "
                             "states its own (ordinate_spec_data_type)")
    quantity = t.string("quantity", "mobility", FRF_QUANTITIES)
    try:
        if uff:
            return FRF.from_uff(path, responses, references)
        return read_frf_csv(path, responses, references, quantity)
    except InputError as exc:
        raise ModelFileError(f"{t.where}: file: {exc}") from None


def _operational(top: Table, fname: str, base: Path) -> Spectrum | CrossSpectrum:
    t = Table(top.raw("operational"), f"{fname}: [operational]", KEYS["operational"])
    given = [k for k in ("spectrum", "cross_spectrum") if k in t]
    if len(given) != 1:
        raise ModelFileError(f"{t.where}: give exactly one of spectrum and cross_spectrum, "
                             f"got {' and '.join(given) or 'neither'}")
    key = given[0]
    path = _file(t, key, base)
    uff = path.suffix.lower() in _UFF
    for opt, ok in (("quantity", not uff), ("amplitude", uff and key == "spectrum"),
                    ("convention", uff and key == "cross_spectrum")):
        if opt in t and not ok:
            raise ModelFileError(f"{t.where}: {opt} does not apply to {key} {path.name!r}")
    quantity = t.string("quantity", "velocity", ("velocity", "acceleration", "displacement"))
    try:
        if key == "spectrum":
            out: Spectrum | CrossSpectrum = (
                Spectrum.from_uff(path, amplitude=t.string("amplitude", "peak",
                                                           ("peak", "rms")))
                if uff else Spectrum.from_csv(path, quantity=quantity))
        else:
            out = (CrossSpectrum.from_uff(path, convention=t.string(
                "convention", "rms", ("rms", "peak")))
                if uff else CrossSpectrum.from_csv(path, quantity=quantity))
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {key}: {exc}") from None
    if out.quantity != "velocity":
        raise ModelFileError(f"{t.where}: {key}: {path.name!r} holds forces: give the "
                             "measured responses (velocity, acceleration or displacement)")
    return out


def _inverse(top: Table, fname: str) -> dict:
    t = Table(top.raw("inverse", {}), f"{fname}: [inverse]", KEYS["inverse"])
    reg = t.string("regularisation", "tikhonov", ("tikhonov", "tsvd", "none"))
    raw = t.raw("parameter", None)
    parameter: str | float | None
    if raw is None:
        parameter = None if reg == "none" else DEFAULT_RULE
    elif isinstance(raw, str):
        parameter = t.string("parameter", choices=(DEFAULT_RULE, *RULES))
    elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
        parameter = raw
    else:
        raise ModelFileError(f"{t.where}: parameter must be one of "
                             f"{', '.join((DEFAULT_RULE, *RULES))} or a number, got "
                             f"{type_name(raw)} {raw!r}")
    if reg == "none" and parameter is not None:
        raise ModelFileError(f"{t.where}: parameter {parameter!r} is given with "
                             "regularisation = 'none': choose 'tikhonov' or 'tsvd'")
    limit = t.number("condition_limit", CONDITION_LIMIT)
    return {"regularisation": None if reg == "none" else reg, "parameter": parameter,
            "validate": _labels(t, "validate", []),
            "choose_per": t.string("choose_per", "frequency",
                                   ("frequency", "third-octave", "octave")),
            "condition_limit": limit}


def _frf_noise(top: Table, fname: str, frf: FRF) -> np.ndarray | None:
    """``[inverse] frf_noise``: the FRFs' noise variance ``E|dH_ij|^2`` as
    :func:`vibropower.blocked_forces` takes it, ``(nf, M, n)``; None when not given.

    A number is the variance of every FRF in mobility's unit squared, ``(m/(N s))^2``
    (the inverse works in mobility whatever the file's quantity); an inline table
    ``{coherence = g2, averages = n}`` estimates it per FRF and frequency from the FRF
    itself, ``(1 - g2) |H|^2 / (g2 n)`` (Bendat & Piersol's random error,
    :func:`vibropower.uncertainty.variance_from_coherence`): a relative error, the same
    in any quantity."""
    from ..core.frf_noise import variance_from_coherence

    t = Table(top.raw("inverse", {}), f"{fname}: [inverse]", KEYS["inverse"])
    raw = t.raw("frf_noise", None)
    if raw is None:
        return None
    shape = frf.H.shape
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        v = float(raw)
        if not np.isfinite(v) or v < 0:
            raise ModelFileError(f"{t.where}: frf_noise must be a variance >= 0 (the FRFs' "
                                 f"E|dH|^2, (m/(N s))^2), got {raw!r}")
        return np.full(shape, v)
    if not isinstance(raw, dict):
        raise ModelFileError(f"{t.where}: frf_noise must be a number (the FRFs' noise "
                             "variance E|dH|^2, (m/(N s))^2) or a table {coherence = ..., "
                             f"averages = ...}}, got {type_name(raw)} {raw!r}"[:300])
    n = Table(raw, f"{t.where}: frf_noise", KEYS["inverse.frf_noise"])
    g2, averages = n.number("coherence"), n.integer("averages")
    if not 0 < g2 <= 1:
        raise ModelFileError(f"{n.where}: coherence must be in (0, 1], got {g2!r}")
    if averages < 1:
        raise ModelFileError(f"{n.where}: averages must be an integer >= 1, got {averages}")
    return variance_from_coherence(frf.H, g2, averages)


def load_config(path: str | Path) -> BlockedForcesConfig:
    """Read and check a blocked-forces configuration and the files it names.

    Parameters
    ----------
    path : path-like
        The TOML file; the files it names are relative to it.

    Returns
    -------
    BlockedForcesConfig

    Raises
    ------
    ModelFileError
        One line naming the file, the table and the key at fault.
    """
    path = Path(path)
    try:
        kind = special_kind(path)
        if kind is not None:
            raise ModelFileError(f"{path}: the configuration is {kind}, not a regular file")
        text = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: configuration file not found") from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the configuration: {exc.strerror}") from None
    try:
        data = tomllib.loads(text.decode("utf-8-sig"))
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ModelFileError(f"{path}: arrays or tables nested too deeply") from None
    fname = path.name
    top = Table(data, fname, KEYS[""])
    for key in ("frf", "operational"):
        if key not in top:
            raise ModelFileError(f"{fname}: missing [{key}] table")
    title = top.string("title", fname)
    frf = _frf(top, fname, path.parent)
    responses = _operational(top, fname, path.parent)
    options = _inverse(top, fname)
    noise = _frf_noise(top, fname, frf)
    if noise is not None:
        options["frf_noise"] = noise
    _check_together(fname, frf, responses, options)
    return BlockedForcesConfig(path, title, frf, responses, options)


def _check_together(fname: str, frf: FRF, responses: Spectrum | CrossSpectrum,
                    options: dict) -> None:
    """The tables agree: one grid, every FRF response measured, validation DOFs among
    the FRF's responses (each refusal naming the tables)."""
    key = "cross_spectrum" if isinstance(responses, CrossSpectrum) else "spectrum"
    ops = f"[operational] {key}"
    try:
        check_grids(frf.omega, responses.omega, f"[frf] file {frf.name!r}",
                    f"{ops} {responses.name!r}")
    except InputError as exc:
        raise ModelFileError(f"{fname}: {exc}") from None
    missing = [d for d in frf.responses if d not in responses.dofs]
    if missing:
        raise ModelFileError(
            f"{fname}: {ops} {responses.name!r} has no response at "
            f"{', '.join(map(repr, missing))}, which [frf] responses names (it has "
            f"{', '.join(responses.dofs)})"[:300])
    unknown = [d for d in options["validate"] if d not in frf.responses]
    if unknown:
        raise ModelFileError(
            f"{fname}: [inverse]: validate names {', '.join(map(repr, unknown))}, not one of "
            f"[frf] responses ({', '.join(frf.responses)})"[:300])


def forces_csv_writer(bf: BlockedForces) -> Writer:
    """The blocked forces as CSV: ``omega_rad_s``, then ``<dof>_re,<dof>_im`` per force
    (N), or for a cross-spectrum ``<a>|<b>_re,<a>|<b>_im`` per entry of its upper
    triangle (N^2 per unit bandwidth); ``%.17g``.  The file is a spectrum file that
    ``[[source]] blocked_forces`` (or ``cross_spectrum``) reads back.

    Parameters
    ----------
    bf : vibropower.BlockedForces
        The forces.
    """
    from ..io.output import csv_writer

    cols, data = ["omega_rad_s"], [bf.omega]
    if bf.cross:
        n = len(bf.dofs)
        pairs = [(i, j) for i in range(n) for j in range(i, n)]
        for i, j in pairs:
            cols += [f"{bf.dofs[i]}|{bf.dofs[j]}_re", f"{bf.dofs[i]}|{bf.dofs[j]}_im"]
            data += [bf.values[:, i, j].real, bf.values[:, i, j].imag]
    else:
        for j, d in enumerate(bf.dofs):
            cols += [f"{d}_re", f"{d}_im"]
            data += [bf.values[:, j].real, bf.values[:, j].imag]
    return csv_writer(cols, np.column_stack(data))


def inverse_csv_writer(bf: BlockedForces) -> Writer:
    """Per frequency: ``omega_rad_s,frequency_Hz,condition,parameter,kept`` (the
    condition number of the indicator FRF matrix, the parameter chosen, the singular
    values kept).

    Parameters
    ----------
    bf : vibropower.BlockedForces
        The forces.
    """
    from ..io.output import csv_writer

    cond = np.where(np.isfinite(bf.condition), bf.condition, np.finfo(float).max)
    return csv_writer(["omega_rad_s", "frequency_Hz", "condition", "parameter", "kept"],
                      np.column_stack([bf.omega, rad_to_hz(bf.omega), cond, bf.parameter,
                                       bf.kept]))


def _text_writer(text: str) -> Writer:
    def write(fh: IO[bytes]) -> None:
        fh.write((text + "\n").encode("utf-8"))

    return write


def _db(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.maximum(x, 1e-300))


def plot_blocked_forces(bf: BlockedForces, title: str = ""):
    """A figure of the inverse: force levels, condition number and, with held-out
    DOFs, the validation error per third-octave band.

    Parameters
    ----------
    bf : vibropower.BlockedForces
        The forces.
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    v = bf.validation
    rows = 3 if v is not None and len(v.bands) else 2
    fig, axes = plt.subplots(rows, 1, figsize=(7.5, 2.6 * rows + 0.6), squeeze=False)
    ax = axes[:, 0]
    hz = rad_to_hz(bf.omega)
    level = (np.diagonal(bf.values, axis1=1, axis2=2).real if bf.cross
             else 0.5 * np.abs(bf.values) ** 2)  # mean square of a peak amplitude
    for j, d in enumerate(bf.dofs):
        ax[0].semilogx(hz, _db(level[:, j]), label=d)
    ax[0].set_ylabel("force level, dB re 1 N^2" + (" per unit bandwidth" if bf.cross else ""))
    ax[0].legend(fontsize=7, ncol=min(4, len(bf.dofs)))
    cond = np.where(np.isfinite(bf.condition), bf.condition, np.nan)
    ax[1].loglog(hz, cond, "k-")
    ax[1].set_ylabel("condition number")
    if rows == 3:
        assert v is not None
        x = np.arange(len(v.bands))
        width = 0.8 / len(v.dofs)
        for j, d in enumerate(v.dofs):
            ax[2].bar(x + (j - (len(v.dofs) - 1) / 2) * width, v.error_db[:, j], width, label=d)
        ax[2].set_xticks(x, v.bands, rotation=90, fontsize=7)
        ax[2].set_ylabel("validation error, dB")
        ax[2].set_xlabel("third-octave band, Hz")
        ax[2].legend(fontsize=7)
    for a in ax[:2]:
        a.set_xlabel("frequency, Hz")
        a.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def _range(x: np.ndarray, fmt: str = ".3g") -> str:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return "-"
    lo, hi = x.min(), x.max()
    if fmt == "d":
        lo, hi = int(lo), int(hi)
    return f"{lo:{fmt}}" if lo == hi else f"{lo:{fmt}}..{hi:{fmt}}"


def run_config(cfg: BlockedForcesConfig, plot: bool = True) -> tuple[dict[str, Writer], str,
                                                                        Any]:
    """Invert ``cfg``: the result files' writers, the summary and the figure (or None).

    Parameters
    ----------
    cfg : BlockedForcesConfig
        The configuration.
    plot : bool
        Draw ``blocked-forces.png``.

    Returns
    -------
    writers : dict
        File name -> writer: ``blocked-forces.csv``, ``inverse.csv``,
        ``validation.csv`` (with held-out DOFs) and ``blocked-forces.png``.
    summary : str
        Lines for the terminal (the condition number, the parameter chosen, the
        validation error per band, each as its range over the sweep).
    figure : matplotlib.figure.Figure or None
        To be closed by the caller once written.

    Raises
    ------
    VibropowerError
        What :func:`vibropower.blocked_forces` refuses, prefixed with the file's name.
    """
    opts = dict(cfg.options)
    try:
        bf = blocked_forces(cfg.frf, cfg.responses, **opts)
    except VibropowerError as exc:  # the same kind of error, saying which file
        try:
            named = type(exc)(f"{cfg.path.name}: {exc}")
        except TypeError:  # an error class with arguments of its own: as it is
            raise exc from None
        raise named from None
    finite = np.isfinite(bf.values)
    if not np.all(finite):  # the writers never write a non-finite number
        raise InputError(f"{cfg.path.name}: the blocked forces are not finite at "
                         f"{int(np.sum(~np.all(finite.reshape(finite.shape[0], -1), 1)))} "
                         "frequencies: nothing written")
    writers: dict[str, Writer] = {"blocked-forces.csv": forces_csv_writer(bf),
                                  "inverse.csv": inverse_csv_writer(bf)}
    if bf.validation is not None:
        writers["validation.csv"] = _text_writer(bf.validation.table())
    hz = rad_to_hz(bf.omega)
    kind = "force cross-spectra" if bf.cross else "blocked forces"
    lines = [f"{cfg.title}: {len(bf.dofs)} {kind} ({', '.join(bf.dofs)}) from "
             f"{len(bf.indicators)} indicators, {hz.size} frequencies {hz[0]:.4g} to "
             f"{hz[-1]:.4g} Hz",
             f"  condition number of the indicator FRF matrix: {_range(bf.condition)} "
             f"(median {np.median(bf.condition):.3g})"]
    if bf.regularisation is None:
        lines.append("  no regularisation (the pseudo-inverse)")
    else:
        how = ("given" if bf.rule == "given" else f"by {bf.rule}"
               + ("" if bf.choose_per == "frequency" else f" per {bf.choose_per} band"))
        if bf.regularisation == "tikhonov":
            rel = bf.parameter / bf.singular_values[:, 0]
            lines.append(f"  tikhonov, lambda {how}: lambda / s_max {_range(rel)}; singular "
                         f"values kept {_range(bf.kept, 'd')} of {bf.singular_values.shape[1]}")
        else:
            lines.append(f"  tsvd, singular values kept {how}: {_range(bf.kept, 'd')} of "
                         f"{bf.singular_values.shape[1]}")
    if "frf_noise" in cfg.options:
        lines.append("  compensated for the FRF noise's attenuation ([inverse] frf_noise: "
                     "errors in variables)")
    v = bf.validation
    if v is not None:
        lines.append(f"  validation at {', '.join(v.dofs)}: error {_range(v.error_db, '.1f')} "
                     f"dB, level difference {_range(v.level_db, '+.1f')} dB over "
                     f"{len(v.bands)} third-octave bands")
    else:
        lines.append("  no validation (give [inverse] validate = [...] to hold indicators out)")
    fig = None
    if plot:
        fig = plot_blocked_forces(bf, cfg.title)
        from ..io.output import figure_writer

        writers["blocked-forces.png"] = figure_writer(fig)
    return writers, "\n".join(lines), fig
