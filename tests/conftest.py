import os
import sys
from pathlib import Path

from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))

# CI must be repeatable: the same examples on every run (locally, explore afresh).
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

# The suite exercises the compiled kernel wherever it covers a solve, as it did before
# the backend's cost model (CI installs numba): without this, its small chains would all
# run the numpy path under backend="auto".  The cost model has its own tests
# (test_numba.py), and the numpy path is forced where a test compares the two.
from vibropower.solvers import OPTIONS  # noqa: E402
from vibropower.solvers.backends import CostModel  # noqa: E402

OPTIONS["cost_model"] = CostModel(price=0.0)  # buys the kernel at once
OPTIONS["numba_solve_work"] = 0  # the same for an assembly solve (counted per solve)


import pytest  # noqa: E402


@pytest.fixture
def fresh_numba(monkeypatch):
    """A fresh compiled backend in the registry (its import, failure and announcement
    state as in a new process), restored afterwards."""
    from vibropower.solvers import backends

    fresh = backends.NumbaBackend()
    monkeypatch.setitem(backends._REGISTRY, "numba", fresh)
    return fresh
