"""Periodic chains by doubling agree with the plain progressive solve."""

from __future__ import annotations

import numpy as np
import pytest
from chains import passive_impedance

import vibropower as vp
from vibropower.studies.periodic import repeat, solve_periodic


def _cell(omega):
    # A lightly damped cell so that something measurable reaches the far end.
    rng = np.random.default_rng(5)
    Z = passive_impedance(rng, omega, 4, mass=1.0, stiff=1e4, damp=0.05)
    return vp.Substructure.from_impedance(omega, Z, 2, name="cell")


@pytest.mark.parametrize("count", [1, 3, 64, 1024])
def test_doubling_matches_plain_chain(count):
    omega = np.linspace(20.0, 200.0, 13)
    cell = _cell(omega)
    receiver = vp.Substructure.from_impedance(
        omega, passive_impedance(np.random.default_rng(9), omega, 2), 2, name="receiver"
    )
    bc = {"force_in": [1.0, 0.5j], "velocity_out": 0}
    per = solve_periodic(cell, count, tail=[receiver], **bc)
    plain = vp.Chain([cell] * count + [receiver]).solve(**bc, method="emm")
    pairs = ((1, 1), (2, count + 1), (3, count + 2))
    for k_per, k_plain in pairs:
        for get in ("force", "velocity"):
            a, b = getattr(per, get)(k_per), getattr(plain, get)(k_plain)
            if b.shape[1]:
                assert np.all(np.linalg.norm(a - b, axis=1) <= 1e-9 * np.linalg.norm(b, axis=1))
    for k_per, k_plain in pairs[:2]:
        scale = np.linalg.norm(plain.force(k_plain), axis=1) * np.linalg.norm(
            plain.velocity(k_plain), axis=1)
        assert np.all(np.abs(per.power(k_per) - plain.power(k_plain)) <= 1e-9 * scale)


def test_repeat_checks_its_arguments():
    omega = np.linspace(20.0, 200.0, 3)
    cell = _cell(omega)
    assert repeat(cell, 5).name == "cell x 5"
    with pytest.raises(vp.InputError):
        repeat(cell, 0)
    odd = vp.Substructure.from_impedance(
        omega, passive_impedance(np.random.default_rng(1), omega, 3), 1)
    with pytest.raises(vp.InputError):
        repeat(odd, 2)
