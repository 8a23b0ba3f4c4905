"""Real data in, engineering results out: a measured machine on mounts on an FE foundation.

Run ``python examples/data_demo.py [--points N] [--out DIR]``.  It

1. writes a "measured" machine FRF set as a universal file (accelerance in Hz, the way a
   test rig exports it) and reads it back with ``Substructure.from_uff``;
2. builds the foundation as a sparse Euler-Bernoulli FE model (200 elements) reduced to
   its mount points by ``FEModel`` (30 modes plus residual flexibility);
3. solves the chain for a harmonic force and for a random force (cross-spectral density);
4. writes third-octave band powers, a NetCDF file of the harmonic result and a UFF of it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import vibropower as vp
from vibropower.io.export import read_netcdf
from vibropower.models.fe import euler_bernoulli_beam


def main() -> None:
    """Run the demo; prints a short summary."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=800, help="frequencies in 2..300 Hz")
    parser.add_argument("--out", type=Path, default=Path("data-demo"), help="output directory")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    omega = vp.hz_to_rad(np.geomspace(2.0, 300.0, args.points))

    # 1. The machine as a test rig would deliver it: FRFs at its drive point and two feet.
    machine = vp.RigidBody(
        mass=400.0, inertia=vp.inertia_tensor(40.0, 40.0, 40.0),
        inputs=[((0.2, 0.0, 0.0), "z")],
        outputs=[((-0.5, 0.0, 0.0), "z"), ((0.5, 0.0, 0.0), "z")], name="machine",
    ).substructure(omega).renamed("machine", dofs=["1:z", "11:z", "12:z"])
    vp.io.write_uff(args.out / "machine.uff", machine, kind="accelerance")
    measured = vp.Substructure.from_uff(args.out / "machine.uff", inputs=["1:z"],
                                        outputs=["11:z", "12:z"])

    # 2. The foundation: an FE beam, mounts at 1.5 m and 2.5 m.
    M, K, dofs = euler_bernoulli_beam(200, 4.0, 2.1e11, 8e-6, 7850.0, 6e-3)
    foundation = vp.FEModel(M, K, loss_factor=0.03, dofs=dofs, inputs=["w@1.5", "w@2.5"],
                            n_modes=30, name="foundation")
    mounts = vp.IsolatorSet(stiffness=2e6, loss_factor=0.15, count=2, name="mounts")
    chain = vp.Chain([measured, mounts, foundation], omega=omega)

    # 3. Harmonic: 1 N at the drive point; random: 0.5 N^2/Hz white force (peak convention).
    res = chain.solve(force_in=[1.0], velocity_out=[])
    rnd = vp.random_power(chain, np.full((omega.size, 1, 1), 0.5), velocity_out=[])

    # 4. Bands, NetCDF, UFF.
    bands = vp.band_power(res.omega, res.interface_powers(), "third-octave", how="mean")
    rbands = vp.band_power(rnd.omega, rnd.psd, "third-octave", how="integral")
    res.to_netcdf(args.out / "harmonic.nc")
    vp.io.write_uff(args.out / "harmonic.uff", res)
    back = read_netcdf(args.out / "harmonic.nc")
    assert np.array_equal(back["power"].values, res.interface_powers())

    i = int(np.argmax(bands.values[:, 0]))
    total = rbands.values.sum(axis=0)
    print(f"FE foundation: {foundation.natural_frequencies[2] / (2 * np.pi):.2f} Hz first "
          f"elastic mode, {foundation.natural_frequencies[-1] / (2 * np.pi):.0f} Hz highest kept")
    print(f"harmonic 1 N: loudest third-octave band {bands.labels[i]} Hz, P1 "
          f"{vp.power_db(bands.values[i, 0]):.1f} dB re 1e-12 W")
    print(f"random 0.5 N^2/Hz, {bands.lower_hz[0]:.3g}-{bands.upper_hz[-1]:.3g} Hz: "
          f"{total[0]:.3g} W in, {total[2]:.3g} W into the foundation")
    print(f"wrote machine.uff, harmonic.nc, harmonic.uff to {args.out}/")


if __name__ == "__main__":
    main()
