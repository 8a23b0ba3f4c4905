"""Several independent substructures side by side, acting as one (e.g. two machines)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..core._docs import DERIVATIVES, SUBSTRUCTURE, documented
from ..core.errors import InputError, InterfaceError, NotApplicableError, NumericalWarning
from ..core.frequency import as_omega
from ..core.limits import check_memory, model_terminals
from ..core.substructure import Model, Substructure, unique_labels
from ._derivatives import choose

__all__ = ["Group"]

@dataclass(frozen=True)
class Group:
    """Independent substructures side by side, acting as one (e.g. two machines).

    The group's inputs are the inputs of all parts in order, then its outputs are the
    outputs of all parts in order; its matrix is block diagonal, since the parts do not
    touch each other.

    Parameters
    ----------
    parts : sequence of models
        Anything with ``.substructure(omega)`` (or :class:`~vibropower.Substructure`).
    name : str
        Name for messages and plots.
    """

    parts: Sequence
    name: str = "group"

    @property
    def n_terminals(self) -> int | None:
        """Terminal DOFs of all parts, from their parameters alone (None: not known).

        What :func:`vibropower.core.limits.model_terminals` reads for the memory estimate.
        """
        try:
            parts = [model_terminals(p) for p in self.parts]
        except TypeError:
            return None
        known = [p for p in parts if p is not None]
        return sum(known) if len(known) == len(parts) else None

    @documented(SUBSTRUCTURE)
    def substructure(self, omega: np.ndarray) -> Substructure:
        """Block-diagonal series, mobility or impedance form on ``omega`` (rad/s)."""
        if isinstance(self.parts, (str, bytes)) or not hasattr(self.parts, "__len__"):
            raise InputError(
                f"group {self.name!r}: parts must be a sequence of models, got "
                f"{type(self.parts).__name__}"
            )
        if len(self.parts) == 0:  # not `not parts`: an array's truth value is ambiguous
            raise InputError(f"group {self.name!r}: needs at least one part")
        for j, p in enumerate(self.parts):
            if not isinstance(p, (Substructure, Model)):
                raise InputError(
                    f"group {self.name!r}: part {j + 1} is of type {type(p).__name__}, not "
                    "a Substructure or model"
                )
        w = as_omega(omega, f"group {self.name!r}: omega")
        subs = [p if isinstance(p, Substructure) else p.substructure(w) for p in self.parts]
        for s in subs:  # a data part on another grid: its numbers belong to other frequencies
            if s.omega.shape != w.shape or not np.allclose(s.omega, w, rtol=1e-12, atol=0):
                raise InterfaceError(
                    f"group {self.name!r}: part {s.name!r} is on a different frequency grid "
                    f"({s.nf} points, {s.omega[0]:.6g}..{s.omega[-1]:.6g} rad/s) than the "
                    f"group's ({w.size} points, {w[0]:.6g}..{w[-1]:.6g} rad/s)")
        # a part's DOF "label" becomes "part/label", inputs of all parts first
        ins = [f"{s.name}/{d}" for s in subs for d in s.dofs[: s.n_in]]
        outs = [f"{s.name}/{d}" for s in subs for d in s.dofs[s.n_in :]]
        dofs = unique_labels(ins + outs)
        if all(s.form == "series" for s in subs):
            return Substructure.series(
                w, _block_diag([s.compliance() for s in subs]), self.name, dofs=dofs,
                variance=_variances(subs, "series", _block_diag),
                covariance=_covariances(subs, "series", _positions(subs, False), self.name),
            )
        # the form its measured parts store first: a converted matrix's entries are no
        # longer the measured ones, so the other would drop their FRF noise
        measured = {s.form for s in subs if s.variance is not None}
        order: tuple[Literal["mobility", "impedance"], ...] = \
            ("impedance", "mobility") if measured == {"impedance"} else ("mobility", "impedance")
        for form in order:
            if all(s.has_form(form) for s in subs):
                mats = [s.mobility() if form == "mobility" else s.impedance() for s in subs]
                mat = _interleave(mats, subs)
                make = (
                    Substructure.from_mobility
                    if form == "mobility"
                    else (Substructure.from_impedance)
                )
                var = _variances(subs, form, lambda m: _interleave(m, subs))
                cov = _covariances(subs, form, _positions(subs, True), self.name)
                if measured and var is None and cov is None:
                    warnings.warn(
                        f"group {self.name!r}: its measured parts store "
                        f"{' and '.join(sorted(measured))} forms, the group is a {form}: "
                        "their FRF noise is dropped (group parts measured in one form)",
                        NumericalWarning, stacklevel=2)
                return make(w, mat, sum(s.n_in for s in subs), name=self.name, dofs=dofs,
                            variance=None if cov is not None else var, covariance=cov)
        raise NotApplicableError(
            f"group {self.name!r}: its parts have no common mobility or impedance form"
        )


    def parameter_names(self) -> tuple[str, ...]:
        """Its parts' parameters, ``"parts[j].name"`` (``j`` from 0, the part's own name
        from its ``parameter_names``); a part given as a Substructure has none."""
        return tuple(n for j, p in enumerate(self.parts) for n in _part_names(p, j))

    @documented(DERIVATIVES)
    def derivatives(self, omega: np.ndarray, params=None) -> dict[str, np.ndarray]:
        """Derivatives of the group's stored matrix with respect to its parts' parameters.

        The part's derivative (:meth:`derivatives` of its model) in the part's block,
        converted to the group's form when the part stores the other one
        (``dY = -Y dZ Y``, ``dZ = -Z dY Z``); zero elsewhere."""
        names = choose(params, self.parameter_names(), f"group {self.name!r}")
        group = self.substructure(omega)
        w = group.omega
        subs = [p if isinstance(p, Substructure) else p.substructure(w) for p in self.parts]
        out = {}
        for name in names:
            j = int(name[len("parts["):name.index("]")])
            key = name[name.index("].") + 2:]
            d = self.parts[j].derivatives(w, [key])[key]
            s = subs[j]
            if group.form != s.form:
                own = s.mobility() if group.form == "mobility" else s.impedance()
                d = -own @ d @ own
            mats = [np.zeros_like(q.matrix, dtype=complex) for q in subs]
            mats[j] = d
            out[name] = _block_diag(mats) if group.form == "series" \
                else _interleave(mats, subs)
        return out

def _variances(subs: list[Substructure], form: str, place) -> np.ndarray | None:
    """The parts' variances in the group's layout, when every part that has one stores
    the group's form (a converted matrix's entries are no longer the measured ones: its
    variance is dropped, and so, with it, the group's); None otherwise."""
    if all(s.variance is None for s in subs):
        return None
    if any(s.variance is not None and s.form != form for s in subs):
        return None
    return place([np.zeros(s.matrix.shape) if s.variance is None else s.variance
                  for s in subs]).real


