"""vibropower: vibrational power flow in coupled structures by progressive EMM/EIM solvers.

See :mod:`vibropower.conventions` for units, signs and array shapes.
"""

from . import incremental, periodic, subsystem, variants
from .chain import Chain
from .conventions import P_REF, power, power_db
from .errors import (
    BackendError,
    BoundaryError,
    InputError,
    InterfaceError,
    ModelFileError,
    NotApplicableError,
    NumericalWarning,
    SingularSystemError,
    VibropowerError,
)
from .frequency import hz_to_rad, linear_sweep, log_sweep, rad_to_hz
from .models import (
    Beam,
    Damper,
    Group,
    IsolatorSet,
    Mass,
    ModalSubstructure,
    RigidBody,
    Spring,
    Terminal,
    inertia_tensor,
)
from .results import Result
from .solvers.settings import options
from .substructure import Substructure

__version__ = "0.1.0"

__all__ = [
    "Chain",
    "incremental",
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
    "InterfaceError",
    "BoundaryError",
    "SingularSystemError",
    "NotApplicableError",
    "BackendError",
    "NumericalWarning",
    "options",
    "__version__",
]
