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

OPTIONS["numba_work"] = 0
OPTIONS["numba_solve_work"] = 0  # the same for an assembly solve (counted per solve)
