"""Every model's analytic ``derivatives(omega)`` against a difference of its matrix.

The reference is a difference of ``substructure(omega).matrix`` itself (the stored form),
extrapolated to a zero step (Ridders' tableau of central differences, :func:`extrapolated`);
the analytic derivative must match it to 1e-7 of its largest entry.  It does so for every
model here to 7e-11 or better (1e-12 for most; the largest, 6e-11, is a one-sided
difference at a rigid-body mode's frequency of 0).  A plain central difference at a
relative step of 1e-6, the earlier reference, is good to 1e-7 at best (measured: 1.4e-7
for the rigid body, a one-sided one at a product of inertia of 0; 2-5e-8 for the beams
and the modal model, whose lightly damped resonances curve on the scale of the loss
factor), which is why the check once stopped at 1e-6.  A wrong factor, sign or missing
term fails by orders of magnitude either way.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import vibropower as vp
from vibropower.models._derivatives import get_parameter
from vibropower.models.parameters import with_parameter

W = vp.log_sweep(5.0, 2000.0, 50)


def extrapolated(model, name, omega=W, rel=0.02, shrink=2.0, levels=10):
    """``dM/dp`` by Ridders' extrapolation of differences of the model's matrix.

    Differences at steps ``h, h / shrink, ...`` (``h = rel |p|``, or ``rel`` itself at
    ``p = 0``) are extrapolated to ``h -> 0`` column by column of the Neville tableau
    and the entry whose change from its neighbours is smallest is returned.  They are
    central (an error even in ``h``), but one-sided (every power of ``h``) at a parameter
    of 0 that the model refuses below 0 (a mass, a damping, a rigid-body mode's
    frequency).  The start step is large so that the tableau has room to go down in step
    until truncation and round-off balance, for each parameter at its own scale (a
    resonance's curvature in a loss factor, its position in a beam's length).
    """
    v = get_parameter(model, name)
    h = rel * abs(v) if v else rel

    def at(x):
        return with_parameter(model, name, x).substructure(omega).matrix

    f0 = None
    if v == 0:
        try:
            at(-h)
        except vp.InputError:
            f0 = at(v)
    power = 1 if f0 is not None else 2  # the error's powers of h: all, or even ones

    def diff(h):
        return (at(v + h) - f0) / h if f0 is not None else (at(v + h) - at(v - h)) / (2 * h)

    prev = [diff(h)]
    best, err = prev[0], np.inf
    for _ in range(1, levels):
        h /= shrink
        row = [diff(h)]
        for j in range(1, len(prev) + 1):
            f = shrink ** (power * j)
            row.append((f * row[j - 1] - prev[j - 1]) / (f - 1))
            e = max(np.max(np.abs(row[j] - row[j - 1])), np.max(np.abs(row[j] - prev[j - 1])))
            if e <= err:
                best, err = row[j], e
        prev = row
    return best


MODELS = {
    "mass": vp.Mass(2.0, ports=2),
    "spring": vp.Spring(1e4, 0.1, damping=3.0, ports=2),
    "grounded spring": vp.Spring(1e4, 0.1, damping=3.0, ports=1),
    "damper": vp.Damper(5.0),
    "isolators, massless": vp.IsolatorSet(1e5, 0.1, count=3),
    "isolators, with masses": vp.IsolatorSet([1e5, 2e5], [0.1, 0.2], [1.0, 2.0]),
    "isolators, mixed": vp.IsolatorSet([1e5, 2e5], 0.1, [0.0, 2.0]),
    "rigid body": vp.RigidBody(
        10.0, vp.inertia_tensor(1.0, 1.5, 2.0, jxy=0.1),
        inputs=[((0.1, 0.2, 0.0), "z")],
        outputs=[((-0.5, 0.0, 0.1), "z"), ((0.5, 0.1, 0.0), (0, 1, 1)), ((0, 0, 0), "rx")]),
    "beam, free-free": vp.Beam("free-free", 2.0, inputs=[0.5], outputs=[1.5, (1.0, "slope")],
                               n_modes=10, mass=5.0, omega1=50.0, loss_factor=0.01,
                               damping_ratio=0.01),
    "beam, section": vp.Beam("clamped-clamped", 2.0, inputs=[0.5], outputs=[(1.5, "slope")],
                             n_modes=8, youngs_modulus=2e11, density=7800.0, area=1e-3,
                             second_moment=1e-7, loss_factor=0.02),
    "beam, pinned": vp.Beam("pinned-pinned", 2.0, inputs=[0.5], outputs=[(1.5, "slope")],
                            n_modes=8, mass=3.0, omega1=40.0, loss_factor=0.02),
    "beam, cantilever": vp.Beam("clamped-free", 2.0, inputs=[0.5], outputs=[(1.5, "slope")],
                                n_modes=8, mass=3.0, omega1=40.0, loss_factor=0.02),
    "modal": vp.ModalSubstructure([[1.0, 0.8], [1.0, -1.2]], [0.0, 120.0], [40.0, 20.0],
                                  n_in=1, damping_ratios=0.02, loss_factor=[0.01, 0.02]),
    "plate": vp.Plate(1.2, 0.9, 0.005, 2e11, 7800.0, 0.3, 0.02, inputs=[(0.3, 0.4)],
                      outputs=[(0.8, 0.5)], n_modes=40),
    "group, impedance": vp.Group([vp.Mass(2.0, ports=1, name="a"),
                                  vp.IsolatorSet([1e5, 2e5], 0.1, [0.0, 2.0], name="b")]),
    "group, series": vp.Group([vp.Spring(1e4, 0.1, name="a"),
                               vp.IsolatorSet(1e5, 0.1, count=2, name="b")]),
}


def worst_error(model, omega=W) -> float:
    """Largest error of any derivative, relative to the larger of its own largest entry
    and 1e-6 of the matrix per unit of the parameter (a derivative that is exactly 0,
    a force's position along its own line, is then compared with that floor)."""
    d = model.derivatives(omega)
    assert set(d) == set(model.parameter_names())
    scale = np.max(np.abs(model.substructure(omega).matrix))
    worst = 0.0
    for name, dm in d.items():
        fd = extrapolated(model, name, omega=omega)
        assert dm.shape == fd.shape == model.substructure(omega).matrix.shape
        floor = 1e-6 * scale / max(abs(get_parameter(model, name)), 1e-3)
        worst = max(worst, float(np.max(np.abs(dm - fd)) / max(np.max(np.abs(fd)), floor)))
    return worst


@pytest.mark.parametrize("key", sorted(MODELS))
def test_analytic_derivatives_match_central_differences_of_the_matrix(key):
    assert worst_error(MODELS[key]) < 1e-7


def test_a_plate_with_its_modes_picked_from_the_sweep_holds_them():
    plate = vp.Plate(1.0, 0.7, 0.004, 7e10, 2700.0, 0.33, 0.01, inputs=[(0.3, 0.2)],
                     outputs=[(0.6, 0.5)], n_modes=None)
    assert worst_error(plate, vp.log_sweep(10.0, 800.0, 30)) < 1e-7


def test_an_fe_model_differentiates_its_loss_factor_and_says_so_only_where_cheap():
    from vibropower.models.fe import euler_bernoulli_beam

    M, K, labels = euler_bernoulli_beam(40, 6.0, 2e11, 1e-6, 7800.0, 1e-3)
    kw = dict(dofs=labels, inputs=["w@0"], outputs=["w@3", "slope@6"], n_modes=12)
    for res in (True, "static", False):
        fe = vp.FEModel(M, K, loss_factor=0.02, residual=res, **kw)
        assert fe.parameter_names() == ("loss_factor",)
        assert worst_error(fe, vp.log_sweep(5.0, 300.0, 40)) < 1e-7
    assert vp.FEModel(M, K, loss_factor=0.02, method="exact", **kw).parameter_names() == ()


def test_only_the_asked_parameters_are_returned_and_an_unknown_one_says_did_you_mean():
    s = vp.Spring(1e4, 0.1)
    assert set(s.derivatives(W, ["stiffness"])) == {"stiffness"}
    with pytest.raises(vp.ParameterError, match=r"no parameter 'stifness'.*did you mean "
                                                r"'stiffness'\?"):
        s.derivatives(W, "stifness")
    assert issubclass(vp.ParameterError, vp.InputError)


def test_a_massless_isolator_offers_no_mass_derivative():
    names = vp.IsolatorSet([1e5, 2e5], 0.1, [0.0, 2.0]).parameter_names()
    assert "mass[1]" in names and "mass[0]" not in names
    assert "mass" not in vp.IsolatorSet(1e5, count=2).parameter_names()


@given(k=st.floats(1e2, 1e8), eta=st.floats(0.01, 2.0),
       r=st.one_of(st.just(0.0), st.floats(0.01, 2.0)))
def test_a_spring_derivatives_hold_over_its_parameter_range(k, eta, r):
    # the damping scaled to the stiffness (j w c ~ r K at 100 rad/s): a parameter that
    # moves C by 1e-12 of itself has a difference made of round-off alone
    spring = vp.Spring(k, eta, damping=r * k / 100.0, ports=2)
    assert worst_error(spring, W[::5]) < 1e-7


# -- design.gradient takes them ------------------------------------------------------------
RAFT_X = {
    "upper_stiffness": 1.67e6, "upper_loss_factor": 0.3, "lower_loss_factor": 0.2,
    "raft_omega1": 70.0, "raft_mass": 1000.0, "raft_length": 6.0,
    "lower_stiffness[1]": 4.12e6, "lower_positions[0]": 0.3, "lower_positions[2]": 3.9,
    "mount_offset": 1.0, "machine_masses[0]": 2500.0, "machine_pitch_inertia[1]": 414.6,
    "machine_cg[0]": 1.5, "raft_offset": 1.0, "foundation_omega1": 120.0,
}


class Counted:
    """A build that counts its calls; ``hooks`` False hides the analytic ones."""

    def __init__(self, build, hooks=True):
        self.build, self.calls = build, 0
        self.matrix_derivatives = build.matrix_derivatives
        if hooks:
            self.model_parameters = build.model_parameters

    def __call__(self, x):
        self.calls += 1
        return self.build(x)


def test_the_raft_gradient_from_the_models_derivatives_equals_the_models_differenced():
    build = vp.design.RaftBuild(omega=vp.log_sweep(10.0, 800.0, 300))
    obj = vp.design.MeanPower("foundation", band=(20.0, 500.0), db=True)
    fast, slow = Counted(build), Counted(build, hooks=False)
    v1, g1 = vp.design.gradient(fast, RAFT_X, obj, **build.solve_kw)
    v2, g2 = vp.design.gradient(slow, RAFT_X, obj, **build.solve_kw)
    assert v1 == v2
    for k in RAFT_X:  # the difference of the models is good to ~1e-8 here
        assert abs(g1[k] - g2[k]) <= 1e-6 * abs(g2[k]), k
    assert fast.calls == 1  # every parameter analytic: the models are not rebuilt
    assert slow.calls == 1 + 2 * (len(RAFT_X) - 4)  # 4 of them have the isolator hook


def test_an_assembly_build_with_model_parameters_uses_the_models_derivatives():
    w = vp.log_sweep(5.0, 500.0, 80)

    def make(x):
        a = vp.Assembly(omega=w)
        a.add(vp.Mass(x["m"], name="m"))
        a.add(vp.Spring(x["k"], 0.1, ports=1, name="s"))
        a.join("m.in1", "s.in1")
        a.force("m.in1", 1.0)
        return a

    class Build:
        calls = 0

        def __call__(self, x):
            self.calls += 1
            return make(x)

        def model_parameters(self, x):
            return {"m": [(0, "mass", 1.0)], "k": [(1, "stiffness", 1.0)]}

    x = {"m": 2.0, "k": 1e4}
    obj = vp.design.MeanPower("s", band=(20.0, 200.0))
    b = Build()
    _, g = vp.design.gradient(b, x, obj)
    _, g_fd = vp.design.gradient(make, x, obj)
    assert b.calls == 1
    for k in x:
        assert abs(g[k] - g_fd[k]) <= 1e-6 * abs(g_fd[k])


def test_the_two_rafts_gradient_from_the_models_derivatives_equals_the_models_differenced():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "two_rafts.py"
    spec = importlib.util.spec_from_file_location("two_rafts_example", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    w = vp.log_sweep(5.0, 3000.0, 150)
    obj = vp.design.MeanPower("hull", band=(20.0, 500.0), db=True)
    x = dict(mod.PARAMETERS)
    _, fast = vp.design.gradient(mod.Build(w), x, obj)
    _, slow = vp.design.gradient(lambda xs: mod.build(w, **xs), x, obj)
    assert set(mod.model_parameters(x)) == set(x)
    for k in x:
        assert abs(fast[k] - slow[k]) <= 1e-6 * abs(slow[k]), k


def test_a_group_holding_measured_data_is_differentiated_on_the_whole_grid():
    # the band's frequencies alone would not match the data part's grid
    w = vp.log_sweep(5.0, 500.0, 60)
    data = vp.Substructure.from_mobility(w, np.ones((w.size, 1, 1)) * 1e-4 * (1 + 1j), 1,
                                         name="data")

    def make(x):
        g = vp.Group([data, vp.Mass(x["m"], name="m")], name="g")
        a = vp.Assembly(omega=w)
        a.add(g)
        a.add(vp.Spring(1e4, 0.1, ports=1, name="s"))
        a.join("g.m/in1", "s.in1")
        a.force("g.m/in1", 1.0)
        a.force("g.data/in1", 1.0)
        return a

    class Build:
        def __call__(self, x):
            return make(x)

        def model_parameters(self, x):
            return {"m": [(0, "parts[1].mass", 1.0)]}

    obj = vp.design.MeanPower("s", band=(20.0, 200.0))
    _, g = vp.design.gradient(Build(), {"m": 2.0}, obj)
    _, g_fd = vp.design.gradient(make, {"m": 2.0}, obj)
    assert abs(g["m"] - g_fd["m"]) <= 1e-6 * abs(g_fd["m"])
