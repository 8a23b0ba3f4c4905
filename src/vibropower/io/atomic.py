"""Atomic file writes: a temporary file in the target's directory, then ``os.replace``.

A reader therefore sees either the old complete file or the new complete one, never a
truncated result, even if the writer fails or is interrupted half way.

:func:`atomic_write_set` replaces the result files of one run *as a set*: every file
is completed as a temporary in the output directory first, then they are renamed onto
their targets with SIGINT and SIGTERM held back, so an interrupt cannot fall between two
renames; nothing else in the directory is touched.

Temporary names carry the writer's process id (``.power.csv.vp1234-abcd.tmp``); files and
directories of that naming whose process is gone are removed by the next write there.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from ..core.errors import InputError, OutputError

__all__ = ["atomic_write", "atomic_write_all", "atomic_write_set", "remove_stale_temporaries"]

_PID_TAG = re.compile(r"\.vp(\d+)-[^.]*\.(tmp|new|old)$")
#: Temporaries of the old naming (no process id) older than this are stale, seconds.
_LEGACY_AGE = 3600.0


@contextlib.contextmanager
def _temp_beside(path: Path) -> Iterator[tuple[IO[bytes], Path]]:
    # Same directory as the target, so that os.replace is a rename on one file system.
    fd, tmp = tempfile.mkstemp(
        prefix=f".{_short(path.name)}.vp{os.getpid()}-", suffix=".tmp", dir=path.parent
    )
    tmp_path = Path(tmp)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh, tmp_path
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _short(name: str) -> str:
    """A target's name as its temporary carries it: whole, or cut where the temporary's
    extra ~30 bytes would pass the file system's 255 (a 253-character name was refused
    for its temporary's length)."""
    return name if len(name.encode()) <= 200 else name.encode()[:100].decode(errors="ignore")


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

    Raises
    ------
    OutputError
        If the system refuses a file (permissions, a full disk, ...): the message names
        the target, never the hidden temporary written first.
    """
    done: list[tuple[Path, Path]] = []
    for t in writers:
        if not isinstance(t, str | os.PathLike):
            raise InputError(f"cannot write to {t!r}: give a file name (str or path-like)")
        if Path(t).is_dir():
            raise InputError(f"cannot write {str(t)!r}: it is a directory; give a file name")
        if not Path(t).parent.is_dir():  # else the OS names the hidden temporary file
            raise InputError(f"cannot write {str(t)!r}: its directory "
                             f"{str(Path(t).parent)!r} does not exist")
    for d in {Path(t).parent for t in writers}:
        remove_stale_temporaries(d, [Path(t).name for t in writers if Path(t).parent == d])
    try:
        for target, write in writers.items():
            path = Path(target)
            try:
                with _temp_beside(path) as (fh, tmp):
                    write(fh)
            except OutputError:
                raise
            except OSError as exc:  # it names the hidden temporary, if anything
                raise _output_error(path, exc) from None
            done.append((tmp, path))
    except BaseException:
        for tmp, _ in done:
            tmp.unlink(missing_ok=True)
        raise
    mode = _default_mode()
    try:
        # no interrupt between two renames: the set is replaced whole or not at all
        with _signals_held():
            for tmp, path in done:
                # mkstemp makes the file private (0600); give it the mode a plain open()
                # would, or keep the mode of the file it replaces.
                try:
                    os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else mode)
                except OSError:
                    pass
                try:
                    os.replace(tmp, path)
                except OSError as exc:
                    raise _output_error(path, exc) from None
    except BaseException:
        for tmp, _ in done:
            tmp.unlink(missing_ok=True)
        raise
    return [path for _, path in done]


def _output_error(path: Path, exc: OSError) -> OutputError:
    """``exc`` as an error that names the target ``path``, not the temporary."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    return OutputError(f"cannot write {str(path)!r}: {reason}")


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back until the block is done, then deliver them.

    The held signal goes to the handler that was in place (Ctrl-C's KeyboardInterrupt,
    the CLI's SIGTERM handler); the exception it raises carries
    ``vibropower_written = True`` when the block completed, so that the caller does not
    claim that nothing was replaced.  Outside the main thread, signals cannot be caught
    and the block runs as is.
    """
    held: list[int] = []
    old: dict[int, Any] = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: held.append(signum))
    except (ValueError, OSError):  # not the main thread
        for signum, h in old.items():
            signal.signal(signum, h)
        yield
        return
    completed = False
    try:
        yield
        completed = True
    finally:
        for signum, h in old.items():
            signal.signal(signum, h)
        if held:
            _deliver(held[0], old[held[0]], completed)


def _deliver(signum: int, handler, completed: bool) -> None:
    try:
        if callable(handler):
            handler(signum, None)
        elif signum == signal.SIGINT and handler == signal.SIG_DFL:
            raise KeyboardInterrupt
        elif handler == signal.SIG_DFL:
            os.kill(os.getpid(), signum)  # the default action, now that the set is whole
    except BaseException as exc:
        exc.vibropower_written = completed  # type: ignore[attr-defined]
        raise


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, another user's
    return True


def remove_stale_temporaries(directory: str | os.PathLike, names: Sequence[str] = ()) -> int:
    """Remove temporaries of this module's naming left by writers that are gone.

    ``.NAME.vpPID-XXXX.tmp`` files and ``.NAME.vpPID-XXXX.new`` / ``.old`` directories
    whose process ``PID`` no longer exists; and, for the target ``names`` given, files of
    the older naming ``.NAME.XXXXXXXX.tmp`` untouched for an hour.

    Parameters
    ----------
    directory : path-like
        Where to look.
    names : sequence of str
        Target file names whose old-style temporaries may also go.

    Returns
    -------
    int
        How many were removed.
    """
    directory = Path(directory)
    removed = 0
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return 0
    now = time.time()
    for e in entries:
        if not e.name.startswith("."):
            continue
        m = _PID_TAG.search(e.name)
        stale = False
        if m:
            stale = not _alive(int(m.group(1)))
        elif e.name.endswith(".tmp") and any(e.name.startswith(f".{n}.") for n in names):
            try:
                stale = now - e.stat(follow_symlinks=False).st_mtime > _LEGACY_AGE
            except OSError:
                stale = False
        if not stale:
            continue
        try:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed += 1
        except OSError:
            pass
    return removed


def atomic_write_set(
    out: str | os.PathLike, writers: Mapping[str, Callable[[IO[bytes]], None]]
) -> list[Path]:
    """Write the files of one result set into directory ``out``, replacing the old set whole.

    Every file is completed as a temporary beside its target first; only then are they
    renamed onto their targets, with SIGINT and SIGTERM held back until the last rename
    (:func:`atomic_write_all`).  An interrupt or a failure before that leaves the old set
    whole; after it, the new set is whole.  Nothing else in ``out`` is touched: files
    other programs create there during the run stay, and a shell whose working directory
    is ``out`` stays in it.  (A reader listing ``out`` during the microseconds of the
    renames may see some new files beside old ones.)

    Parameters
    ----------
    out : path-like
        Output directory; created (with its parents) if missing, and removed again if the
        set then fails to be written.
    writers : mapping of str to callable
        File name in ``out`` -> ``write(fh)`` as in :func:`atomic_write`.

    Returns
    -------
    list of pathlib.Path
        The files written, in order.

    Raises
    ------
    OutputError
        If ``out`` is not a directory or cannot be created, or a file cannot be written:
        the message names ``out`` or the file, never a hidden temporary.
    """
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise OutputError(f"cannot write {str(out)!r}: it is a file, not a directory")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # exc names out or one of its parents: the user's own paths
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(out) else ""
        raise OutputError(f"cannot write {str(out)!r}: the output directory cannot be "
                          f"created{where}: {exc.strerror or exc}") from None
    remove_stale_temporaries(out.parent)  # dead runs' leftovers beside it (.new, .old)
    try:
        return atomic_write_all({out / name: w for name, w in writers.items()})
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if still empty: nobody else's file goes with it
        raise


def _default_mode() -> int:
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask
