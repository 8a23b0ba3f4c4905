"""Results out as labelled data: xarray Datasets, NetCDF files and pandas DataFrames.

xarray, pandas and a NetCDF engine (h5netcdf with h5py, or netCDF4) are optional: the
``data`` extra, ``pip install "vibropower[data]"``.  Without them these functions raise
:class:`~vibropower.core.errors.MissingDependencyError` saying so.

Dataset layout (:func:`to_xarray`)
----------------------------------
dims ``frequency`` (``nf``), ``interface`` (``n + 1``), ``substructure`` (``n``) and
``dof`` (every interface DOF, interface by interface);

coords ``omega`` (rad/s) and ``frequency_hz`` (Hz) on ``frequency``; ``interface``
(1..n+1); ``substructure`` (names); on ``dof``: ``dof_interface`` (k), ``dof_label`` (the
labels of ``S_k``'s inputs, the last interface's those of ``S_n``'s outputs) and
``dof_index`` (0-based position within the interface);

data ``power`` (frequency, interface) W, ``dissipated`` (frequency, substructure) W,
``force`` and ``velocity`` (frequency, dof) complex N and m/s, peak amplitudes;

attrs ``method``, ``case``, ``notes``, ``convention`` and per variable ``units``.

For an assembly result (:class:`~vibropower.systems.assembly_result.AssemblyResult`) the
dataset is over its DOFs: dims ``frequency``, ``dof`` (every part DOF, ``"name.dof"``,
the :attr:`~vibropower.systems.assembly_result.AssemblyResult.dofs` order) and ``part``;
coords ``omega``, ``frequency_hz``, ``dof`` (the labels), ``dof_part`` (each DOF's part)
and ``part`` (names); data ``force`` and ``velocity`` (frequency, dof) complex, ``power``
(frequency, dof) W into the part at that DOF, ``power_into`` (frequency, part) W and
``input_power`` (frequency) W; attrs ``kind = "assembly"``, ``method``, ``notes``,
``convention``.

NetCDF has no complex type: :func:`to_netcdf` stores ``force`` and ``velocity`` as
``force_real``/``force_imag`` (attribute ``complex_part``) and :func:`read_netcdf` joins
them again, so every number comes back bit for bit.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core import providers
from ..core.errors import InputError, MissingDependencyError
from ..core.frequency import rad_to_hz

__all__ = ["to_xarray", "to_netcdf", "read_netcdf", "to_dataframe", "netcdf_writer"]

_COMPLEX = ("force", "velocity")


def need_xarray():
    """The ``xarray`` module, or a one-line ``MissingDependencyError`` naming the ``data`` extra."""
    try:
        import xarray as xr
    except ImportError:
        raise MissingDependencyError(
            "xarray is not installed: pip install 'vibropower[data]' (xarray, pandas, h5netcdf)"
        ) from None
    return xr


def need_pandas():
    """The ``pandas`` module, or a one-line ``MissingDependencyError`` naming the ``data`` extra."""
    try:
        import pandas as pd
    except ImportError:
        raise MissingDependencyError(
            "pandas is not installed: pip install 'vibropower[data]' (xarray, pandas, h5netcdf)"
        ) from None
    return pd


def _dof_labels(result) -> tuple[list[int], list[str], list[int]]:
    ks, labels, idx = [], [], []
    subs = result.substructures
    for k in range(1, result.n + 2):
        r = result.force(k).shape[1]
        if subs and k <= result.n:
            labs = subs[k - 1].dofs[:r]
        elif subs:
            labs = subs[-1].dofs[subs[-1].n_in:]
        else:
            labs = tuple(f"{j + 1}" for j in range(r))
        ks += [k] * r
        labels += list(labs)
        idx += list(range(r))
    return ks, labels, idx


def _is_assembly(result) -> bool:
    # duck-typed: io stands above systems, but naming the class here would add an import
    # is_chain first: a chain's result is an assembly result too, and its system may not
    # be there to probe (keep="power", no substructures)
    return (not getattr(result, "is_chain", False) and hasattr(result, "system")
            and hasattr(result, "dof_powers"))


def _dof_parts(result) -> np.ndarray:
    sizes = [p.n_terminals for p in result.system.parts]
    return np.repeat(np.array(result.names, dtype=str), sizes)


def _common_coords(omega) -> dict:
    w = np.asarray(omega, dtype=float)
    return {
        "omega": ("frequency", w, {"units": "rad/s", "long_name": "angular frequency"}),
        "frequency_hz": ("frequency", rad_to_hz(w), {"units": "Hz", "long_name": "frequency"}),
    }


_CONVENTION = "exp(+j omega t), peak amplitudes; see vibropower docs/conventions.md"


def _assembly_xarray(result, xr):
    values = {}
    if getattr(result, "kept", "all") != "power":  # keep="power": the powers only
        values = {
            "force": (("frequency", "dof"), np.asarray(result.dof_forces, dtype=complex),
                      {"units": "N",
                       "long_name": "force applied to the part at the DOF (peak, complex)"}),
            "velocity": (("frequency", "dof"), np.asarray(result.dof_velocities, dtype=complex),
                         {"units": "m/s", "long_name": "velocity at the DOF (peak, complex)"}),
        }
    return xr.Dataset(
        {
            **values,
            "power": (("frequency", "dof"), result.dof_powers(), {"units": "W",
                      "long_name": "1/2 Re(conj(f) v), power into the part at the DOF"}),
            "power_into": (("frequency", "part"), result.part_powers(), {"units": "W",
                           "long_name": "net power into the part"}),
            "input_power": (("frequency",), result.input_power(), {"units": "W",
                            "long_name": "power delivered by all external sources"}),
        },
        coords={
            **_common_coords(result.omega),
            "dof": ("dof", np.array(result.dofs, dtype=str)),
            "dof_part": ("dof", _dof_parts(result)),
            "part": ("part", np.array(result.names, dtype=str)),
        },
        attrs={
            "kind": "assembly",
            "method": str(result.method),
            "notes": "; ".join(result.notes),
            "convention": _CONVENTION,
            "source": "vibropower",
        },
    )


def to_xarray(result):
    """The result as an :class:`xarray.Dataset` (layout in this module's docstring).

    Parameters
    ----------
    result : vibropower.Result or vibropower.AssemblyResult
        A solved chain (over interfaces) or assembly (over DOFs).
    """
    xr = need_xarray()
    if _is_assembly(result):
        return _assembly_xarray(result, xr)

    ks, labels, idx = _dof_labels(result)
    nf = result.omega.size
    forces = [np.asarray(f, dtype=complex).reshape(nf, -1) for f in result.interface_forces]
    velocities = [np.asarray(v, dtype=complex).reshape(nf, -1)
                  for v in result.interface_velocities]
    F = np.concatenate(forces, axis=1) if ks else np.zeros((nf, 0), complex)
    V = np.concatenate(velocities, axis=1) if ks else np.zeros((nf, 0), complex)
    P = result.interface_powers()
    D = (np.column_stack([result.dissipated(k) for k in range(1, result.n + 1)])
         if result.n else np.zeros((nf, 0)))
    ds = xr.Dataset(
        {
            "power": (("frequency", "interface"), P, {"units": "W",
                      "long_name": "P_k = 1/2 Re(F_k^H V_k), power into S_k at interface k"}),
            "dissipated": (("frequency", "substructure"), D, {"units": "W",
                           "long_name": "power dissipated in S_k, P_k - P_(k+1) "
                           "(from its own matrix where that is accurate)"}),
            "force": (("frequency", "dof"), F, {"units": "N",
                      "long_name": "F_k, force S_(k-1) exerts on S_k (peak, complex)"}),
            "velocity": (("frequency", "dof"), V, {"units": "m/s",
                         "long_name": "V_k, velocity at interface k (peak, complex)"}),
        },
        coords={
            "omega": ("frequency", np.asarray(result.omega, dtype=float),
                      {"units": "rad/s", "long_name": "angular frequency"}),
            "frequency_hz": ("frequency", rad_to_hz(result.omega),
                             {"units": "Hz", "long_name": "frequency"}),
            "interface": ("interface", np.arange(1, result.n + 2)),
            "substructure": ("substructure", np.array(result.names, dtype=str)),
            "dof_interface": ("dof", np.array(ks, dtype=np.int64)),
            "dof_label": ("dof", np.array(labels, dtype=str)),
            "dof_index": ("dof", np.array(idx, dtype=np.int64)),
        },
        attrs={
            "method": str(result.method),
            "case": int(result.case),
            "notes": "; ".join(result.notes),
            "convention": _CONVENTION,
            "source": "vibropower",
        },
    )
    return ds


def _split_complex(ds):
    out = ds.copy()
    for name in _COMPLEX:
        if name not in ds:  # a keep="power" result: the powers only
            continue
        var = ds[name]
        for part, values in (("real", var.values.real), ("imag", var.values.imag)):
            out[f"{name}_{part}"] = (var.dims, np.ascontiguousarray(values),
                                     {**var.attrs, "complex_part": part})
        out = out.drop_vars(name)
    return out


def netcdf_writer(result, engine: str | None = None):
    """A writer of ``result`` as NetCDF (for :func:`vibropower.io.atomic.atomic_write`).

    Parameters
    ----------
    result : vibropower.Result
        A solved chain.
    engine : str, optional
        xarray's NetCDF engine (``"h5netcdf"``, ``"netcdf4"``, ``"scipy"``); default the
        first installed.
    """
    ds = _split_complex(to_xarray(result))

    def write(fh) -> None:
        import tempfile

        # The NetCDF engines write to a path: a scratch file, copied into the atomic one.
        with tempfile.TemporaryDirectory() as scratch:
            tmp = Path(scratch) / "result.nc"
            try:
                ds.to_netcdf(tmp, engine=engine)
            except ValueError as exc:  # no engine installed, or not one xarray knows
                if engine is not None and "unrecognized engine" in str(exc):
                    raise InputError(f"to_netcdf: engine {engine!r} is not one xarray "
                                     "writes NetCDF with (h5netcdf, netcdf4, scipy)"
                                     ) from None
                raise MissingDependencyError(
                    f"cannot write NetCDF ({exc}): pip install 'vibropower[data]' "
                    "(h5netcdf and h5py, or netCDF4)"
                ) from None
            fh.write(tmp.read_bytes())

    return write


def to_netcdf(result, path, engine: str | None = None) -> Path:
    """Write ``result`` to a NetCDF file (atomically); read it back with :func:`read_netcdf`.

    Parameters
    ----------
    result : vibropower.Result
    path : path-like
    engine : str, optional
        xarray's NetCDF engine (``"h5netcdf"``, ``"netcdf4"``, ``"scipy"``); default its
        first available.

    Returns
    -------
    pathlib.Path
    """
    from .atomic import atomic_write

    if not isinstance(path, str | os.PathLike):
        raise InputError(f"to_netcdf: give a file name (str or path-like), got {path!r}")
    return atomic_write(Path(path), netcdf_writer(result, engine))


def read_netcdf(path, engine: str | None = None):
    """A NetCDF file written by :func:`to_netcdf`, as the Dataset of :func:`to_xarray`.

    Parameters
    ----------
    path : path-like
        The file.
    engine : str, optional
        As :func:`netcdf_writer`.
    """
    xr = need_xarray()
    if not isinstance(path, str | os.PathLike):
        raise InputError(f"read_netcdf: give a file name (str or path-like), got {path!r}")
    if not Path(path).exists():
        raise InputError(f"read_netcdf: {str(path)!r} not found")
    if Path(path).is_dir():
        raise InputError(f"read_netcdf: {str(path)!r} is a directory, not a NetCDF file")
    try:
        with xr.open_dataset(path, engine=engine) as raw:
            ds = raw.load()
    except (ValueError, OSError) as exc:
        raise InputError(f"read_netcdf: {str(path)!r} is not a NetCDF file xarray can read "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})") from None
    if ds.attrs.get("source") != "vibropower" or "power" not in ds:
        raise InputError(f"read_netcdf: {str(path)!r} was not written by vibropower's "
                         "to_netcdf (no attribute source = vibropower, or no power)")
    for name in _COMPLEX:
        if f"{name}_real" not in ds:  # written from a keep="power" result
            continue
        re_, im_ = ds[f"{name}_real"], ds[f"{name}_imag"]
        attrs = {k: v for k, v in re_.attrs.items() if k != "complex_part"}
        values = re_.values + 1j * im_.values
        ds = ds.drop_vars([f"{name}_real", f"{name}_imag"])
        ds[name] = (re_.dims, values, attrs)
    return ds


def to_dataframe(result, what: str = "power"):
    """The result as a :class:`pandas.DataFrame`.

    Parameters
    ----------
    what : {"power", "interfaces"}
        ``"power"``: one row per frequency, index ``omega_rad_s``, columns
        ``frequency_Hz, P1_W, ..., P{n+1}_W`` (as ``power.csv``).  ``"interfaces"``: one
        row per frequency and interface DOF (index ``omega_rad_s, interface, dof``),
        columns ``force_N`` and ``velocity_m_s`` (complex).
    result : vibropower.Result or vibropower.AssemblyResult
        A solved chain or assembly.  For an assembly ``"power"`` has the columns
        ``frequency_Hz, input_power_W`` and ``<part>_W`` (net power into each part), and
        ``what="dofs"`` gives one row per frequency and DOF (index ``omega_rad_s, dof``),
        columns ``force_N``, ``velocity_m_s`` (complex) and ``power_W``.
    """
    pd = need_pandas()
    w = np.asarray(result.omega, dtype=float)
    if _is_assembly(result):
        return _assembly_dataframe(result, what, pd, w)
    if what == "power":
        P = result.interface_powers()
        data = {"frequency_Hz": rad_to_hz(w)}
        data.update({f"P{k + 1}_W": P[:, k] for k in range(P.shape[1])})
        return pd.DataFrame(data, index=pd.Index(w, name="omega_rad_s"))
    if what == "interfaces":
        ks, labels, _ = _dof_labels(result)
        nf = w.size
        F = np.concatenate([np.asarray(f, complex).reshape(nf, -1)
                            for f in result.interface_forces], 1)
        V = np.concatenate([np.asarray(v, complex).reshape(nf, -1)
                            for v in result.interface_velocities], 1)
        index = pd.MultiIndex.from_arrays(
            [np.repeat(w, len(ks)), np.tile(ks, nf), np.tile(np.array(labels, dtype=object), nf)],
            names=["omega_rad_s", "interface", "dof"],
        )
        return pd.DataFrame({"force_N": F.ravel(), "velocity_m_s": V.ravel()}, index=index)
    raise InputError(f"to_dataframe: what must be 'power' or 'interfaces', got {what!r}")


def _assembly_dataframe(result, what: str, pd, w: np.ndarray):
    if what == "power":
        data = {"frequency_Hz": rad_to_hz(w), "input_power_W": result.input_power()}
        data.update({f"{n}_W": p for n, p in zip(result.names, result.part_powers().T,
                                                  strict=True)})
        return pd.DataFrame(data, index=pd.Index(w, name="omega_rad_s"))
    if what == "dofs":
        dofs = np.array(result.dofs, dtype=object)
        index = pd.MultiIndex.from_arrays([np.repeat(w, dofs.size), np.tile(dofs, w.size)],
                                          names=["omega_rad_s", "dof"])
        return pd.DataFrame({"force_N": np.asarray(result.dof_forces, complex).ravel(),
                             "velocity_m_s": np.asarray(result.dof_velocities, complex).ravel(),
                             "power_W": result.dof_powers().ravel()}, index=index)
    raise InputError(f"to_dataframe: what must be 'power' or 'dofs' for an assembly, "
                     f"got {what!r}")


# fills the slots of vibropower.core.providers (the lower layers call them)
providers.to_xarray.provide(to_xarray)
providers.to_netcdf.provide(to_netcdf)
providers.to_dataframe.provide(to_dataframe)
