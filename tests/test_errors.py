"""Every library-level bad input gets a clear error that names the culprit (issue 4).

``python tests/test_errors.py`` prints the table of ``docs/errors.md``.
"""

import numpy as np
import pytest

import vibropower as vp
import vibropower.design  # noqa: F401  (vp.design)
import vibropower.io.uff  # noqa: F401  (vp.io.uff)
from vibropower.core.limits import MemoryLimitError

W = vp.log_sweep(1.0, 100.0, 5)


def _mob(n=2, n_in=1, name="s"):
    return vp.Substructure.from_mobility(W, np.broadcast_to(np.eye(n), (W.size, n, n)), n_in, name)


def _chain2():
    return vp.Chain([_mob(3, 1, "machine"), _mob(2, 2, "foundation")])


def _nan_matrix():
    m = np.ones((W.size, 2, 2), complex)
    m[3, 0, 1] = np.nan
    return vp.Substructure.from_mobility(W, m, 1, name="fe export")


def _two_stage(k, omega=W):
    return vp.Chain([vp.Mass(2.0, ports=2), vp.Spring(k, 0.1, ports=2),
                     vp.Mass(5.0, ports=2), vp.Spring(1e5, 0.1, ports=1)], omega=omega)


def _gradient(build, x=None, objective=None, **kw):
    return vp.design.gradient(build, {"k": 1e4} if x is None else x,
                              vp.design.MeanPower(4) if objective is None else objective,
                              force_in=1.0, velocity_out=[], **kw)


def _noisy_build():
    rng = np.random.default_rng(1)
    return lambda x: _two_stage(x["k"] * (1 + 1e-4 * rng.normal()))


def _sources_build(x):
    a = vp.Assembly(omega=W)
    a.add(vp.Mass(2.0, name="m"))
    a.add(vp.Spring(x["k"], 0.1, ports=1, name="s"))
    a.join("m.in1", "s.in1")
    a.force("m.in1", x["k"] / 1e4)
    return a


def _one_mass_assembly(extra=None):
    a = vp.Assembly(W)
    a.add(vp.Mass(1.0, name="m"))
    if extra is not None:
        a.add(extra)
    a.force("m.in1", 1.0)
    return a


def _spectrum_file(header):
    """read_spectrum of a two-row CSV with ``header``, in a fresh temporary directory."""
    import tempfile
    from pathlib import Path

    from vibropower.core.spectra import read_spectrum

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "force.csv"
        n = header.count(",")
        path.write_text(header + "\n" + "\n".join(f"{w}," + ",".join(["1.0"] * n)
                                                  for w in (1, 2)) + "\n")
        return read_spectrum(path)


def _fine_beam():
    """M, K of a free-free steel beam of 3000 elements over 6 m (2 mm each)."""
    from vibropower.models.fe import euler_bernoulli_beam

    M, K, _ = euler_bernoulli_beam(3000, 6.0, 2.1e11, 2e-6, 7850.0, 2e-3)
    return M, K


def _uff(tmp=[]):  # noqa: B006  (one file for every UFF case)
    """A small universal file of one mobility, written once."""
    import tempfile
    from pathlib import Path

    from vibropower.io.uff import write_uff

    if not tmp:
        import atexit
        import shutil

        tmp.append(Path(tempfile.mkdtemp()) / "s.uff")
        atexit.register(shutil.rmtree, tmp[0].parent, True)
        write_uff(tmp[0], vp.Substructure.from_mobility(
            W, np.broadcast_to(np.eye(2, dtype=complex), (W.size, 2, 2)), 1, "s",
            dofs=["1:z", "2:z"]))
    return tmp[0]


# (kind of bad input, call, exception, text the message must contain)
CASES = [
    ("mobility matrix of wrong shape",
     lambda: vp.Substructure.from_mobility(W, np.ones((4, 2, 2)), 1, "frf"), vp.InputError,
     "'frf': mobility matrix must have shape (nf, n, n) with nf=5"),
    ("non-square matrix",
     lambda: vp.Substructure.from_impedance(W, np.ones((5, 2, 3)), 1, "frf"), vp.InputError,
     "'frf': impedance matrix is not square"),
    ("non-finite matrix", _nan_matrix, vp.InputError,
     "'fe export': mobility matrix has non-finite values at 1 frequencies"),
    ("n_in out of range", lambda: _mob(2, 3, "frf"), vp.InputError, "'frf': n_in must be"),
    ("omega <= 0", lambda: vp.Substructure.from_mobility([0.0, 1.0], np.eye(2), 1, "m"),
     vp.InputError, "omega must be > 0 rad/s"),
    ("interface sizes differ", lambda: vp.Chain([_mob(3, 1, "machine"), _mob(2, 1, "raft")]),
     vp.InterfaceError, "'machine' has 2 outputs but the next one, 'raft', has 1 inputs"),
    ("frequency grids differ",
     lambda: vp.Chain([_mob(2, 1, "a"),
                       vp.Substructure.from_mobility(W * 2, np.eye(1), 1, "b")]),
     vp.InterfaceError, "'b' has a different frequency grid (5 points, 2..200 rad/s) from "
                        "substructure 'a'"),
    ("model without a grid", lambda: vp.Chain([vp.Mass(1.0, name="m1")]), vp.InputError,
     "'m1') is a model: give the chain an omega"),
    ("boundary vector of wrong length",
     lambda: _chain2().solve(force_in=[1.0, 2.0], velocity_out=0), vp.BoundaryError,
     "force_in has 2 values but the interface has 1 DOFs"),
    ("two values for one end",
     lambda: _chain2().solve(force_in=[1.0], velocity_in=[1.0], velocity_out=0),
     vp.BoundaryError, "exactly one of force_in and velocity_in at the start, got both"),
    ("no value for one end", lambda: _chain2().solve(force_in=[1.0]), vp.BoundaryError,
     "exactly one of velocity_out and force_out at the end, got neither"),
    ("non-numeric boundary", lambda: _chain2().solve(force_in=["x"], velocity_out=0),
     vp.BoundaryError, "force_in must be numbers"),
    ("unknown method", lambda: _chain2().solve(force_in=[1.0], velocity_out=0, method="fast"),
     vp.InputError, "method must be one of"),
    ("negative mass", lambda: vp.Mass(-1.0, name="m1").substructure(W), vp.InputError,
     "mass 'm1': mass must be finite and > 0"),
    ("zero stiffness", lambda: vp.IsolatorSet(0.0, name="mounts").substructure(W),
     vp.InputError, "isolator set 'mounts': stiffness must be finite and > 0"),
    ("loss factor out of range",
     lambda: vp.IsolatorSet(1e5, loss_factor=-0.1, name="mounts").substructure(W),
     vp.InputError, "isolator set 'mounts': loss_factor must be finite and >= 0"),
    ("terminal off a beam",
     lambda: vp.Beam("free-free", 6.0, inputs=[7.0], mass=1.0, omega1=70.0,
                     name="raft").substructure(W), vp.InputError,
     "beam 'raft': terminal at x = 7 m is off the beam (0..6 m)"),
    ("unknown beam boundary condition",
     lambda: vp.Beam("hinged", 6.0, inputs=[1.0], mass=1.0, omega1=70.0).substructure(W),
     vp.InputError, "beam boundary condition must be one of"),
    ("beam under-specified",
     lambda: vp.Beam("free-free", 6.0, inputs=[1.0], mass=1.0, name="raft").substructure(W),
     vp.InputError, "beam 'raft': give mass and omega1, or youngs_modulus"),
    ("zero beam length",
     lambda: vp.Beam("free-free", 0.0, inputs=[0.0], mass=1.0, omega1=1.0,
                     name="raft").substructure(W), vp.InputError,
     "beam 'raft': length must be finite and > 0"),
    ("inertia not positive definite",
     lambda: vp.RigidBody(1.0, np.diag([1.0, -1.0, 1.0]), inputs=[((0, 0, 0), "z")],
                          name="pump").substructure(W), vp.InputError,
     "rigid body 'pump': inertia tensor must be positive definite"),
    ("bad terminal direction",
     lambda: vp.RigidBody(1.0, np.eye(3), inputs=[((0, 0, 0), "up")],
                          name="pump").substructure(W), vp.InputError,
     "rigid body 'pump', terminal 1: direction must be x, y, z, rx, ry, rz"),
    ("modal data of mismatched size",
     lambda: vp.ModalSubstructure(np.ones((2, 3)), [1.0, 2.0], 1.0, 1,
                                  name="hull").substructure(W), vp.InputError,
     "modal substructure 'hull': natural_frequencies must have 3 entries"),
    ("isolator parameters disagree on N",
     lambda: vp.IsolatorSet([1e5, 2e5], mass=[1.0, 1.0, 1.0], name="mounts").substructure(W),
     vp.InputError, "disagree on N"),
    ("EIM on a free rigid body (no impedance)",
     lambda: vp.Chain([vp.Mass(2.0, ports=2, name="block"), vp.Spring(1e4, ports=1)],
                      omega=W).solve(force_in=[1.0], velocity_out=0, method="eim"),
     vp.NotApplicableError, "substructure 'block' has no impedance"),
    ("interface out of range in a result",
     lambda: _chain2().solve(force_in=[1.0], velocity_out=0).power(7), vp.InputError,
     "interface must be in 1..3"),
    # issue 10, item 9: inputs that used to raise plain TypeError/ValueError/AttributeError
    ("string matrix", lambda: vp.Substructure.from_mobility(W, "abc", 1, "frf"),
     vp.InputError, "'frf': mobility matrix must be an array of numbers, got str"),
    ("object matrix",
     lambda: vp.Substructure.from_impedance(W, np.array([[None, 1], [1, 1]], dtype=object), 1,
                                            "frf"),
     vp.InputError, "'frf': impedance matrix must be an array of numbers, got an array of obj"),
    ("n_in None", lambda: vp.Substructure.from_mobility(W, np.eye(2), None, "frf"),
     vp.InputError, "'frf': n_in must be an integer in 0..2, got None"),
    ("n_in NaN", lambda: vp.Substructure.from_mobility(W, np.eye(2), float("nan"), "frf"),
     vp.InputError, "'frf': n_in must be an integer in 0..2, got nan"),
    ("chain of None", lambda: vp.Chain(None), vp.InputError,
     "substructures must be a sequence of Substructure or models, got NoneType"),
    ("mass given as an array", lambda: vp.Chain([vp.Mass([1, 2], name="m1")], omega=W),
     vp.InputError, "mass 'm1': mass must be one number, got shape (2,)"),
    ("ports a float", lambda: vp.Chain([vp.Mass(1.0, ports=1.0, name="m1")], omega=W),
     vp.InputError, "mass 'm1': ports must be 1 (grounded / end element) or 2, got 1.0"),
    ("ports a boolean", lambda: vp.Chain([vp.Spring(1.0, ports=True, name="k")], omega=W),
     vp.InputError, "spring 'k': ports must be 1 (grounded / end element) or 2, got True"),
    ("2-D isolator stiffness",
     lambda: vp.Chain([vp.IsolatorSet(np.ones((2, 2)), name="mounts")], omega=W),
     vp.InputError, "isolator set 'mounts': stiffness must be a number or a 1-D array"),
    ("group of numbers", lambda: vp.Chain([vp.Group([1, 2], name="g")], omega=W),
     vp.InputError, "group 'g': part 1 is of type int, not a Substructure or model"),
    ("omega as strings", lambda: vp.Chain([vp.Mass(1.0)], omega=["a", "b"]), vp.InputError,
     "the chain's omega must be real numbers (rad/s)"),
    ("data omega as strings",
     lambda: vp.Substructure.from_mobility(["1", "2"], np.eye(1), 1, "frf"), vp.InputError,
     "substructure 'frf': omega must be real numbers (rad/s)"),
    ("non-numeric stiffness", lambda: vp.Chain([vp.Spring("x", name="k")], omega=W),
     vp.InputError, "spring 'k': stiffness must be a number, got 'x'"),
    # item 10: one rule for a grid, API and data files alike
    ("unsorted omega", lambda: vp.Chain([vp.Mass(1.0)], omega=[2.0, 1.0]), vp.InputError,
     "the chain's omega must be strictly increasing: it decreases at index 1"),
    ("repeated omega", lambda: vp.Substructure.from_mobility([1.0, 1.0], np.eye(1), 1, "frf"),
     vp.InputError, "'frf': omega must be strictly increasing: it repeats at index 1"),
    ("matrices not kept",
     lambda: _chain2().solve(force_in=[1.0], velocity_out=0).equivalent_mobility(1),
     vp.InputError, "solve with keep_matrices=True"),
    # found by a review (session 7): raw TypeError / ValueError before
    ("interface given as a string",
     lambda: _chain2().solve(force_in=[1.0], velocity_out=0).power("a"), vp.InputError,
     "interface must be in 1..3, got 'a'"),
    ("chunk_size a string",
     lambda: _chain2().solve(force_in=[1.0], velocity_out=0, chunk_size="3"), vp.InputError,
     "chunk_size must be an integer >= 1 or None, got '3'"),
    ("frequency_chunk a string",
     lambda: vp.variants.sweep(lambda v: [vp.Mass(1.0, ports=2), vp.Spring(1e4, ports=1)],
                               [None], W, force_in=1.0, velocity_out=0,
                               frequency_chunk="a"), vp.InputError,
     "frequency_chunk must be an integer >= 1 or None, got 'a'"),
    ("one point for a range", lambda: vp.log_sweep(1.0, 100.0, 1), vp.InputError,
     "points = 1 but omega_max (100) differs from omega_min (1 rad/s)"),
    ("rigid body inertia a string",
     lambda: vp.RigidBody(1.0, "abc", inputs=[((0, 0, 0), "z")], name="r").substructure(W),
     vp.InputError, "rigid body 'r': inertia must be a finite 3x3 matrix of numbers"),
    ("mass a boolean", lambda: vp.Chain([vp.Mass(True, name="m1")], omega=W), vp.InputError,
     "mass 'm1': mass must be a number, got True"),
    ("modal masses of the wrong length",
     lambda: vp.ModalSubstructure(np.ones((2, 1)), [100.0], [1.0, 2.0], 1, name="md"
                                  ).substructure(W), vp.InputError,
     "modal substructure 'md': modal_masses must be one number or 1 (one per mode)"),
    ("complex FE stiffness",
     lambda: vp.FEModel(np.eye(2), np.array([[2, -1], [-1, 2]]) * (1 + 0.1j), inputs=[0],
                        outputs=[1], method="exact", name="fe").substructure(W),
     vp.InputError, "FE model 'fe': stiffness must be real; give hysteretic damping as "
     "loss_factor="),
    ("parts of a group on two grids",
     lambda: vp.Group([vp.Mass(1.0, ports=2, name="m1").substructure(W),
                       vp.Mass(1.0, ports=2, name="m2").substructure(2 * W)], name="g"
                      ).substructure(W), vp.InterfaceError,
     "group 'g': part 'm2' is on a different frequency grid"),
    ("FE inputs a string",
     lambda: vp.FEModel(np.eye(2), np.array([[2.0, -1.0], [-1.0, 2.0]]), inputs="ab",
                        outputs=[1], method="exact", name="fe").substructure(W),
     vp.InputError, "FE model 'fe': inputs must be a sequence of DOF indices or labels"),
    ("beam inputs a string",
     lambda: vp.Chain([vp.Beam("free-free", 1.0, inputs="abc", mass=1.0, omega1=10.0,
                               name="b")], omega=W), vp.InputError,
     "beam 'b': inputs must be a sequence of terminals (e.g. [0.5]), got 'abc'"),
    ("beam terminal malformed",
     lambda: vp.Beam("free-free", 1.0, inputs=[(0.1, "slope", 3)], mass=1.0,
                     omega1=10.0, name="b").substructure(W), vp.InputError,
     "beam 'b': a terminal must be a position x (m) or (x, 'slope')"),
    ("rigid body inputs one Terminal",
     lambda: vp.RigidBody(1.0, np.eye(3), inputs=vp.Terminal((0, 0, 0)), name="r"
                          ).substructure(W), vp.InputError,
     "rigid body 'r': inputs must be a sequence of terminals"),
    ("terminal position a string",
     lambda: vp.RigidBody(1.0, np.eye(3), inputs=[vp.Terminal("abc")], name="r"
                          ).substructure(W), vp.InputError,
     "rigid body 'r', terminal 1: position must be 3 finite numbers, got 'abc'"),
    ("design build whose grid depends on x",
     lambda: _gradient(lambda x: _two_stage(1e4, W * x["k"] / 1e4)), vp.InputError,
     "parameter 'k': build(x) at k = 9999.99 has a different frequency grid from build(x) "
     "at k = 10000: only the parts' matrices may depend on the parameters"),
    ("design build whose sources depend on x",
     lambda: vp.design.gradient(_sources_build, {"k": 1e4}, vp.design.MeanPower("s")),
     vp.InputError, "parameter 'k': build(x) at k = 9999.99 has other forces or prescribed "
     "velocities than at k = 10000"),
    ("design build with random noise",
     lambda: _gradient(_noisy_build()), vp.InputError,
     "parameter 'k': substructure 'spring' is not a smooth function of it between build(x) "
     "calls"),
    ("design gradient step 0", lambda: _gradient(lambda x: _two_stage(x["k"]), step=0.0),
     vp.InputError, "step must be a finite number > 0 (the relative step of the models' "
     "difference), got 0.0"),
    ("design x not a mapping", lambda: _gradient(lambda x: _two_stage(x["k"]), x=[1e4]),
     vp.InputError, "x must be a mapping of parameter names to numbers (e.g. {'k': 1e4}), "
     "got list"),
    ("design x a string", lambda: _gradient(lambda x: _two_stage(x["k"]), x={"k": "1e4"}),
     vp.InputError, "x['k'] must be a finite number, got '1e4'"),
    ("design objective a string",
     lambda: _gradient(lambda x: _two_stage(x["k"]), objective="power"), vp.InputError,
     "objective must be a vibropower.design.MeanPower (or an object with weights, "
     "power_value, value, chain_rule, sources), got str 'power'"),
    ("design unknown optimizer",
     lambda: vp.design.minimize(lambda x: _two_stage(x["k"]), {"k": 1e4},
                                vp.design.MeanPower(4), optimizer="bogus", force_in=1.0,
                                velocity_out=[]), vp.InputError,
     "optimizer must be one of Nelder-Mead, Powell, CG, BFGS"),
    ("design bounds NaN",
     lambda: vp.design.minimize(lambda x: _two_stage(x["k"]), {"k": 1e4},
                                vp.design.MeanPower(4), bounds={"k": (float("nan"), 1e5)},
                                force_in=1.0, velocity_out=[]), vp.InputError,
     "bounds['k'] must be (lo, hi) with numbers lo <= hi or None, got (nan, 100000.0)"),
    ("UFF path None", lambda: vp.io.uff.read_uff(None), vp.InputError,
     "read_uff: the path must be a file name (str or path-like), got NoneType"),
    ("UFF inputs a string", lambda: vp.Substructure.from_uff(_uff(), "1:z"), vp.InputError,
     "s.uff: inputs must be a sequence of DOF labels (e.g. ['1:z']), got '1:z'"),
    ("UFF outputs None", lambda: vp.Substructure.from_uff(_uff(), ["1:z"], None),
     vp.InputError, "s.uff: outputs must be a sequence of DOF labels (e.g. ['1:z']), got None"),
    ("UFF matrix DOFs a number", lambda: vp.io.uff.read_uff(_uff()).matrix(5), vp.InputError,
     "s.uff: dofs must be a sequence of DOF labels (e.g. ['1:z']), got 5"),
    ("UFF reciprocity a string",
     lambda: vp.Substructure.from_uff(_uff(), ["1:z"], reciprocity="yes"), vp.InputError,
     "s.uff: reciprocity must be True or False, got 'yes'"),
    ("UFF resample of the wrong shape",
     lambda: vp.io.uff.resample(W, np.ones((3, 2, 2)), W), vp.InputError,
     "resample: matrix must have shape (nf_data, n, n) with nf_data = 5 (one per "
     "omega_data), got (3, 2, 2)"),
    ("UFF write kind a list", lambda: vp.io.uff.write_uff(_uff(), _mob(), kind=[]),
     vp.InputError, "write_uff: kind must be one of mobility, accelerance, receptance, got []"),
    ("UFF write binary a string", lambda: vp.io.uff.write_uff(_uff(), _mob(), binary="no"),
     vp.InputError, "write_uff: binary must be True or False, got 'no'"),
    ("UFF write to a directory", lambda: vp.io.uff.write_uff(_uff().parent, _mob()),
     vp.InputError, "is a directory: give a file name"),
    ("FE damping ratio with a loss factor",
     lambda: vp.FEModel(np.eye(2), np.array([[2.0, -1.0], [-1.0, 2.0]]), damping_ratio=0.02,
                        loss_factor=0.01, inputs=[0], method="exact", name="fe"
                        ).substructure(W), vp.InputError,
     "FE model 'fe': damping_ratio cannot be combined with damping or loss_factor"),
    ("FE stiffness indefinite",
     lambda: vp.FEModel(np.eye(2), np.array([[1.0, 3.0], [3.0, 1.0]]), inputs=[0],
                        method="exact", name="fe").substructure(W), vp.InputError,
     "FE model 'fe': stiffness is not positive semi-definite: it has the eigenvalue -2 "),
    ("FE mass indefinite",
     lambda: vp.FEModel(np.array([[1.0, 2.0], [2.0, 1.0]]), np.array([[2.0, -1.0], [-1.0, 2.0]]),
                        inputs=[0], name="fe").substructure(W), vp.InputError,
     "FE model 'fe': mass is not positive definite: it has the eigenvalue -1 "),
    # found by the fuzz run of issue 21 (a raw ValueError, TypeError or MemoryError before)
    ("assembly keep an array",
     lambda: _one_mass_assembly().solve(keep=np.array(["all", "power"])), vp.InputError,
     "keep must be 'all' or 'power', got array(['all', 'power']"),
    ("beam mass an array, the model called itself",
     lambda: vp.Beam("free-free", 1.0, inputs=[0.5], mass=np.ones(2), omega1=10.0, name="b"
                     ).substructure(W), vp.InputError,
     "beam 'b': mass must be one number, got shape (2,)"),
    ("group parts an array",
     lambda: vp.Group(np.ones((2, 2)), name="g").substructure(W), vp.InputError,
     "group 'g': part 1 is of type ndarray, not a Substructure or model"),
    ("substructure name a number", lambda: vp.Mass(1.0, name=2.5).substructure(W),
     vp.InputError, "substructure name must be a string, got 2.5"),
    ("FE method an array",
     lambda: vp.FEModel(np.eye(2), np.array([[2.0, -1.0], [-1.0, 2.0]]), inputs=[0],
                        method=np.array(["modal", "exact"]), name="fe").substructure(W),
     vp.InputError, "FE model 'fe': method must be 'modal' or 'exact', got array("),
    ("FE dofs a number",
     lambda: vp.FEModel(np.eye(2), np.array([[2.0, -1.0], [-1.0, 2.0]]), inputs=[0],
                        dofs=2.5, name="fe").substructure(W), vp.InputError,
     "FE model 'fe': dofs must be a sequence of 2 labels (strings), got 2.5"),
    ("FE mass None",
     lambda: vp.FEModel(None, np.eye(2), inputs=[0], name="fe").substructure(W),
     vp.InputError, "FE model 'fe': mass is required (a square matrix), got None"),
    ("UFF interpolation an array",
     lambda: vp.io.uff.resample(W, np.ones((5, 2, 2)), W, np.array(["polar", "polar"])),
     vp.InputError, "resample: interpolation must be 'polar' or 'cartesian', got array("),
    ("band_power how an array",
     lambda: vp.band_power(W, np.ones(5), "octave", how=np.array(["mean", "mean"])),
     vp.InputError, "band_power: how must be 'mean' or 'integral', got array("),
    ("file name with a NUL character",
     lambda: vp.Substructure.from_uff("s\0.uff", ["1:z"]), vp.InputError,
     "file name 's\\x00.uff' holds a NUL character (\\0): no file can have that name"),
    ("assembly part over the memory limit",
     lambda: _one_mass_assembly(vp.IsolatorSet(1e4, count=10**6, name="i")).solve(),
     MemoryLimitError,
     "part 'i': 2000000 terminal DOFs on 5 frequencies needs about"),
    # issue 21, items 15 and 19
    ("spectrum CSV with half a pair of columns", lambda: _spectrum_file("omega_rad_s,x_re,y_im"),
     vp.InputError, "columns 'x_re' and 'y_im' (columns 2 and 3) are not one DOF's pair"),
    ("FE shift lost to round-off (a fine mesh)",
     lambda: vp.FEModel(*_fine_beam(), inputs=[0], shift=-1.0, name="fine").reduce(),
     vp.InputError, "FE model 'fine': shift -1 (rad/s)^2 is lost to round-off in K - shift "
     "M: the model's eigenvalue scale max K_ii / M_ii is 7.022e+17"),
    ("modal labels of the wrong length",
     lambda: vp.ModalSubstructure(np.ones((2, 1)), [10.0], 1.0, 1, name="md", dofs=["a"]
                                  ).substructure(W), vp.InputError,
     "modal substructure 'md': dofs has 1 labels for 2 terminals (rows of shapes)"),
    # issue 23: second order in the tolerances
    ("second-order step out of range",
     lambda: __import__("vibropower.uncertainty").uncertainty.second_order(
         _one_mass_assembly(), "m", tolerances={"m.mass": 0.1}, step=5.0),
     vp.UncertaintyError, "second_order step must be a number in (0, 3] (a fraction of each "
     "standard deviation), got 5.0"),
    ("second order of a result",
     lambda: __import__("vibropower.uncertainty").uncertainty.second_order(
         _one_mass_assembly().solve(), "m", tolerances={"m.mass": 0.1}),
     vp.InputError, "second_order needs the Assembly or the Chain (its models carry the "
     "toleranced parameters), got AssemblyResult"),
    # a reader's pass over the uncertainty and sources work (2026-12-25)
    ("tolerance on a part the system lacks",
     lambda: __import__("vibropower.uncertainty").uncertainty.power_into_std(
         _one_mass_assembly(), "m", tolerances={"n.mass": 0.1}),
     vp.ParameterError, "tolerances: 'n.mass': no part named 'n'; the parts are 'm'"),
    ("second-order node outside the parameter's range",
     lambda: __import__("vibropower.uncertainty").uncertainty.second_order(
         _one_mass_assembly(), "m", tolerances={"m.mass": 0.9}),
     vp.UncertaintyError, "second_order: the step of 'm.mass' leaves the model's range"),
    ("first-order spread of a keep='power' solve",
     lambda: __import__("vibropower.uncertainty").uncertainty.power_into_std(
         _one_mass_assembly(), "m", tolerances={"m.mass": 0.1}, keep="power"),
     vp.InputError, "keep='power': first-order spreads need the forces and velocities"),
    ("source error covariance not positive semi-definite",
     lambda: vp.Source("s", vp.Mass(1.0), vp.Spectrum(W, np.ones(W.size), ["in1"], "force"),
                       error_covariance=-np.ones((W.size, 1, 1))),
     vp.InputError, "Source 's': error_covariance is not positive semi-definite"),
]


