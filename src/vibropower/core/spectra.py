"""Excitation spectra from files: force or velocity amplitudes over frequency.

A spectrum file gives one complex peak amplitude per DOF at each of its frequencies:

``.csv``
    A header row, then one row per frequency.  The first column is ``omega_rad_s``
    (rad/s) or ``frequency_Hz`` (Hz); then either ``r`` columns of real values, or ``2 r``
    columns in pairs ``<name>_re,<name>_im`` (real and imaginary parts, side by side in
    either order).  A ``_re`` or ``_im`` column without its partner beside it is refused,
    naming it, rather than read as a DOF of its own.
``.npz``
    ``omega`` (rad/s) or ``frequency_hz`` (Hz), shape ``(nf_data,)``, and ``value``, shape
    ``(nf_data,)`` or ``(nf_data, r)``, real or complex.  Read with pickles refused.

The values are interpolated onto the analysis grid in real and imaginary parts (a force
spectrum is a smooth load, not a resonant FRF); a grid equal to the file's (relative
1e-9) is taken as it is.  Frequencies outside the file's range are refused, not
extrapolated: an excitation known only over part of the sweep is an input error.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from .errors import InputError
from .files import special_kind

__all__ = ["read_spectrum", "read_labelled_spectrum", "read_cross_spectrum",
           "spectrum_on_grid"]

GRID_RTOL = 1e-9


def read_spectrum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(omega, value)`` of a spectrum file: rad/s ``(nf,)`` and complex ``(nf, r)``.

    Parameters
    ----------
    path : path-like
        The spectrum file.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it.
    """
    w, v, _ = read_labelled_spectrum(path)
    return w, v


