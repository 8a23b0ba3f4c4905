"""Atomic file writes: a temporary file in the target's directory, then ``os.replace``.

A reader therefore sees either the old complete file or the new complete one, never a
truncated result, even if the writer fails or is interrupted half way.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO

__all__ = ["atomic_write", "atomic_write_all"]


@contextlib.contextmanager
def _temp_beside(path: Path) -> Iterator[tuple[IO[bytes], Path]]:
    # Same directory as the target, so that os.replace is a rename on one file system.
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp_path = Path(tmp)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh, tmp_path
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` atomically.

    Parameters
    ----------
    path : path-like
        Target file; its directory must exist.
    write : callable
        ``write(fh)`` writes the whole content into the binary file object ``fh``.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    return atomic_write_all({path: write})[0]


def atomic_write_all(
    writers: Mapping[str | os.PathLike, Callable[[IO[bytes]], None]],
) -> list[Path]:
    """Write several files so that none is replaced unless all were written in full.

    Every temporary file is completed first; only then are they renamed onto their
    targets, one ``os.replace`` each.  If any writer fails, every temporary file is
    removed and no target is touched.  The renames themselves are not one transaction:
    should one fail (rare, since each stays in its own directory), the targets renamed
    before it are new, the rest old, and the leftover temporary files are removed.

    Parameters
    ----------
    writers : mapping of path to callable
        Target path -> ``write(fh)`` as in :func:`atomic_write`.

    Returns
    -------
    list of pathlib.Path
        The targets, in order.
    """
    done: list[tuple[Path, Path]] = []
    try:
        for target, write in writers.items():
            path = Path(target)
            with _temp_beside(path) as (fh, tmp):
                write(fh)
            done.append((tmp, path))
    except BaseException:
        for tmp, _ in done:
            tmp.unlink(missing_ok=True)
        raise
    mode = _default_mode()
    try:
        for tmp, path in done:
            # mkstemp makes the file private (0600); give it the mode a plain open()
            # would, or keep the mode of the file it replaces.
            try:
                os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else mode)
            except OSError:
                pass
            os.replace(tmp, path)
    except BaseException:
        for tmp, _ in done:
            tmp.unlink(missing_ok=True)
        raise
    return [path for _, path in done]


def _default_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask
