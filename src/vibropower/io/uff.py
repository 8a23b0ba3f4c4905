"""Measured FRFs in and results out as universal files, dataset 58 (via pyuff).

Reading (:func:`read_uff`, :meth:`vibropower.Substructure.from_uff`)
    Every dataset 58 of function type 4 (FRF) with abscissa in Hz (specific data type 18)
    and a force denominator (13) is one entry ``Y[rsp, ref]``.  The response and
    reference DOFs become labels ``"<node>:<dir>"``, ``dir`` in ``x, y, z, rx, ry, rz``
    (UFF direction codes 1-6); a negative direction code (``-3``, the -z direction) flips
    the sign of the entry so that every label means the positive direction.  The
    ordinate (specific data type 8 displacement, 11 velocity, 12 acceleration) is
    converted to mobility ``V / F`` with ``exp(+j omega t)``: ``Y = j omega H`` from a
    receptance, ``Y = A / (j omega)`` from an accelerance.  Units are applied where the
    file states them (:func:`frf_units`): a dataset's axis unit labels (``g``, ``mm/s``,
    ``m/s^2``, ``lbf``, ``g/N`` ...; ``NONE`` or blank for none) first, else the unit
    system of the last dataset 164 before it (file values divided by its length and
    force factors), else SI; a label vibropower does not know, or one whose quantity
    is not the dataset's, is refused, naming it.  Ordinates must be complex
    (``ord_data_type`` 5 or 6): real ones (2 or 4, a magnitude-only export) are
    refused, as is a dataset holding fewer or more points than its header says (a
    truncated file).  A first line at
    0 Hz (the DC line of an FFT-based measurement) is left out: grids are > 0 Hz.  A
    scalar DOF (direction code 0) is labelled as :func:`write_uff` wrote it (the label
    in the id line, so a written substructure reads back), else by its node alone.
Writing (:func:`write_uff`)
    A substructure's mobility (function type 4, velocity over force), or a result's
    interface velocities and forces (function type 0, general: pyuff writes no type 12
    spectrum), one dataset per entry;
    binary (58b) by default, which stores float64 exactly (ASCII keeps 12 digits of the
    data and only 6 of an uneven abscissa).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import providers
from ..core.errors import InputError, NumericalWarning
from ..core.files import special_kind
from ..core.frequency import as_omega, hz_to_rad, rad_to_hz

__all__ = ["read_uff", "read_uff_spectra", "UffFrf", "uff_substructure", "uff_frf",
           "resample", "write_uff", "DIRECTIONS"]

#: UFF direction codes 1..6 and their label names.
DIRECTIONS = {1: "x", 2: "y", 3: "z", 4: "rx", 5: "ry", 6: "rz"}
_CODES = {v: k for k, v in DIRECTIONS.items()}
_ORDINATE = {8: "displacement", 11: "velocity", 12: "acceleration"}
#: Relative tolerance to which the datasets of one file must share a frequency grid.
GRID_RTOL = 1e-9

#: Standard gravity, m/s^2 (an ordinate in g).
G_N = 9.80665
#: Length units of axis labels, m.
_LENGTHS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "micron": 1e-6, "nm": 1e-9,
            "in": 0.0254, "inch": 0.0254, "ft": 0.3048}
#: Force units of axis labels, N.
_FORCES = {"n": 1.0, "kn": 1e3, "mn": 1e-3, "lbf": 4.4482216152605, "lb": 4.4482216152605,
           "kgf": G_N}


def _numerators() -> dict:
    """Axis labels of a response: label -> (quantity, factor to SI)."""
    out = {}
    for name, f in _LENGTHS.items():
        out[name] = ("displacement", f)
        for per_s in ("/s", "/sec", "s^-1"):
            out[name + per_s] = ("velocity", f)
        for per_s2 in ("/s^2", "/s2", "/s/s", "/sec^2", "/sec2", "s^-2"):
            out[name + per_s2] = ("acceleration", f)
    for g in ("g", "gn", "g0"):
        out[g] = ("acceleration", G_N)
    return out


_NUMERATORS = _numerators()
#: Abscissa labels of a frequency axis: label -> factor to Hz.
_FREQUENCIES = {"hz": 1.0, "1/s": 1.0, "khz": 1e3, "rad/s": 1.0 / (2.0 * np.pi)}


def _pyuff():
    try:
        import pyuff
    except ImportError:  # pragma: no cover - pyuff is a dependency
        raise InputError(
            "reading universal files needs pyuff: pip install pyuff (or vibropower[uff])"
        ) from None
    return pyuff


def label(node: int, direction: int, where: str = "universal file",
          written: str | None = None) -> tuple[str, float]:
    """``("<node>:<dir>", sign)`` of a UFF node and direction code (sign -1 for negative).

    Direction code 0 (scalar) is labelled ``written`` (the label :func:`write_uff` kept
    in the dataset's id line) or else ``"<node>"``."""
    if int(direction) == 0:
        return (str(int(node)) if written is None else written), 1.0
    d = abs(int(direction))
    if d not in DIRECTIONS:
        raise InputError(f"{where}: UFF direction code {direction!r} is not one of 0 "
                         "(scalar) or +-1..6 (x..rz)")
    return f"{int(node)}:{DIRECTIONS[d]}", (-1.0 if direction < 0 else 1.0)


#: The id line :func:`write_uff` gives a substructure's FRF: ``"name: rsp / ref"``.
_ID = re.compile(r"^.*: (?P<rsp>[^/]+) / (?P<ref>[^/]+)$")


def parse_label(text: str) -> tuple[int, int]:
    """``"12:rz"`` -> ``(12, 6)``; for writing labels back as node and direction code."""
    m = re.fullmatch(r"\s*(\d+)\s*:\s*(x|y|z|rx|ry|rz)\s*", str(text))
    if not m:
        raise InputError(f"DOF label {text!r} is not of the form '<node>:<dir>' (dir x..rz)")
    return int(m.group(1)), _CODES[m.group(2)]


def _as_path(path, where: str) -> Path:
    if isinstance(path, (str, bytes)) or hasattr(path, "__fspath__"):
        try:
            return Path(path.decode() if isinstance(path, bytes) else path)
        except (TypeError, ValueError, UnicodeDecodeError):
            pass
    raise InputError(f"{where}: the path must be a file name (str or path-like), got "
                     f"{type(path).__name__}")


def _labels(value, what: str, where: str) -> list:
    """A sequence of DOF labels (strings), or a one-line error (a bare string is one)."""
    if isinstance(value, str) or not isinstance(value, (list, tuple, np.ndarray)) or not all(
            isinstance(v, str) for v in value):
        raise InputError(f"{where}: {what} must be a sequence of DOF labels (e.g. "
                         f"['1:z']), got {value!r}"[:200])
    return list(value)


def _flag(value, what: str, where: str) -> bool:
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, int) and value in (0, 1)):
        return bool(value)
    raise InputError(f"{where}: {what} must be True or False, got {value!r}")


