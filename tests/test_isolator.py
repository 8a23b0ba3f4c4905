"""Isolator sets: the paper's eq. (41), the massless series limit, dissipation."""

import numpy as np
import pytest

import vibropower as vp

W = vp.log_sweep(1.0, 5000.0, 57)


def eq41(omega, K, eta, M):
    """The paper's eq. (41) exactly as printed, for one isolator."""
    Ks = K * (1 + 1j * eta)
    w = omega
    den = (2 * Ks - M * w**2) ** 2 - (2 * Ks) ** 2
    m11 = 1j * w * (4 * Ks - M * w**2) * (2 * Ks - M * w**2) / (2 * Ks * den)
    m12 = 1j * w * (4 * Ks - M * w**2) / den
    return m11, m12


def test_mobility_matches_eq41():
    K, eta, M = np.array([1e5, 2e5, 3e5]), np.array([0.1, 0.2, 0.3]), np.array([0.5, 1.0, 2.0])
    s = vp.IsolatorSet(K, eta, M).substructure(W)
    assert s.form == "mobility" and s.n_in == s.n_out == 3
    for i in range(3):
        m11, m12 = eq41(W, K[i], eta[i], M[i])
        np.testing.assert_allclose(s.matrix[:, i, i], m11, rtol=1e-9)
        np.testing.assert_allclose(s.matrix[:, i, 3 + i], m12, rtol=1e-9)
        np.testing.assert_allclose(s.matrix[:, 3 + i, i], m12, rtol=1e-9)
        np.testing.assert_allclose(s.matrix[:, 3 + i, 3 + i], m11, rtol=1e-9)
    off = s.matrix.copy()
    for i in range(3):
        off[:, i, i] = off[:, i, 3 + i] = off[:, 3 + i, i] = off[:, 3 + i, 3 + i] = 0
    assert np.all(off == 0)


def test_massless_is_series():
    s = vp.IsolatorSet(2e5, 0.2, 0.0, count=4).substructure(W)
    assert s.form == "series" and s.n_in == 4
    np.testing.assert_allclose(s.compliance()[:, 2, 2], 1j * W / (2e5 * (1 + 0.2j)))
    with pytest.raises(vp.NotApplicableError, match="series"):
        s.mobility()


@pytest.mark.parametrize("method", ["emm", "eim", "direct"])
def test_mass_to_zero_limit_equals_series(method):
    """A chain with isolator mass M -> 0 converges to the series element, error ~ M."""

    def solve(M):
        iso = vp.IsolatorSet(1e5, 0.2, M, count=2)
        subs = [
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, terminals=4), 2, "upper"),
            iso.substructure(W),
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, 2.0), 2, "lower"),
        ]
        return vp.Chain(subs).solve(force_in=[1.0, 0.5], velocity_out=0, method="direct")

    ref = vp.Chain(
        [
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, terminals=4), 2, "upper"),
            vp.IsolatorSet(1e5, 0.2, 0.0, count=2).substructure(W),
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, 2.0), 2, "lower"),
        ]
    ).solve(force_in=[1.0, 0.5], velocity_out=0, method=method)
    errs = []
    for M in (1e-3, 1e-5):
        r = solve(M)
        errs.append(np.max(np.abs(r.power(3) - ref.power(3)) / np.abs(ref.power(3))))
    # the mid-mass effect is ~ (w / Omega_mid)^2 = w^2 M / (4 K): 1e-3 at 5000 rad/s for
    # M = 1e-5; a smaller M only trades it for round-off in 1/(j w M) - 1/(j w M)
    assert errs[1] < 3e-3
    assert errs[1] < errs[0] / 30  # shrinks like M


def _two_dof_impedance(omega, scale=1.0, terminals=2):
    """Passive impedance of a small lumped structure, ``terminals`` x ``terminals``."""
    rng = np.random.default_rng(terminals)
    a = rng.normal(size=(terminals, terminals))
    spd = a @ a.T / terminals + 0.5 * np.eye(terminals)
    w = omega[:, None, None]
    return scale * (1j * w * 2.0 * spd + 5.0 * spd + 3e4 * spd / (1j * w))


def test_isolator_dissipation_matches_closed_form():
    K, eta = np.array([1e5, 3e5]), np.array([0.2, 0.4])
    chain = vp.Chain(
        [
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, terminals=4), 2, "machine"),
            vp.IsolatorSet(K, eta),
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, 3.0), 2, "foundation"),
        ],
        omega=W,
    )
    res = chain.solve(force_in=[1.0, -0.7], velocity_out=0)
    F = res.force(2)
    expected = np.sum(0.5 * np.abs(F) ** 2 * W[:, None] * eta / (K * (1 + eta**2)), axis=1)
    np.testing.assert_allclose(res.dissipated(2), expected, rtol=1e-9)


def test_mixed_set_uses_impedance_and_direct():
    iso = vp.IsolatorSet([1e5, 1e5], 0.1, [0.0, 1.0])
    s = iso.substructure(W)
    assert s.form == "impedance"
    chain = vp.Chain(
        [
            vp.Substructure.from_impedance(W, _two_dof_impedance(W, terminals=4), 2, "a"),
            s,
            vp.Substructure.from_impedance(W, _two_dof_impedance(W), 2, "b"),
        ]
    )
    res = chain.solve(force_in=[1.0, 1.0], velocity_out=0)
    # the massless isolator (first DOF) transmits its force unchanged
    np.testing.assert_allclose(res.force(3)[:, 0], res.force(2)[:, 0], rtol=1e-9)
    assert np.all(res.dissipated(2) >= -1e-12 * res.power(1))


def test_a_shared_mass_of_a_counted_set_is_one_parameter():
    """``mass = 1.2, count = 4``: one mass for all four isolators, its derivative exact."""
    import dataclasses

    s = vp.IsolatorSet(stiffness=8e5, loss_factor=0.15, mass=1.2, count=4)
    assert s.parameter_names() == ("stiffness", "loss_factor", "mass")
    w = vp.log_sweep(10.0, 2000.0, 7)
    h = 1e-6
    fd = (dataclasses.replace(s, mass=1.2 + h).substructure(w).matrix
          - dataclasses.replace(s, mass=1.2 - h).substructure(w).matrix) / (2 * h)
    d = s.derivatives(w, ["mass"])["mass"]
    assert np.abs(d - fd).max() < 1e-7 * np.abs(fd).max()


@pytest.mark.parametrize("field, value", [("stiffness", [8e5]), ("mass", [1.2]),
                                          ("loss_factor", [0.15])])
def test_a_field_of_one_value_in_a_counted_set_is_shared_by_every_isolator(field, value):
    """``stiffness = [k], count = 4`` broadcasts one value to the four isolators: its one
    element ``stiffness[0]`` moves all four, and its derivative is the whole set's (it
    was isolator 0's alone, 100 % off; ``mass = [m]`` failed in ``parameter_names``)."""
    import dataclasses

    base = {"stiffness": 8e5, "loss_factor": 0.15, "mass": 1.2, field: value}
    s = vp.IsolatorSet(count=4, **base)
    name = f"{field}[0]"
    assert name in s.parameter_names()
    w = vp.log_sweep(10.0, 2000.0, 7)
    h = 1e-6 * value[0]
    fd = (dataclasses.replace(s, **{field: [value[0] + h]}).substructure(w).matrix
          - dataclasses.replace(s, **{field: [value[0] - h]}).substructure(w).matrix) / (2 * h)
    d = s.derivatives(w, [name])[name]
    assert np.abs(d - fd).max() < 1e-6 * np.abs(fd).max()