@pytest.mark.parametrize("kind, call, exc, text", CASES, ids=[c[0] for c in CASES])
def test_error_names_the_culprit(kind, call, exc, text):
    with pytest.raises(exc) as info:
        call()
    msg = str(info.value)
    assert text in msg
    assert "\n" not in msg  # one line
    assert isinstance(info.value, vp.VibropowerError)


# -- more refusals (issue 10) -------------------------------------------------------------
def test_unsorted_grids_are_refused_by_one_rule():
    """A chain's grid and a substructure's grid: the same rule, the same words
    (reliability round 2, item 10)."""
    with pytest.raises(vp.InputError, match="strictly increasing"):
        vp.Chain([vp.Mass(1.0)], omega=[1.0, 3.0, 2.0])
    with pytest.raises(vp.InputError, match="strictly increasing"):
        vp.Substructure.from_mobility([1.0, 1.0], np.eye(1), 1)


def test_value_on_an_end_without_dofs_is_refused():
    """A non-zero value at a blocked end is an error, not ignored (reliability round 2,
    item 10)."""
    chain = vp.Chain([vp.Mass(1.0)], omega=[1.0, 2.0])
    with pytest.raises(vp.BoundaryError, match="velocity_out is .* no DOFs"):
        chain.solve(force_in=1.0, velocity_out=5)
    chain.solve(force_in=1.0, velocity_out=0)  # 0 (or []) stays valid