@dataclass(frozen=True)
class UffFrf:
    """The FRFs of one universal file, as mobility.

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, shape ``(nf,)``.
    entries : dict
        ``(response label, reference label) -> mobility`` (complex, ``(nf,)``, m s^-1 N^-1).
    path : pathlib.Path
    """

    omega: np.ndarray
    entries: dict
    path: Path

    @property
    def labels(self) -> tuple[str, ...]:
        """Every DOF label that appears, sorted."""
        return tuple(sorted({lab for pair in self.entries for lab in pair}))

    def matrix(self, dofs, reciprocity: bool = False) -> np.ndarray:
        """Mobility ``(nf, n, n)`` over ``dofs`` (labels, rows and columns in this order).

        A missing ``Y[i, j]`` is taken as the measured ``Y[j, i]`` only with
        ``reciprocity=True`` (Maxwell-Betti: a passive linear structure has a symmetric
        mobility); otherwise any missing entry is an :class:`InputError` naming it.

        Parameters
        ----------
        dofs : sequence of str
            DOF labels ``"<node>:<dir>"``.
        reciprocity : bool
            Fill a missing ``Y[i, j]`` from ``Y[j, i]``.
        """
        dofs = _labels(dofs, "dofs", self.path.name)
        reciprocity = _flag(reciprocity, "reciprocity", self.path.name)
        if len(set(dofs)) != len(dofs):
            raise InputError(f"{self.path.name}: a DOF is given twice in {dofs}")
        known = set(self.labels)
        for d in dofs:
            if d not in known:
                raise InputError(
                    f"{self.path.name}: no FRF involves DOF {d!r} (the file has "
                    f"{', '.join(sorted(known))})"
                )
        n = len(dofs)
        y = np.empty((self.omega.size, n, n), dtype=complex)
        missing = []
        for i, a in enumerate(dofs):
            for j, b in enumerate(dofs):
                if (a, b) in self.entries:
                    y[:, i, j] = self.entries[(a, b)]
                elif reciprocity and (b, a) in self.entries:
                    y[:, i, j] = self.entries[(b, a)]
                else:
                    missing.append((a, b))
        if missing:
            a, b = missing[0]
            hint = (
                " (its reciprocal is measured: pass reciprocity=True to fill it)"
                if (b, a) in self.entries
                else ""
            )
            raise InputError(
                f"{self.path.name}: {len(missing)} FRFs missing, first response {a!r} / "
                f"reference {b!r}{hint}"
            )
        return y


    def rectangular(self, responses, references) -> np.ndarray:
        """Mobility ``(nf, n_resp, n_ref)``: row ``i`` response ``responses[i]``, column
        ``j`` reference ``references[j]``; every entry must be in the file (a missing one
        is an :class:`InputError` naming it and how many are missing).

        Parameters
        ----------
        responses, references : sequence of str
            DOF labels ``"<node>:<dir>"``.
        """
        name = self.path.name
        rsp = _labels(responses, "responses", name)
        ref = _labels(references, "references", name)
        for what, labs in (("response", rsp), ("reference", ref)):
            have = {pair[0 if what == "response" else 1] for pair in self.entries}
            unknown = [lab for lab in labs if lab not in have]
            if unknown:
                raise InputError(
                    f"{name}: no FRF has {what} {', '.join(map(repr, unknown))} (its "
                    f"{what}s are {', '.join(sorted(have))})"[:300])
        missing = [(a, b) for a in rsp for b in ref if (a, b) not in self.entries]
        if missing:
            a, b = missing[0]
            raise InputError(f"{name}: {len(missing)} FRFs missing, first response {a!r} / "
                             f"reference {b!r}")
        y = np.empty((self.omega.size, len(rsp), len(ref)), dtype=complex)
        for i, a in enumerate(rsp):
            for j, b in enumerate(ref):
                y[:, i, j] = self.entries[(a, b)]
        return y


