"""Shared pieces of the benchmark scripts: cases, baselines, timing, tables.

Not a test module: nothing here asserts a time.  Every ratio printed by the scripts is
between timings taken in the same process, interleaved, so machine load affects both
sides alike.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import vibropower as vp  # noqa: E402
from vibropower.core.conventions import power  # noqa: E402
from vibropower.solvers import solve_emm  # noqa: E402


def build_audit_passes() -> None:
    """Audit by the compiled passes from the first checked kernel solve on, as a process
    does once its audits have paid for their compile, or at once when numba's cache holds
    them (``NumbaBackend.audit_ready``); like the kernel's, their compile is never timed
    (warm-up calls)."""
    if has_numba():
        from vibropower.solvers import OPTIONS

        OPTIONS["cost_model"].audit_price = 0.0


def machine() -> str:
    """One line describing the machine and the BLAS."""
    try:
        from threadpoolctl import threadpool_info

        blas = ", ".join(f"{i['internal_api']} {i.get('version', '')}" for i in threadpool_info())
    except ImportError:
        blas = "unknown BLAS"
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}, {blas}")


def blas_threads(n: int):
    """Context limiting BLAS to ``n`` threads (threadpoolctl), or a no-op with a note."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        import contextlib

        print(f"(threadpoolctl not installed: BLAS threads not limited to {n})",
              file=sys.stderr)
        return contextlib.nullcontext()
    return threadpool_limits(n)


def timeit(funcs: dict[str, Callable], repeat: int = 5, min_time: float = 0.0,
           prime: bool = False) -> dict:
    """Fastest seconds per call of each function, runs interleaved round-robin.

    The minimum, not the median: on this shared two-core machine load from other users
    only ever adds time, and the same call varied by up to 1.5x between rounds.  With
    ``prime`` each timed call follows an untimed call of the same function: for calls
    of hundreds of MB, whichever ran after another function's frees paid fresh pages
    and cold caches (at r = 50 the call after the floor took 0.5 s more, in whatever
    order), which a loop of the same call does not.
    """
    times: dict[str, list] = {k: [] for k in funcs}
    for f in funcs.values():  # warm-up (caches, lazy conversions)
        f()
    for _ in range(repeat):
        for k, f in funcs.items():
            if prime:
                f()
            t0 = time.perf_counter()
            f()
            times[k].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in times.items()}


