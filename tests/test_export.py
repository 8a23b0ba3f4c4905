"""Results out: xarray Dataset, NetCDF round trip bit for bit, pandas DataFrames."""

from __future__ import annotations

import numpy as np
import pytest

import vibropower as vp
from vibropower.app.cli import main
from vibropower.io import load_model

xr = pytest.importorskip("xarray")
pd = pytest.importorskip("pandas")


@pytest.fixture(scope="module")
def result():
    from vibropower.studies.raft import solve_raft

    return solve_raft(points=60)


def test_to_xarray_layout(result):
    ds = result.to_xarray()
    assert dict(ds.sizes) == {"frequency": 60, "interface": 6, "substructure": 5, "dof": 18}
    assert np.array_equal(ds["omega"].values, result.omega)
    assert np.array_equal(ds["frequency_hz"].values, result.frequency_hz)
    assert np.array_equal(ds["power"].values, result.interface_powers())
    assert ds["power"].attrs["units"] == "W" and ds["omega"].attrs["units"] == "rad/s"
    assert ds.attrs["method"] == result.method and ds.attrs["case"] == result.case
    f3 = ds["force"].where(ds["dof_interface"] == 3, drop=True)
    assert np.array_equal(f3.values, result.force(3))
    assert list(ds["dof_label"].values[:2]) == list(result.substructures[0].dofs[:2])
    assert np.array_equal(ds["dissipated"].sel(substructure=result.names[2]).values,
                          result.dissipated(3))


def test_netcdf_round_trip_bit_for_bit(tmp_path, result):
    pytest.importorskip("h5netcdf")
    from vibropower.io.export import read_netcdf

    path = result.to_netcdf(tmp_path / "r.nc")
    back = read_netcdf(path)
    ref = result.to_xarray()
    for name in ("power", "dissipated", "force", "velocity"):
        assert back[name].dtype == ref[name].dtype
        assert np.array_equal(back[name].values, ref[name].values), name
    for name in ("omega", "frequency_hz", "dof_interface", "dof_index"):
        assert np.array_equal(back[name].values, ref[name].values), name
    assert list(back["dof_label"].values) == list(ref["dof_label"].values)
    assert list(back["substructure"].values) == list(result.names)
    assert back.attrs["method"] == result.method and back["force"].attrs["units"] == "N"


def test_dataframes(result):
    df = result.to_dataframe()
    assert df.index.name == "omega_rad_s"
    assert list(df.columns) == ["frequency_Hz", "P1_W", "P2_W", "P3_W", "P4_W", "P5_W", "P6_W"]
    assert np.array_equal(df["P5_W"].to_numpy(), result.power(5))
    long = result.to_dataframe("interfaces")
    assert long.shape == (60 * 18, 2)
    row = long.xs((result.omega[7], 2), level=("omega_rad_s", "interface"))
    assert np.array_equal(row["velocity_m_s"].to_numpy(), result.velocity(2)[7])
    with pytest.raises(vp.InputError, match="what must be"):
        result.to_dataframe("nope")


def test_missing_package_message(monkeypatch, result):
    import builtins

    real = builtins.__import__

    def fake(name, *a, **k):
        if name == "xarray":
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(vp.core.errors.MissingDependencyError, match=r"vibropower\[data\]"):
        result.to_xarray()


def test_cli_format_netcdf(tmp_path):
    pytest.importorskip("h5netcdf")
    from vibropower.io.export import read_netcdf

    model = tmp_path / "m.toml"
    model.write_text(
        "[sweep]\nomega_min = 1.0\nomega_max = 100.0\npoints = 30\n"
        '[[substructure]]\ntype = "mass"\nmass = 2.0\nports = 2\n'
        '[[substructure]]\ntype = "spring"\nstiffness = 1e3\nloss_factor = 0.1\n'
        "[boundary]\nforce_in = [1.0]\nvelocity_out = 0\n"
    )
    assert main(["run", str(model), "--out", str(tmp_path / "r"), "--format", "netcdf",
                 "--no-plot"]) == 0
    ds = read_netcdf(tmp_path / "r" / "results.nc")
    spec = load_model(model)
    assert np.array_equal(ds["power"].values, spec.solve().interface_powers())
    assert (tmp_path / "r" / "power.csv").exists()


