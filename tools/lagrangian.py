"""Symbolic derivation of the conveyor's equations of motion from the paper (sympy).

Written straight from the printed formulas, independently of vibsync_ros/model/equations.py:

* eq 2.1  vibrator mass centres  xi_i = xi10 +- e sin(phi_i), zeta_i = +-zeta10 + e cos(phi_i), eta_i = eta10
* eq 2.4  their absolute velocities (first-order small-rotation kinematics)
* eq 2.7  body angular velocity  omega_xi = theta' + phi Psi', omega_eta = Psi' + phi theta',
          omega_zeta = phi' - theta Psi'
* eq 2.5  the Lagrangian (with 1/2 m_k: the scan dropped the 1/2; eq 2.14's m_k + 2 m_w confirms it),
          rotor spins omega_eta1 = phi1' + omega_eta, omega_eta2 = -phi2' + omega_eta
* eq 2.8  Lagrange's equations with the dissipation function N of eq 2.10
* eq 2.9  generalized forces Q_phi_i = M_el_i - M_load_i only: the rotor angles are measured
          relative to the trough, so the motor reaction on the trough is already in the kinematics;
          eq 2.9's Q_Psi on top would count it twice.

``equations()`` returns (M, f, T, V) with M(q) u' = f(q, u) the equations of motion.
Used by test/test_derivation.py; run this file to print the mass matrix.
"""
from __future__ import annotations

from functools import lru_cache

import sympy as sp

COORDINATES = "x y z psi theta phi phi1 phi2"
PARAMETERS = ("m_k m_w J_xi J_eta J_zeta J_w J_xy e xi10 zeta10 eta10 "
              "k_x k_y k_z k_psi k_theta k_phi b_x b_y b_z b_psi b_theta b_phi b_w M_1 M_2")


def symbols():
    """(t, q(t) functions, parameter symbols by name)."""
    t = sp.Symbol("t")
    q = [sp.Function(name)(t) for name in COORDINATES.split()]
    par = {name: sp.Symbol(name) for name in PARAMETERS.split()}
    return t, q, par


def lagrangian_terms():
    """T, V, N and the generalized forces Q, written from eqs 2.1-2.10."""
    t, q, s = symbols()
    x, y, z, psi, theta, phi, phi1, phi2 = q
    d = lambda f: sp.diff(f, t)  # noqa: E731  time derivative
    e, xi10, zeta10, eta10 = s["e"], s["xi10"], s["zeta10"], s["eta10"]

    def vibrator_velocity(phi_i, sign):
        # eq 2.4 (upper sign: vibrator 1, lower: vibrator 2); note the paper's "e phi1' sin(phi_1,2)"
        # is e phi_i' sin(phi_i), as the derivative of eq 2.3 shows.
        vx = -xi10 * d(psi) + eta10 * d(theta) - e * d(phi_i) * sp.sin(phi_i) - sign * e * d(psi) * sp.sin(phi_i) + d(x)
        vy = (sign * zeta10 * d(psi) + sign * e * d(phi_i) * sp.cos(phi_i) + e * d(psi) * sp.cos(phi_i)
              - eta10 * d(phi) + d(y))
        vz = -sign * zeta10 * d(theta) + xi10 * d(phi) - e * d(theta) * sp.cos(phi_i) + sign * e * d(phi) * sp.sin(phi_i) + d(z)
        return vx, vy, vz

    omega_xi = d(theta) + phi * d(psi)      # eq 2.7
    omega_eta = d(psi) + phi * d(theta)
    omega_zeta = d(phi) - theta * d(psi)
    T = sp.Rational(1, 2) * s["m_k"] * (d(x) ** 2 + d(y) ** 2 + d(z) ** 2)
    T += sp.Rational(1, 2) * (s["J_xi"] * omega_xi ** 2 + s["J_eta"] * omega_eta ** 2 + s["J_zeta"] * omega_zeta ** 2)
    for phi_i, sign, spin in ((phi1, 1, d(phi1) + omega_eta), (phi2, -1, -d(phi2) + omega_eta)):
        T += sp.Rational(1, 2) * s["m_w"] * sum(v ** 2 for v in vibrator_velocity(phi_i, sign))
        T += sp.Rational(1, 2) * (s["J_w"] * spin ** 2 + s["J_xy"] * omega_xi ** 2 + s["J_xy"] * omega_zeta ** 2)
    body = (x, y, z, psi, theta, phi)
    stiffness = [s[n] for n in ("k_x", "k_y", "k_z", "k_psi", "k_theta", "k_phi")]
    damping = [s[n] for n in ("b_x", "b_y", "b_z", "b_psi", "b_theta", "b_phi")]
    V = sp.Rational(1, 2) * sum(k * c ** 2 for k, c in zip(stiffness, body))
    N = sum(b * d(c) ** 2 for b, c in zip(damping, body)) + s["b_w"] * (d(phi1) ** 2 + d(phi2) ** 2)
    Q = [0, 0, 0, 0, 0, 0, s["M_1"], s["M_2"]]  # eq 2.9 without Q_Psi (see module docstring)
    return t, q, T, V, N, Q


@lru_cache(maxsize=1)
def equations():
    """(M, f, T, V): eq 2.8 as M(q) u' = f(q, u) in plain symbols q_i, u_i (u = q')."""
    t, q, T, V, N, Q = lagrangian_terms()
    L = T - V
    qs = sp.symbols("q0:8")
    us = sp.symbols("u0:8")
    accs = sp.symbols("a0:8")
    plain = {}
    for qi, q_sym, u_sym, a_sym in zip(q, qs, us, accs):
        plain[sp.diff(qi, t, 2)] = a_sym
        plain[sp.diff(qi, t)] = u_sym
    residuals = []
    for qi, Qi in zip(q, Q):
        lagrange = sp.diff(sp.diff(L, sp.diff(qi, t)), t) - sp.diff(L, qi) + sp.Rational(1, 2) * sp.diff(N, sp.diff(qi, t))
        residuals.append(sp.expand((lagrange - Qi).subs(plain)))
    # functions q_i(t) -> symbols after the derivatives are replaced
    residuals = [r.subs(dict(zip(q, qs))) for r in residuals]
    M = sp.Matrix([[sp.diff(r, a) for a in accs] for r in residuals])
    f = sp.Matrix([-r.subs({a: 0 for a in accs}) for r in residuals])
    derivatives = {sp.diff(qi, t): u for qi, u in zip(q, us)}
    return M, f, T.subs(derivatives).subs(dict(zip(q, qs))), V.subs(dict(zip(q, qs))), qs, us


if __name__ == "__main__":
    M, f, T, V, qs, us = equations()
    sp.pprint(sp.simplify(M))
