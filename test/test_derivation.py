"""The reference equations of motion (equations.py) against the symbolic derivation (tools/lagrangian.py).

tools/lagrangian.py writes the Lagrangian straight from eqs 2.1, 2.2, 2.5, 2.6, 2.8-2.10 (the exact
rotation, no small-angle shortcut) and lets sympy form Lagrange's equations; here the code's M(q),
right-hand side and energy must match it at random states, to rounding.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

sp = pytest.importorskip("sympy")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import lagrangian  # noqa: E402

from vibsync_ros.model import equations as eq  # noqa: E402
from vibsync_ros.model.parameters import load_preset  # noqa: E402


@pytest.fixture(scope="module")
def symbolic():
    M, f, T, V, qs, us = lagrangian.equations()
    _, _, par = lagrangian.symbols()
    names = sorted(par)
    args = [par[n] for n in names] + list(qs) + list(us)
    return (sp.lambdify(args, M, "numpy"), sp.lambdify(args, f, "numpy"),
            sp.lambdify(args, T + V, "numpy"), names)


def _parameters_with_offset_plane():
    """A preset with eta10 != 0 and distinct inertias so that every coupling term is exercised."""
    return load_preset("fig9_d").replace("conveyor", J_w=0.013, J_xy=0.007)


def _symbolic_values(parameters, torques):
    c = parameters.conveyor
    values = dict(m_k=c.m_k, m_w1=c.m_w, m_w2=c.m_w, J_xi=c.J_xi, J_eta=c.J_eta, J_zeta=c.J_zeta, J_w=c.J_w,
                  J_xy=c.J_xy, e=c.e, xi10=c.xi10, zeta10=c.zeta10, eta10=c.eta10, b_w1=parameters.motor.friction,
                  b_w2=parameters.motor.friction, M_1=torques[0], M_2=torques[1])
    for name, k, b in zip(("x", "y", "z", "psi", "theta", "phi"), c.stiffness(), c.damping()):
        values["k_" + name], values["b_" + name] = k, b
    return values


def _random_state(rng):
    """Body rotations of tenths of a radian: every nonlinear term of the exact rotation counts."""
    q = rng.normal(scale=0.02, size=8)
    q[3:6] = rng.uniform(-0.4, 0.4, 3)
    q[6:] = rng.uniform(-np.pi, np.pi, 2)
    u = rng.normal(scale=0.5, size=8)
    u[6:] = rng.uniform(50, 160, 2)
    return q, u


@pytest.mark.slow
def test_mass_matrix_rhs_and_energy_match_the_symbolic_lagrangian(symbolic):
    M_fn, f_fn, E_fn, names = symbolic
    parameters = _parameters_with_offset_plane()
    p = eq.pack(parameters)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, u = _random_state(rng)
        torques = rng.normal(size=2)
        values = _symbolic_values(parameters, torques)
        args = [values[n] for n in names] + list(q) + list(u)
        M_sym = np.array(M_fn(*args), dtype=float)
        f_sym = np.array(f_fn(*args), dtype=float).ravel()
        M = eq.mass_matrix(q, p)
        f = eq.passive_forces(q, u, p)
        f[eq.PHI1] += torques[0]
        f[eq.PHI2] += torques[1]
        np.testing.assert_allclose(M, M_sym, rtol=1e-12, atol=1e-12 * np.abs(M_sym).max())
        np.testing.assert_allclose(f, f_sym, rtol=1e-9, atol=1e-9 * np.abs(f_sym).max())
        assert eq.energy(q, u, p) == pytest.approx(float(E_fn(*args)), rel=1e-12)


@pytest.mark.slow
def test_offset_plane_couples_z_theta_phi_to_the_rotors(symbolic):
    """eta10 != 0 (Fig. 9 D, E): the rotor coordinates appear in the theta and phi rows of M."""
    parameters = _parameters_with_offset_plane()
    q = np.zeros(8)
    q[6:] = (0.3, 1.1)
    M = eq.mass_matrix(q, eq.pack(parameters))
    assert abs(M[eq.THETA, eq.PHI1]) > 1e-3 and abs(M[eq.PHI, eq.PHI2]) > 1e-3
    M0 = eq.mass_matrix(q, eq.pack(load_preset("table1_5a_7b_7d")))
    assert M0[eq.THETA, eq.PHI1] == 0.0 and M0[eq.PHI, eq.PHI2] == 0.0
