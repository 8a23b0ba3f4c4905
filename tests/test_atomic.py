"""Result sets replaced whole (io.atomic): interrupts, SIGTERM, stale temporaries.

A run writes its files beside the output directory and swaps them in at the end; an
interrupt before the swap leaves the old set as it was, one after it says so truly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from model_runs import DAMPED_MODEL, one_error_line, write_model

import vibropower as vp
from vibropower.app.cli import main


def _files(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_interrupted_run_leaves_the_old_set_whole(tmp_path, capsys, monkeypatch):
    """Ctrl-C after every new file is complete but before the renames (reliability round
    2, item 13)."""
    import contextlib

    from vibropower.io import atomic

    out = tmp_path / "o"
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    (out / "notes.txt").write_text("mine")  # a user's file beside the results
    before = _files(out)
    model.write_text(DAMPED_MODEL.replace("mass = 1.0", "mass = 2.0"))

    @contextlib.contextmanager
    def interrupted():
        raise KeyboardInterrupt  # after every new file is complete, before the renames
        yield

    monkeypatch.setattr(atomic, "_signals_held", interrupted)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 130
    assert "no result file was replaced" in one_error_line(capsys)
    assert _files(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.toml", "o"]
    monkeypatch.undo()
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    after = _files(out)
    assert after["notes.txt"] == b"mine"
    assert after["power.csv"] != before["power.csv"]
    assert after["interfaces.npz"] != before["interfaces.npz"]


def test_held_interrupt_between_renames_is_reported_truly(tmp_path, capsys, monkeypatch):
    """With a subdirectory in the output, files are renamed one by one: an interrupt then
    waits for the last rename, and the message says the new set was written.
    (Reliability round 2, item 13.)"""
    import os
    import signal

    out = tmp_path / "o"
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    (out / "sub").mkdir()
    model.write_text(DAMPED_MODEL.replace("mass = 1.0", "mass = 2.0"))
    real = os.replace
    calls = []

    def replace(a, b):
        calls.append(b)
        real(a, b)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)  # between the two renames

    monkeypatch.setattr(os, "replace", replace)
    # as in a terminal: a shell's background job (CI runners, `cmd &`) inherits SIGINT ignored
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        status = main(["run", str(model), "--out", str(out), "--no-plot"])
    finally:
        signal.signal(signal.SIGINT, previous)
    assert status == 130
    assert "interrupted; after the result files were written" in one_error_line(capsys)
    assert len(calls) == 2
    monkeypatch.undo()
    ref = vp.io.load_model(model).solve()
    _, table = vp.io.read_power_csv(out / "power.csv")
    with np.load(out / "interfaces.npz") as z:
        np.testing.assert_array_equal(z["P"], ref.interface_powers())
    np.testing.assert_array_equal(table[:, 1:], ref.interface_powers())


def test_output_in_the_working_directory_is_not_swapped(tmp_path, monkeypatch, capsys):
    """`--out .`: the directory a user stands in (or an ancestor) is written file by
    file, never swapped out from under them (a later fix to reliability round 2, item 13)."""
    import os

    monkeypatch.chdir(tmp_path)
    before = os.stat(".").st_ino
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", ".", "--no-plot"]) == 0
    capsys.readouterr()
    assert os.stat(tmp_path).st_ino == before  # the directory we stand in is still ours
    assert sorted(p.name for p in tmp_path.iterdir()) == ["interfaces.npz", "m.toml",
                                                          "power.csv"]


def test_sigterm_is_handled_like_sigint(tmp_path, capsys, monkeypatch):
    """`kill PID` half way through the files: exit 143, nothing replaced, nothing left
    behind (reliability round 2, item 12)."""
    import os
    import signal

    from vibropower.io import output

    real = output.csv_writer

    def killed(columns, table):
        write = real(columns, table)

        def w(fh):
            write(fh)
            os.kill(os.getpid(), signal.SIGTERM)  # as `kill PID` half way through the files

        return w

    monkeypatch.setattr(output, "csv_writer", killed)
    out = tmp_path / "o"
    assert main(["raft", "--out", str(out), "--points", "20", "--no-plots"]) == 143
    assert "terminated (SIGTERM); no result file was replaced" in one_error_line(capsys)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no temporary left behind
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler is restored


def test_stale_temporaries_are_removed(tmp_path, capsys):
    """Temporaries of dead runs, and old ones of the former naming, are removed; a fresh
    one, perhaps another run's, is left (reliability round 2, item 12)."""
    import os
    import time

    out = tmp_path / "o"
    out.mkdir()
    dead = 2**22 + 12345  # above the default pid_max: no such process
    stale = [out / f".raft-70.csv.vp{dead}-x1y2.tmp", tmp_path / f".o.vp{dead}-abcd.new"]
    stale[0].write_bytes(b"x" * 1000)
    stale[1].mkdir()
    legacy = out / ".raft-169.csv.k3j4h5g6.tmp"  # the old naming, an hour old
    legacy.write_bytes(b"y")
    old = time.time() - 7200
    os.utime(legacy, (old, old))
    fresh = out / ".raft-1200.csv.a1b2c3d4.tmp"  # perhaps another run's, in progress
    fresh.write_bytes(b"z")
    assert main(["raft", "--out", str(out), "--points", "20", "--no-plots"]) == 0
    capsys.readouterr()
    assert not any(p.exists() for p in (*stale, legacy))
    assert fresh.exists()


