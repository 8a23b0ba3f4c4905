"""Two machines on their own mounts on two rafts on one hull beam: an assembly (a tree).

The same system as ``examples/two_rafts.toml``, in Python.  Run::

    python examples/two_rafts.py [--out DIR] [--points N]

It prints the power each part absorbs at the input-power peak and writes
``two_rafts.png``: power into each part in dB re 1e-12 W.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import vibropower as vp

#: Design parameters of :func:`build` and their values in examples/two_rafts.toml.
PARAMETERS = {
    "pump_mount_stiffness": 2.0e6, "pump_mount_loss_factor": 0.2,     # N/m each, -
    "generator_mount_stiffness": 4.0e6, "generator_mount_loss_factor": 0.2,
    "raft1_omega1": 200.0, "raft2_omega1": 400.0,                      # rad/s
    "raft1_mount_stiffness": 5.0e6, "raft2_mount_stiffness": 5.0e6,
    "raft1_mount_loss_factor": 0.3, "raft2_mount_loss_factor": 0.3,
    "raft1_hull_x1": 2.0, "raft1_hull_x2": 3.0,                        # m along the hull
    "raft2_hull_x1": 6.5, "raft2_hull_x2": 7.5,
}


def build(omega: np.ndarray, **overrides: float) -> vp.Assembly:
    """The assembly, with the machines' forces applied.

    ``overrides`` change any of :data:`PARAMETERS` (for design studies:
    ``vp.design.gradient(lambda x: build(omega, **x), x, objective)``).
    """
    unknown = set(overrides) - set(PARAMETERS)
    if unknown:
        raise KeyError(f"unknown parameters {sorted(unknown)}; known: {list(PARAMETERS)}")
    p = {**PARAMETERS, **overrides}
    asm = vp.Assembly(omega)
    machines = {"pump": (800.0, (90.0, 120.0, 90.0), 0.2, 0.5),
                "generator": (1600.0, (180.0, 250.0, 180.0), 0.3, 0.6)}
    rafts = {"raft1": (2.0, 300.0, [0.5, 1.5], [0.2, 1.8]),
             "raft2": (2.4, 450.0, [0.6, 1.8], [0.2, 2.2])}
    hull_at = {r: [p[f"{r}_hull_x1"], p[f"{r}_hull_x2"]] for r in rafts}
    asm.add(vp.Beam("clamped-clamped", length=10.0, mass=4000.0, omega1=150.0,
                    loss_factor=0.02, n_modes=20, inputs=[*hull_at["raft1"], *hull_at["raft2"]],
                    name="hull"))
    for (name, (m, j, h, half)), (raft, (L, mr, ins, outs)) in zip(
        machines.items(), rafts.items(), strict=True
    ):
        hull_x = hull_at[raft]
        asm.add(vp.RigidBody(
            mass=m, inertia=vp.inertia_tensor(*j),
            inputs=[vp.Terminal((0.0, 0.0, h), "z", "drive")],
            outputs=[vp.Terminal((-half, 0.0, 0.0), "z", "foot1"),
                     vp.Terminal((half, 0.0, 0.0), "z", "foot2")], name=name))
        asm.add(vp.IsolatorSet(stiffness=p[f"{name}_mount_stiffness"],
                               loss_factor=p[f"{name}_mount_loss_factor"], count=2,
                               name=f"{name}_mounts"))
        asm.add(vp.Beam("free-free", length=L, mass=mr, omega1=p[f"{raft}_omega1"],
                        loss_factor=0.05, n_modes=12, inputs=ins, outputs=outs, name=raft))
        asm.add(vp.IsolatorSet(stiffness=p[f"{raft}_mount_stiffness"],
                               loss_factor=p[f"{raft}_mount_loss_factor"], count=2,
                               name=f"{raft}_mounts"))
        asm.join([f"{name}.foot1", f"{name}.foot2"],
                 [f"{name}_mounts.top1", f"{name}_mounts.top2"])
        asm.join([f"{name}_mounts.bottom1", f"{name}_mounts.bottom2"],
                 [f"{raft}.w@{ins[0]:g}", f"{raft}.w@{ins[1]:g}"])
        asm.join([f"{raft}.w@{outs[0]:g}", f"{raft}.w@{outs[1]:g}"],
                 [f"{raft}_mounts.top1", f"{raft}_mounts.top2"])
        # a beam labels its DOFs f"w@{x:g}", so a moved position keeps its join
        asm.join([f"{raft}_mounts.bottom1", f"{raft}_mounts.bottom2"],
                 [f"hull.w@{hull_x[0]:g}", f"hull.w@{hull_x[1]:g}"])
    asm.force("pump.drive", 100.0)  # N
    asm.force("generator.drive", 50.0j)  # in quadrature
    return asm


#: Position of each part in the order :func:`build` adds them.
PARTS = ("hull", "pump", "pump_mounts", "raft1", "raft1_mounts",
         "generator", "generator_mounts", "raft2", "raft2_mounts")


def model_parameters(x) -> dict:
    """Which model fields each of :data:`PARAMETERS` moves, ``{name: [(part, field, 1)]}``:
    for ``vp.design.gradient``, whose build then takes the models' analytic derivatives
    (``build.model_parameters = model_parameters``)."""
    out = {}
    for key in x:
        head, _, rest = key.partition("_")
        if rest in ("mount_stiffness", "mount_loss_factor"):
            field = rest.removeprefix("mount_")
            out[key] = [(PARTS.index(f"{head}_mounts"), field, 1.0)]
        elif rest == "omega1":
            out[key] = [(PARTS.index(head), "omega1", 1.0)]
        elif rest in ("hull_x1", "hull_x2"):
            k = 2 * (head == "raft2") + (rest == "hull_x2")
            out[key] = [(0, f"inputs[{k}]", 1.0)]
    return out


class Build:
    """``build(x)`` on a fixed sweep, with :func:`model_parameters` for the gradient."""

    def __init__(self, omega: np.ndarray) -> None:
        self.omega = omega

    def __call__(self, x) -> vp.Assembly:
        return build(self.omega, **x)

    def model_parameters(self, x) -> dict:
        return model_parameters(x)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("."), help="folder for the figure")
    ap.add_argument("--points", type=int, default=600, help="frequencies, 5-3000 rad/s")
    args = ap.parse_args(argv)
    omega = vp.log_sweep(5.0, 3000.0, args.points)
    res = build(omega).solve()
    i = int(np.argmax(res.input_power()))
    print(f"{res}: input power peak {res.input_power()[i]:.4g} W at {omega[i]:.4g} rad/s")
    for name in res.names:
        print(f"  {name:18s} absorbs {res.power_into(name)[i]:10.4g} W")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, _, _ = res.plot_power(title="Two machines on two rafts on one hull")
    args.out.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out / "two_rafts.png", dpi=120)
    plt.close(fig)
    print(f"wrote {args.out / 'two_rafts.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
