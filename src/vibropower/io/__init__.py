"""Input and output: model files, result files, atomic writes."""

from .atomic import atomic_write, atomic_write_all
from .model_file import ModelSpec, load_model
from .output import interfaces_npz_writer, power_csv_writer, read_power_csv
from .uff import read_uff, write_uff

__all__ = [
    "atomic_write",
    "atomic_write_all",
    "ModelSpec",
    "load_model",
    "interfaces_npz_writer",
    "power_csv_writer",
    "read_power_csv",
    "read_uff",
    "write_uff",
]
