"""The Examples sections of the main entry points run as doctests (issue 10, item 20)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "vibropower.systems.chain",
    "vibropower.core.frequency",
    "vibropower.systems.results",
    "vibropower.studies.raft",
    "vibropower.app.plotting",
    "vibropower.core.substructure",
    "vibropower.io.model_file",
    "vibropower.systems.assembly",
    "vibropower.systems.assembly_result",
    "vibropower.core.dofs",
    "vibropower.models.lumped",
    "vibropower.models.rigid",
    "vibropower.models.beam",
    "vibropower.models.plate",
    "vibropower.studies.bands",
    "vibropower.design.adjoint",
    "vibropower.core.parameter_tolerances",
    "vibropower.uncertainty.second_order",
    "vibropower.uncertainty.first_order",
]


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    if name == "vibropower.app.plotting":
        pytest.importorskip("matplotlib")
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0
    assert result.attempted > 0  # the module has examples


def test_main_entry_points_have_examples():
    import vibropower as vp
    from vibropower.app import plotting
    from vibropower.io import load_model
    from vibropower.studies import bands
    from vibropower.studies.raft import solve_raft

    for obj in (vp.Chain, vp.Chain.solve, vp.Result, vp.Result.check, vp.log_sweep,
                plotting.plot_power, vp.Substructure.from_mobility, load_model, solve_raft,
                vp.Mass, vp.Spring, vp.Damper, vp.RigidBody, vp.Beam, vp.inertia_tensor,
                vp.linear_sweep, vp.hz_to_rad, vp.design.gradient, bands.band_power,
                bands.nominal_label):
        assert "Examples\n" in (obj.__doc__ or ""), obj.__qualname__