def _positions(subs: list[Substructure], interleaved: bool) -> list[np.ndarray]:
    """Per part, the group's row (and column) of each row of the part's stored matrix:
    the block diagonal's (a series part's ``r x r`` compliance, a mobility's or an
    impedance's every terminal), reordered as :func:`_interleave` does when
    ``interleaved``."""
    sizes = [s.matrix.shape[1] for s in subs]
    offsets = np.cumsum([0] + sizes)
    where = np.arange(offsets[-1])
    if interleaved:
        ins = [i for s, o in zip(subs, offsets, strict=False) for i in range(o, o + s.n_in)]
        outs = [i for s, o, k in zip(subs, offsets, sizes, strict=False)
                for i in range(o + s.n_in, o + k)]
        where = np.argsort(np.array(ins + outs, dtype=np.intp))  # big index -> group's
    return [where[o:o + k] for o, k in zip(offsets, sizes, strict=False)]


def _covariances(subs: list[Substructure], form: str, rows: list[np.ndarray],
                 name: str = "group") -> np.ndarray | None:
    """The group's covariance across its flattened entries, when a part has one: each
    part's block (its covariance, or its variance on the diagonal) at its entries'
    places, zero across parts (they are measured apart: independent) and at the entries
    between them (exact zeros); None when no part has a covariance, or a part with a
    variance stores another form than the group's (as :func:`_variances`)."""
    if all(s.covariance is None for s in subs):
        return None
    if any(s.variance is not None and s.form != form for s in subs):
        return None
    n = sum(s.matrix.shape[1] for s in subs)
    # dense across the group's entries, mostly zeros: 16 nf n^4 bytes
    check_memory(16.0 * subs[0].nf * float(n) ** 4,
                 f"the covariance of group {name!r} ({len(subs)} parts, {n} DOFs, "
                 f"{subs[0].nf} lines; give its parts to the assembly one by one instead)")
    out = np.zeros((subs[0].nf, n * n, n * n), dtype=complex)
    for s, g in zip(subs, rows, strict=True):
        if s.variance is None:
            continue
        flat = (g[:, None] * n + g[None, :]).ravel()  # the part's (i, j), row-major
        block = s.covariance if s.covariance is not None else \
            np.einsum("fa,ab->fab", s.variance.reshape(s.nf, -1), np.eye(flat.size))
        out[:, flat[:, None], flat[None, :]] = block
    return out


def _part_names(part, j: int) -> list[str]:
    names = getattr(part, "parameter_names", None)
    if names is None or not callable(getattr(part, "derivatives", None)):
        return []
    return [f"parts[{j}].{k}" for k in names()]


def _block_diag(mats: list[np.ndarray]) -> np.ndarray:
    nf = mats[0].shape[0]
    n = sum(m.shape[1] for m in mats)
    out = np.zeros((nf, n, n), dtype=complex)
    i = 0
    for m in mats:
        k = m.shape[1]
        out[:, i : i + k, i : i + k] = m
        i += k
    return out


def _interleave(mats: list[np.ndarray], subs: list[Substructure]) -> np.ndarray:
    # Reorder the block diagonal so that all inputs come first, then all outputs.
    big = _block_diag(mats)
    ins: list[int] = []
    outs: list[int] = []
    i = 0
    for s in subs:
        ins.extend(range(i, i + s.n_in))
        outs.extend(range(i + s.n_in, i + s.n_terminals))
        i += s.n_terminals
    order = np.array(ins + outs, dtype=np.intp)
    return big[:, order[:, None], order[None, :]]