def _normal(label) -> str:
    """An axis unit label, comparable: lower case, no blanks or brackets, ``**`` and
    ``²`` as ``^2``, ``µ`` as ``u``; ``""`` for none (blank or ``NONE``)."""
    t = str(label if label is not None else "").strip()
    t = t.replace("**", "^").replace("\u00b2", "^2").replace("\u00b5", "u")
    t = t.replace("\u03bc", "u")
    t = "".join(c for c in t if not c.isspace() and c not in "()[]").lower()
    return "" if t in ("", "none") else t


def frf_units(s: dict, system: dict | None, where: str) -> tuple[float, float]:
    """``(factor, abscissa factor)``: an FRF dataset's ordinate times ``factor`` is in
    SI (m, m/s or m/s^2 per N), its abscissa times the other in Hz.

    Parameters
    ----------
    s : dict
        The dataset 58, as pyuff reads it.
    system : dict or None
        The last dataset 164 before it (its ``length`` and ``force`` factors: a file
        value divided by them is SI), or None.
    where : str
        Context for messages.
    """
    kind = _ORDINATE.get(int(s.get("ordinate_spec_data_type") or 0), "")
    num_lab = _normal(s.get("ordinate_axis_units_lab"))
    den_lab = _normal(s.get("orddenom_axis_units_lab"))
    raw_num = str(s.get("ordinate_axis_units_lab", "")).strip()
    raw_den = str(s.get("orddenom_axis_units_lab", "")).strip()
    if "/" in num_lab and num_lab not in _NUMERATORS:  # a whole FRF unit, 'g/N'
        head, _, tail = num_lab.rpartition("/")
        if tail in _FORCES and head in _NUMERATORS:
            if den_lab and den_lab != tail:
                raise InputError(f"{where}: the ordinate's unit {raw_num!r} has a force "
                                 f"other than the denominator's {raw_den!r}")
            num_lab, den_lab = head, tail
    length = force = 1.0  # the dataset 164's factors: file value / factor = SI
    if system is not None:
        try:
            length, force = float(system["length"]), float(system["force"])
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{where}: its dataset 164 (units) has no length and force "
                             "factors") from None
        if not (np.isfinite(length) and length > 0 and np.isfinite(force) and force > 0):
            raise InputError(f"{where}: its dataset 164 (units) has length factor "
                             f"{length:g} and force factor {force:g}: they must be > 0")
    if num_lab:
        if num_lab not in _NUMERATORS:
            raise InputError(
                f"{where}: ordinate unit {raw_num!r} is not one vibropower knows (a length "
                "m, mm, um, in, ft; per s for a velocity, per s^2 or g for an "
                "acceleration): convert the file to SI, or relabel it")
        what, f_num = _NUMERATORS[num_lab]
        if what != kind:
            raise InputError(
                f"{where}: ordinate unit {raw_num!r} is a unit of {what}, but "
                f"ordinate_spec_data_type {s.get('ordinate_spec_data_type')} says {kind}")
    else:
        f_num = 1.0 / length
    if den_lab:
        if den_lab not in _FORCES:
            raise InputError(f"{where}: denominator unit {raw_den!r} is not a force unit "
                             "vibropower knows (N, kN, mN, lbf, kgf)")
        f_den = _FORCES[den_lab]
    else:
        f_den = 1.0 / force
    ab_lab = _normal(s.get("abscissa_axis_units_lab"))
    if ab_lab and ab_lab not in _FREQUENCIES:
        raise InputError(
            f"{where}: abscissa unit {str(s.get('abscissa_axis_units_lab')).strip()!r} is "
            "not a frequency unit vibropower knows (Hz, kHz, rad/s)")
    return f_num / f_den, _FREQUENCIES.get(ab_lab, 1.0)


def _datasets(path: Path, func_types: tuple[int, ...]) -> tuple[list, list]:
    """The datasets 58 of ``func_types`` in a universal file, each with the unit system
    (the last dataset 164 before it, or None) in force where it stands."""
    name = path.name
    try:
        kind = special_kind(path)
    except OSError:
        raise InputError(f"universal file {name!r} not found (looked in {path.parent})") from None
    if kind is not None:
        raise InputError(f"universal file {str(path)!r} is {kind}, not a regular file")
    pyuff = _pyuff()
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises bare Exceptions for malformed files
        raise InputError(f"cannot read universal file {name!r}: {exc}") from None
    if isinstance(sets, dict):
        sets = [sets]
    found, systems = [], []
    system = None
    for s in sets:
        if s.get("type") == 164:
            system = s
        elif s.get("type") == 58 and s.get("func_type") in func_types:
            found.append(s)
            systems.append(system)
    return found, systems


