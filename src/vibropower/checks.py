"""Numerical honesty: is a solved chain's power balance closed, its data passive?

For each substructure the power it absorbs is computed twice: from the interface values,
``P_k - P_(k+1)``, and from its own matrix and the solved forces (or velocities),
``1/2 Re(f^H Y f)`` (``1/2 Re(v^H Z v)``, ``1/2 Re(F^H C F)`` for a series element).
They agree to round-off when the solve is accurate; their difference, relative to
``1/2 |f| |v|``, is the balance residual.  A substructure that absorbs negative power is
non-passive (measured FRFs can be); that is reported, not hidden.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CheckReport", "check_result", "BALANCE_TOL", "RCOND_TOL"]

#: Balance residual (relative to 1/2 |f||v|) above which a result is flagged.
BALANCE_TOL = 1e-6
#: Reciprocal condition number of an inverted matrix below which a result is flagged.
RCOND_TOL = 1e-12


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_result` found.

    Attributes
    ----------
    ok : bool
        True when nothing was flagged.
    messages : tuple of str
        One line per problem, naming the substructure and the frequencies concerned.
    balance_residual : numpy.ndarray
        Shape ``(nf, n)``: per frequency and substructure, the power balance residual.
    absorbed : numpy.ndarray
        Shape ``(nf, n)``: power absorbed by each substructure from its own matrix, W.
    rcond : numpy.ndarray or None
        Shape ``(nf,)``: worst reciprocal condition number the solver met, if it
        reported one.
    """

    ok: bool
    messages: tuple[str, ...]
    balance_residual: np.ndarray
    absorbed: np.ndarray
    rcond: np.ndarray | None = field(default=None)

    def __str__(self) -> str:
        return "ok" if self.ok else "\n".join(self.messages)


def _freqs(omega: np.ndarray, mask: np.ndarray) -> str:
    idx = np.nonzero(mask)[0]
    shown = ", ".join(f"{omega[i]:.6g}" for i in idx[:5])
    more = f" and {idx.size - 5} more" if idx.size > 5 else ""
    return f"{idx.size} frequencies ({shown}{more} rad/s)"


def _norm(x: np.ndarray) -> np.ndarray:
    """Row 2-norms, scaled so that huge (but finite) values do not overflow."""
    m = np.max(np.abs(x), axis=1, initial=0.0)
    safe = np.where(m > 0, m, 1.0)
    return m * np.linalg.norm(x / safe[:, None], axis=1)


def _absorbed(sub, f_in, f_out_applied, v_in, v_out):
    """Power absorbed by ``sub`` from its own matrix, and the scale 1/2 |f||v|."""
    if sub.form == "series":
        d = 0.5 * np.real(np.einsum("fi,fij,fj->f", np.conj(f_in), sub.compliance(), f_in))
        dv = v_in - v_out
        return d, 0.5 * _norm(f_in) * _norm(dv)
    f = np.concatenate([f_in, f_out_applied], axis=1)
    v = np.concatenate([v_in, v_out], axis=1)
    if sub.form == "mobility":
        d = 0.5 * np.real(np.einsum("fi,fij,fj->f", np.conj(f), sub.matrix, f))
    else:
        # f = Z v, so 1/2 Re(f^H v) = 1/2 Re(v^H Z^H v) = 1/2 Re(v^H Z v)
        d = 0.5 * np.real(np.einsum("fi,fij,fj->f", np.conj(v), sub.matrix, v))
    return d, 0.5 * _norm(f) * _norm(v)


def check_result(result, balance_tol: float = BALANCE_TOL, rcond_tol: float = RCOND_TOL):
    """Check a :class:`~vibropower.results.Result` for imbalance and non-passivity.

    Parameters
    ----------
    result : Result
        A solved chain (it carries its substructures).
    balance_tol : float
        Flag balance residuals above this, relative to ``1/2 |f| |v|``.
    rcond_tol : float
        Flag frequencies where the solver's reciprocal condition estimate is below this.

    Returns
    -------
    CheckReport
    """
    subs = result.substructures
    omega = result.omega
    nf, n = omega.size, len(subs)
    resid = np.zeros((nf, n))
    absorbed = np.zeros((nf, n))
    msgs: list[str] = []
    with np.errstate(over="ignore", invalid="ignore"):
        _balance(result, subs, resid, absorbed, msgs, balance_tol)
    rcond = result.matrices.get("rcond") if result.matrices else None
    if rcond is not None:
        low = rcond < rcond_tol
        if np.any(low):
            msgs.append(
                f"near-singular solve (reciprocal condition down to {rcond.min():.2g}) at "
                f"{_freqs(omega, low)}: results there may have lost most of their digits"
            )
    return CheckReport(not msgs, tuple(msgs), resid, absorbed, rcond)


def _balance(result, subs, resid, absorbed, msgs, balance_tol) -> None:
    omega = result.omega
    tiny = np.finfo(float).tiny
    for k, s in enumerate(subs):
        F1, F2 = result.forces[k], result.forces[k + 1]
        V1, V2 = result.velocities[k], result.velocities[k + 1]
        d, scale = _absorbed(s, F1, -F2, V1, V2)
        interface = result.dissipated(k + 1)
        resid[:, k] = np.abs(d - interface) / np.maximum(scale, tiny)
        absorbed[:, k] = d
        bad = resid[:, k] > balance_tol
        if np.any(bad):
            msgs.append(
                f"substructure {s.name!r}: power balance does not close (worst residual "
                f"{resid[:, k].max():.2g}) at {_freqs(omega, bad)}"
            )
        gen = d < -1e-9 * np.maximum(scale, tiny)
        if np.any(gen):
            msgs.append(
                f"substructure {s.name!r} is non-passive: it generates power "
                f"(down to {d.min():.3g} W) at {_freqs(omega, gen)}"
            )
