"""Reprs stay short: a long chain, its result and its check report print in a line or two."""

from __future__ import annotations

import numpy as np

import vibropower as vp


def test_reprs_of_a_fifty_part_chain_are_short():
    """A 50-part chain on 300 frequencies: reprs summarise, not print arrays (reliability
    round 2, item 17)."""
    rng = np.random.default_rng(17)
    w = vp.log_sweep(1.0, 1000.0, 300)
    subs = [vp.Mass(float(m), ports=2, name=f"m{i}") for i, m in enumerate(rng.uniform(1, 2, 49))]
    chain = vp.Chain([*subs, vp.Spring(1e4, 0.1, ports=1, name="ground")], omega=w)
    res = chain.solve(force_in=1.0, velocity_out=[])
    text = repr(res)
    assert len(text) < 200, len(text)
    assert "50 in all" in text and "300 frequencies" in text
    assert len(repr(res.check())) < 100 and len(repr(chain)) < 1000