def test_resonance_on_the_grid_names_the_frequency(tmp_path, capsys):
    """An undamped resonance exactly on a grid point: the error says which frequency
    (reliability round 2, item 10)."""
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Spring(1e4, ports=1)], omega=[50.0, 100.0, 200.0])
    with pytest.raises(vp.SingularSystemError, match=r"singular at 1 of 3 frequencies \(100 rad"):
        chain.solve(force_in=1.0, velocity_out=[])
    modal = vp.ModalSubstructure(np.ones((1, 1)), [100.0], 1.0, 1, name="hull")
    with pytest.raises(vp.InputError, match=r"'hull'.*\(first at omega = 100 rad/s\)"):
        vp.Chain([modal], omega=[50.0, 100.0])


def test_what_the_fuzz_run_found_is_refused(tmp_path, capsys):
    """What the fuzz run found: a vanishing beam length, infinite n_modes, an array method.
    (Issue 10, benchmarks/fuzz.py.)"""
    beam = vp.Beam("clamped-clamped", 3e-283, inputs=[1e-283], youngs_modulus=2e11,
                   density=7800.0, area=0.01, second_moment=1e-5, name="b")
    with pytest.raises(vp.InputError, match="beam 'b'.*out of range"):
        vp.Chain([beam], omega=[1.0])
    with pytest.raises(vp.InputError, match="n_modes"):
        vp.Chain([vp.Beam("free-free", 1.0, inputs=[0.5], mass=1.0, omega1=1.0,
                          n_modes=float("inf"))], omega=[1.0])
    chain = vp.Chain([vp.Mass(1.0)], omega=[1.0])
    with pytest.raises(vp.InputError, match="method must be one of"):
        chain.solve(force_in=1.0, velocity_out=[], method=np.array(["a", "b"]))


