"""Reading FE matrices: Matrix Market (``.mtx``, ``.mtx.gz``) and scipy sparse ``.npz``.

Both are read by scipy (:func:`scipy.io.mmread`, :func:`scipy.sparse.load_npz`, which
refuses pickles); every failure is an :class:`~vibropower.core.errors.InputError` naming the
file.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.files import special_kind
from ..core.limits import check_memory

__all__ = ["read_matrix", "read_labels"]


def _ending_in_newline(path: Path):
    """``path``, or its content with a final newline added, for ``scipy.io.mmread``.

    scipy 1.17's Matrix Market reader (fast_matrix_market) reads past the end of a file
    whose last number stops at a bare exponent (``1 1 1e`` with no newline after): it
    crashed the process, where the same file with a final newline is a clean
    ``ValueError``.
    """
    import io

    if path.name.endswith(".gz"):
        import gzip

        with gzip.open(path, "rb") as fh:
            data = fh.read()
    else:
        with open(path, "rb") as fh:
            size = fh.seek(0, io.SEEK_END)
            if size == 0:
                return path
            fh.seek(size - 1)
            if fh.read(1) == b"\n":
                return path
            fh.seek(0)
            data = fh.read()
    return io.BytesIO(data if data.endswith(b"\n") else data + b"\n")


def read_matrix(path: str | Path, what: str = "matrix"):
    """A real square sparse matrix from ``.mtx`` / ``.mtx.gz`` or a scipy sparse ``.npz``.

    Parameters
    ----------
    path : path-like
        The file.
    what : str
        What the matrix is (``"mass"``, ...), for messages.

    Returns
    -------
    scipy.sparse.csr_matrix
        Shape ``(N, N)``, float64.

    Raises
    ------
    InputError
        If the file is missing, unreadable, complex, or not square.
    """
    import scipy.sparse as sp  # lazily: loading a model file needs it only for FE types

    path = Path(path)
    name = path.name
    try:
        kind = special_kind(path)
    except OSError:
        raise InputError(f"{what} file {name!r} not found (looked in {path.parent})") from None
    if kind is not None:
        raise InputError(f"{what} file {str(path)!r} is {kind}, not a regular file")
    try:
        if name.endswith((".mtx", ".mtx.gz", ".mm")):
            from scipy.io import mminfo, mmread

            # the header's declared size first: a 3-line file claiming 1e8 DOFs read for
            # minutes at 17 GB before anything said no
            rows, cols, entries, fmt, _, symmetry = mminfo(path)
            nbytes = (16.0 * rows * cols if fmt == "array" else
                      24.0 * entries * (1 if symmetry == "general" else 2) + 8.0 * rows)
            check_memory(nbytes, f"{what} file {name!r} ({rows} x {cols}, {entries} "
                         "entries declared)")
            m = mmread(_ending_in_newline(path))
        elif name.endswith(".npz"):
            m = sp.load_npz(path)
        else:
            raise InputError(
                f"{what} file {name!r}: give a Matrix Market .mtx or a scipy sparse .npz"
            )
    except InputError:
        raise
    except (OSError, ValueError, TypeError, IndexError, EOFError, KeyError,
            zipfile.BadZipFile) as exc:
        raise InputError(f"cannot read {what} file {name!r}: {exc}") from None
    m = sp.csr_matrix(m)
    if np.iscomplexobj(m.data):
        raise InputError(f"{what} file {name!r} holds a complex matrix; FE matrices are real")
    if m.shape[0] != m.shape[1] or m.shape[0] == 0:
        raise InputError(f"{what} file {name!r}: matrix must be square, got shape {m.shape}")
    return m.astype(float)


def read_labels(path: str | Path) -> tuple[str, ...]:
    """DOF labels from a text file, one per line (blank lines and ``#`` comments skipped).

    Parameters
    ----------
    path : path-like
        The label file.
    """
    path = Path(path)
    try:
        kind = special_kind(path)  # a FIFO would block the read forever
        if kind is not None:
            raise InputError(f"DOF label file {str(path)!r} is {kind}, not a regular file")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(
            f"DOF label file {path.name!r} not found (looked in {path.parent})"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read DOF label file {path.name!r}: {exc}") from None
    return tuple(
        line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")
    )


#: Keys of the model-file type ``fe`` (besides ``name`` and ``type``).
FE_KEYS = (
    "mass",
    "stiffness",
    "damping",
    "loss_factor",
    "damping_ratio",
    "dofs",
    "inputs",
    "outputs",
    "n_modes",
    "residual",
    "method",
    "shift",
)


def _terminal_list(t, key: str, default) -> list:
    from ..core.errors import ModelFileError

    v = t.raw(key, default)
    ok = isinstance(v, list) and all(
        isinstance(x, str) or (isinstance(x, int) and not isinstance(x, bool)) for x in v
    )
    if not ok:
        raise ModelFileError(
            f"{t.where}: {key} must be an array of DOF labels (strings) or indices (integers)"
        )
    return v


def fe_from_table(t, name: str, base: Path, kind: str = "fe"):
    """The model-file type ``fe``: an :class:`~vibropower.FEModel` from matrix files.

    ``t`` is the substructure's :class:`vibropower.io._fields.Table`; file names are
    relative to ``base``.  See ``docs/model-files.md``.
    """
    from ..core.errors import ModelFileError
    from ..models.fe import FEModel
    from ._fields import REQUIRED

    try:
        mats = {
            key: read_matrix(base / t.string(key), key)
            for key in ("mass", "stiffness", "damping")
            if key in t or key != "damping"
        }
        dofs = t.raw("dofs", None)
        if isinstance(dofs, str):
            dofs = read_labels(base / dofs)
        elif dofs is not None and not (
            isinstance(dofs, list) and all(isinstance(x, str) for x in dofs)
        ):
            raise ModelFileError(
                f"{t.where}: dofs must be an array of labels or the name of a text file"
            )
    except ModelFileError:
        raise
    except InputError as exc:
        raise ModelFileError(f"{t.where}: {exc}") from None
    if "damping_ratio" in t:
        other = [key for key in ("damping", "loss_factor") if key in t]
        if other:
            raise ModelFileError(f"{t.where}: damping_ratio cannot be combined with "
                                 f"{other[0]}: give one damping model")
    residual = t.raw("residual", True)
    if residual not in (True, False, "static"):
        raise ModelFileError(
            f"{t.where}: residual must be true, false or 'static', got {residual!r}"
        )
    return FEModel(
        mass=mats["mass"],
        stiffness=mats["stiffness"],
        damping=mats.get("damping"),
        loss_factor=t.number("loss_factor", None),
        damping_ratio=t.numbers("damping_ratio", None),
        dofs=dofs,
        inputs=_terminal_list(t, "inputs", REQUIRED),
        outputs=_terminal_list(t, "outputs", []),
        n_modes=t.integer("n_modes", None),
        residual=residual,
        method=t.string("method", "modal", ("modal", "exact")),
        shift=t.number("shift", None),
        name=name,
    )
