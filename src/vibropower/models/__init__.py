"""Substructure models: each evaluates to a :class:`~vibropower.Substructure` on a grid."""

from .beam import Beam, beam_frequency_parameters, beam_mode_shapes
from .fe import FEModel, euler_bernoulli_beam
from .group import Group
from .isolator import IsolatorSet
from .lumped import Damper, Mass, Spring
from .modal import ModalSubstructure
from .plate import Plate
from .rigid import RigidBody, Terminal, inertia_tensor

__all__ = [
    "Beam",
    "beam_frequency_parameters",
    "beam_mode_shapes",
    "FEModel",
    "euler_bernoulli_beam",
    "Group",
    "IsolatorSet",
    "Damper",
    "Mass",
    "Spring",
    "ModalSubstructure",
    "Plate",
    "RigidBody",
    "Terminal",
    "inertia_tensor",
]
