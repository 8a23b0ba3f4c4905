"""Model files: a chain, its sweep and its boundary conditions in TOML.

See ``docs/model-files.md`` for every key, its unit and default, with a worked example per
substructure type.  In short::

    title = "optional"
    [sweep]                  # omega_min/omega_max (rad/s) or hz_min/hz_max, points, spacing
    [solve]                  # optional: method = "auto" | "progressive" | "emm" | "eim" | "direct"
    [[substructure]]         # one per substructure, chain order: name, type, type's keys
    [boundary]               # one of force_in / velocity_in, one of velocity_out / force_out
    [substructure.tolerance] # optional: parameter tolerances, {"part.parameter": Tolerance}

The file is parsed with :mod:`tomllib`; ``.npz`` data are read with pickles refused, and
nothing in a model file is ever evaluated as code.  Every problem raises
:class:`~vibropower.core.errors.ModelFileError` naming the file, the substructure and the key.
"""

from __future__ import annotations

import difflib
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from ..core.errors import InputError, ModelFileError, UncertaintyError, VibropowerError
from ..core.files import special_kind
from ..core.frequency import hz_to_rad, linear_sweep, log_sweep
from ..core.limits import MemoryLimitError, check_model_memory
from ..core.parameter_tolerances import DISTRIBUTIONS, Tolerance
from ..core.substructure import Substructure
from ..models import Beam, Damper, Group, IsolatorSet, Mass, ModalSubstructure, RigidBody, Spring
from ..models import inertia_tensor as _inertia_tensor
from ..models.plate import PLATE_KEYS, plate_from_table
from ..solvers import METHODS
from ..systems.assembly import Assembly
from ..systems.assembly_result import AssemblyResult
from ..systems.chain import Chain, Method
from ..systems.results import Result
from ._fields import REQUIRED, Table, as_complex, check_coherence, coherence_averages, type_name
from .assembly_file import ASSEMBLY_SECTIONS, RandomLoads, build_assembly, read_sources
from .fe_files import FE_KEYS, fe_from_table
from .uff import UFF_KEYS, uff_from_table

__all__ = ["ModelSpec", "load_model", "parse_model", "TYPES", "GRID_RTOL"]

#: Relative tolerance to which a data file's grid must equal the sweep.
GRID_RTOL = 1e-9

_TOP = ("title", "description", "sweep", "solve", "substructure", "boundary", "join", "force",
        "velocity", "source")
_SWEEP = ("omega_min", "omega_max", "hz_min", "hz_max", "points", "spacing", "unit")
_BOUNDARY = ("force_in", "velocity_in", "velocity_out", "force_out")
_COMMON = ("name", "type")
#: Keys of a data part's FRF noise (``mobility``, ``impedance``, ``series``): a variance
#: array of the .npz, a covariance array across the entries, or the coherence (a number
#: or an array of the .npz) and averages.
_NOISE = ("variance", "covariance", "coherence", "averages")
#: Keys of a tolerance given as a table (a number is an absolute standard deviation).
_TOLERANCE = ("spread", "relative", "distribution")

#: Keys of each substructure type, besides ``name`` and ``type``.
TYPES: dict[str, tuple[str, ...]] = {
    "mobility": ("file", "n_in", *_NOISE),
    "impedance": ("file", "n_in", *_NOISE),
    "series": ("file", *_NOISE),
    "rigid_body": ("mass", "inertia", "inputs", "outputs"),
    "modal": (
        "shapes",
        "natural_frequencies",
        "modal_masses",
        "n_in",
        "damping_ratios",
        "loss_factor",
        "dofs",
    ),
    "beam": (
        "bc",
        "length",
        "inputs",
        "outputs",
        "n_modes",
        "mass",
        "omega1",
        "youngs_modulus",
        "density",
        "area",
        "second_moment",
        "loss_factor",
        "damping_ratio",
        "rigid_modes",
    ),
    "isolators": ("stiffness", "loss_factor", "mass", "count"),
    "mass": ("mass", "ports"),
    "spring": ("stiffness", "loss_factor", "damping", "ports"),
    "damper": ("damping", "ports"),
    "group": ("part",),
    "fe": FE_KEYS,
    "uff": UFF_KEYS,
    "plate": PLATE_KEYS,
}

_DATA_TYPES = ("mobility", "impedance", "series")

#: Built-in errors a model may raise on a value its own checks let through.
_LEAKS = (ValueError, TypeError, IndexError, KeyError, AttributeError, ArithmeticError)