def test_netcdf_bad_engine_and_missing_directory_are_named(tmp_path):
    """A mistyped engine was a MissingDependencyError ('pip install vibropower[data]'),
    and a missing directory a FileNotFoundError naming the hidden temporary file."""
    pytest.importorskip("xarray")
    from vibropower.io.export import to_netcdf

    chain = vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(1e4, ports=1)],
                     omega=vp.log_sweep(10.0, 1000.0, 5))
    res = chain.solve(force_in=1.0, velocity_out=[])
    with pytest.raises(vp.InputError, match="engine 'h5netcdff' is not one xarray"):
        to_netcdf(res, tmp_path / "x.nc", engine="h5netcdff")
    with pytest.raises(vp.InputError, match="its directory .*nodir' does not exist"):
        to_netcdf(res, tmp_path / "nodir" / "x.nc")
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def tree_result():
    """Two machines on two rafts on one hull: a tree, not a path (examples/two_rafts.toml)."""
    from pathlib import Path

    res = load_model(Path(__file__).parents[1] / "examples" / "two_rafts.toml").solve()
    assert res.method == "progressive"
    return res


def test_an_assembly_dataset_is_over_its_dofs_and_parts(tree_result):
    res = tree_result
    ds = res.to_xarray()
    assert dict(ds.sizes) == {"frequency": res.omega.size, "dof": len(res.dofs),
                              "part": len(res.names)}
    assert list(ds["dof"].values) == list(res.dofs)
    assert np.array_equal(ds["force"].sel(dof="hull.w@6.5").values, res.force("hull.w@6.5"))
    hull = res.names.index("hull")
    assert np.array_equal(ds["power_into"].sel(part="hull").values, res.powers()[:, hull])
    np.testing.assert_allclose(ds["power_into"].sel(part="hull").values, res.power_into("hull"),
                               rtol=1e-12, atol=0)
    assert np.array_equal(ds["input_power"].values, res.input_power())
    # each DOF's part, and the parts' power as the sum over their DOFs
    by_part = ds["power"].groupby("dof_part").sum().sel(dof_part=list(res.names))
    np.testing.assert_allclose(by_part.values, res.powers(), rtol=1e-12,
                               atol=1e-12 * np.abs(res.powers()).max())
    assert ds.attrs["kind"] == "assembly" and ds.attrs["method"] == res.method


def test_an_assembly_netcdf_round_trip_is_bit_for_bit(tmp_path, tree_result):
    pytest.importorskip("h5netcdf")
    from vibropower.io.export import read_netcdf

    res = tree_result
    back = read_netcdf(res.to_netcdf(tmp_path / "a.nc"))
    ref = res.to_xarray()
    for name in ("force", "velocity", "power", "power_into", "input_power", "omega"):
        assert back[name].dtype == ref[name].dtype, name
        assert np.array_equal(back[name].values, ref[name].values), name
    for name in ("dof", "dof_part", "part"):
        assert list(back[name].values) == list(ref[name].values), name


def test_assembly_dataframes(tree_result):
    res = tree_result
    df = res.to_dataframe()
    assert list(df.columns) == ["frequency_Hz", "input_power_W", *(f"{n}_W" for n in res.names)]
    assert np.array_equal(df["hull_W"].to_numpy(), res.powers()[:, res.names.index("hull")])
    long = res.to_dataframe("dofs")
    assert long.shape == (res.omega.size * len(res.dofs), 3)
    row = long.loc[(res.omega[3], "pump.drive")]
    assert row["force_N"] == res.force("pump.drive")[3]
    assert row["power_W"] == res.power("pump.drive")[3]
    with pytest.raises(vp.InputError, match="'power' or 'dofs'"):
        res.to_dataframe("interfaces")


