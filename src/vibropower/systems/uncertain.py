"""First-order standard deviations of a result's powers, for both result types.

:class:`Uncertain` gives :class:`~vibropower.systems.results.Result` and
:class:`~vibropower.systems.assembly_result.AssemblyResult` the same ``power_std``,
``power_into_std`` and ``input_power_std``: each is the function of
:mod:`vibropower.uncertainty` of that name (reached through
:mod:`vibropower.core.providers`), on the parts' matrix variances
(``Substructure.variance``) by one adjoint solve.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core import providers

__all__ = ["Uncertain"]


class Uncertain:
    """The uncertainty accessors of a solved result (a mixin)."""

    def power_std(self, ref, **kwargs: Any) -> np.ndarray:
        """Standard deviation of :meth:`power` ``(ref)`` from the parts' variances, W.

        Parameters
        ----------
        ref : int, str or tuple of str
            As :meth:`power` (a chain's interface or DOF, an assembly's DOF).
        **kwargs
            As :func:`vibropower.uncertainty.power_std` (``frf``, ``adjoint``).

        Returns
        -------
        numpy.ndarray
            ``(nf,)``, W, to first order.
        """
        return providers.power_std(self, ref, **kwargs)

    def power_into_std(self, name, **kwargs: Any) -> np.ndarray:
        """Standard deviation of :meth:`power_into` ``(name)`` from the parts' variances, W.

        Parameters
        ----------
        name : str
            The part (a chain's substructure).
        **kwargs
            As :func:`vibropower.uncertainty.power_into_std`.

        Returns
        -------
        numpy.ndarray
            ``(nf,)``, W, to first order.
        """
        return providers.power_into_std(self, name, **kwargs)

    def input_power_std(self, **kwargs: Any) -> np.ndarray:
        """Standard deviation of :meth:`input_power` from the parts' variances, W.

        Parameters
        ----------
        **kwargs
            As :func:`vibropower.uncertainty.input_power_std`.

        Returns
        -------
        numpy.ndarray
            ``(nf,)``, W, to first order.
        """
        return providers.input_power_std(self, **kwargs)
