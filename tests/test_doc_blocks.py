"""Every python block of README.md and docs/*.md runs as written, in order, per file.

Run from a scratch directory that sees the repository's examples/ as the root does, so
that the files the blocks write (machine.uff, res.nc, s1.npz) land there (issue 21, item
18: five blocks of data.md, design.md's assembly gradient and a model-files.md block
failed)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted(p for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
              if "```python" in p.read_text(encoding="utf-8"))


def _blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), re.S)


def test_the_docs_have_python_blocks():
    assert {p.name for p in DOCS} >= {"README.md", "data.md", "design.md", "model-files.md"}


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_python_block_runs_in_order(path, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (tmp_path / "examples").symlink_to(ROOT / "examples")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.path", list(__import__("sys").path))  # a block may add to it
    ns: dict = {"__name__": "__doc_block__"}
    for i, block in enumerate(_blocks(path)):
        exec(compile(block, f"{path.name}, python block {i + 1}", "exec"), ns)
    plt.close("all")