if __name__ == "__main__":
    print("| bad input (Python API) | exception | message |")
    print("|---|---|---|")
    for kind, call, _exc, _text in CASES:
        try:
            call()
        except vp.VibropowerError as e:
            print(f"| {kind} | `{type(e).__name__}` | {str(e).replace('|', '/')} |")


# -- names and labels are one line of printable text (issue 21, item 12) ----------------
@pytest.mark.parametrize("name", ["a\nb", "tab\there", "nul\x00", "bell\x07"])
def test_a_name_with_a_control_character_is_refused(name):
    w = np.array([10.0, 100.0])
    with pytest.raises(vp.InputError, match="control character U\\+00"):
        vp.Mass(1.0, name=name).substructure(w)
    asm = vp.Assembly(w)
    with pytest.raises(vp.InputError, match="control character"):
        asm.add(vp.Mass(1.0), name=name)
    with pytest.raises(vp.InputError, match="DOF label .*control character"):
        vp.Substructure.from_mobility(w, np.ones((2, 1, 1)), 1, dofs=[name])


def test_a_model_file_part_name_with_a_newline_is_exit_2(tmp_path, capsys):
    from vibropower.app.cli import main

    model = tmp_path / "m.toml"
    model.write_text('[sweep]\nomega_min = 1.0\nomega_max = 10.0\npoints = 5\n'
                     '[[substructure]]\nname = "a\\nb"\ntype = "mass"\nmass = 1.0\nports = 1\n'
                     '[boundary]\nforce_in = [1.0]\nvelocity_out = []\n')
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "control character U+000A" in err[0]
    assert not (tmp_path / "o").exists()