def read_uff(path: str | Path) -> UffFrf:
    """Read the FRFs (dataset 58, function type 4) of a universal file as mobility.

    Parameters
    ----------
    path : path-like
        The universal file.

    Raises
    ------
    InputError
        If the file is missing or unreadable, holds no FRF, an FRF's abscissa is not
        frequency or its denominator not force, the grids differ, or an entry repeats;
        if an FRF is real-valued, holds fewer or more points than its header says, or
        states a unit vibropower does not know or one of another quantity.
    """
    path = _as_path(path, "read_uff")
    name = path.name
    frfs, systems = _datasets(path, (4,))
    if not frfs:
        raise InputError(f"universal file {name!r} holds no dataset 58 FRF (function type 4)")
    for k, s in enumerate(frfs):  # before any use of the grid: a short one misleads
        where = f"{name}: FRF {k + 1}"
        if s.get("ord_data_type") not in (5, 6):
            raise InputError(
                f"{where}: its ordinates are real (ord_data_type {s.get('ord_data_type')}): "
                "an FRF needs magnitude and phase, complex values (ord_data_type 5 or 6); "
                "a magnitude-only export cannot be read as mobility")
        n_data = np.asarray(s["data"]).size
        n_head = s.get("num_pts")
        if n_head is not None and n_data != int(n_head):
            raise InputError(
                f"{where}: the dataset holds {n_data} points but its header says "
                f"{int(n_head)}: the file is {'truncated' if n_data < n_head else 'damaged'}")
    x0 = np.asarray(frfs[0]["x"], dtype=float)
    # a first line at 0 Hz (an FFT's DC line) is left out before any j omega conversion
    dc = int(np.argmax(x0 != 0.0)) if x0.size and x0[0] == 0.0 else 0
    entries: dict = {}
    hz0 = None
    for k, (s, system) in enumerate(zip(frfs, systems, strict=True)):
        where = f"{name}: FRF {k + 1}"
        if s.get("abscissa_spec_data_type") != 18:
            raise InputError(
                f"{where}: abscissa_spec_data_type is {s.get('abscissa_spec_data_type')}, "
                "not 18 (frequency, Hz)"
            )
        if s.get("orddenom_spec_data_type") != 13:
            raise InputError(
                f"{where}: orddenom_spec_data_type is {s.get('orddenom_spec_data_type')}, "
                "not 13 (excitation force)"
            )
        kind = _ORDINATE.get(s.get("ordinate_spec_data_type"))
        if kind is None:
            raise InputError(
                f"{where}: ordinate_spec_data_type is {s.get('ordinate_spec_data_type')}; "
                "need 8 (displacement), 11 (velocity) or 12 (acceleration)"
            )
        factor, hz = frf_units(s, system, where)
        if hz0 is None:
            hz0 = hz
        x = np.asarray(s["x"], dtype=float)
        if x.shape != x0.shape or not np.allclose(x * hz, x0 * hz0, rtol=GRID_RTOL, atol=0):
            raise InputError(f"{where}: its frequencies differ from the first FRF's")
        # the labels of a scalar DOF, where vibropower wrote them (its entity name)
        mine = str(s.get("rsp_ent_name", "")).strip() == "vibropower"
        m = _ID.match(str(s.get("id1", "")).strip()) if mine else None
        rsp, s_rsp = label(s["rsp_node"], s["rsp_dir"], where,
                           m.group("rsp").strip() if m else None)
        ref, s_ref = label(s["ref_node"], s["ref_dir"], where,
                           m.group("ref").strip() if m else None)
        if (rsp, ref) in entries:
            raise InputError(f"{where}: response {rsp!r} / reference {ref!r} appears twice")
        raw = np.asarray(s["data"], dtype=complex)[dc:]
        bad = ~np.isfinite(raw)
        if np.any(bad):  # "1e3084" reads as inf: an FRF of it would be taken as data
            raise InputError(
                f"{where}: {int(bad.sum())} of its {raw.size} values are not finite (inf "
                f"or NaN), the first at {hz0 * x0[dc:][np.argmax(bad)]:.6g} Hz: the file is "
                "damaged")
        data = factor * raw
        jw = 1j * hz_to_rad(hz0 * x0[dc:])
        if kind == "displacement":
            data = data * jw
        elif kind == "acceleration":
            data = data / jw
        entries[(rsp, ref)] = s_rsp * s_ref * data
    x0 = x0[dc:] * (1.0 if hz0 is None else hz0)
    try:
        w = as_omega(hz_to_rad(x0), f"{name}: frequencies")
    except InputError:
        raise InputError(f"{name}: frequencies must be finite and > 0 Hz") from None
    if np.any(np.diff(w) <= 0):
        raise InputError(f"{name}: frequencies must increase")
    return UffFrf(w, entries, path)


#: Function types of dataset 58 read as spectra and as cross-spectra.
SPECTRUM_TYPES = {12: "spectrum"}
CROSS_TYPES = {2: "auto-spectrum", 3: "cross-spectrum", 9: "power spectral density"}
_AMPLITUDES = {8: "displacement", 11: "velocity", 12: "acceleration", 13: "force"}


