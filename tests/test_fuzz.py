"""A small run of benchmarks/fuzz.py (issue 10): the full run is 10^4 files, 10^3 calls.

Every mutated model file exits 0 or 2 with one error line, writes only finite numbers and
leaves nothing behind; every random API call gives a result or a VibropowerError.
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
    assert counts["exit 0"] > 10  # the mutations leave many files valid: the solve runs


def test_random_api_calls():
    counts, failures = fuzz.fuzz_api(300, seed=5)
    assert not failures, failures[0]
    assert counts["result"] > 30 and counts["clean error"] > 30
