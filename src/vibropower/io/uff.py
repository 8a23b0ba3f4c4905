"""Measured FRFs in and results out as universal files, dataset 58 (via pyuff).

Reading (:func:`read_uff`, :meth:`vibropower.Substructure.from_uff`)
    Every dataset 58 of function type 4 (FRF) with abscissa in Hz (specific data type 18)
    and a force denominator (13) is one entry ``Y[rsp, ref]``.  The response and
    reference DOFs become labels ``"<node>:<dir>"``, ``dir`` in ``x, y, z, rx, ry, rz``
    (UFF direction codes 1-6); a negative direction code (``-3``, the -z direction) flips
    the sign of the entry so that every label means the positive direction.  The
    ordinate (specific data type 8 displacement, 11 velocity, 12 acceleration) is
    converted to mobility ``V / F`` with ``exp(+j omega t)``: ``Y = j omega H`` from a
    receptance, ``Y = A / (j omega)`` from an accelerance.  Values are taken as SI (m,
    m/s, m/s^2 per N): unit exponents in the file are not applied.  A first line at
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

from ..core.errors import InputError, NumericalWarning
from ..core.frequency import as_omega, hz_to_rad, rad_to_hz

__all__ = ["read_uff", "UffFrf", "uff_substructure", "resample", "write_uff", "DIRECTIONS"]

#: UFF direction codes 1..6 and their label names.
DIRECTIONS = {1: "x", 2: "y", 3: "z", 4: "rx", 5: "ry", 6: "rz"}
_CODES = {v: k for k, v in DIRECTIONS.items()}
_ORDINATE = {8: "displacement", 11: "velocity", 12: "acceleration"}
#: Relative tolerance to which the datasets of one file must share a frequency grid.
GRID_RTOL = 1e-9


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
        dofs = list(dofs)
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
        frequency or its denominator not force, the grids differ, or an entry repeats.
    """
    path = Path(path)
    name = path.name
    if not path.is_file():
        raise InputError(f"universal file {name!r} not found (looked in {path.parent})")
    pyuff = _pyuff()
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises bare Exceptions for malformed files
        raise InputError(f"cannot read universal file {name!r}: {exc}") from None
    if isinstance(sets, dict):
        sets = [sets]
    frfs = [s for s in sets if s.get("type") == 58 and s.get("func_type") == 4]
    if not frfs:
        raise InputError(f"universal file {name!r} holds no dataset 58 FRF (function type 4)")
    x0 = np.asarray(frfs[0]["x"], dtype=float)
    # a first line at 0 Hz (an FFT's DC line) is left out before any j omega conversion
    dc = int(np.argmax(x0 != 0.0)) if x0.size and x0[0] == 0.0 else 0
    entries: dict = {}
    for k, s in enumerate(frfs):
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
        x = np.asarray(s["x"], dtype=float)
        if x.shape != x0.shape or not np.allclose(x, x0, rtol=GRID_RTOL, atol=0):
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
        data = np.asarray(s["data"], dtype=complex)[dc:]
        jw = 1j * hz_to_rad(x0[dc:])
        if kind == "displacement":
            data = data * jw
        elif kind == "acceleration":
            data = data / jw
        entries[(rsp, ref)] = s_rsp * s_ref * data
    x0 = x0[dc:]
    try:
        w = as_omega(hz_to_rad(x0), f"{name}: frequencies")
    except InputError:
        raise InputError(f"{name}: frequencies must be finite and > 0 Hz") from None
    if np.any(np.diff(w) <= 0):
        raise InputError(f"{name}: frequencies must increase")
    return UffFrf(w, entries, path)


def resample(
    omega_data: np.ndarray,
    matrix: np.ndarray,
    omega: np.ndarray,
    interpolation: str = "polar",
    where: str = "resample",
) -> np.ndarray:
    """A complex ``(nf_data, n, n)`` stack interpolated onto ``omega`` (rad/s).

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
        Complex ``(nf_data, n, n)``.
    omega : numpy.ndarray
        Target angular frequencies, rad/s, ``(nf,)``.
    interpolation : {"polar", "cartesian"}
        See above.
    where : str
        Context for messages.
    """
    if interpolation not in ("polar", "cartesian"):
        raise InputError(
            f"{where}: interpolation must be 'polar' or 'cartesian', got {interpolation!r}"
        )
    w = as_omega(omega, f"{where}: omega")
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
    dofs = [*inputs, *outputs]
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
    path = Path(path)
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
        if kind not in conv:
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
UFF_KEYS = ("file", "inputs", "outputs", "reciprocity", "interpolation")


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
        return Substructure.from_mobility(target, y, self.n_in, name=self.name, dofs=self.dofs)


def uff_from_table(t, name: str, base: Path, kind: str = "uff") -> UffModel:
    """The model-file type ``uff`` (``t``: the substructure's table; files relative to
    ``base``); see ``docs/model-files.md``."""
    from ..core.errors import ModelFileError
    from ._fields import REQUIRED

    lists = {}
    for key, default in (("inputs", REQUIRED), ("outputs", [])):
        v = t.raw(key, default)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise ModelFileError(f"{t.where}: {key} must be an array of labels '<node>:<dir>'")
        lists[key] = v
    interpolation = t.string("interpolation", "polar", ("polar", "cartesian"))
    reciprocity = t.boolean("reciprocity", False)
    try:
        frf = read_uff(base / t.string("file"))
        model = UffModel(
            frf, (*lists["inputs"], *lists["outputs"]), len(lists["inputs"]), name,
            interpolation, reciprocity,
        )
        frf.matrix(model.dofs, reciprocity=reciprocity)  # every entry there: fail early
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {exc}") from None
    return model