@dataclass(frozen=True)
class _Data:
    """A data substructure read from an .npz, placed on the chain grid later."""

    where: str
    kind: str
    file: Path
    omega: np.ndarray
    matrix: np.ndarray
    n_in: int | None
    name: str
    variance: np.ndarray | None = None
    covariance: np.ndarray | None = None

    def substructure(self, omega: np.ndarray) -> Substructure:
        if self.omega.shape != omega.shape or not np.allclose(
            self.omega, omega, rtol=GRID_RTOL, atol=0
        ):
            raise ModelFileError(
                f"{self.where}: the frequency grid of {self.file.name} ({_grid(self.omega)}) "
                f"differs from the chain's ({_grid(omega)})"
            )
        # The data's own matrix, on the chain's grid (equal to GRID_RTOL).
        if self.kind == "series":
            return Substructure.series(omega, self.matrix, name=self.name,
                                       variance=self.variance, covariance=self.covariance)
        make = (
            Substructure.from_mobility if self.kind == "mobility" else Substructure.from_impedance
        )
        assert self.n_in is not None  # set for every kind but "series"
        return make(omega, self.matrix, self.n_in, name=self.name, variance=self.variance,
                    covariance=self.covariance)


def _grid(w: np.ndarray) -> str:
    return f"{w.size} points, {w[0]:.6g}..{w[-1]:.6g} rad/s" if w.size else "empty"


@dataclass(frozen=True)
class ModelSpec:
    """A model file, read and checked: ready to solve.

    Attributes
    ----------
    path : pathlib.Path
        The model file.
    title : str
        Its ``title`` (default: the file name).
    chain : vibropower.Chain or None
        The substructures on the sweep (None for an assembly file).
    boundary : dict
        Keyword arguments for :meth:`vibropower.Chain.solve` (``force_in=...`` etc.).
    method : str
        Solver from ``[solve] method`` (default ``"auto"``).
    assembly : vibropower.Assembly or None
        For a file with ``[[join]]``, ``[[force]]`` or ``[[velocity]]`` sections.
    unit : str
        ``"hz"`` or ``"rad/s"``: the frequency unit of result files, plots and summaries
        (``[sweep] unit``; default ``"hz"`` for an ``hz_min``/``hz_max`` sweep).
    tolerances : dict of str to Tolerance
        The parameter tolerances of ``[substructure.tolerance]`` tables, keyed
        ``"part.parameter"`` as :func:`vibropower.uncertainty.power_std` takes them
        (``tolerances=spec.tolerances``); an array field's tolerance is one per element,
        independent.  Empty when the file gives none.
    random : RandomLoads or None
        For an assembly file with random sources (``[[source]]`` with a
        ``cross_spectrum``): the excited DOFs and their force cross-spectrum, for
        :func:`vibropower.random_power`; :meth:`solve` refuses such a file.
    """

    path: Path
    title: str
    chain: Chain | None
    boundary: dict = field(default_factory=dict)
    method: Method = "auto"
    assembly: Assembly | None = None
    unit: str = "rad/s"
    random: RandomLoads | None = None
    tolerances: dict[str, Tolerance] = field(default_factory=dict)

    @property
    def omega(self) -> np.ndarray:
        """The model's angular frequencies, rad/s."""
        if self.chain is None:
            assert self.assembly is not None  # a model file is a chain or an assembly
            return self.assembly.system().omega
        return self.chain.omega

    @property
    def n_parts(self) -> int:
        """Number of substructures."""
        if self.chain is None:
            assert self.assembly is not None
            return len(self.assembly.names)
        return len(self.chain)

    def solve(self, method: Method | None = None) -> Result | AssemblyResult:
        """Solve with the file's boundary values or sources (and ``method`` if given).

        Parameters
        ----------
        method : str, optional
            Overrides the file's ``[solve] method``; see :meth:`vibropower.Chain.solve`.
        """
        if self.random is not None:
            raise InputError(
                f"{self.path.name}: its sources {', '.join(map(repr, self.random.names))} are "
                "random (cross-spectra): solve with vibropower.random_power(spec.assembly, "
                "spec.random.csd, at=spec.random.at)")
        if self.assembly is not None:
            return self.assembly.solve(**self.solve_kw(method))
        assert self.chain is not None
        return self.chain.solve(**self.solve_kw(method))

    def solve_kw(self, method: Method | None = None) -> dict:
        """The keywords :meth:`solve` passes: a chain's boundary values and the method.

        What :func:`vibropower.uncertainty.power_std` and kin take with the system
        (``vu.power_std(spec.chain, 2, tolerances=spec.tolerances, **spec.solve_kw())``).

        Parameters
        ----------
        method : str, optional
            Overrides the file's ``[solve] method``.
        """
        m = method or self.method
        if self.assembly is not None:
            if m in ("emm", "eim"):
                raise InputError(
                    f"{self.path.name}: method {m!r} is a chain solver; an assembly file "
                    "takes 'auto', 'progressive' or 'direct'")
            return {"method": "direct" if m == "direct" else "auto" if m == "auto"
                    else "progressive"}
        return {**self.boundary, "method": m}


