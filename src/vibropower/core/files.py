"""What a path names: the one check that a file to read is a regular file.

Reading a FIFO blocks until a writer comes, a device may never end, and a directory is
no file at all: each reader asks :func:`special_kind` first and names what it found.
"""

from __future__ import annotations

import stat
from pathlib import Path

from .errors import InputError

__all__ = ["special_kind"]


def special_kind(path: str | Path) -> str | None:
    """None for a regular file, else what ``path`` is: ``"a directory"``, ``"a FIFO (named
    pipe)"`` or ``"a device or socket"``.

    Parameters
    ----------
    path : path-like
        The path, followed through symbolic links.

    Raises
    ------
    FileNotFoundError
        If nothing is there (the caller says "not found" in its own words).
    InputError
        If the name holds a NUL character, which no file name can.
    """
    if "\0" in str(path):  # os.stat would raise a bare ValueError
        raise InputError(f"file name {str(path)!r} holds a NUL character (\\0): no file "
                         "can have that name")
    mode = Path(path).stat().st_mode
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    return "a FIFO (named pipe)" if stat.S_ISFIFO(mode) else "a device or socket"