def test_bad_grids_and_csds_and_mode_counts_are_input_errors():
    """Raw ValueErrors before (issue 21, item 13)."""
    chain = vp.Chain([vp.Mass(1.0, ports=2), vp.Damper(5.0)], omega=np.array([10.0, 100.0]))
    with pytest.raises(vp.InputError, match="Assembly omega must be real numbers"):
        vp.Assembly(["a", "b"])
    with pytest.raises(vp.InputError, match="S_FF must be numbers"):
        vp.random_power(chain, "abc")
    with pytest.raises(vp.InputError, match="n_modes must be an integer in 1..2, got 'two'"):
        vp.FEModel(np.eye(3), np.diag([1.0, 2.0, 3.0]), n_modes="two", inputs=[0],
                   outputs=[1]).substructure(np.array([1.0, 2.0]))


def test_unclear_assembly_and_band_inputs_say_what_is_wrong(tmp_path, capsys):
    """Issue 21, item 15: a boolean force taken as 1 N, a grid mismatch without ranges,
    NaN bands from NaN powers, method 'emm' on an assembly file run as progressive."""
    from pathlib import Path

    from vibropower.app.cli import main

    w = np.array([10.0, 100.0])
    asm = vp.Assembly(w)
    asm.add(vp.Mass(1.0, name="m"))
    asm.force("m.in1", True)
    with pytest.raises(vp.BoundaryError, match="a boolean is no force or velocity"):
        asm.solve()
    asm = vp.Assembly(w)
    asm.add(vp.Substructure.from_mobility(np.array([1.0, 2.0, 3.0]), np.ones((3, 1, 1)), 1,
                                          name="d"))
    with pytest.raises(vp.InterfaceError, match=r"\(3 points, 1..3 rad/s\) from the "
                       r"assembly's \(2 points, 10..100 rad/s\)"):
        asm.system()
    with pytest.raises(vp.InputError, match="not finite .* at 1 frequencies"):
        vp.band_power(vp.log_sweep(10.0, 1000.0, 50), np.r_[np.ones(49), np.nan])
    model = Path(__file__).parents[1] / "examples" / "two_rafts.toml"
    assert main(["run", str(model), "--out", str(tmp_path / "o"), "--no-plot",
                 "--method", "emm"]) == 2
    assert "method 'emm' is a chain solver; an assembly file takes" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["directory", "fifo"])
