"""The raft against an independent solve written from raft.md alone.

One global dynamic-stiffness system in physical (machine heave and pitch) and modal
(raft, foundation) coordinates, with the eight isolators as springs between them: no
mobility matrices, no chain, no recursion.  Thanks to the project's reviewer.
"""

import numpy as np
import pytest

from vibropower.models.beam import beam_frequency_parameters, beam_mode_shapes
from vibropower.studies.raft import solve_raft

W = np.geomspace(1.0, 2000.0, 60)


def independent(omega1):
    m, J = 2500.0, 414.6
    Ku, Kl = 1.67e6 * (1 + 0.3j), 4.12e6 * (1 + 0.2j)
    x_up = np.array([0.5, 2.5, 3.2, 5.2])
    x_lo = np.array([0.3, 2.1, 3.9, 5.7])
    x_f = x_lo + 1.0
    Lr, mr, Lf, mf = 6.0, 1000.0, 8.0, 1250.0
    b = beam_frequency_parameters("free-free", 28)
    om_r = np.concatenate([[0.0, 0.0], omega1 * (b / b[0]) ** 2])

    def phi_raft(x):
        xi = x / Lr
        return np.column_stack([np.ones_like(xi), np.sqrt(12) * (xi - 0.5),
                                beam_mode_shapes("free-free", 28, xi)])

    bf = beam_frequency_parameters("clamped-clamped", 30)
    om_f = 120.0 * (bf / bf[0]) ** 2
    n = 4 + 30 + 30  # [z1, th1, z2, th2], raft q, foundation q
    Tm = np.zeros((4, n))  # mount points of the machines, at CG -1 m and +1 m
    Tm[0, [0, 1]] = [1, -1]
    Tm[1, [0, 1]] = [1, 1]
    Tm[2, [2, 3]] = [1, -1]
    Tm[3, [2, 3]] = [1, 1]
    Tu = np.zeros((4, n))
    Tu[:, 4:34] = phi_raft(x_up)
    Tl = np.zeros((4, n))
    Tl[:, 4:34] = phi_raft(x_lo)
    Tf = np.zeros((4, n))
    Tf[:, 34:] = beam_mode_shapes("clamped-clamped", 30, x_f / Lf)
    K = Ku * (Tm - Tu).T @ (Tm - Tu) + Kl * (Tl - Tf).T @ (Tl - Tf)
    K[4:34, 4:34] += np.diag(mr * om_r**2 * (1 + 0.05j))
    K[34:, 34:] += np.diag(mf * om_f**2 * (1 + 0.05j))
    M = np.diag([m, J, m, J] + [mr] * 30 + [mf] * 30)
    f = np.zeros(n, complex)
    f[0], f[2] = 1.0, 2.0
    P = []
    for om in W:
        x = np.linalg.solve(K - om**2 * M, f)
        v = 1j * om * x
        f_up, f_lo = Ku * ((Tm - Tu) @ x), Kl * ((Tl - Tf) @ x)
        P.append([0.5 * np.real(np.vdot(f, v)), 0.5 * np.real(np.vdot(f_up, Tu @ v)),
                  0.5 * np.real(np.vdot(f_lo, Tf @ v))])
    return np.array(P)


@pytest.mark.parametrize("omega1", [70.0, 169.0, 1200.0])
def test_raft_equals_independent_solve(omega1):
    ref = independent(omega1)
    P = solve_raft(omega=W, raft_omega1=omega1).interface_powers()[:, [0, 2, 4]]
    np.testing.assert_allclose(P, ref, rtol=1e-9)