def test_netcdf_paths_and_files_that_are_not_its_own_are_refused_in_one_line(tmp_path, result):
    """Raw TypeError, FileNotFoundError, ValueError and OSError before (issue 21, item 13)."""
    pytest.importorskip("h5netcdf")
    from vibropower.io.export import read_netcdf

    (tmp_path / "text.nc").write_text("hello")
    xr.Dataset({"a": ("x", np.ones(3))}).to_netcdf(tmp_path / "foreign.nc", engine="h5netcdf")
    for call, match in [
        (lambda: result.to_netcdf(None), "give a file name"),
        (lambda: result.to_netcdf(tmp_path), "is a directory"),
        (lambda: read_netcdf(tmp_path / "nope.nc"), "not found"),
        (lambda: read_netcdf(tmp_path), "is a directory"),
        (lambda: read_netcdf(tmp_path / "text.nc"), "not a NetCDF file xarray can read"),
        (lambda: read_netcdf(tmp_path / "foreign.nc"), "not written by vibropower"),
    ]:
        with pytest.raises(vp.InputError, match=match):
            call()
    # a name of 253 characters: its temporary's name no longer passes the 255 limit
    long = tmp_path / ("r" * 250 + ".nc")
    assert read_netcdf(result.to_netcdf(long))["power"].shape == (60, 6)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["text.nc", "foreign.nc", long.name])


def test_an_assembly_solved_for_its_powers_only_equals_the_full_solve(tmp_path, tree_result):
    """keep='power' on a tree assembly, in chunks: every power the full solve gives, bit for
    bit, its audit the chunks' joined; forces and velocities refused (issue 20, item 3)."""
    from pathlib import Path

    from vibropower.io.export import read_netcdf

    spec = load_model(Path(__file__).parents[1] / "examples" / "two_rafts.toml")
    full = tree_result
    kept = spec.assembly.solve(keep="power", chunk_size=64)  # 600 lines: 10 chunks
    assert kept.kept == "power" and kept.method == full.method == "progressive"
    np.testing.assert_array_equal(kept.dof_powers(), full.dof_powers())
    np.testing.assert_array_equal(kept.powers(), full.powers())
    np.testing.assert_array_equal(kept.input_power(), full.input_power())
    np.testing.assert_array_equal(kept.power("hull.w@6.5"), full.power("hull.w@6.5"))
    np.testing.assert_array_equal(kept.power_into("hull"), full.power_into("hull"))
    report, ref = kept.check(), full.check()
    assert report.ok and ref.ok
    np.testing.assert_array_equal(report.balance_residual, ref.balance_residual)
    with pytest.raises(vp.InputError, match="forces were not kept.*keep='power'"):
        kept.force("pump.drive")
    with pytest.raises(vp.InputError, match="velocities were not kept"):
        kept.velocity("pump.drive")
    with pytest.raises(vp.InputError, match="no audit"):
        spec.assembly.solve(keep="power", check=False).check()
    with pytest.raises(vp.InputError, match="keep must be 'all' or 'power'"):
        spec.assembly.solve(keep="interfaces")
    with pytest.raises(vp.InputError, match="chunk_size must be an integer >= 1"):
        spec.assembly.solve(keep="power", chunk_size=0)
    pytest.importorskip("h5netcdf")
    back = read_netcdf(kept.to_netcdf(tmp_path / "p.nc"))
    assert "force" not in back and np.array_equal(back["power_into"].values, full.powers())


def test_a_power_only_assembly_solve_takes_the_backend_of_the_full_solve():
    """The backend is chosen once for the whole sweep, not per chunk: with the per-solve
    threshold between a chunk's work and the sweep's, keep="power" ran numpy where the
    full solve ran the kernel (an independent review of issue 20's backend layer)."""
    from pathlib import Path

    pytest.importorskip("numba")
    spec = load_model(Path(__file__).parents[1] / "examples" / "two_rafts.toml")
    system = spec.assembly.system()
    work = float(system.omega.size) * sum(p.n_terminals ** 3 for p in system.parts)
    with vp.options(numba="auto", numba_solve_work=work / 2):
        full = spec.assembly.solve()
        kept = spec.assembly.solve(keep="power", chunk_size=64)  # a chunk: ~1/10 the work
    assert full.backend == kept.backend == "numba"