def test_fe_and_spectrum_paths_that_are_no_regular_file_say_what_they_are(tmp_path, kind):
    """They said 'not found' (issue 21, item 15); a FIFO is never opened (it would block)."""
    import os
    import re

    from vibropower.core.spectra import read_spectrum
    from vibropower.io.fe_files import read_matrix

    path = tmp_path / "k.mtx"
    if kind == "directory":
        path.mkdir()
        said = "a directory"
    else:
        os.mkfifo(path)
        said = "a FIFO (named pipe)"
    said = re.escape(said)
    with pytest.raises(vp.InputError, match=f"stiffness file .*k.mtx' is {said}, not a "
                       "regular file"):
        read_matrix(path, "stiffness")
    with pytest.raises(vp.InputError, match=f"spectrum file .*k.mtx' is {said}"):
        read_spectrum(path)
    with pytest.raises(vp.InputError, match="stiffness file 'none.mtx' not found"):
        read_matrix(tmp_path / "none.mtx", "stiffness")
    # the DOF label file too (the fuzz run of issue 21 hung on `dofs = "pipe"`)
    from vibropower.io.fe_files import read_labels

    with pytest.raises(vp.InputError, match=f"DOF label file .*k.mtx' is {said}, not a "
                       "regular file"):
        read_labels(path)