def _amplitude_unit(s: dict, system: dict | None, what: str, where: str) -> float:
    """Factor from a spectrum dataset's ordinate to SI (m, m/s, m/s^2 or N): its unit
    label (of the amplitude, e.g. ``g``, ``mm/s``, ``lbf``), else the dataset 164's
    factors, else 1."""
    lab = _normal(s.get("ordinate_axis_units_lab"))
    raw = str(s.get("ordinate_axis_units_lab", "")).strip()
    if lab:
        if what == "force":
            if lab not in _FORCES:
                raise InputError(f"{where}: ordinate unit {raw!r} is not a force unit "
                                 "vibropower knows (N, kN, mN, lbf, kgf)")
            return _FORCES[lab]
        if lab not in _NUMERATORS or _NUMERATORS[lab][0] != what:
            raise InputError(f"{where}: ordinate unit {raw!r} is not a unit of {what} "
                             "vibropower knows (give the amplitude's unit, e.g. g, m/s, mm)")
        return _NUMERATORS[lab][1]
    if system is None:
        return 1.0
    try:
        length, force = float(system["length"]), float(system["force"])
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where}: its dataset 164 (units) has no length and force "
                         "factors") from None
    return 1.0 / (force if what == "force" else length)


def read_uff_spectra(path, cross: bool = False):
    """Spectra (function type 12) or auto/cross-spectra (2, 3, 9) of a universal file.

    Every dataset must state its ordinate (8 displacement, 11 velocity, 12 acceleration
    or 13 force, one quantity for the file) and share one frequency grid (Hz, a 0 Hz
    first line left out).  Units as for FRFs: the ordinate's unit label (of the
    amplitude: a cross-spectrum's values are multiplied by its square), else the
    dataset 164's factors, else SI.  Kinematic data are returned as velocity: a spectrum
    ``a / (j omega)``, ``j omega x``; a cross-spectrum ``S_aa / omega^2``,
    ``omega^2 S_xx``.  The values are taken as they are: the caller states their
    convention.

    Parameters
    ----------
    path : path-like
        The universal file.
    cross : bool
        Read cross-spectra (``(rsp, ref) -> S``) instead of spectra (``rsp -> X``).

    Returns
    -------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    entries : dict
        Spectra: label -> complex ``(nf,)``; cross-spectra: ``(label, label) -> (nf,)``.
    quantity : str
        ``"velocity"`` or ``"force"``.
    stem : str
        The file's stem.
    """
    path = _as_path(path, "read_uff_spectra")
    name = path.name
    types = CROSS_TYPES if cross else SPECTRUM_TYPES
    sets, systems = _datasets(path, tuple(types))
    what_file = "cross-spectra" if cross else "spectra"
    if not sets:
        raise InputError(f"universal file {name!r} holds no dataset 58 {what_file} (function "
                         f"type {', '.join(f'{k} ({v})' for k, v in types.items())})")
    x0 = np.asarray(sets[0]["x"], dtype=float)
    dc = int(np.argmax(x0 != 0.0)) if x0.size and x0[0] == 0.0 else 0
    entries: dict = {}
    quantity = None
    hz0 = None
    for k, (s, system) in enumerate(zip(sets, systems, strict=True)):
        where = f"{name}: dataset {k + 1} ({types[s['func_type']]})"
        if s.get("abscissa_spec_data_type") != 18:
            raise InputError(f"{where}: abscissa_spec_data_type is "
                             f"{s.get('abscissa_spec_data_type')}, not 18 (frequency, Hz)")
        what = _AMPLITUDES.get(s.get("ordinate_spec_data_type"))
        if what is None:
            raise InputError(f"{where}: ordinate_spec_data_type is "
                             f"{s.get('ordinate_spec_data_type')}; need 8 (displacement), 11 "
                             "(velocity), 12 (acceleration) or 13 (force)")
        stored = "force" if what == "force" else "velocity"
        if quantity is None:
            quantity = stored
        elif stored != quantity:
            raise InputError(f"{where}: a {what} among {quantity} data: one quantity a file")
        if not cross and s.get("ord_data_type") not in (5, 6):
            raise InputError(f"{where}: its ordinates are real (ord_data_type "
                             f"{s.get('ord_data_type')}): a spectrum needs complex values")
        n_data, n_head = np.asarray(s["data"]).size, s.get("num_pts")
        if n_head is not None and n_data != int(n_head):
            raise InputError(f"{where}: the dataset holds {n_data} points but its header says "
                             f"{int(n_head)}")
        ab = _normal(s.get("abscissa_axis_units_lab"))
        if ab and ab not in _FREQUENCIES:
            raise InputError(f"{where}: abscissa unit "
                             f"{str(s.get('abscissa_axis_units_lab')).strip()!r} is not a "
                             "frequency unit vibropower knows (Hz, kHz, rad/s)")
        hz = _FREQUENCIES.get(ab, 1.0)
        hz0 = hz if hz0 is None else hz0
        x = np.asarray(s["x"], dtype=float)
        if x.shape != x0.shape or not np.allclose(x * hz, x0 * hz0, rtol=GRID_RTOL, atol=0):
            raise InputError(f"{where}: its frequencies differ from the first dataset's")
        factor = _amplitude_unit(s, system, what, where)
        rsp, s_rsp = label(s["rsp_node"], s["rsp_dir"], where)
        data = np.asarray(s["data"], dtype=complex)[dc:]
        jw = 1j * hz_to_rad(hz0 * x0[dc:])
        p = {"displacement": -1, "acceleration": 1}.get(what, 0)
        if cross:
            ref, s_ref = label(s["ref_node"], s["ref_dir"], where)
            key: tuple[str, str] | str = (rsp, rsp) if s["func_type"] in (2, 9) else (rsp, ref)
            sign = 1.0 if key[0] == key[1] else s_rsp * s_ref
            value = sign * factor**2 * data * np.abs(jw) ** (-2 * p)
        else:
            key = rsp
            value = s_rsp * factor * data / jw**p
        if key in entries:
            raise InputError(f"{where}: {key!r} appears twice")
        entries[key] = value
    try:
        w = as_omega(hz_to_rad(x0[dc:] * (1.0 if hz0 is None else hz0)), f"{name}: frequencies")
    except InputError:
        raise InputError(f"{name}: frequencies must be finite, > 0 Hz and increasing") from None
    return w, entries, quantity, path.stem


