"""The layer folders: old module paths still work (with a warning), models size themselves."""

from __future__ import annotations

import importlib
import sys
import warnings

import pytest

import vibropower as vp
from vibropower._moved import MOVED
from vibropower.core.limits import model_terminals


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_path_is_the_new_module_with_a_deprecation_warning(old):
    new = importlib.import_module(MOVED[old])
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} has moved to {MOVED[old]}"):
        got = importlib.import_module(old)
    assert got is new
    assert new.__spec__.name == MOVED[old]  # its own spec, not the old name's
    with warnings.catch_warnings():  # once imported, the old name is simply there
        warnings.simplefilter("error")
        assert importlib.import_module(old) is new


def test_from_old_path_import_a_name_still_gives_it():
    sys.modules.pop("vibropower.raft", None)
    with pytest.warns(DeprecationWarning, match="vibropower.studies.raft"):
        from vibropower.raft import solve_raft
    assert solve_raft is vp.studies.raft.solve_raft


def test_the_public_modules_need_no_old_path():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from vibropower import design, incremental, periodic, raft, subsystem, variants
    assert raft.__name__ == "vibropower.studies.raft"
    assert {m.__name__.split(".")[1] for m in (incremental, subsystem)} == {"solvers"}
    assert {m.__name__.split(".")[1] for m in (periodic, variants)} == {"studies"}
    assert design.__name__ == "vibropower.design"


def test_models_say_their_own_size_for_the_memory_estimate():
    assert model_terminals(vp.IsolatorSet(1e6, count=3)) == 6
    assert model_terminals(vp.IsolatorSet([1e6, 2e6])) == 4
    group = vp.Group([vp.IsolatorSet(1e6, count=2), vp.Mass(1.0)])
    assert group.n_terminals == 4 + model_terminals(vp.Mass(1.0))
    assert vp.Group([object()]).n_terminals is None  # a part of unknown size
