"""What the lower layers offer and the higher layers provide (dependency inversion).

A :class:`~vibropower.Chain` has ``solve()``, a result has ``check()``, ``to_netcdf()``,
``plot_power()`` and ``contributions()``, a :class:`~vibropower.Substructure` has
``from_uff()``: their code lives in the engine, audit, io, app and design layers, which
``core`` and ``systems`` may not import (docs/architecture.md, "Layers").  Each such
function is a :class:`Provided` slot here, which its provider fills when that module is
imported (``providers.check_chain.provide(check_result)`` at the foot of
``audit/checks.py``).  The package root, ``vibropower/__init__.py``, imports every
provider, so the slots are filled before any user code runs; the import graph has no
cycle, since the lower layer calls the slot and the higher layer imports ``core``.

The slots are few and named for what the user calls; each says its provider, and a call
to an empty slot says which module was not imported rather than failing obscurely.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["Provided", "SLOTS"]


class Provided:
    """One function a lower layer calls and a higher layer provides.

    Parameters
    ----------
    name : str
        What the user calls (``"Chain.solve"``), for the message of an empty slot.
    provider : str
        The module that fills it.
    """

    __slots__ = ("name", "provider", "_fn")

    def __init__(self, name: str, provider: str) -> None:
        self.name = name
        self.provider = provider
        self._fn: Callable[..., Any] | None = None

    def provide(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        """Fill the slot with ``fn`` (returned, so that it can decorate).

        Parameters
        ----------
        fn : callable
            The implementation.

        Returns
        -------
        callable
            ``fn``.
        """
        self._fn = fn
        return fn

    @property
    def provided(self) -> bool:
        """Whether the provider has filled the slot."""
        return self._fn is not None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self._fn is None:
            raise RuntimeError(f"vibropower: {self.name} is provided by {self.provider}, "
                               "which was not imported (import vibropower first)")
        return self._fn(*args, **kwargs)

    def __repr__(self) -> str:
        return f"<{self.name}, provided by {self.provider}>"


solve_chain = Provided("Chain.solve", "vibropower.engine.chain")
solve_assembly = Provided("Assembly.solve", "vibropower.engine.assembly")
solve_assembly_power = Provided('Assembly.solve(keep="power")', "vibropower.engine.assembly")
incremental = Provided("Chain.incremental", "vibropower.solvers.incremental")
check_chain = Provided("Result.check", "vibropower.audit.checks")
check_assembly = Provided("AssemblyResult.check", "vibropower.audit.assembly_checks")
contributions = Provided("Result.contributions", "vibropower.design.contributions")
to_xarray = Provided("Result.to_xarray", "vibropower.io.export")
to_netcdf = Provided("Result.to_netcdf", "vibropower.io.export")
to_dataframe = Provided("Result.to_dataframe", "vibropower.io.export")
plot_power = Provided("Result.plot_power", "vibropower.app.plotting")
plot_parts = Provided("AssemblyResult.plot_power", "vibropower.app.plotting")
power_std = Provided("Result.power_std", "vibropower.uncertainty.first_order")
power_into_std = Provided("Result.power_into_std", "vibropower.uncertainty.first_order")
input_power_std = Provided("Result.input_power_std", "vibropower.uncertainty.first_order")
uff_substructure = Provided("Substructure.from_uff", "vibropower.io.uff")
uff_frf = Provided("FRF.from_uff", "vibropower.io.uff")
uff_spectra = Provided("Spectrum.from_uff", "vibropower.io.uff")

#: Every slot, by name (tests check that importing vibropower fills them all).
SLOTS: dict[str, Provided] = {
    k: v for k, v in dict(globals()).items() if isinstance(v, Provided)
}
