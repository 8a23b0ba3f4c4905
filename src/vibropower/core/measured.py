"""Measured data with DOF labels: FRFs (responses x references), spectra, cross-spectra.

Three pure data types, validated once where they are made:

:class:`FRF`
    A rectangular FRF matrix ``H[f, i, j]`` (response ``responses[i]`` over reference
    force ``references[j]``), ``(nf, n_resp, n_ref)``, given as mobility, accelerance or
    receptance and held as mobility ``V / F`` (m s^-1 N^-1, ``exp(+j omega t)``):
    ``Y = A / (j omega)`` from an accelerance, ``Y = j omega R`` from a receptance.
:class:`Spectrum`
    Complex peak amplitudes ``(nf, n)`` at labelled DOFs: velocities (m/s; an
    acceleration or displacement spectrum is converted on the way in) or forces (N).
:class:`CrossSpectrum`
    A cross-spectral matrix ``S[f] = E[x x^H]`` per unit bandwidth ``(nf, n, n)``,
    Hermitian (the library's peak convention, docs/theory.md "Random excitation"),
    of velocities or forces, converted like a spectrum (``S_vv = S_aa / omega^2``).

Every type refuses NaN or inf, a grid that is not rad/s > 0 increasing, labels that are
not unique one-line strings, and a shape that does not fit the labels, each in one line
naming the argument.  A measured driving-point mobility (a response label equal to a
reference label) must have ``Re Y_ii >= 0`` (the power ``1/2 |F|^2 Re Y_ii`` a force puts
in): where it does not, a :class:`~vibropower.core.errors.NumericalWarning` names the DOF
and the band (first and last frequency, Hz).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from . import providers
from .dofs import check_printable
from .errors import InputError, NumericalWarning
from .frequency import as_omega, rad_to_hz

__all__ = ["FRF", "Spectrum", "CrossSpectrum", "same_grid", "GRID_RTOL", "PASSIVITY_TOL",
           "HERMITIAN_TOL", "FRF_QUANTITIES", "SPECTRUM_QUANTITIES"]

#: Relative tolerance to which two grids are the same grid.
GRID_RTOL = 1e-9
#: A driving-point mobility with ``Re Y_ii < -PASSIVITY_TOL |Y_ii|`` is reported non-passive.
PASSIVITY_TOL = 1e-6
#: A cross-spectrum with ``|S - S^H| > HERMITIAN_TOL max|S|`` at a frequency is refused.
HERMITIAN_TOL = 1e-8
#: FRF quantities: the power of ``j omega`` that turns the mobility into each.
FRF_QUANTITIES = {"mobility": 0, "accelerance": 1, "receptance": -1}
#: Spectrum quantities: what each is stored as, and the power of ``j omega`` from it.
SPECTRUM_QUANTITIES = {"velocity": ("velocity", 0), "acceleration": ("velocity", 1),
                       "displacement": ("velocity", -1), "force": ("force", 0)}


def _labels(value, what: str, n: int | None = None) -> tuple[str, ...]:
    """Unique one-line string labels (``n`` of them if given), or a one-line error."""
    if isinstance(value, str) or not isinstance(value, (Sequence, np.ndarray)):
        raise InputError(f"{what} must be a sequence of DOF labels (e.g. ['1:z']), got "
                         f"{value!r}"[:200])
    labels = tuple(value)
    for lab in labels:
        if not isinstance(lab, str) or not lab or lab != lab.strip():
            raise InputError(f"{what}: label {lab!r} must be a non-empty string without outer "
                             "blanks")
        check_printable(lab, f"{what}: label")
    if len(set(labels)) != len(labels):
        twice = next(lab for lab in labels if labels.count(lab) > 1)
        raise InputError(f"{what}: label {twice!r} is given twice")
    if n is not None and len(labels) != n:
        raise InputError(f"{what}: {len(labels)} labels for {n} values")
    return labels


def _complex(value, what: str, ndim: int) -> np.ndarray:
    try:
        a = np.array(value, dtype=complex)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be an array of numbers") from None
    if a.ndim != ndim:
        raise InputError(f"{what} must have {ndim} dimensions (frequency first), got shape "
                         f"{a.shape}")
    bad = ~np.isfinite(a)
    if np.any(bad):
        first = np.unravel_index(int(np.argmax(bad)), a.shape)
        raise InputError(f"{what} holds {int(bad.sum())} NaN or inf values (first at index "
                         f"{tuple(int(i) for i in first)})")
    a.flags.writeable = False
    return a


def _jw_power(omega: np.ndarray, p: int, ndim: int) -> np.ndarray:
    """``(j omega)^p`` shaped to broadcast over a frequency-first array of ``ndim``."""
    return ((1j * omega) ** p).reshape((-1,) + (1,) * (ndim - 1))


def same_grid(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two grids (rad/s) are one grid, to a relative :data:`GRID_RTOL`.

    Parameters
    ----------
    a, b : numpy.ndarray
        Angular frequencies, rad/s.
    """
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=GRID_RTOL, atol=0))


