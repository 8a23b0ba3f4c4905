"""Rigid bodies in 3-D against an independent Newton-Euler solve."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import vibropower as vp

W = np.array([3.0, 50.0, 700.0])


def newton_euler(mass, J, points, dirs, rot, forces, omega):
    """Terminal velocities of a free rigid body from sum F = j w m v, sum M = j w J Omega."""
    F = np.zeros(3, complex)
    Mt = np.zeros(3, complex)
    for p, d, r, f in zip(points, dirs, rot, forces, strict=True):
        if r:
            Mt += f * d
        else:
            F += f * d
            Mt += np.cross(p, f * d)
    v = F / (1j * omega * mass)
    om = np.linalg.solve(J, Mt) / (1j * omega)
    return np.array([d @ om if r else d @ (v + np.cross(om, p))
                     for p, d, r in zip(points, dirs, rot, strict=True)])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(0, 5))
def test_matches_newton_euler_with_products_of_inertia(seed, n_in, n_out):
    rng = np.random.default_rng(seed)
    mass = rng.uniform(1, 100)
    # principal moments in [5, 10] satisfy the triangle inequality; a random rotation
    # gives the products of inertia
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    J = q @ np.diag(rng.uniform(5, 10, 3)) @ q.T
    J = 0.5 * (J + J.T)
    n = n_in + n_out
    points = rng.uniform(-2, 2, (n, 3))
    dirs, rot, terms = [], [], []
    for i in range(n):
        if rng.uniform() < 0.2:
            axis = "xyz"[rng.integers(3)]
            dirs.append(np.eye(3)["xyz".index(axis)])
            rot.append(True)
            terms.append(vp.Terminal(tuple(points[i]), "r" + axis))
        else:
            u = rng.normal(size=3)
            dirs.append(u / np.linalg.norm(u))
            rot.append(False)
            terms.append(vp.Terminal(tuple(points[i]), tuple(u)))
    body = vp.RigidBody(mass, J, inputs=terms[:n_in], outputs=terms[n_in:])
    Y = body.substructure(W).matrix
    f = rng.normal(size=n) + 1j * rng.normal(size=n)
    for i, w in enumerate(W):
        ref = newton_euler(mass, J, points, dirs, rot, f, w)
        np.testing.assert_allclose(Y[i] @ f, ref, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(Y, np.swapaxes(Y, 1, 2), rtol=1e-12, atol=1e-15)  # reciprocity


def test_planar_formula():
    """Vertical force/velocity with pitch inertia: Y_ij = (1/m + x_i x_j / J) / (j w)."""
    m, J = 2500.0, 414.6
    xs = [-1.0, 0.0, 1.0, 0.4]
    # Jxx, Jzz do not enter; 300 keeps the tensor physical (J_yy <= J_xx + J_zz, issue 10)
    body = vp.RigidBody(m, vp.inertia_tensor(300.0, J, 300.0),
                        inputs=[((0, 0, 0), "z")], outputs=[((x, 0, 0), "z") for x in xs[1:]])
    Y = body.substructure(W).matrix
    x = np.array([0.0, *xs[1:]])
    expected = (1 / m + np.outer(x, x) / J)[None] / (1j * W)[:, None, None]
    np.testing.assert_allclose(Y, expected, rtol=1e-12)


def test_three_direction_formula():
    """REFERENCES 2.5: Y_ij = (I/m - R_i J^-1 R_j) / (j w) for xyz terminals at r_i, r_j."""
    rng = np.random.default_rng(3)
    m = 12.0
    J = vp.inertia_tensor(4.0, 5.0, 6.0, 0.5, -0.3, 0.2)
    r = rng.uniform(-1, 1, (2, 3))
    terms = [vp.Terminal(tuple(p), a) for p in r for a in "xyz"]
    Y = vp.RigidBody(m, J, inputs=terms[:3], outputs=terms[3:]).substructure(W).matrix

    def skew(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    block = np.eye(3) / m - skew(r[0]) @ np.linalg.solve(J, skew(r[1]))
    np.testing.assert_allclose(Y[:, :3, 3:], block[None] / (1j * W)[:, None, None], rtol=1e-12)


def test_principal_moments_must_satisfy_the_triangle_inequality():
    """An impossible inertia tensor is refused by the body's name; a thin disc, at the
    limit, is allowed (reliability round 2, item 10)."""
    with pytest.raises(vp.InputError, match="'pump': principal moments .* triangle inequality"):
        vp.RigidBody(1.0, vp.inertia_tensor(1, 1, 5), inputs=[((0, 0, 0), "z")],
                     name="pump").substructure(np.array([1.0]))
    vp.RigidBody(1.0, vp.inertia_tensor(1, 1, 2), inputs=[((0, 0, 0), "z")]).substructure(
        np.array([1.0]))  # a thin disc: J_zz = J_xx + J_yy is allowed
