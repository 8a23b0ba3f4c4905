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


def test_every_provider_slot_is_filled_once_vibropower_is_imported():
    """The lower layers call what the higher ones provide through the slots of
    core/providers.py (no import reaches upward); importing the package fills each."""
    from vibropower.core import providers

    empty = [name for name, slot in providers.SLOTS.items() if not slot.provided]
    assert not empty, empty
    assert vp.solvers.solve_chain is providers.solve_chain  # the old name is the slot


def test_an_empty_slot_names_its_provider():
    from vibropower.core.providers import Provided

    slot = Provided("Thing.do", "vibropower.somewhere")
    with pytest.raises(RuntimeError, match="Thing.do is provided by vibropower.somewhere"):
        slot()
    assert slot.provide(len) is len and slot([1, 2]) == 2


def test_no_import_cycle_but_the_documented_pair():
    """Function-local and TYPE_CHECKING imports included (grimp reads every import
    statement): the only cycle is the one pair inside design (docs/architecture.md)."""
    grimp = pytest.importorskip("grimp")
    graph = grimp.build_graph("vibropower", cache_dir=None)
    mods = sorted(graph.modules)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles = []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for m in mods:
        if m not in index:
            visit(m)
    assert cycles == [["vibropower.design.adjoint", "vibropower.design.assembly_adjoint"]]


def test_the_audits_warnings_point_at_the_callers_line():
    """Through the providers' slots the audit's NumericalWarnings still name the line
    that called solve() (a frame more would name vibropower's own code)."""
    import inspect

    import numpy as np

    m, k = 1.0, 1e4
    w0 = np.sqrt(k / m)
    omega = np.array([10.0, w0 + 2 * np.spacing(w0)])  # an undamped resonance: flagged
    chain = vp.Chain([vp.Mass(m, ports=2), vp.Spring(k, 0.0, ports=1)], omega=omega)
    asm = vp.Assembly(omega)  # c on two springs of k / 2: the same resonance
    for part in (vp.Mass(m, name="c"), vp.Spring(k / 2, ports=1, name="s1"),
                 vp.Spring(k / 2, ports=1, name="s2")):
        asm.add(part)
    asm.join("c.in1", "s1.in1", "s2.in1")
    asm.force("c.in1", 1.0)
    path = vp.Assembly(omega)  # a path: solved by the chain solver, which warns
    path.add(vp.Mass(m, name="c"))
    path.add(vp.Spring(k, ports=1, name="s"))
    path.join("c.in1", "s.in1")
    path.force("c.in1", 1.0)
    calls = [lambda: chain.solve(force_in=1.0, velocity_out=[], method="progressive"),
             lambda: chain.solve(force_in=1.0, velocity_out=[], keep="power"),
             lambda: asm.solve(method="progressive"),
             lambda: asm.solve(method="progressive", keep="power"),  # the tree, in chunks
             lambda: path.solve(method="progressive", keep="power")]  # the chain solver's
    for call in calls:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            call()
        assert caught, inspect.getsource(call)
        assert {w.filename for w in caught} == {__file__}
