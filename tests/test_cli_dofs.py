"""`vibropower dofs MODEL.toml`: every part's DOF labels (issue 21, item 20)."""

from __future__ import annotations

from pathlib import Path

from vibropower.app.cli import main
from vibropower.io import load_model

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_dofs_lists_an_assemblys_labels(capsys):
    assert main(["dofs", str(EXAMPLES / "two_rafts.toml")]) == 0
    out = capsys.readouterr().out.splitlines()
    parts = load_model(EXAMPLES / "two_rafts.toml").assembly.system().parts
    assert "assembly of 9 substructures" in out[0]
    for sub, line in zip(parts, out[1:], strict=False):
        assert line.strip().startswith(f"{sub.name}:")
        for dof in sub.dofs:
            assert dof in line
    assert out[-1] == "a DOF is referenced as 'name.dof', e.g. 'pump.drive'"


def test_dofs_names_a_chains_interfaces(capsys):
    assert main(["dofs", str(EXAMPLES / "raft.toml")]) == 0
    out = capsys.readouterr().out
    assert "chain of 5 substructures (interfaces 1..6)" in out
    assert "raft: inputs (interface 3): w@0.5" in out and "outputs (interface 6): -" in out


def test_dofs_of_a_missing_file_is_one_line_and_exit_2(capsys, tmp_path):
    assert main(["dofs", str(tmp_path / "no.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not found" in err[0]
