"""A small run of benchmarks/fuzz.py (issues 10 and 21): the full run is 10^4 files, 10^3 calls.

Every mutated model or data file exits 0 or 2 with one error line, writes only finite
numbers and leaves nothing behind; every random API call gives a result or a
VibropowerError, and a non-finite result fails its own check().
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import fuzz  # noqa: E402


@pytest.mark.parametrize("seed", [11, 12])
def test_mutated_model_files(seed):
    counts, failures = fuzz.fuzz_models(120, seed=seed, plots_every=40)
    assert not failures, failures[0]
    assert counts["tried"] == 120 and counts["internal error"] == 0
    # the mutations leave some files valid, so the solve and the writers run too (6-17
    # of 120 for random seeds 11-14 since the uncertainty bases joined)
    assert counts["exit 0"] > 4


@pytest.mark.parametrize("family", ["assembly", "fe", "uff"])
def test_mutated_assembly_fe_and_uff_files(family):
    """Issue 21: assembly files, FE models and their matrix files, universal files."""
    counts, failures = fuzz.fuzz_models(80, seed=21, plots_every=40, family=family)
    assert not failures, failures[0]
    assert counts["tried"] == 80 and counts["internal error"] == 0
    assert counts["exit 0"] > 4


def test_random_api_calls():
    counts, failures = fuzz.fuzz_api(300, seed=5)
    assert not failures, failures[0]
    assert counts["result"] > 30 and counts["clean error"] > 30


@pytest.mark.parametrize("family", ["assembly", "fe", "uff"])
def test_random_assembly_fe_and_uff_calls(family):
    counts, failures = fuzz.fuzz_api(100, seed=21, family=family)
    assert not failures, failures[0]
    assert counts["result"] > 5 and counts["clean error"] > 5
