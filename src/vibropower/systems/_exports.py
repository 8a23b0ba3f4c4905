"""What both result types do alike: their sweep in Hz and their NetCDF file.

:class:`~vibropower.systems.results.Result` and
:class:`~vibropower.systems.assembly_result.AssemblyResult` each build their own
``to_xarray`` dataset (interfaces or DOFs); writing it is the same call for both, through
the io layer's writer (:mod:`vibropower.core.providers`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..core import providers
from ..core.frequency import rad_to_hz

__all__ = ["Exports"]


class _Swept(Protocol):
    @property
    def omega(self) -> np.ndarray: ...


class Exports:
    """The sweep in Hz and :meth:`to_netcdf` of a solved result (a mixin)."""

    @property
    def frequency_hz(self: _Swept) -> np.ndarray:
        """The sweep in Hz, ``omega / (2 pi)``, shape ``(nf,)``."""
        return rad_to_hz(self.omega)

    def to_netcdf(self, path, engine: str | None = None):
        """Write the dataset of :meth:`to_xarray` to NetCDF, atomically.

        Complex parts are stored split; :func:`vibropower.io.export.read_netcdf` joins
        them, bit for bit.  Needs the ``data`` extra.

        Parameters
        ----------
        path : str or os.PathLike
            The file (nothing is left if the write fails).
        engine : str, optional
            xarray's NetCDF engine (``"h5netcdf"``, ``"netcdf4"``, ``"scipy"``); default
            its first available.

        Returns
        -------
        pathlib.Path
        """
        return providers.to_netcdf(self, path, engine)
