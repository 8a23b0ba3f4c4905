"""Design tools: per-path power contributions, adjoint sensitivities, an optimiser.

* :func:`contributions` splits the power into a substructure by the DOFs it enters by.
* :class:`MeanPower` is a band-averaged power objective.
* :func:`gradient` gives the objective and its derivative with respect to every named
  parameter of ``build(x)`` (a ``Chain`` or an ``Assembly``) from one forward and one
  adjoint solve.
* :class:`Robust` (mean plus ``k`` standard deviations under tolerances) and
  :class:`WorstCase` (the worst of a sampled tolerance box) are objectives for both.
* :func:`minimize` optimises the parameters with scipy.optimize and that gradient.
"""

from .adjoint import Evaluation, Sensitivity, chain_sensitivities, evaluate, gradient
from .assembly_adjoint import assembly_sensitivities
from .contributions import contributions, path_powers
from .objectives import MeanPower, band_weights
from .optimize import DesignOptimum, minimize
from .raft_design import RaftBuild, equal_share_min_stiffness, static_deflections
from .robust import Robust, Tolerance, WorstCase, tolerance

__all__ = [
    "contributions",
    "path_powers",
    "MeanPower",
    "band_weights",
    "gradient",
    "minimize",
    "DesignOptimum",
    "Robust",
    "WorstCase",
    "Tolerance",
    "tolerance",
    "RaftBuild",
    "static_deflections",
    "equal_share_min_stiffness",
    "evaluate",
    "Evaluation",
    "Sensitivity",
    "chain_sensitivities",
    "assembly_sensitivities",
]