def load_model(path: str | Path) -> ModelSpec:
    """Read, check and build a model file.

    Parameters
    ----------
    path : path-like
        The ``.toml`` model file; data files it names are relative to it.

    Returns
    -------
    ModelSpec

    Raises
    ------
    ModelFileError
        For any problem with the file or the data it names; the message starts with the
        file name and names the substructure and key at fault.
    MemoryLimitError
        If a substructure or a data file would need more memory than the limit
        (:mod:`vibropower.core.limits`).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from vibropower.io import load_model
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "m.toml"
    >>> _ = path.write_text('''
    ... [sweep]
    ... omega_min = 10.0
    ... omega_max = 100.0
    ... points = 3
    ... [[substructure]]
    ... type = "mass"
    ... mass = 2.0
    ... [boundary]
    ... force_in = 1.0
    ... velocity_out = []
    ... ''')
    >>> spec = load_model(path)
    >>> spec.title, len(spec.chain), spec.omega.size
    ('m.toml', 1, 3)
    >>> spec.solve().case
    1
    """
    path = Path(path)
    try:
        _regular_file(path, f"{path}: the model file")
        text = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: model file not found") from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file: {exc.strerror}") from None
    if text.startswith(b"\xef\xbb\xbf"):
        # tomllib calls a BOM an "invalid statement (line 1, column 1)": say what it is
        raise ModelFileError(
            f"{path}: starts with a UTF-8 byte-order mark (BOM): save it as UTF-8 without BOM"
        )
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelFileError(f"{path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ModelFileError(f"{path}: arrays or tables nested too deeply") from None
    try:
        return parse_model(data, path)
    except RecursionError:
        raise ModelFileError(f"{path}: groups or values nested too deeply") from None


def _regular_file(path: Path, what: str) -> None:
    """Refuse what is not a regular file: reading a FIFO or a device blocks or never ends."""
    kind = special_kind(path)  # FileNotFoundError passes through to the caller
    if kind is not None:
        raise ModelFileError(f"{what} is {kind}, not a regular file")


def parse_model(data: dict, path: str | Path = "<model>") -> ModelSpec:
    """Build a :class:`ModelSpec` from parsed TOML ``data`` (``path``: for messages, data files).

    Parameters
    ----------
    data : dict
        The parsed TOML.
    path : path-like
        The file, for messages and to find data files beside it.
    """
    path = Path(path)
    fname = path.name
    top = Table(data, fname, _TOP)
    title = top.string("title", fname)
    top.string("description", "")
    omega = _sweep(top, fname)
    method: Method = "auto"
    if "solve" in top:
        # .string() checks the value against METHODS, the values of Method
        method = cast(Method, Table(top.raw("solve"), f"{fname}: [solve]", ("method",)).string(
            "method", "auto", METHODS
        ))
    entries = top.tables("substructure", None)
    # tolerances are read once the models are built: they name the models' parameters
    stripped = [_strip_tolerances(e) for e in entries or []]
    entries = [e for e, _ in stripped]
    has_sources = "source" in top
    if not entries and not has_sources:
        raise ModelFileError(f"{fname}: no [[substructure]] tables: a chain needs at least one")
    models = [
        _substructure(entry, f"{fname}: substructure {i + 1}", f"S{i + 1}", path.parent)
        for i, entry in enumerate(entries or [])
    ]
    sources = read_sources(top, fname, path.parent, _substructure) if has_sources else []
    if omega is None:
        grids = [m for m in _walk([*models, *(s.model for s in sources)])
                 if isinstance(m, _Data) or getattr(m, "is_data", False)]
        if not grids and not sources:
            raise ModelFileError(
                f"{fname}: missing [sweep] table (needed unless a data substructure gives the grid)"
            )
        # a measured part's grid, else the first source's blocked forces'
        omega = grids[0].omega if grids else sources[0].omega
    tolerances = {}
    toleranced = set()
    for i, (model, (_, tables)) in enumerate(zip(models, stripped, strict=True)):
        tol = _tolerances(model, tables, f"{fname}: substructure {i + 1} ({model.name!r})")
        tolerances.update(tol)
        if tol:
            toleranced.add(i)
    subs = []
    for i, model in enumerate(models):
        where = f"{fname}: substructure {i + 1} ({model.name!r})"
        try:
            check_model_memory(model, omega.size, where)
            subs.append(model.substructure(omega))
        except (ModelFileError, MemoryLimitError):
            raise
        except VibropowerError as exc:
            raise ModelFileError(f"{where}: {exc}") from None
        except _LEAKS as exc:
            # A value the model's own checks let through; still the file's fault.
            raise ModelFileError(f"{where}: invalid value: {exc}") from None
    # A toleranced part goes in as its model (evaluated again, on the same grid): the
    # uncertainty layer differentiates the model, which a Substructure no longer has.
    parts: list = [models[i] if i in toleranced else s for i, s in enumerate(subs)]
    if any(key in top for key in ASSEMBLY_SECTIONS):
        if "boundary" in top:
            raise ModelFileError(
                f"{fname}: [boundary] is for a chain; an assembly ([[join]], [[force]], "
                "[[velocity]]) gives its sources as [[force]] and [[velocity]]"
            )
        for src in sources:
            check_model_memory(src.model, omega.size, src.where)
        asm, random = build_assembly(top, fname, parts, omega, sources)
        return ModelSpec(path=path, title=title, chain=None, method=method, assembly=asm,
                         unit=_sweep_unit(top, fname), random=random, tolerances=tolerances)
    try:
        chain = Chain(parts, omega=omega if toleranced else None)
    except InputError as exc:
        raise ModelFileError(f"{fname}: {exc}") from None
    boundary = _boundary(top, fname, chain, path.parent)
    try:
        chain.boundary_values(**boundary)
    except InputError as exc:
        raise ModelFileError(f"{fname}: [boundary]: {exc}") from None
    return ModelSpec(
        path=path, title=title, chain=chain, boundary=boundary, method=method,
        unit=_sweep_unit(top, fname), tolerances=tolerances,
    )


def _walk(models):
    for m in models:
        if isinstance(m, Group):
            yield from _walk(m.parts)
        else:
            yield m


# -- [substructure.tolerance] --------------------------------------------------------------
def _strip_tolerances(entry: Any, prefix: str = "") -> tuple[Any, list]:
    """``entry`` without its ``tolerance`` tables (a group's parts' too) and those tables,
    as ``(prefix, table)``: a group part ``j``'s parameters are the group's ``parts[j].``."""
    if not isinstance(entry, dict):
        return entry, []
    found = [(prefix, entry["tolerance"])] if "tolerance" in entry else []
    out = {k: v for k, v in entry.items() if k != "tolerance"}
    if entry.get("type") == "group" and isinstance(entry.get("part"), list):
        parts = []
        for j, part in enumerate(entry["part"]):
            p, more = _strip_tolerances(part, f"{prefix}parts[{j}].")
            parts.append(p)
            found += more
        out["part"] = parts
    return out, found


def _tolerances(model, tables: list, where: str) -> dict[str, Tolerance]:
    """``{"part.parameter": Tolerance}`` from a substructure's ``tolerance`` tables."""
    out: dict[str, Tolerance] = {}
    given: dict[str, str] = {}  # "part.parameter" -> the key that set it
    if not tables:
        return out
    if isinstance(model, _Data) or getattr(model, "is_data", False):
        raise ModelFileError(f"{where}: tolerance: a measured part has no model parameters; "
                             "give its FRF noise as variance or coherence and averages")
    known = list(model.parameter_names())
    for prefix, table in tables:
        if not isinstance(table, dict):
            raise ModelFileError(f"{where}: tolerance must be a table of parameter = "
                                 f"tolerance, got {type_name(table)}")
        if table and "." in model.name:
            # "part.parameter" is split at the first dot (vibropower.uncertainty)
            raise ModelFileError(f"{where}: tolerance: the part's name {model.name!r} holds "
                                 "a '.', which a tolerance's 'part.parameter' cannot")
        for key, value in table.items():
            name = prefix + key
            # a whole array field: the same tolerance on every element, independently
            names = [n for n in known if n.startswith(f"{name}[") and "." not in n[len(name):]]
            if name not in known and not names:
                close = difflib.get_close_matches(name, known, n=1)
                hint = f" (did you mean {close[0][len(prefix):]!r}?)" if close else ""
                shown = ", ".join(k[len(prefix):] for k in known if k.startswith(prefix))
                raise ModelFileError(f"{where}: tolerance: unknown parameter {key!r}{hint}; "
                                     f"the model has {shown or 'none'}")
            tol = _tolerance(value, f"{where}: tolerance.{key}")
            for n in names or [name]:
                full = f"{model.name}.{n}"
                if full in given:  # a whole array's key and one element's: say which
                    raise ModelFileError(f"{where}: tolerance: {n!r} is given twice (by "
                                         f"tolerance.{given[full]} and tolerance.{key})")
                out[full], given[full] = tol, key
    return out


def _tolerance(value: Any, where: str) -> Tolerance:
    """A number (an absolute normal standard deviation) or ``{spread, relative,
    distribution}``."""
    if isinstance(value, dict):
        t = Table(value, where, _TOLERANCE)
        spread = t.number("spread")
        relative = t.boolean("relative", False)
        dist = t.string("distribution", "normal", DISTRIBUTIONS)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        spread, relative, dist = float(value), False, "normal"
    else:
        raise ModelFileError(f"{where} must be a standard deviation (a number, in the "
                             "parameter's unit) or a table {spread = .., relative = true, "
                             f"distribution = 'uniform'}}, got {type_name(value)} {value!r}")
    if not (np.isfinite(spread) and spread >= 0):
        raise ModelFileError(f"{where}: spread must be a finite number >= 0, got {spread!r}")
    try:
        return Tolerance(spread, relative, dist)
    except UncertaintyError as exc:  # pragma: no cover - checked above
        raise ModelFileError(f"{where}: {exc}") from None


# -- [sweep] -------------------------------------------------------------------------------
def _sweep(top: Table, fname: str) -> np.ndarray | None:
    if "sweep" not in top:
        return None
    t = Table(top.raw("sweep"), f"{fname}: [sweep]", _SWEEP)
    has_w = "omega_min" in t or "omega_max" in t
    has_f = "hz_min" in t or "hz_max" in t
    if has_w and has_f:
        raise ModelFileError(f"{t.where}: give omega_min/omega_max or hz_min/hz_max, not both")
    if has_f:
        lo, hi = hz_to_rad(t.number("hz_min")), hz_to_rad(t.number("hz_max"))
    else:
        lo, hi = t.number("omega_min"), t.number("omega_max")
    points = t.integer("points")
    spacing = t.string("spacing", "log", ("log", "linear"))
    try:
        return (log_sweep if spacing == "log" else linear_sweep)(float(lo), float(hi), points)
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {exc}") from None


def _sweep_unit(top: Table, fname: str) -> str:
    if "sweep" not in top:
        return "rad/s"
    t = Table(top.raw("sweep"), f"{fname}: [sweep]", _SWEEP)
    default = "hz" if ("hz_min" in t or "hz_max" in t) else "rad/s"
    return t.string("unit", default, ("rad/s", "hz"))


# -- [boundary] ----------------------------------------------------------------------------
def _boundary(top: Table, fname: str, chain: Chain | None = None, base: Path = Path()) -> dict:
    if "boundary" not in top:
        raise ModelFileError(f"{fname}: missing [boundary] table")
    t = Table(top.raw("boundary"), f"{fname}: [boundary]", _BOUNDARY)
    out = {}
    for key in _BOUNDARY:
        if key not in t:
            continue
        v = t.raw(key)
        where = f"{t.where}: {key}"
        if isinstance(v, dict) and chain is not None:
            out[key] = _spectrum(Table(v, where, ("file",)), key, chain, base)
        elif isinstance(v, list):
            out[key] = np.array(
                [as_complex(x, f"{where}[{j}]") for j, x in enumerate(v)], dtype=complex
            )
        else:
            out[key] = np.asarray(as_complex(v, where))
    return out


def _spectrum(t: Table, key: str, chain: Chain, base: Path) -> np.ndarray:
    """``key = { file = "..." }``: a spectrum file on the chain's grid, ``(nf, r)``."""
    from ..core.spectra import spectrum_on_grid

    sizes = chain.interface_sizes
    size = sizes[0] if key.endswith("_in") else sizes[-1]
    try:
        return spectrum_on_grid(base / t.string("file"), chain.omega, size)
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {exc}") from None


# -- [[substructure]] ----------------------------------------------------------------------
def _substructure(entry: Any, where: str, default_name: str, base: Path):
    if not isinstance(entry, dict):
        raise ModelFileError(f"{where} must be a table, got {type_name(entry)}")
    if isinstance(entry.get("name"), str):
        where = f"{where} ({entry['name']!r})"
    kind = entry.get("type")
    if kind is None:
        raise ModelFileError(f"{where}: missing required key 'type' (one of {', '.join(TYPES)})")
    pre = Table({"type": kind}, where, ("type",))
    kind = pre.string("type", choices=TYPES)
    t = Table(entry, where, (*_COMMON, *TYPES[kind]))
    name = t.string("name", default_name)
    if "name" not in entry:
        t.where = f"{where} ({name!r})"
    return _BUILDERS[kind](t, name, base, kind)


def _data(t: Table, name: str, base: Path, kind: str) -> _Data:
    rel = t.string("file")
    n_in = t.integer("n_in") if kind != "series" else None
    file = base / rel
    where = t.where
    try:
        _regular_file(file, f"{where}: data file {rel!r}")
        with open(file, "rb") as fh:
            magic = fh.read(6)
        # np.load would take any other bytes for a pickle; say what they really are.
        is_numpy = magic.startswith(b"PK") or magic == b"\x93NUMPY"
        archive = np.load(file, allow_pickle=False) if is_numpy else None
    except FileNotFoundError:
        raise ModelFileError(f"{where}: data file {rel!r} not found (looked in {base})") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{where}: cannot read data file {rel!r}: {exc}") from None
    if archive is None or not isinstance(archive, np.lib.npyio.NpzFile):
        raise ModelFileError(f"{where}: data file {rel!r} is not an .npz archive")
    with archive:
        missing = [k for k in ("omega", "matrix") if k not in archive.files]
        if missing:
            raise ModelFileError(
                f"{where}: data file {rel!r} lacks array {missing[0]!r} (it holds "
                f"{', '.join(archive.files) or 'nothing'}; needs 'omega' and 'matrix')"
            )
        try:
            # shapes and sizes from the headers first: a header may claim terabytes, or
            # a small archive may inflate to gigabytes of zeros before np.load refuses it
            _check_npz_headers(file, where, rel)
            w = archive["omega"]
            m = archive["matrix"]
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelFileError(f"{where}: cannot read data file {rel!r}: {exc}") from None
    if w.dtype.kind not in "iuf" or w.ndim != 1 or w.size == 0:
        raise ModelFileError(
            f"{where}: {rel}: 'omega' must be a non-empty 1-D real array, got "
            f"{w.dtype} of shape {w.shape}"
        )
    w = w.astype(float)
    if not np.all(np.isfinite(w)) or np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise ModelFileError(f"{where}: {rel}: 'omega' must be finite, > 0 and increasing")
    if (
        m.dtype.kind not in "iufc"
        or m.ndim != 3
        or m.shape[0] != w.size
        or m.shape[1] != m.shape[2]
    ):
        raise ModelFileError(
            f"{where}: {rel}: 'matrix' must be a numeric (nf, n, n) array with nf = {w.size}, "
            f"got {m.dtype} of shape {m.shape}"
        )
    if not np.all(np.isfinite(m)):
        bad = np.unique(np.nonzero(~np.isfinite(m))[0])
        raise ModelFileError(
            f"{where}: {rel}: 'matrix' has non-finite values at {bad.size} frequencies "
            f"(first at omega = {w[bad[0]]:g} rad/s)"
        )
    if n_in is not None and not 0 <= n_in <= m.shape[1]:
        raise ModelFileError(f"{where}: n_in must be in 0..{m.shape[1]}, got {n_in}")
    m = m.astype(complex)
    if "covariance" in t:
        return _Data(where, kind, file, w, m, n_in, name, None,
                     _covariance(t, file, rel, m, name))
    variance = _noise(t, file, rel, m, kind)
    return _Data(where, kind, file, w, m, n_in, name, variance)


def _covariance(t: Table, file: Path, rel: str, matrix: np.ndarray, name: str) -> np.ndarray:
    """``covariance = "array"`` of the .npz: ``C_ab = E[dM_a conj(dM_b)]`` over the
    row-major flattened entries, ``(nf, n*n, n*n)`` or one ``(n*n, n*n)`` for every line,
    Hermitian positive semi-definite (``Substructure``'s checks, as one line naming the
    key); its diagonal is the variance, so neither ``variance`` nor ``coherence`` with it."""
    from ..core.substructure import check_covariance

    other = [k for k in ("variance", "coherence", "averages") if k in t]
    if other:
        raise ModelFileError(f"{t.where}: give covariance or {other[0]}, not both (the "
                             "covariance's diagonal is the entries' variance)")
    c = _npz_array(t, "covariance", file, rel)
    if c.dtype.kind not in "iufc":
        raise ModelFileError(f"{t.where}: covariance: {rel}: {t.string('covariance')!r} "
                             f"must be numbers, got {c.dtype}")
    try:
        return check_covariance(c, matrix, name)
    except UncertaintyError as exc:
        msg = _one_line(str(exc)).removeprefix(f"substructure {name!r}: ")
        raise ModelFileError(f"{t.where}: covariance: {rel}: {msg}") from None


def _noise(t: Table, file: Path, rel: str, matrix: np.ndarray,
           kind: str = "mobility") -> np.ndarray | None:
    """The variance ``E|dM|^2`` of a data part's matrix: ``variance = "array"`` of the .npz,
    or (a mobility's) ``coherence`` (a number or an array of the .npz) with ``averages``;
    None if neither."""
    from ..core.frf_noise import variance_from_coherence

    if "coherence" in t and kind != "mobility":
        # an impedance or compliance is not measured entry by entry: a measured
        # mobility's noise reaches it through dZ = -Z dY Z, not as (1-g2)|Z|^2/(g2 n)
        raise ModelFileError(f"{t.where}: coherence is a measured mobility's: give this "
                             f"{kind} matrix's noise as variance (E|dM_ij|^2 of its entries), "
                             "or the part as the mobility measured")
    if "variance" in t and "coherence" in t:
        raise ModelFileError(f"{t.where}: give variance or coherence (with averages), not both")
    averages = coherence_averages(t)
    if "variance" in t:
        v = _npz_array(t, "variance", file, rel)
        if v.dtype.kind not in "iuf" or v.shape != matrix.shape:
            raise ModelFileError(f"{t.where}: variance: {rel}: {t.string('variance')!r} must "
                                 f"be a real array of the matrix's shape {matrix.shape}, got "
                                 f"{v.dtype} of shape {v.shape}")
        v = v.astype(float)
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ModelFileError(f"{t.where}: variance: {rel}: {t.string('variance')!r} "
                                 "must be finite and >= 0 (the variance of each entry at "
                                 "each line)")
        return v
    if "coherence" not in t:
        return None
    raw = t.raw("coherence")
    if isinstance(raw, str):
        g2 = _npz_array(t, "coherence", file, rel)
        if g2.dtype.kind not in "iuf":
            raise ModelFileError(f"{t.where}: coherence: {rel}: {raw!r} must be a real array")
    else:
        g2 = np.asarray(t.number("coherence"))
    check_coherence(t, g2)
    assert averages is not None  # coherence given: averages required above
    try:
        return variance_from_coherence(matrix, g2, averages)
    except (UncertaintyError, ValueError) as exc:  # a coherence array of another shape
        raise ModelFileError(f"{t.where}: coherence: {_one_line(str(exc))}") from None


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _npz_array(t: Table, key: str, file: Path, rel: str) -> np.ndarray:
    """The array named by ``key`` (a string) in the data part's .npz, read without pickles."""
    member = t.string(key)
    with np.load(file, allow_pickle=False) as archive:
        if member not in archive.files:
            raise ModelFileError(f"{t.where}: {key}: data file {rel!r} holds no array "
                                 f"{member!r} (it holds {', '.join(archive.files)})")
        with zipfile.ZipFile(file) as zf:
            shape, dtype, size = _npy_header(zf, f"{member}.npy")
        if dtype.hasobject:
            raise ModelFileError(f"{t.where}: {key}: {rel}: {member!r} holds Python objects "
                                 "(a pickle); vibropower reads numbers only")
        from ..core.limits import check_memory

        check_memory(4 * float(np.prod(shape, dtype=float)) * dtype.itemsize,
                     f"{t.where}: {rel}: {member!r} of shape {shape}")
        try:
            return np.asarray(archive[member])
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ModelFileError(f"{t.where}: cannot read {member!r} of {rel!r}: {exc}"
                                 ) from None


def _npy_header(zf: zipfile.ZipFile, member: str) -> tuple[tuple, np.dtype, int]:
    """Shape, dtype and declared uncompressed size of one array of an .npz, unread."""
    info = zf.getinfo(member)
    with zf.open(member) as fh:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy format version {version}")
    return tuple(shape), dtype, info.file_size


def _check_npz_headers(file: Path, where: str, rel: str) -> None:
    from ..core.limits import check_memory

    with zipfile.ZipFile(file) as zf:
        heads = {k: _npy_header(zf, f"{k}.npy") for k in ("omega", "matrix")}
    (ws, _, _), (ms, md, _) = heads["omega"], heads["matrix"]
    for key, (shape, dtype, size) in heads.items():
        if dtype.hasobject:
            raise ModelFileError(
                f"{where}: {rel}: '{key}' holds Python objects (a pickle); vibropower reads "
                "numbers only (allow_pickle=False)"
            )
        nbytes = float(np.prod(shape, dtype=float)) * dtype.itemsize
        # the zip directory's size must agree with the header: else the data are not what
        # the header says (a bomb, or a forged header)
        if size > nbytes + 65536:
            raise ModelFileError(
                f"{where}: {rel}: '{key}' inflates to {size} bytes but its header declares "
                f"{shape} of {dtype} ({int(nbytes)} bytes)"
            )
        check_memory(4 * nbytes, f"{where}: {rel}: '{key}' of shape {shape}")
    if len(ws) != 1 or len(ms) != 3 or ms[0] != ws[0] or ms[1] != ms[2]:
        raise ModelFileError(
            f"{where}: {rel}: 'matrix' must be a numeric (nf, n, n) array with nf = "
            f"{ws[0] if len(ws) == 1 else '?'}, got {md} of shape {ms}"
        )


def _terminal_3d(v: Any, where: str):
    t = Table(v, where, ("position", "direction", "label"))
    pos = t.numbers("position", [0.0, 0.0, 0.0], scalar=False)
    if np.shape(pos) != (3,):
        raise ModelFileError(f"{where}: position must be 3 numbers [x, y, z] in m, got {pos!r}")
    d = t.raw("direction", "z")
    if isinstance(d, list):
        d = tuple(t.numbers("direction", scalar=False))
    elif not isinstance(d, str):
        raise ModelFileError(f"{where}: direction must be a string or 3 numbers, got {d!r}")
    label = t.string("label", None)
    return (tuple(float(x) for x in pos), d, *(() if label is None else (label,)))


def _terminals_3d(t: Table, key: str, default: Any = REQUIRED) -> list:
    items = t.tables(key, default)
    return [_terminal_3d(v, f"{t.where}: {key}[{j}]") for j, v in enumerate(items)]


def _rigid(t: Table, name: str, base: Path, kind: str) -> RigidBody:
    raw = t.raw("inertia")
    if isinstance(raw, list) and raw and all(isinstance(r, list) for r in raw):
        J = t.matrix("inertia")
        if J.shape != (3, 3):
            raise ModelFileError(f"{t.where}: inertia must be 3 numbers or a 3x3 array")
    else:
        J3 = t.numbers("inertia", scalar=False)
        if J3.shape != (3,):
            raise ModelFileError(
                f"{t.where}: inertia must be [Jxx, Jyy, Jzz] (kg m^2) or a 3x3 array, got {raw!r}"
            )
        J = _inertia_tensor(*J3)
    return RigidBody(
        mass=t.number("mass"),
        inertia=J,
        inputs=_terminals_3d(t, "inputs"),
        outputs=_terminals_3d(t, "outputs", []),
        name=name,
    )


def _modal(t: Table, name: str, base: Path, kind: str) -> ModalSubstructure:
    dofs = t.raw("dofs", None)
    if dofs is not None and not (isinstance(dofs, list) and all(isinstance(x, str) for x in dofs)):
        raise ModelFileError(f"{t.where}: dofs must be an array of labels (strings), one per "
                             f"row of shapes, got {dofs!r}")
    return ModalSubstructure(
        shapes=t.matrix("shapes"),
        natural_frequencies=t.numbers("natural_frequencies", scalar=False),
        modal_masses=t.numbers("modal_masses"),
        n_in=t.integer("n_in"),
        damping_ratios=t.numbers("damping_ratios", 0.0),
        loss_factor=t.numbers("loss_factor", 0.0),
        name=name,
        dofs=dofs,
    )


def _beam_terminals(t: Table, key: str) -> list:
    v = t.raw(key, [] if key == "outputs" else REQUIRED)
    if not isinstance(v, list):
        raise ModelFileError(f"{t.where}: {key} must be an array of positions (m)")
    out: list[float | tuple[float, str]] = []
    for j, x in enumerate(v):
        where = f"{t.where}: {key}[{j}]"
        if isinstance(x, dict):
            tt = Table(x, where, ("x", "kind"))
            out.append((tt.number("x"), tt.string("kind", "w", ("w", "slope"))))
        elif isinstance(x, (int, float)) and not isinstance(x, bool):
            out.append(float(x))
        else:
            raise ModelFileError(
                f"{where} must be a position in m or a table {{x = ..., kind = 'slope'}}, got {x!r}"
            )
    return out


def _beam(t: Table, name: str, base: Path, kind: str) -> Beam:
    opt = {
        k: t.number(k, None)
        for k in ("mass", "omega1", "youngs_modulus", "density", "area", "second_moment")
    }
    return Beam(
        bc=t.string("bc"),
        length=t.number("length"),
        inputs=_beam_terminals(t, "inputs"),
        outputs=_beam_terminals(t, "outputs"),
        n_modes=t.integer("n_modes", 30),
        loss_factor=t.number("loss_factor", 0.0),
        damping_ratio=t.number("damping_ratio", 0.0),
        rigid_modes=t.boolean("rigid_modes", True),
        name=name,
        **opt,
    )


def _isolators(t: Table, name: str, base: Path, kind: str) -> IsolatorSet:
    return IsolatorSet(
        stiffness=t.numbers("stiffness"),
        loss_factor=t.numbers("loss_factor", 0.0),
        mass=t.numbers("mass", 0.0),
        count=t.integer("count", None),
        name=name,
    )


def _mass(t: Table, name: str, base: Path, kind: str) -> Mass:
    return Mass(mass=t.number("mass"), ports=t.integer("ports", 1), name=name)


def _spring(t: Table, name: str, base: Path, kind: str) -> Spring:
    return Spring(
        stiffness=t.number("stiffness"),
        loss_factor=t.number("loss_factor", 0.0),
        damping=t.number("damping", 0.0),
        ports=t.integer("ports", 2),
        name=name,
    )


def _damper(t: Table, name: str, base: Path, kind: str) -> Damper:
    return Damper(damping=t.number("damping"), ports=t.integer("ports", 2), name=name)


def _group(t: Table, name: str, base: Path, kind: str) -> Group:
    parts = t.tables("part")
    if not parts:
        raise ModelFileError(f"{t.where}: a group needs at least one [[substructure.part]]")
    built = [
        _substructure(p, f"{t.where}, part {j + 1}", f"{name} part {j + 1}", base)
        for j, p in enumerate(parts)
    ]
    return Group(built, name=name)


_BUILDERS = {
    "mobility": _data,
    "impedance": _data,
    "series": _data,
    "rigid_body": _rigid,
    "modal": _modal,
    "beam": _beam,
    "isolators": _isolators,
    "mass": _mass,
    "spring": _spring,
    "damper": _damper,
    "group": _group,
    "fe": fe_from_table,
    "uff": uff_from_table,
    "plate": plate_from_table,
}
