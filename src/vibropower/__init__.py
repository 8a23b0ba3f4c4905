"""vibropower: vibrational power flow in coupled structures by progressive EMM/EIM solvers.

"The paper" in this package is Y. P. Xiong, J. T. Xing and W. G. Price, "Power flow
analysis of complex coupled systems by progressive approaches", Journal of Sound and
Vibration, 2001; equation, section and case numbers refer to it.

See :mod:`vibropower.conventions` for units, signs and array shapes.
"""

from . import design, incremental, periodic, subsystem, variants
from .assembly import Assembly
from .assembly_result import AssemblyResult
from .bands import band_power
from .chain import Chain
from .conventions import P_REF, power, power_db
from .errors import (
    BackendError,
    BoundaryError,
    InputError,
    InterfaceError,
    MissingDependencyError,
    ModelFileError,
    NonFiniteResultError,
    NotApplicableError,
    NumericalWarning,
    SingularSystemError,
    VibropowerError,
)
from .frequency import hz_to_rad, linear_sweep, log_sweep, rad_to_hz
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
from .random_excitation import random_power
from .results import Result
from .solvers.settings import options
from .substructure import Substructure

__version__ = "0.1.0"


def __getattr__(name: str):
    # vp.io (vp.io.write_uff, vp.io.load_model) on first use: importing the package stays
    # as light as before.
    if name == "io":
        import importlib

        return importlib.import_module(".io", __name__)
    raise AttributeError(f"module 'vibropower' has no attribute {name!r}")


__all__ = [
    "Chain",
    "Assembly",
    "AssemblyResult",
    "design",
    "band_power",
    "random_power",
    "incremental",
    "io",
    "periodic",
    "subsystem",
    "variants",
    "Substructure",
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
    "InterfaceError",
    "BoundaryError",
    "SingularSystemError",
    "NotApplicableError",
    "BackendError",
    "NonFiniteResultError",
    "NumericalWarning",
    "options",
    "__version__",
]
