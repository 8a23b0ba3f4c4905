"""The repository's own text: files it cites exist, the paper is cited, the licence, words.

These read the tracked files (``git ls-files``), not the installed package.
"""

from __future__ import annotations

from pathlib import Path

from vibropower.app.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _project_texts():
    import subprocess

    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    for name in names:
        if name.endswith((".py", ".md", ".toml")):
            yield name, (ROOT / name).read_text()


def test_cited_files_exist_and_the_paper_is_cited(capsys):
    """Every docs/, benchmarks/ or examples/ path a tracked file names exists; the README,
    the theory and raft docs and the package cite the paper (reliability round 2, item 14)."""
    import re

    for name, text in _project_texts():
        for ref in re.findall(r"\b(?:docs|benchmarks|examples)/[\w./-]+\.(?:md|toml|py)", text):
            assert (ROOT / ref).exists(), f"{name} cites {ref}, which does not exist"
    for name in ("README.md", "docs/theory.md", "docs/raft.md", "src/vibropower/__init__.py"):
        text = " ".join((ROOT / name).read_text().split())
        assert "Xiong" in text and "Journal of Sound and Vibration" in text and "2001" in text
    assert main(["raft", "--help"]) == 0
    assert "docs/raft.md" in capsys.readouterr().out


def test_seed_means_a_random_seed_only():
    """The word is kept for a random seed, nothing else (reliability round 2, item 14)."""
    import re

    # the refactored solver files are left to their owners (issue 10 report)
    others = ("src/vibropower/solvers/", "src/vibropower/solvers/incremental.py",
              "src/vibropower/solvers/subsystem.py", "src/vibropower/studies/periodic.py")
    for name, text in _project_texts():
        if name.startswith(others):
            continue
        for line in text.splitlines():
            if re.search(r"\bseed'?s?\b", line, re.IGNORECASE):
                assert re.search(r"rng|random|seed\s*[=%,):]|\(seed\)|\"seed\"|seed = |"
                                 r"for seed|seed in|--seed|\.seed|\{seed\}", line), \
                f"{name}: {line.strip()}"


def test_licence_is_mit():
    """LICENSE and pyproject.toml agree: MIT (reliability round 2, item 15)."""
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert 'license = "MIT"' in (ROOT / "pyproject.toml").read_text()