def table(rows: list[list], header: list[str]) -> str:
    """A GitHub-markdown table."""
    cells = [header] + [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + " |"  # noqa: E731
    out = [line(cells[0]), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in cells[1:]]
    return "\n".join(out)


def _fmt(c) -> str:
    if isinstance(c, float):
        if c == 0 or 1e-3 <= abs(c) < 1e4:
            return f"{c:.3g}"
        return f"{c:.2e}"
    return str(c)


# -- cases ---------------------------------------------------------------------------
def raft(nf: int):
    """The paper's raft (vibropower.studies.raft) on ``nf`` log-spaced frequencies."""
    from vibropower.studies import raft as r
    omega = vp.log_sweep(1.0, 2000.0, nf)
    chain = r.raft_chain(omega)
    return chain, {"force_in": r.raft_force(), "velocity_out": 0}


def random_mobility_chain(n: int, r: int, nf: int, pool: int | None = None, seed: int = 0):
    """Chain of ``n`` random passive mobilities with ``r`` DOFs at every interface.

    With ``pool`` the chain cycles through that many distinct substructures (a chain of
    10^4 distinct 12x12 mobilities on 10^3 frequencies would hold 23 GB of input).
    """
    from chains import boundary, passive_impedance

    rng = np.random.default_rng(seed)
    omega = np.linspace(10.0, 1000.0, nf)
    distinct = n if pool is None else min(pool, n)
    subs = []
    for k in range(distinct):
        Z = passive_impedance(rng, omega, 2 * r)
        Y = np.linalg.solve(Z, np.broadcast_to(np.eye(2 * r), Z.shape))
        subs.append(vp.Substructure.from_mobility(omega, Y, r, name=f"S{k + 1}"))
    chain = vp.Chain([subs[k % distinct] for k in range(n)])
    return chain, boundary(rng, chain, 1)


def has_numba() -> bool:
    """Whether the compiled EMM kernel (``vibropower[fast]``) is available."""
    try:
        import vibropower.solvers._numba  # noqa: F401
    except ImportError:
        return False
    return True


def progressive(chain, bc, numba: bool | None = None) -> Callable:
    """The progressive EMM solve of case 1 (all interface F and V; powers from them).

    ``numba`` sets ``OPTIONS["numba"]`` for the call (None: leave it as it is).  The
    first call compiles (or loads the cached) kernel; :func:`timeit` warms up first.
    """
    from vibropower.solvers import OPTIONS

    kind, start, kind_end, end = chain.boundary_values(**bc)
    subs = chain.substructures

    def run():
        old = OPTIONS["numba"]
        if numba is not None:
            OPTIONS["numba"] = numba
        try:
            F, V, _ = solve_emm(subs, kind, start, kind_end, end)
        finally:
            OPTIONS["numba"] = old
        return [power(f, v) for f, v in zip(F, V, strict=True)]

    return run


def direct(chain, bc) -> Callable:
    """The direct (monolithic) solver."""
    return lambda: chain.solve(**bc, method="direct", check=False) if _has_check() else \
        chain.solve(**bc, method="direct")


def _has_check() -> bool:
    import inspect

    return "check" in inspect.signature(vp.Chain.solve).parameters


def floor(n: int, r: int, nf: int, iterations: int | None = None) -> Callable:
    """n batched (nf, r, r) solves with r right-hand sides plus n batched matmuls.

    With ``iterations < n`` only that many are run and the caller scales by n/iterations
    (the floor is linear in n by construction).
    """
    rng = np.random.default_rng(1)
    A = rng.normal(size=(nf, r, r)) + 1j * rng.normal(size=(nf, r, r)) + 4 * np.eye(r)
    B = rng.normal(size=(nf, r, r)) + 1j * rng.normal(size=(nf, r, r))
    its = n if iterations is None else iterations

    def run():
        X = B
        for _ in range(its):
            X = np.linalg.solve(A, B)
            X = np.matmul(A, X)
        return X

    return run


def lmfbs(chain, bc, frequencies: slice | None = None) -> tuple[Callable, Callable]:
    """Plain-numpy LM-FBS of the assembly, as an engineer would write it by hand.

    Uncoupled block-diagonal mobility ``Y`` of all substructures with mobilities;
    signed Boolean ``B`` (one row per interface DOF, +1 on the upstream side, -1 on the
    downstream side); a series element between two substructures is the interface
    flexibility ``C``.  ``Y_c = Y - Y B^T (B Y B^T + C)^-1 B Y``, batched over frequency;
    the prescribed end velocity enters as ``B v = c``.  Returns ``(run, check)``: ``run``
    computes the coupled response, ``check`` the largest relative difference of the
    interface velocities from the progressive solve (a sanity check of the baseline).
    """
    subs = chain.substructures
    sl = slice(None) if frequencies is None else frequencies
    blocks, offsets, N = [], [], 0
    for s in subs:
        if s.form == "series":
            offsets.append(None)
            continue
        blocks.append(s.mobility()[sl])
        offsets.append(N)
        N += s.n_terminals
    nf = blocks[0].shape[0]
    _, start, _, end = chain.boundary_values(**bc)
    start, end = start[sl], end[sl]
    rows: list = []  # (upstream dof or None, downstream dof or None, compliance or None)
    k = 0
    while k < len(subs):
        s = subs[k]
        if s.form == "series":
            k += 1
            continue
        up = [offsets[k] + s.n_in + i for i in range(s.n_out)]
        j, C = k + 1, None
        while j < len(subs) and subs[j].form == "series":
            C = subs[j].compliance()[sl] if C is None else C + subs[j].compliance()[sl]
            j += 1
        down = [offsets[j] + i for i in range(subs[j].n_in)] if j < len(subs) else None
        rows.append((up, down, C))
        k = j
    nB = sum(len(u) for u, _, _ in rows)
    Bm = np.zeros((nB, N))
    Cint = np.zeros((nf, nB, nB), dtype=complex)
    c = np.zeros((nf, nB), dtype=complex)
    row = 0
    for up, down, C in rows:
        m = len(up)
        Bm[row + np.arange(m), up] = 1.0
        if down is not None:
            Bm[row + np.arange(m), down] = -1.0
            if C is not None:
                Cint[:, row:row + m, row:row + m] = C
        else:
            c[:, row:row + m] = end  # prescribed end velocity
        row += m
    f = np.zeros((nf, N), dtype=complex)
    f[:, : subs[0].n_in] = start

    def run():
        Y = np.zeros((nf, N, N), dtype=complex)
        o = 0
        for b in blocks:
            Y[:, o:o + b.shape[1], o:o + b.shape[1]] = b
            o += b.shape[1]
        YBt = Y @ Bm.T
        BY = Bm @ Y
        BYBt = BY @ Bm.T + Cint
        Yc = Y - YBt @ np.linalg.solve(BYBt, BY)
        corr = YBt @ np.linalg.solve(BYBt, c[..., None])
        v = (Yc @ f[..., None] + corr)[..., 0]
        return v

    def check():
        v = run()
        ref = chain.solve(**bc, method="emm")
        worst = 0.0
        for k2, s in enumerate(subs):
            if s.form == "series" or s.n_in == 0:
                continue
            got = v[:, offsets[k2]:offsets[k2] + s.n_in]
            want = ref.velocity(k2 + 1)[sl]
            worst = max(worst, float(np.max(np.linalg.norm(got - want, axis=1)
                                            / np.linalg.norm(want, axis=1))))
        return worst

    return run, check