def check_grids(a: np.ndarray, b: np.ndarray, what_a: str, what_b: str) -> None:
    """One-line :class:`InputError` unless ``a`` and ``b`` are the same grid.

    Parameters
    ----------
    a, b : numpy.ndarray
        Angular frequencies, rad/s.
    what_a, what_b : str
        What each grid belongs to, for the message.
    """
    if same_grid(a, b):
        return
    if a.shape != b.shape:
        detail = f"{a.size} against {b.size} frequencies"
    else:
        i = int(np.argmax(~np.isclose(a, b, rtol=GRID_RTOL, atol=0)))
        detail = f"first difference at index {i}: {a[i]:.9g} against {b[i]:.9g} rad/s"
    raise InputError(f"the frequency grids of {what_a} ({a[0]:.6g}..{a[-1]:.6g} rad/s) and "
                     f"{what_b} ({b[0]:.6g}..{b[-1]:.6g} rad/s) differ: {detail}")


def _band(omega: np.ndarray, mask: np.ndarray) -> str:
    f = rad_to_hz(omega[mask])
    return f"{f[0]:.4g}..{f[-1]:.4g} Hz ({int(mask.sum())} of {omega.size} frequencies)"


def _pick(labels: tuple[str, ...], wanted, what: str, where: str) -> list[int]:
    """Indices of ``wanted`` in ``labels``; unknown ones named in one line."""
    wanted = _labels(wanted, f"{where}: {what}")
    unknown = [w for w in wanted if w not in labels]
    if unknown:
        raise InputError(f"{where}: unknown {what} {', '.join(map(repr, unknown))} (it has "
                         f"{', '.join(labels)})"[:300])
    return [labels.index(w) for w in wanted]


