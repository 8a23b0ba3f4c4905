"""vibropower: vibrational power flow in coupled structures by progressive EMM/EIM solvers.

"The paper" in this package is Y. P. Xiong, J. T. Xing and W. G. Price, "Power flow
analysis of complex coupled systems by progressive approaches", Journal of Sound and
Vibration, 2001; equation, section and case numbers refer to it.

See :mod:`vibropower.core.conventions` for units, signs and array shapes.
"""

from . import (
    _moved,  # noqa: F401  (first: old module paths resolve from here on)
    design,
    engine,  # noqa: F401  (Chain.solve, Assembly.solve: vibropower.core.providers)
    sources,
    uncertainty,
)

# the composition root: the providers of vibropower.core.providers' slots, imported so
# that the lower layers' check(), to_netcdf(), plot_power(), from_uff() find them
from .app import plotting as _plotting  # noqa: F401
from .audit import assembly_checks as _assembly_checks  # noqa: F401
from .core.conventions import P_REF, power, power_db
from .core.errors import (
    BackendError,
    BoundaryError,
    InputError,
    InterfaceError,
    MissingDependencyError,
    ModelFileError,
    NonFiniteResultError,
    NotApplicableError,
    NumericalWarning,
    OutputError,
    ParameterError,
    SingularSystemError,
    UncertaintyError,
    VibropowerError,
)
from .core.frequency import hz_to_rad, linear_sweep, log_sweep, rad_to_hz
from .core.measured import FRF, CrossSpectrum, Spectrum
from .core.substructure import Substructure
from .io import export as _export  # noqa: F401
from .io import uff as _uff  # noqa: F401
from .models import (
    Beam,
    Damper,
    FEModel,
    Group,
    IsolatorSet,
    Mass,
    ModalSubstructure,
    Plate,
    RigidBody,
    Spring,
    Terminal,
    inertia_tensor,
)
from .solvers import incremental, subsystem
from .solvers.settings import options
from .sources import BlockedForces, Source, Validation, blocked_forces
from .studies import periodic, raft, variants
from .studies.bands import band_power
from .studies.random_excitation import random_power
from .systems.assembly import Assembly
from .systems.assembly_result import AssemblyResult
from .systems.chain import Chain
from .systems.results import Result

__version__ = "0.1.0"


def __getattr__(name: str):
    # vp.io (vp.io.write_uff, vp.io.load_model) on first use: importing the package stays
    # as light as before.  An old module name (vp.plotting, vp.checks) is its new module,
    # with the DeprecationWarning of vibropower._moved.
    import importlib

    if name == "io" or f"{__name__}.{name}" in _moved.MOVED:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'vibropower' has no attribute {name!r}")


__all__ = [
    "Chain",
    "Assembly",
    "AssemblyResult",
    "design",
    "uncertainty",
    "band_power",
    "random_power",
    "incremental",
    "io",
    "periodic",
    "raft",
    "subsystem",
    "sources",
    "variants",
    "Substructure",
    "FRF",
    "Spectrum",
    "CrossSpectrum",
    "blocked_forces",
    "BlockedForces",
    "Source",
    "Validation",
    "Result",
    "RigidBody",
    "Terminal",
    "inertia_tensor",
    "ModalSubstructure",
    "Beam",
    "Plate",
    "FEModel",
    "Group",
    "IsolatorSet",
    "Mass",
    "Spring",
    "Damper",
    "log_sweep",
    "linear_sweep",
    "hz_to_rad",
    "rad_to_hz",
    "power",
    "power_db",
    "P_REF",
    "VibropowerError",
    "InputError",
    "ModelFileError",
    "MissingDependencyError",
    "OutputError",
    "InterfaceError",
    "BoundaryError",
    "SingularSystemError",
    "NotApplicableError",
    "BackendError",
    "NonFiniteResultError",
    "NumericalWarning",
    "ParameterError",
    "UncertaintyError",
    "options",
    "__version__",
]