def read_labelled_spectrum(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(omega, value, names)`` of a spectrum file, as :func:`read_spectrum`, with a name
    per value column: a CSV's column names (a pair ``<name>_re,<name>_im`` gives
    ``<name>``), an ``.npz``'s string array ``dofs`` or else ``"1"``, ``"2"``, ...

    Parameters
    ----------
    path : path-like
        The spectrum file.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it.
    """
    path = Path(path)
    name = path.name
    names: list[str] | None = None
    try:
        kind = special_kind(path)
    except OSError:
        raise InputError(f"spectrum file {name!r} not found (looked in {path.parent})") from None
    if kind is not None:
        raise InputError(f"spectrum file {str(path)!r} is {kind}, not a regular file")
    if name.endswith(".npz"):
        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                key = "omega" if "omega" in files else "frequency_hz"
                if key not in files or "value" not in files:
                    raise InputError(
                        f"spectrum file {name!r} needs arrays 'omega' (or 'frequency_hz') and "
                        f"'value'; it holds {', '.join(sorted(files)) or 'nothing'}"
                    )
                w = np.asarray(z[key], dtype=float)
                v = np.asarray(z["value"])
                names = ([str(d) for d in np.atleast_1d(z["dofs"])] if "dofs" in files
                         else None)
        except InputError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"cannot read spectrum file {name!r}: {exc}") from None
        if key == "frequency_hz":
            w = 2 * np.pi * w
        if v.dtype.kind not in "iufc":
            raise InputError(f"spectrum file {name!r}: 'value' must be numeric")
        v = v.astype(complex)
    elif name.endswith(".csv"):
        try:
            # utf-8-sig: a BOM (Excel's "CSV UTF-8") is no part of the first name
            with open(path, encoding="utf-8-sig") as fh:
                header = [h.strip() for h in fh.readline().strip().split(",")]
            table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read spectrum file {name!r}: {exc}") from None
        if table.shape[1] != len(header) or len(header) < 2:
            raise InputError(
                f"spectrum file {name!r}: {len(header)} header names for {table.shape[1]} "
                "columns (need a frequency column and at least one value column)"
            )
        if header[0] not in ("omega_rad_s", "frequency_Hz"):
            raise InputError(
                f"spectrum file {name!r}: first column must be omega_rad_s or frequency_Hz, "
                f"got {header[0]!r}"
            )
        w = table[:, 0] * (2 * np.pi if header[0] == "frequency_Hz" else 1.0)
        cols = header[1:]
        v = _csv_values(name, cols, table[:, 1:])
        # pairs <name>_re,<name>_im give one DOF each, named by the pair's first column
        names = cols if v.shape[1] == len(cols) else [c[:-3] for c in cols[::2]]
    else:
        raise InputError(f"spectrum file {name!r}: give a .csv or .npz file")
    if v.ndim == 1:
        v = v[:, None]
    if w.ndim != 1 or v.ndim != 2 or v.shape[0] != w.size or w.size == 0:
        raise InputError(
            f"spectrum file {name!r}: values of shape {v.shape} do not fit {w.size} frequencies"
        )
    if not (np.all(np.isfinite(w)) and np.all(w > 0) and np.all(np.diff(w) > 0)):
        raise InputError(f"spectrum file {name!r}: frequencies must be finite, > 0, increasing")
    if not np.all(np.isfinite(v)):
        raise InputError(f"spectrum file {name!r}: values must be finite")
    if names is None or len(names) != v.shape[1]:
        names = [str(j + 1) for j in range(v.shape[1])]
    return w, v, names


def read_cross_spectrum(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """``(omega, S, dofs)`` of a cross-spectrum file: rad/s ``(nf,)``, complex ``(nf, n, n)``.

    ``.csv``: a spectrum file (see :func:`read_labelled_spectrum`) whose value columns are
    pairs ``<a>|<b>_re,<a>|<b>_im``, the entry ``S[a, b]``; an entry given one way only
    is filled the other by ``S[b, a] = conj(S[a, b])``, one given neither way is refused.
    ``.npz``: ``omega`` (or ``frequency_hz``), ``S`` ``(nf, n, n)`` and ``dofs``.

    Parameters
    ----------
    path : path-like
        The file.

    Raises
    ------
    InputError
        Naming the file and what is wrong with it.
    """
    path = Path(path)
    name = path.name
    if name.endswith(".npz"):
        try:
            kind = special_kind(path)
        except OSError:
            raise InputError(f"spectrum file {name!r} not found (looked in "
                             f"{path.parent})") from None
        if kind is not None:
            raise InputError(f"spectrum file {str(path)!r} is {kind}, not a regular file")
        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                key = "omega" if "omega" in files else "frequency_hz"
                if not {key, "S", "dofs"} <= files:
                    raise InputError(
                        f"cross-spectrum file {name!r} needs arrays 'omega' (or "
                        f"'frequency_hz'), 'S' and 'dofs'; it holds "
                        f"{', '.join(sorted(files)) or 'nothing'}")
                w = np.asarray(z[key], dtype=float) * (2 * np.pi if key == "frequency_hz" else 1)
                S = np.asarray(z["S"])
                dofs = [str(d) for d in np.atleast_1d(z["dofs"])]
        except InputError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"cannot read spectrum file {name!r}: {exc}") from None
        if S.dtype.kind not in "iufc" or S.ndim != 3 or S.shape[0] != w.size:
            raise InputError(f"cross-spectrum file {name!r}: 'S' must be numbers of shape "
                             f"(nf, n, n) with nf = {w.size}, got {S.shape}")
        return w, S.astype(complex), dofs
    w, v, names = read_labelled_spectrum(path)
    pairs = []
    for col in names:
        a, bar, b = col.partition("|")
        if not bar or not a or not b:
            raise InputError(f"cross-spectrum file {name!r}: column {col!r} is not an entry "
                             "'<a>|<b>' (give pairs '<a>|<b>_re,<a>|<b>_im')")
        pairs.append((a, b))
    dofs = list(dict.fromkeys(lab for pair in pairs for lab in pair))
    n = len(dofs)
    S = np.full((w.size, n, n), np.nan + 0j)
    for (a, b), col in zip(pairs, v.T, strict=True):
        i, j = dofs.index(a), dofs.index(b)
        S[:, i, j] = col
        if np.isnan(S[0, j, i].real):
            S[:, j, i] = col.conj()
    missing = [(a, b) for a in dofs for b in dofs if np.isnan(S[0, dofs.index(a),
                                                               dofs.index(b)].real)]
    if missing:
        raise InputError(f"cross-spectrum file {name!r}: {len(missing)} entries missing, first "
                         f"{missing[0][0]}|{missing[0][1]} (nor its conjugate given)")
    return w, S, dofs


def _csv_values(name: str, cols: list[str], table: np.ndarray) -> np.ndarray:
    """The value columns of a spectrum CSV as complex ``(nf, r)``: real columns, or pairs
    ``<name>_re`` and ``<name>_im`` side by side in either order; a column of a pair
    without its partner, or a real column among pairs, is refused, naming it."""
    parts = [c[:-3] if c.endswith(("_re", "_im")) else None for c in cols]
    if all(p is None for p in parts):
        return table.astype(complex)
    hint = ("give each DOF as a pair <name>_re,<name>_im side by side (either order), or "
            "every column real")
    real = [c for c, p in zip(cols, parts, strict=True) if p is None]
    if real:
        raise InputError(f"spectrum file {name!r}: column {real[0]!r} is real among "
                         f"_re/_im columns: {hint}")
    if len(cols) % 2:
        raise InputError(f"spectrum file {name!r}: column {cols[-1]!r} has no partner: {hint}")
    out = np.empty((table.shape[0], len(cols) // 2), dtype=complex)
    for j in range(0, len(cols), 2):
        a, b = cols[j], cols[j + 1]
        if parts[j] != parts[j + 1] or a[-3:] == b[-3:]:
            raise InputError(f"spectrum file {name!r}: columns {a!r} and {b!r} (columns "
                             f"{j + 2} and {j + 3}) are not one DOF's pair: {hint}")
        re_, im_ = (j, j + 1) if a.endswith("_re") else (j + 1, j)
        out[:, j // 2] = table[:, re_] + 1j * table[:, im_]
    return out


def spectrum_on_grid(path: str | Path, omega: np.ndarray, size: int | None = None) -> np.ndarray:
    """A spectrum file's values on ``omega`` (rad/s): complex ``(nf, r)``.

    ``size``, if given, is the number of DOFs the values must have.

    Parameters
    ----------
    path : path-like
        The spectrum file.
    omega : numpy.ndarray
        Angular frequencies, rad/s, shape ``(nf,)``.
    size : int, optional
        Number of DOFs the values must have.
    """
    name = Path(path).name
    w_data, v = read_spectrum(path)
    omega = np.asarray(omega, dtype=float)
    if size is not None and v.shape[1] != size:
        raise InputError(
            f"spectrum file {name!r} has {v.shape[1]} value columns but the interface has "
            f"{size} DOFs"
        )
    if w_data.shape == omega.shape and np.allclose(w_data, omega, rtol=GRID_RTOL, atol=0):
        return v
    lo, hi = w_data[0] * (1 - GRID_RTOL), w_data[-1] * (1 + GRID_RTOL)
    if omega[0] < lo or omega[-1] > hi:
        raise InputError(
            f"spectrum file {name!r} covers {w_data[0]:.6g}..{w_data[-1]:.6g} rad/s, not the "
            f"sweep's {omega[0]:.6g}..{omega[-1]:.6g} rad/s"
        )
    out = np.empty((omega.size, v.shape[1]), dtype=complex)
    for j in range(v.shape[1]):  # per DOF, each vectorised over frequency
        out[:, j] = np.interp(omega, w_data, v[:, j].real) + 1j * np.interp(
            omega, w_data, v[:, j].imag
        )
    return out