def resample(
    omega_data: np.ndarray,
    matrix: np.ndarray,
    omega: np.ndarray,
    interpolation: str = "polar",
    where: str = "resample",
) -> np.ndarray:
    """A complex ``(nf_data, n, m)`` stack interpolated onto ``omega`` (rad/s).

    ``interpolation="polar"`` interpolates magnitude and unwrapped phase linearly in
    frequency (an FRF's magnitude and phase vary more smoothly between resonances than
    its real and imaginary parts, which oscillate); ``"cartesian"`` interpolates the real
    and imaginary parts.  Outside the data's range the end values are held, with a
    :class:`~vibropower.core.errors.NumericalWarning` saying how many frequencies that is.

    Parameters
    ----------
    omega_data : numpy.ndarray
        The data's angular frequencies, rad/s, ``(nf_data,)``, increasing.
    matrix : numpy.ndarray
        Complex ``(nf_data, n, m)``.
    omega : numpy.ndarray
        Target angular frequencies, rad/s, ``(nf,)``.
    interpolation : {"polar", "cartesian"}
        See above.
    where : str
        Context for messages.
    """
    if not isinstance(interpolation, str) or interpolation not in ("polar", "cartesian"):
        raise InputError(
            f"{where}: interpolation must be 'polar' or 'cartesian', got {interpolation!r}"
        )
    w = as_omega(omega, f"{where}: omega")
    omega_data = as_omega(omega_data, f"{where}: omega_data")
    try:
        matrix = np.asarray(matrix, dtype=complex)
    except (TypeError, ValueError):
        raise InputError(f"{where}: matrix must be an array of numbers") from None
    if matrix.ndim != 3 or matrix.shape[0] != omega_data.size:
        raise InputError(f"{where}: matrix must have shape (nf_data, n, n) with nf_data = "
                         f"{omega_data.size} (one per omega_data), got {matrix.shape}")
    out = (w < omega_data[0] * (1 - GRID_RTOL)) | (w > omega_data[-1] * (1 + GRID_RTOL))
    if np.any(out):
        warnings.warn(
            f"{where}: {int(out.sum())} of {w.size} frequencies lie outside the data "
            f"({rad_to_hz(omega_data[0]):.4g}..{rad_to_hz(omega_data[-1]):.4g} Hz): "
            "extrapolated by holding the end values",
            NumericalWarning,
            stacklevel=3,
        )
    flat = matrix.reshape(matrix.shape[0], -1)
    res = np.empty((w.size, flat.shape[1]), dtype=complex)
    if interpolation == "polar":
        mag = np.abs(flat)
        phase = np.unwrap(np.angle(flat), axis=0)
    # one interpolation per matrix entry (n^2), each vectorised over frequency
    for c in range(flat.shape[1]):
        if interpolation == "polar":
            res[:, c] = np.interp(w, omega_data, mag[:, c]) * np.exp(
                1j * np.interp(w, omega_data, phase[:, c])
            )
        else:
            res[:, c] = np.interp(w, omega_data, flat[:, c].real) + 1j * np.interp(
                w, omega_data, flat[:, c].imag
            )
    return res.reshape(w.size, *matrix.shape[1:])


def uff_substructure(
    path,
    inputs,
    outputs=(),
    name: str | None = None,
    omega=None,
    reciprocity: bool = False,
    interpolation: str = "polar",
):
    """A mobility :class:`~vibropower.Substructure` from a universal file's FRFs.

    Parameters
    ----------
    path : path-like
        The universal file (ASCII or binary dataset 58).
    inputs, outputs : sequence of str
        Terminal DOF labels ``"<node>:<dir>"`` (inputs first); each becomes a row and
        column of the mobility and a label in ``dofs``.
    name : str, optional
        Default: the file's stem.
    omega : array_like, optional
        Analysis grid, rad/s: the FRFs are resampled onto it (see :func:`resample`);
        default the file's own grid.
    reciprocity : bool
        Fill a missing ``Y[i, j]`` from a measured ``Y[j, i]``.
    interpolation : {"polar", "cartesian"}
        How to resample.

    Returns
    -------
    vibropower.Substructure
        Form ``"mobility"``, ``n_in = len(inputs)``.
    """
    from ..core.substructure import Substructure

    frf = read_uff(path)
    dofs = [*_labels(inputs, "inputs", frf.path.name),
            *_labels(list(outputs) if isinstance(outputs, tuple) else outputs, "outputs",
                     frf.path.name)]
    if not dofs:
        raise InputError(f"{frf.path.name}: give at least one terminal in inputs/outputs")
    y = frf.matrix(dofs, reciprocity=reciprocity)
    w = frf.omega
    if omega is not None:
        target = as_omega(omega, f"{frf.path.name}: omega")
        if target.shape != w.shape or not np.allclose(target, w, rtol=GRID_RTOL, atol=0):
            y = resample(w, y, target, interpolation, where=frf.path.name)
        w = target
    return Substructure.from_mobility(
        w, y, len(inputs), name=frf.path.stem if name is None else name, dofs=dofs
    )