class FRF:
    """Measured FRFs from reference forces to responses, held as mobility.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, ``(nf,)``, > 0, increasing.
    H : array_like
        Complex ``(nf, n_resp, n_ref)``: ``H[f, i, j]`` is response ``responses[i]`` per
        unit force at ``references[j]``, of ``quantity``.
    responses : sequence of str
        Response DOF labels (rows).
    references : sequence of str
        Reference (force) DOF labels (columns).
    quantity : {"mobility", "accelerance", "receptance"}
        What ``H`` is: m s^-1 N^-1, m s^-2 N^-1 or m N^-1.
    name : str
        For messages.

    Attributes
    ----------
    omega : numpy.ndarray
        rad/s, ``(nf,)``.
    H : numpy.ndarray
        Mobility, complex ``(nf, n_resp, n_ref)``, read-only.
    responses, references : tuple of str
        The labels.
    name : str

    Examples
    --------
    >>> import numpy as np, vibropower as vp
    >>> w = np.array([10.0, 20.0])
    >>> frf = vp.FRF(w, np.ones((2, 1, 1)) * 1j * w[:, None, None], ["a"], ["a"],
    ...              quantity="accelerance")
    >>> frf.H[:, 0, 0]                       # A / (j w): a unit mobility
    array([1.+0.j, 1.+0.j])
    """

    def __init__(self, omega, H, responses, references, quantity: str = "mobility",
                 name: str = "FRF") -> None:
        if not isinstance(name, str):
            raise InputError(f"FRF: name must be a string, got {name!r}")
        w = as_omega(omega, f"{name}: omega")
        if not isinstance(quantity, str) or quantity not in FRF_QUANTITIES:
            raise InputError(f"{name}: quantity must be one of {', '.join(FRF_QUANTITIES)}, "
                             f"got {quantity!r}")
        h = _complex(H, f"{name}: H", 3)
        if h.shape[0] != w.size:
            raise InputError(f"{name}: H has {h.shape[0]} frequencies (first axis) but omega "
                             f"{w.size}")
        rsp = _labels(responses, f"{name}: responses", h.shape[1])
        ref = _labels(references, f"{name}: references", h.shape[2])
        p = FRF_QUANTITIES[quantity]
        if p:
            h = h / _jw_power(w, p, 3)
            h.flags.writeable = False
        self.omega, self.H, self.responses, self.references, self.name = w, h, rsp, ref, name
        self._check_passivity()

    def _check_passivity(self) -> None:
        for i, lab in enumerate(self.responses):
            if lab not in self.references:
                continue
            y = self.H[:, i, self.references.index(lab)]
            bad = y.real < -PASSIVITY_TOL * np.abs(y)
            if np.any(bad):
                warnings.warn(
                    f"{self.name}: the driving-point mobility at {lab!r} is non-passive (Re Y < 0:"
                    f" it would give power out) over {_band(self.omega, bad)}: check the "
                    "measurement's sign and calibration there",
                    NumericalWarning, stacklevel=3)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(nf, n_resp, n_ref)``."""
        return self.H.shape

    def __repr__(self) -> str:
        return (f"FRF({self.name!r}, {self.omega.size} frequencies, {len(self.responses)} "
                f"responses x {len(self.references)} references)")

    def as_quantity(self, quantity: str = "mobility") -> np.ndarray:
        """The FRFs as mobility, accelerance (``j omega Y``) or receptance (``Y / (j omega)``).

        Parameters
        ----------
        quantity : {"mobility", "accelerance", "receptance"}
            What to return.
        """
        if not isinstance(quantity, str) or quantity not in FRF_QUANTITIES:
            raise InputError(f"{self.name}: quantity must be one of "
                             f"{', '.join(FRF_QUANTITIES)}, got {quantity!r}")
        return self.H * _jw_power(self.omega, FRF_QUANTITIES[quantity], 3)

    def select(self, responses=None, references=None) -> FRF:
        """The FRFs of some responses and references, in the order given.

        Parameters
        ----------
        responses, references : sequence of str, optional
            Labels; default all, in their order.
        """
        i = (list(range(len(self.responses))) if responses is None
             else _pick(self.responses, responses, "responses", self.name))
        j = (list(range(len(self.references))) if references is None
             else _pick(self.references, references, "references", self.name))
        with warnings.catch_warnings():  # said once, when this one was made
            warnings.simplefilter("ignore", NumericalWarning)
            return FRF(self.omega, self.H[:, i][:, :, j], [self.responses[k] for k in i],
                       [self.references[k] for k in j], name=self.name)

    @classmethod
    def from_uff(cls, path, responses, references, omega=None,
                 interpolation: str = "polar", name: str | None = None) -> FRF:
        """FRFs read from a universal file (dataset 58 FRFs, via pyuff), as mobility.

        As :meth:`vibropower.Substructure.from_uff` reads them
        (:func:`vibropower.io.uff.read_uff`): labels ``"<node>:<dir>"``, a negative
        direction flips the sign, units where the file states them, displacement or
        acceleration FRFs converted to mobility, Hz to rad/s.  Every pair (response,
        reference) asked for must be in the file.

        Parameters
        ----------
        path : path-like
            The universal file.
        responses, references : sequence of str
            Labels of the rows and columns, in this order.
        omega : array_like, optional
            Resample onto this grid, rad/s (see :func:`vibropower.io.uff.resample`).
        interpolation : {"polar", "cartesian"}
            How to resample.
        name : str, optional
            Default the file's stem.
        """
        w, h, rsp, ref, stem = providers.uff_frf(  # vibropower.io.uff.uff_frf
            path, responses, references, omega, interpolation)
        return cls(w, h, rsp, ref, name=stem if name is None else name)


class _Spectral:
    """What :class:`Spectrum` and :class:`CrossSpectrum` share."""

    omega: np.ndarray
    values: np.ndarray
    dofs: tuple[str, ...]
    quantity: str
    name: str

    def _init(self, omega, values, dofs, quantity, name, ndim) -> tuple[np.ndarray, int]:
        kind = type(self).__name__
        if not isinstance(name, str):
            raise InputError(f"{kind}: name must be a string, got {name!r}")
        w = as_omega(omega, f"{name}: omega")
        if not isinstance(quantity, str) or quantity not in SPECTRUM_QUANTITIES:
            raise InputError(f"{name}: quantity must be one of "
                             f"{', '.join(SPECTRUM_QUANTITIES)}, got {quantity!r}")
        v = _complex(values, f"{name}: values", ndim)
        if v.shape[0] != w.size:
            raise InputError(f"{name}: values have {v.shape[0]} frequencies (first axis) but "
                             f"omega {w.size}")
        self.dofs = _labels(dofs, f"{name}: dofs", v.shape[1])
        stored, p = SPECTRUM_QUANTITIES[quantity]
        self.omega, self.quantity, self.name = w, stored, name
        return v, p

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.name!r}, {self.quantity}, {self.omega.size} "
                f"frequencies, dofs {', '.join(self.dofs)})"[:200])

    def index(self, dofs, what: str = "dofs") -> list[int]:
        """Positions of some labels in :attr:`dofs` (an unknown one named in one line).

        Parameters
        ----------
        dofs : sequence of str
            Labels.
        what : str
            What they are, for the message.
        """
        return _pick(self.dofs, dofs, what, self.name)


class Spectrum(_Spectral):
    """Complex spectra (peak amplitudes) at labelled DOFs, ``(nf, n)``.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, ``(nf,)``.
    values : array_like
        Complex ``(nf, n)`` (or ``(nf,)`` for one DOF).
    dofs : sequence of str
        One label per column.
    quantity : {"velocity", "acceleration", "displacement", "force"}
        What ``values`` are (m/s, m/s^2, m, N); kinematic ones are held as velocity
        (``a / (j omega)``, ``j omega x``).
    name : str
        For messages.

    Attributes
    ----------
    omega : numpy.ndarray
    values : numpy.ndarray
        Complex ``(nf, n)``, read-only: velocity (m/s) or force (N).
    dofs : tuple of str
    quantity : str
        ``"velocity"`` or ``"force"``.
    name : str
    """

    def __init__(self, omega, values, dofs, quantity: str = "velocity",
                 name: str = "spectrum") -> None:
        if isinstance(values, (list, tuple, np.ndarray)) and np.ndim(values) == 1:
            values = np.asarray(values)[:, None]
        v, p = self._init(omega, values, dofs, quantity, name, 2)
        if p:
            v = v / _jw_power(self.omega, p, 2)
            v.flags.writeable = False
        self.values = v

    def select(self, dofs) -> Spectrum:
        """The spectra at some DOFs, in the order given.

        Parameters
        ----------
        dofs : sequence of str
            Labels.
        """
        i = self.index(dofs)
        return Spectrum(self.omega, self.values[:, i], [self.dofs[k] for k in i],
                        self.quantity, self.name)

    def cross(self) -> CrossSpectrum:
        """The rank-one cross-spectrum ``x x^H`` of these spectra (a deterministic signal)."""
        v = self.values
        return CrossSpectrum(self.omega, v[:, :, None] * v[:, None, :].conj(), self.dofs,
                             self.quantity, self.name)

    @classmethod
    def from_csv(cls, path, dofs=None, quantity: str = "velocity",
                 name: str | None = None) -> Spectrum:
        """A spectrum file (``.csv`` or ``.npz``) as :func:`vibropower.core.spectra.read_spectrum`
        reads it: a frequency column ``omega_rad_s`` or ``frequency_Hz``, then one column
        per DOF or pairs ``<label>_re,<label>_im``.

        Parameters
        ----------
        path : path-like
            The file.
        dofs : sequence of str, optional
            Labels of the value columns; default the file's column names (without
            ``_re``/``_im``; an ``.npz`` may hold them as ``dofs``).
        quantity : {"velocity", "acceleration", "displacement", "force"}
            What the file's values are.
        name : str, optional
            Default the file's stem.
        """
        from .spectra import read_labelled_spectrum

        w, v, names = read_labelled_spectrum(path)
        return cls(w, v, names if dofs is None else dofs, quantity,
                   Path(path).stem if name is None else name)

    @classmethod
    def from_uff(cls, path, dofs=None, amplitude: str = "peak",
                 name: str | None = None) -> Spectrum:
        """Spectra from a universal file: its datasets 58 of function type 12 (spectrum).

        Labels, signs and units as for FRFs (:func:`vibropower.io.uff.read_uff_spectra`);
        displacement and acceleration become velocity, force stays force (one quantity a
        file).

        Parameters
        ----------
        path : path-like
            The universal file.
        dofs : sequence of str, optional
            Labels ``"<node>:<dir>"`` to take, in this order; default all, in file order.
        amplitude : {"peak", "rms"}
            What the file's amplitudes are: ``"rms"`` values are multiplied by sqrt(2)
            (the library's spectra are peak amplitudes).
        name : str, optional
            Default the file's stem.
        """
        if amplitude not in ("peak", "rms"):
            raise InputError(f"Spectrum.from_uff: amplitude must be 'peak' or 'rms', got "
                             f"{amplitude!r}")
        w, entries, quantity, stem = providers.uff_spectra(path)
        labels = tuple(entries)
        take = labels if dofs is None else _labels(dofs, f"{stem}: dofs")
        unknown = [d for d in take if d not in entries]
        if unknown:
            raise InputError(f"{stem}: no spectrum at {', '.join(map(repr, unknown))} (the "
                             f"file has {', '.join(labels)})"[:300])
        values = np.column_stack([entries[d] for d in take])
        scale = np.sqrt(2.0) if amplitude == "rms" else 1.0
        return cls(w, scale * values, take, quantity, stem if name is None else name)


class CrossSpectrum(_Spectral):
    """Cross-spectral matrices ``S = E[x x^H]`` per unit bandwidth at labelled DOFs.

    Parameters
    ----------
    omega : array_like
        Angular frequencies, rad/s, ``(nf,)``.
    S : array_like
        Complex ``(nf, n, n)``, Hermitian at every frequency (to a relative
        :data:`HERMITIAN_TOL`; it is then made exactly so).
    dofs : sequence of str
        One label per row and column.
    quantity : {"velocity", "acceleration", "displacement", "force"}
        Of what; kinematic ones are held as velocity (``S_aa / omega^2``,
        ``omega^2 S_xx``).
    name : str
        For messages.

    Attributes
    ----------
    omega : numpy.ndarray
    values : numpy.ndarray
        Complex ``(nf, n, n)``, Hermitian, read-only.
    dofs : tuple of str
    quantity : str
        ``"velocity"`` or ``"force"``.
    name : str
    """

    def __init__(self, omega, S, dofs, quantity: str = "velocity",
                 name: str = "cross-spectrum") -> None:
        v, p = self._init(omega, S, dofs, quantity, name, 3)
        if v.shape[1] != v.shape[2]:
            raise InputError(f"{name}: S must be square (nf, n, n), got shape {v.shape}")
        skew = np.max(np.abs(v - v.conj().transpose(0, 2, 1)), axis=(1, 2))
        scale = np.max(np.abs(v), axis=(1, 2))
        bad = skew > HERMITIAN_TOL * scale
        if np.any(bad):
            raise InputError(f"{name}: S is not Hermitian (S != S^H) over "
                             f"{_band(self.omega, bad)}: a cross-spectrum has S_ji = conj(S_ij)")
        v = 0.5 * (v + v.conj().transpose(0, 2, 1))
        if p:
            v = v * np.abs(self.omega.reshape(-1, 1, 1)) ** (-2 * p)
        v.flags.writeable = False
        self.values = v

    def select(self, dofs) -> CrossSpectrum:
        """The cross-spectra among some DOFs, in the order given.

        Parameters
        ----------
        dofs : sequence of str
            Labels.
        """
        i = self.index(dofs)
        return CrossSpectrum(self.omega, self.values[:, i][:, :, i], [self.dofs[k] for k in i],
                             self.quantity, self.name)

    def auto(self) -> np.ndarray:
        """The auto-spectra (the real diagonal), ``(nf, n)``."""
        return np.diagonal(self.values, axis1=1, axis2=2).real.copy()

    @classmethod
    def from_csv(cls, path, dofs=None, quantity: str = "velocity",
                 name: str | None = None) -> CrossSpectrum:
        """A cross-spectrum file (:func:`vibropower.core.spectra.read_cross_spectrum`):
        CSV columns ``<a>|<b>_re,<a>|<b>_im`` (an entry given one way is filled the other
        by conjugation), or an ``.npz`` with ``omega``, ``S`` and ``dofs``.

        Parameters
        ----------
        path : path-like
            The file.
        dofs : sequence of str, optional
            Labels to take, in this order; default all, in the file's order.
        quantity : {"velocity", "acceleration", "displacement", "force"}
            What the file's values are the cross-spectra of.
        name : str, optional
            Default the file's stem.
        """
        from .spectra import read_cross_spectrum

        w, S, labels = read_cross_spectrum(path)
        out = cls(w, S, labels, quantity, Path(path).stem if name is None else name)
        return out if dofs is None else out.select(dofs)

    @classmethod
    def from_uff(cls, path, dofs=None, convention: str = "rms",
                 name: str | None = None) -> CrossSpectrum:
        """Cross-spectra from a universal file: datasets 58 of function type 2
        (auto-spectrum), 3 (cross-spectrum) or 9 (power spectral density).

        A cross-spectrum dataset is ``S[rsp, ref] = E[x_rsp conj(x_ref)]`` (Bendat and
        Piersol's ``G_xy`` with ``x`` the reference); an entry measured one way only is
        filled the other by conjugation, one measured neither way is refused.  Labels,
        signs and units as for FRFs (the unit label is the amplitude's, squared here);
        displacement and acceleration become velocity.

        Parameters
        ----------
        path : path-like
            The universal file.
        dofs : sequence of str, optional
            Labels to take, in this order; default every one, in file order.
        convention : {"rms", "peak"}
            What the file's values are: ``"rms"`` (default: an analyser's one-sided
            mean-square spectra ``G``) are doubled into the library's peak convention
            ``S = 2 G`` (docs/theory.md, "Random excitation"); ``"peak"`` are taken as
            they are.
        name : str, optional
            Default the file's stem.
        """
        if convention not in ("peak", "rms"):
            raise InputError(f"CrossSpectrum.from_uff: convention must be 'rms' or 'peak', "
                             f"got {convention!r}")
        w, entries, quantity, stem = providers.uff_spectra(path, cross=True)
        labels = tuple(dict.fromkeys(lab for pair in entries for lab in pair))
        take = labels if dofs is None else _labels(dofs, f"{stem}: dofs")
        unknown = [d for d in take if d not in labels]
        if unknown:
            raise InputError(f"{stem}: no cross-spectrum involves {', '.join(map(repr, unknown))}"
                             f" (the file has {', '.join(labels)})"[:300])
        n = len(take)
        S = np.empty((w.size, n, n), dtype=complex)
        missing = []
        for i, a in enumerate(take):
            for j, b in enumerate(take):
                if (a, b) in entries:
                    S[:, i, j] = entries[(a, b)]
                elif (b, a) in entries:
                    S[:, i, j] = entries[(b, a)].conj()
                else:
                    missing.append((a, b))
        if missing:
            a, b = missing[0]
            raise InputError(f"{stem}: {len(missing)} cross-spectra missing, first {a!r} / "
                             f"{b!r} (nor its conjugate)")
        scale = 2.0 if convention == "rms" else 1.0
        return cls(w, scale * S, take, quantity, stem if name is None else name)
