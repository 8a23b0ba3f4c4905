"""The Examples sections of the assembly API run as written."""

from __future__ import annotations

import doctest

import pytest

import vibropower.assembly
import vibropower.dofs
import vibropower.substructure


@pytest.mark.parametrize("module", [vibropower.assembly, vibropower.dofs,
                                    vibropower.substructure])
def test_examples(module):
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0