def uff_frf(path, responses, references, omega=None, interpolation: str = "polar"):
    """``(omega, H, responses, references, stem)``: a universal file's FRFs as a
    rectangular mobility, for :meth:`vibropower.FRF.from_uff`.

    Parameters
    ----------
    path : path-like
        The universal file.
    responses, references : sequence of str
        Labels of the rows and columns.
    omega : array_like, optional
        Resample onto this grid, rad/s (see :func:`resample`); default the file's.
    interpolation : {"polar", "cartesian"}
        How to resample.
    """
    frf = read_uff(path)
    y = frf.rectangular(responses, references)
    w = frf.omega
    if omega is not None:
        target = as_omega(omega, f"{frf.path.name}: omega")
        if target.shape != w.shape or not np.allclose(target, w, rtol=GRID_RTOL, atol=0):
            y = resample(w, y, target, interpolation, where=frf.path.name)
        w = target
    return w, y, list(responses), list(references), frf.path.stem


def _node_dir(lab: str, fallback_node: int) -> tuple[int, int]:
    try:
        return parse_label(lab)
    except InputError:
        return fallback_node, 0  # scalar direction: the label goes into the id line


def _id_line(name: str, rsp: str, ref: str, scalar: bool) -> str:
    """The dataset's id line ``"name: rsp / ref"`` (80 characters), the name shortened
    first; where a DOF is scalar its label must read back whole (:func:`read_uff`)."""
    tail = f": {rsp} / {ref}"
    if scalar and any(c in lab for lab in (rsp, ref) for c in ("/", ": ")) \
            or scalar and len(tail) > 80:
        raise InputError(
            f"write_uff: DOF labels {rsp!r} / {ref!r} do not fit a UFF id line (80 "
            "characters, no '/' or ': '): use '<node>:<dir>' labels or shorter ones")
    return (name[:max(0, 80 - len(tail))] + tail)[:80]


def write_uff(path, obj, binary: bool = True, kind: str = "mobility") -> Path:
    """Write a substructure's FRFs or a result's interface spectra as dataset 58.

    Parameters
    ----------
    path : path-like
        The file; replaced atomically if it exists.
    obj : vibropower.Substructure or vibropower.Result
        A substructure: its mobility ``Y[i, j]`` (function type 4, response ``dofs[i]``,
        reference ``dofs[j]``), as ``kind``.  A result: ``V_k`` (velocity) and ``F_k``
        (force) at every interface ``k`` with DOFs (function type 0, general; complex
        peak amplitudes, ordinate data type 11 or 13), labelled as ``S_k``'s inputs (the
        last interface as ``S_n``'s outputs).
        Labels ``"<node>:<dir>"`` are written as that node and direction; other labels as
        node ``1000 k + j`` (interface ``k``, DOF ``j``) with a scalar direction, the
        label in the dataset's id line.
    binary : bool
        Binary 58b (float64 exact) or ASCII.
    kind : {"mobility", "accelerance", "receptance"}
        Substructure FRFs only: the ordinate written.

    Returns
    -------
    pathlib.Path
    """
    from ..core.substructure import Substructure
    from ..systems.results import Result
    from .atomic import atomic_write

    pyuff = _pyuff()
    path = _as_path(path, "write_uff")
    binary = _flag(binary, "binary", "write_uff")
    if path.is_dir():
        raise InputError(f"write_uff: {str(path)!r} is a directory: give a file name")
    sets = []
    common = dict(
        binary=int(bool(binary)),
        abscissa_spacing=0,
        abscissa_spec_data_type=18,
        rsp_ent_name="vibropower",
        ref_ent_name="vibropower",
    )
    if isinstance(obj, Substructure):
        conv = {"mobility": (11, 1), "accelerance": (12, 1j), "receptance": (8, -1j)}
        if not isinstance(kind, str) or kind not in conv:
            raise InputError(f"write_uff: kind must be one of {', '.join(conv)}, got {kind!r}")
        code, power = conv[kind]
        w = obj.omega
        # accelerance = j w Y, receptance = Y / (j w)
        factor = {1: 1.0, 1j: 1j * w, -1j: 1 / (1j * w)}[power]
        y = obj.mobility()
        x = rad_to_hz(w)
        nd = [_node_dir(lab, 1000 + i + 1) for i, lab in enumerate(obj.dofs)]
        for i, (rn, rd) in enumerate(nd):
            for j, (fn, fd) in enumerate(nd):
                sets.append(
                    pyuff.prepare_58(
                        func_type=4, rsp_node=rn, rsp_dir=rd, ref_node=fn, ref_dir=fd,
                        data=y[:, i, j] * factor, x=x,
                        id1=_id_line(obj.name, obj.dofs[i], obj.dofs[j],
                                     scalar=rd == 0 or fd == 0),
                        ordinate_spec_data_type=code, orddenom_spec_data_type=13, **common,
                    )
                )
    elif isinstance(obj, Result):
        x = rad_to_hz(obj.omega)
        for k in range(1, obj.n + 2):
            r = obj.force(k).shape[1]
            if not r:
                continue
            subs = obj.substructures
            if subs and k <= obj.n:
                labs = subs[k - 1].dofs[:r]  # the inputs of S_k
            elif subs:
                labs = subs[-1].dofs[subs[-1].n_in:]  # the outputs of S_n
            else:
                labs = tuple(f"{k}.{j + 1}" for j in range(r))
            for j in range(r):
                node, d = _node_dir(labs[j], 1000 * k + j + 1)
                for what, data, code in (("V", obj.velocity(k), 11), ("F", obj.force(k), 13)):
                    sets.append(
                        pyuff.prepare_58(
                            func_type=0, rsp_node=node, rsp_dir=d, ref_node=0, ref_dir=0,
                            data=data[:, j], x=x, id1=f"{what}{k} {labs[j]}"[:80],
                            ordinate_spec_data_type=code, orddenom_spec_data_type=0, **common,
                        )
                    )
    else:
        raise InputError(
            f"write_uff: give a Substructure or a Result, got {type(obj).__name__}"
        )

    def write(fh) -> None:
        import tempfile

        # pyuff writes to a named file only: a scratch file, copied into the atomic one.
        with tempfile.TemporaryDirectory() as scratch:
            tmp = Path(scratch) / "out.uff"
            # mode "add" on a fresh file: pyuff 2.5's "overwrite" garbles binary 58b sets
            pyuff.UFF(str(tmp)).write_sets(sets, mode="add")
            fh.write(tmp.read_bytes())

    atomic_write(path, write)
    return path


