"""Small model files and the command line's one error line, for the tests that run
``vibropower run`` on a file (importable by several test modules)."""

from __future__ import annotations

from pathlib import Path


def one_error_line(capsys) -> str:
    """The one ``vibropower: error: ...`` line on stderr (no traceback), as the CLI promises."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("vibropower: error: ")
    assert "Traceback" not in err
    return lines[0]


def write_model(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    """``text`` written to ``tmp_path / name``; the path."""
    path = tmp_path / name
    path.write_text(text)
    return path


# A free mass under a unit force, five frequencies.
MASS_MODEL = """
[sweep]
omega_min = 1.0
omega_max = 100.0
points = 5
[[substructure]]
type = "mass"
mass = 1.0
[boundary]
force_in = 1.0
velocity_out = []
"""

# The same mass on a grounded damper: two substructures.
DAMPED_MODEL = MASS_MODEL.replace("mass = 1.0", "mass = 1.0\nports = 2").replace(
    "[boundary]", "[[substructure]]\ntype = 'damper'\ndamping = 3.0\nports = 1\n[boundary]")


def data_model(tmp_path: Path, npz_name: str) -> Path:
    """A model whose one substructure is the mobility data file ``npz_name``."""
    return write_model(tmp_path, f"""
[[substructure]]
type = "mobility"
file = "{npz_name}"
n_in = 1
[boundary]
force_in = 1.0
force_out = []
""")