def test_a_result_set_leaves_other_programs_files_and_shells_alone(tmp_path, capsys,
                                                                    monkeypatch):
    """Files another program creates in --out during the run stay, and the directory is
    the same one (a shell standing in it is not left in a deleted copy); a writable --out
    under a read-only parent is written (issue 21, item 14)."""
    import os
    import stat

    from vibropower.io import atomic

    out = tmp_path / "o"
    model = write_model(tmp_path, DAMPED_MODEL)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    inode = os.stat(out).st_ino
    real = atomic.atomic_write_all

    def meanwhile(writers):  # another program writes while the set is being written
        (out / "other.log").write_text("theirs")
        return real(writers)

    monkeypatch.setattr(atomic, "atomic_write_all", meanwhile)
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    monkeypatch.undo()
    assert (out / "other.log").read_text() == "theirs"
    assert os.stat(out).st_ino == inode
    assert sorted(p.name for p in out.iterdir()) == ["interfaces.npz", "other.log",
                                                     "power.csv"]
    if os.geteuid() == 0:
        return  # root writes under a read-only parent anyway: nothing to show
    tmp_path.chmod(stat.S_IRUSR | stat.S_IXUSR)
    try:
        assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 0
    finally:
        tmp_path.chmod(stat.S_IRWXU)
    capsys.readouterr()


# -- issue 21, item 15: output errors name the user's path, not a hidden temporary ----------
def _refuse(*names):
    """An OSError as the system gives it, naming the file it was handed."""
    import errno

    def fail(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", *names)

    return fail


def test_an_unwritable_out_names_the_file_not_the_temporary(tmp_path, capsys, monkeypatch):
    from vibropower.io import atomic

    out = tmp_path / "o"
    out.mkdir()
    model = write_model(tmp_path, DAMPED_MODEL)
    monkeypatch.setattr(atomic.tempfile, "mkstemp",
                        _refuse(str(out / ".power.csv.vp1-abcd.tmp")))
    assert main(["run", str(model), "--out", str(out), "--no-plot"]) == 2
    line = one_error_line(capsys)
    assert ".tmp" not in line and ".vp" not in line
    assert f"cannot write {str(out / 'power.csv')!r}: Permission denied" in line
    assert list(out.iterdir()) == []


def test_a_failed_rename_names_the_target(tmp_path, monkeypatch):
    from vibropower.io import atomic

    target = tmp_path / "a.csv"
    monkeypatch.setattr(atomic.os, "replace", _refuse(str(tmp_path / ".a.csv.vp1-x.tmp"),
                                                      str(target)))
    with pytest.raises(vp.OutputError) as info:
        atomic.atomic_write(target, lambda fh: fh.write(b"x"))
    assert str(info.value) == f"cannot write {str(target)!r}: Permission denied"
    assert isinstance(info.value, OSError) and list(tmp_path.iterdir()) == []


def test_a_full_disk_names_the_file(tmp_path):
    import errno

    from vibropower.io import atomic

    def full(fh):
        raise OSError(errno.ENOSPC, "No space left on device")

    target = tmp_path / "b.npz"
    with pytest.raises(vp.OutputError) as info:
        atomic.atomic_write_all({tmp_path / "a.csv": lambda fh: fh.write(b"x"), target: full})
    assert str(info.value) == f"cannot write {str(target)!r}: No space left on device"
    assert list(tmp_path.iterdir()) == []


def test_an_out_that_cannot_be_created_is_named(tmp_path, capsys, monkeypatch):
    model = write_model(tmp_path, DAMPED_MODEL)
    monkeypatch.setattr(Path, "mkdir", _refuse(str(tmp_path / "o")))
    assert main(["run", str(model), "--out", str(tmp_path / "o" / "p"), "--no-plot"]) == 2
    line = one_error_line(capsys)
    assert f"cannot write {str(tmp_path / 'o' / 'p')!r}: the output directory cannot be " \
           f"created ({tmp_path / 'o'}): Permission denied" in line