#: Keys of the model-file type ``uff`` (besides ``name`` and ``type``).
UFF_KEYS = ("file", "inputs", "outputs", "reciprocity", "interpolation", "coherence",
            "averages")


@dataclass(frozen=True)
class UffModel:
    """A model-file ``uff`` substructure: the file's FRFs, placed on the chain's grid.

    ``omega`` is the file's own grid (used when the model file has no ``[sweep]``);
    :meth:`substructure` resamples onto another grid, warning where it extrapolates.
    """

    frf: UffFrf
    dofs: tuple[str, ...]
    n_in: int
    name: str
    interpolation: str = "polar"
    reciprocity: bool = False
    is_data: bool = True
    #: The FRFs' coherence and number of averages (model-file keys): their noise.
    coherence: float | None = None
    averages: int | None = None

    @property
    def omega(self) -> np.ndarray:
        """The file's frequencies, rad/s."""
        return self.frf.omega

    def substructure(self, omega: np.ndarray):
        from ..core.substructure import Substructure

        y = self.frf.matrix(self.dofs, reciprocity=self.reciprocity)
        w = self.frf.omega
        target = as_omega(omega, f"{self.frf.path.name}: omega")
        if target.shape != w.shape or not np.allclose(target, w, rtol=GRID_RTOL, atol=0):
            y = resample(w, y, target, self.interpolation, where=self.frf.path.name)
        variance = None
        if self.coherence is not None:
            from ..core.frf_noise import variance_from_coherence

            # on the part's grid: the resampled FRF's magnitude sets the noise
            variance = variance_from_coherence(y, self.coherence, self.averages)
        return Substructure.from_mobility(target, y, self.n_in, name=self.name, dofs=self.dofs,
                                          variance=variance)


def uff_from_table(t, name: str, base: Path, kind: str = "uff") -> UffModel:
    """The model-file type ``uff`` (``t``: the substructure's table; files relative to
    ``base``); see ``docs/model-files.md``."""
    from ..core.errors import ModelFileError
    from ._fields import REQUIRED, check_coherence, coherence_averages

    lists = {}
    for key, default in (("inputs", REQUIRED), ("outputs", [])):
        v = t.raw(key, default)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise ModelFileError(f"{t.where}: {key} must be an array of labels '<node>:<dir>'")
        lists[key] = v
    interpolation = t.string("interpolation", "polar", ("polar", "cartesian"))
    reciprocity = t.boolean("reciprocity", False)
    coherence = t.number("coherence", None)
    if coherence is not None:
        check_coherence(t, np.asarray(coherence))
    averages = coherence_averages(t)
    try:
        frf = read_uff(base / t.string("file"))
        model = UffModel(
            frf, (*lists["inputs"], *lists["outputs"]), len(lists["inputs"]), name,
            interpolation, reciprocity, coherence=coherence, averages=averages,
        )
        frf.matrix(model.dofs, reciprocity=reciprocity)  # every entry there: fail early
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {exc}") from None
    return model


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.uff_substructure.provide(uff_substructure)
providers.uff_frf.provide(uff_frf)
providers.uff_spectra.provide(read_uff_spectra)
