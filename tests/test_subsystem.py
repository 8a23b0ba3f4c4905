"""Condensing consecutive substructures leaves every outer interface unchanged."""

from __future__ import annotations

import numpy as np
import pytest
from chains import boundary, random_chain

import vibropower as vp
from vibropower.solvers.subsystem import combine, combine_pair


@pytest.mark.parametrize("seed", range(8))
def test_condensed_chain_matches_full_chain(seed):
    rng = np.random.default_rng(seed)
    omega = np.linspace(10.0, 500.0, 19)
    sizes = rng.integers(1, 4, size=6)
    kinds = rng.choice(["mobility", "impedance", "series"], size=5)
    chain = random_chain(rng, omega, sizes, kinds)
    case = int(rng.integers(1, 5))
    bc = boundary(rng, chain, case)
    full = chain.solve(**bc, method="direct")
    s = chain.substructures
    reduced = vp.Chain([s[0], combine(s[1:4]), s[4]]).solve(**bc, method="direct")
    for k_red, k_full in ((1, 1), (2, 2), (3, 5), (4, 6)):
        for get in ("force", "velocity"):
            a, b = getattr(reduced, get)(k_red), getattr(full, get)(k_full)
            assert np.allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(b).max())


def test_combine_keeps_forms_and_terminals():
    rng = np.random.default_rng(1)
    omega = np.linspace(10.0, 100.0, 5)
    chain = random_chain(rng, omega, [2, 3, 3, 1], ["series", "series", "mobility"])
    s = chain.substructures
    both_series = combine_pair(s[0], s[1]) if s[0].form == s[1].form == "series" else None
    if both_series is not None:
        assert both_series.form == "series"
    whole = combine(s, name="all")
    assert (whole.n_in, whole.n_out, whole.name) == (s[0].n_in, s[-1].n_out, "all")
    assert whole.form == "mobility"


def test_combine_rejects_mismatched_terminals():
    rng = np.random.default_rng(2)
    omega = np.linspace(10.0, 100.0, 5)
    a = random_chain(rng, omega, [2, 3], ["mobility"]).substructures[0]
    with pytest.raises(vp.InterfaceError):
        combine([a, a])



def test_impedance_condensation_when_a_mobility_is_missing():
    # A rigid mass joining its input and output: Z = j w m [[1, 1], [1, 1]] is singular,
    # so it has no mobility and the pair is condensed in impedance form.
    from chains import passive_impedance

    rng = np.random.default_rng(11)
    omega = np.linspace(10.0, 300.0, 9)
    Za = 1j * omega[:, None, None] * 2.0 * np.ones((1, 2, 2))
    a = vp.Substructure.from_impedance(omega, Za, 1, name="a")
    b = vp.Substructure.from_impedance(omega, passive_impedance(rng, omega, 3), 1, name="b")
    assert not a.has_form("mobility")
    ab = combine_pair(a, b)
    assert ab.form == "impedance"
    bc = {"velocity_in": [1e-3], "force_out": [1.0, 0.5]}
    full = vp.Chain([a, b]).solve(**bc, method="direct")
    red = vp.Chain([ab]).solve(**bc, method="direct")
    for k_red, k_full in ((1, 1), (2, 3)):
        assert np.allclose(red.force(k_red), full.force(k_full), rtol=1e-9)
        assert np.allclose(red.velocity(k_red), full.velocity(k_full), rtol=1e-9)


def test_combine_keeps_the_outer_dof_labels():
    """The condensed part's DOFs are the first part's inputs and the last's outputs, by
    label ('name.dof' references and objectives on a condensed chain rely on them)."""
    from vibropower.solvers.subsystem import combine
    from vibropower.studies.raft import raft_models

    models = raft_models()[1:4]
    w = vp.log_sweep(1.0, 2000.0, 20)
    parts = [m.substructure(w) for m in models]
    c = combine(models, omega=w)
    assert c.dofs == (*parts[0].dofs[:parts[0].n_in], *parts[-1].dofs[parts[-1].n_in:])
    assert c.dofs[0] == "top1" and c.dofs[-1] == "bottom4"
