"""Old module paths (before the layer folders) kept importable, with a DeprecationWarning.

``import vibropower.chain`` or ``from vibropower.raft import solve_raft`` still work and
give the module at its new place (``vibropower.systems.chain``, ``vibropower.studies.raft``);
the table is :data:`MOVED`.  Importing this module installs the finder once.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: Old dotted path -> new dotted path (CHANGELOG.md, 0.2.0).
MOVED: dict[str, str] = {
    f"vibropower.{old}": f"vibropower.{new}"
    for old, new in {
        "errors": "core.errors", "conventions": "core.conventions",
        "frequency": "core.frequency", "dofs": "core.dofs", "limits": "core.limits",
        "substructure": "core.substructure", "spectra": "core.spectra",
        "chain": "systems.chain", "assembly": "systems.assembly",
        "results": "systems.results", "assembly_result": "systems.assembly_result",
        "subsystem": "solvers.subsystem", "incremental": "solvers.incremental",
        "solvers.assembly_solve": "engine.assembly",
        "solvers.assembly_chain": "engine.assembly_chain",
        "checks": "audit.checks", "assembly_checks": "audit.assembly_checks",
        "bands": "studies.bands", "periodic": "studies.periodic",
        "variants": "studies.variants", "random_excitation": "studies.random_excitation",
        "raft": "studies.raft", "cli": "app.cli", "plotting": "app.plotting",
    }.items()
}


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec):  # the module at its new place, not a copy
        warnings.warn(f"{spec.name} has moved to {self.new}; import it from there",
                      DeprecationWarning, stacklevel=2)
        module = importlib.import_module(self.new)
        self.spec = module.__spec__
        return module

    def exec_module(self, module) -> None:
        # the import system stamped the old name's spec on the module: its own goes back,
        # or its relative imports would resolve against the old package
        module.__spec__ = self.spec


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        return None if new is None else importlib.util.spec_from_loader(fullname, _Alias(new))


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedFinder())