def test_an_undamped_resonance_on_an_assemblys_grid_is_named():
    """An undamped mass on a spring driven at sqrt(k/m) = 100 rad/s: the singular solve said
    'at some frequency' (issue 21, item 15)."""
    w = np.array([50.0, 100.0, 150.0, 200.0])
    asm = vp.Assembly(w)
    asm.add(vp.Mass(1.0, name="m"))
    asm.add(vp.Spring(1e4, 0.0, ports=1, name="k"))
    asm.join("m.in1", "k.in1")
    asm.force("m.in1", 1.0)
    for method in ("auto", "direct"):
        with pytest.raises(vp.SingularSystemError, match=r"exactly singular at 100 rad/s "
                           r"\(an undamped resonance on the grid"):
            asm.solve(method=method)


def test_a_coupled_modal_solve_singular_at_one_frequency_names_it():
    """A free body with non-proportional damping (a dashpot between two DOFs: its rigid
    mode undamped) at omega = 1e-300 rad/s, where omega^2 underflows to 0: the batched
    modal solve raised numpy's LinAlgError (found by the fuzz run of issue 21); now the
    other frequencies are solved and that one is named, as in the uncoupled case."""
    k = 1e4
    K = np.array([[k, -k, 0], [-k, 2 * k, -k], [0, -k, k]])
    C = np.array([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    fe = vp.FEModel(np.eye(3), K, damping=C, inputs=[0], n_modes=2, residual=False,
                    name="trio")
    assert fe.substructure(np.array([10.0])).matrix.shape == (1, 1, 1)
    with pytest.raises(vp.InputError, match=r"substructure 'trio': mobility matrix has "
                       r"non-finite values at 1 frequencies \(first at omega = 1e-300 "):
        fe.substructure(np.array([1e-300, 10.0]))
