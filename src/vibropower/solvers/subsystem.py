"""Subsystems: consecutive substructures condensed into one equivalent substructure.

The seed's "subsystem assembled from several inter-connected substructures": the inner
interfaces of ``S_a .. S_b`` are eliminated, leaving one :class:`~vibropower.Substructure`
whose inputs are ``S_a``'s inputs and whose outputs are ``S_b``'s outputs.  Substituting
it into a chain leaves every outer interface force and velocity unchanged.

For two mobilities ``a`` (inputs ``i``, outputs ``j``) and ``b`` (inputs ``j``, outputs
``o``), with ``F_j`` the force ``a`` exerts on ``b`` and ``S = a22 + b11``, compatibility of
``v_j`` gives ``F_j = S^-1 (a21 f_i - b12 f_o)`` and so::

    Y = [[a11 - a12 S^-1 a21,  a12 S^-1 b12],
         [b21 S^-1 a21,        b22 - b21 S^-1 b12]]

This is one progressive step (:func:`vibropower.solvers.step.condense`) through ``a``
with ``b``'s inputs as the downstream relation, ``v_j = b11 F_j - b12 F_o``: the step's
equivalent mobility is ``Y11``, its transmitted term ``-Y12`` and its transfer
``F_j = G f_i - H F_o`` gives ``Y21 = b21 G``, ``Y22 = b22 + b21 H``.

A series element ``C`` simply adds to the adjoining diagonal block
(``[[C + b11, b12], [b21, b22]]`` before ``b``, ``a22 + C`` after ``a``); two series
elements add their compliances.  When a mobility is missing the impedances are condensed
instead, by the same step on the dual pair (impedances read as mobilities, see
:mod:`vibropower.solvers.eim`): the outer interfaces are two apart, so the dual signs
flip the off-diagonal blocks (``Z12 = -za12 S^-1 zb12``, ``Z21 = -zb21 S^-1 za21``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from ..core.errors import InputError, InterfaceError, NotApplicableError
from ..core.substructure import Model, Substructure
from .step import StepBlocks, condense

__all__ = ["combine", "combine_pair"]


def combine(
    substructures: Sequence[Substructure | Model],
    omega: np.ndarray | None = None,
    name: str | None = None,
) -> Substructure:
    """Condense consecutive substructures into one with the same outer terminals.

    Parameters
    ----------
    substructures : sequence of Substructure or Model
        ``S_a .. S_b`` in chain order (``S_k``'s outputs joined to ``S_(k+1)``'s inputs).
    omega : array_like, optional
        Angular frequencies, rad/s; required if models are given.
    name : str, optional
        Name of the result (default: the names joined by ``+``).

    Returns
    -------
    Substructure
        Series form if all are series elements, else mobility form when every part has
        a mobility (or is a series element), else impedance form.

    Raises
    ------
    InterfaceError
        If consecutive terminal counts or frequency grids disagree.
    NotApplicableError
        If neither a mobility nor an impedance condensation exists.
    """
    subs = list(substructures)
    if not subs:
        raise InputError("combine needs at least one substructure")
    built = []
    for s in subs:
        if isinstance(s, Substructure):
            built.append(s)
        elif isinstance(s, Model):
            if omega is None:
                raise InputError(f"{s.name!r} is a model: give combine an omega")
            built.append(s.substructure(np.asarray(omega, dtype=float)))
        else:
            raise InputError(f"{type(s).__name__} is not a Substructure or model")
    out = built[0]
    for s in built[1:]:
        out = combine_pair(out, s)
    label = name if name is not None else "+".join(s.name for s in built)
    return out.renamed(label)


def _has_mobility(s: Substructure) -> bool:
    return s.form == "series" or s.has_form("mobility")


def combine_pair(a: Substructure, b: Substructure, name: str | None = None) -> Substructure:
    """Condense ``a`` followed by ``b`` (``a``'s outputs joined to ``b``'s inputs).

    Parameters
    ----------
    a : Substructure
        The first substructure.
    b : Substructure
        The second; ``b.n_in == a.n_out``.
    name : str, optional
        Default ``"<a>+<b>"``.
    """
    if a.n_out != b.n_in:
        raise InterfaceError(
            f"{a.name!r} has {a.n_out} outputs but {b.name!r} has {b.n_in} inputs"
        )
    if a.omega.shape != b.omega.shape or not np.allclose(a.omega, b.omega, rtol=1e-12, atol=0):
        raise InterfaceError(f"{a.name!r} and {b.name!r} have different frequency grids")
    label = name if name is not None else f"{a.name}+{b.name}"
    w = a.omega
    # the outer DOFs keep their labels (a's inputs, b's outputs) where they are distinct
    outer = [*a.dofs[:a.n_in], *b.dofs[b.n_in:]]
    dofs = outer if len(set(outer)) == len(outer) else None
    if a.form == "series" and b.form == "series":
        return Substructure.series(w, a.compliance() + b.compliance(), name=label, dofs=dofs)
    if _has_mobility(a) and _has_mobility(b):
        return Substructure.from_mobility(w, _mobility_pair(a, b), a.n_in, name=label,
                                          dofs=dofs)
    if a.has_form("impedance") and b.has_form("impedance"):
        return Substructure.from_impedance(w, _impedance_pair(a, b), a.n_in, name=label,
                                           dofs=dofs)
    raise NotApplicableError(
        f"cannot condense {a.name!r} and {b.name!r}: neither both mobilities nor both "
        "impedances exist"
    )


def _mobility_pair(a: Substructure, b: Substructure) -> np.ndarray:
    if a.form == "series":
        b11, b12, b21, b22 = b.blocks("mobility")
        return np.block([[a.compliance() + b11, b12], [b21, b22]])
    if b.form == "series":
        a11, a12, a21, a22 = a.blocks("mobility")
        return np.block([[a11, a12], [a21, a22 + b.compliance()]])
    return _pair(a, b, "mobility")


def _impedance_pair(a: Substructure, b: Substructure) -> np.ndarray:
    Y = _pair(a, b, "impedance")
    i, j = a.n_in, Y.shape[1] - b.n_out  # the dual signs: (-1)^2 across two interfaces
    Y[:, :i, j:] *= -1.0
    Y[:, j:, :i] *= -1.0
    return Y


def _pair(
    a: Substructure, b: Substructure, form: Literal["mobility", "impedance"]
) -> np.ndarray:
    """``a`` then ``b`` condensed by one step, both read as mobilities of ``form``."""
    mat = a.mobility() if form == "mobility" else a.impedance()
    b11, b12, b21, b22 = b.blocks(form)
    st = condense(StepBlocks.from_mobility(mat, a.n_in, a.name), b11, -b12, rcond=False)
    return np.block([[st.equivalent_mobility, -st.tail],
                     [b21 @ st.transfer, b22 + b21 @ st.source]])
