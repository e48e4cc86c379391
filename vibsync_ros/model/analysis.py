"""The paper's analysis of the plane model (eqs 2.14-4.5), vectorized over the rotor speed.

Every function takes a ``Parameters`` object and the common rotor speed omega [rad/s] as a
float or a numpy array of any shape (pure broadcasting, no loops over speeds). The plane
model is eq 2.14: the synchronization plane passes through the centre of mass (eta10 = 0),
so only x_C, y_C, Psi move. Fig. 9 cases D and E (eta10 != 0) excite z, theta, phi too: the
``general_*`` functions repeat eqs 2.15 and 4.2 on the linearized full model (the mass
matrix of equations.py), which covers them; for eta10 = 0 they are the plane functions
with J_eta* + 2 J_w (the rotors' spin inertia, absent from eq 2.14; ~1 % for J_w = 0.02 kg m^2).

Phase convention (``steady_state_amplitudes``): phi1 = omega t, phi2 = omega t + alpha,
and each body coordinate is q(t) = Re[A exp(i phi1)]. The printed eq 2.15 uses
q(t) = Im[A_paper exp(i phi1)], i.e. A_paper = i A (same moduli).

What the scan garbled and how it was corrected (derivations and checks: docs/analysis.md):
  * eq 2.16 (empty): m_k* = m_k + 2 m_w, J_eta* = J_eta + 2 m_w (L^2 + e^2) (NOTES.md),
    confirmed: with them the printed eq 2.15 equals the linear solve of eq 2.14.
  * eq 3.3: the first term must be divided by Delta^2, not Delta (it fails the dimension
    check otherwise), and its numerator lacks the x-Psi inertia coupling; both together
    reduce to the compact corrected form of ``synchronization_function``.
  * eq 3.1/3.4: the desired state alpha = pi is stable where the corrected G > 0, which is
    where the averaged Lagrangian <T - V> is *largest* at alpha = pi (the printed 3.1
    drops the minus sign of Blekhman's potential D = -<L>). Decided by the full-model
    simulation (test/test_analysis.py); the Fig. 5 legend ("-1 desirable") is wrong.
  * eq 4.3: the denominator carries m_k*, not m_k (re-derived from eq 4.2 in the limit of
    vanishing stiffness); gives 0.550 N m for Fig. 9 case A (paper: 0.54 N m).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from . import equations as eq
from .parameters import ConveyorParameters, Parameters

X_C, Y_C, PSI = range(3)  # plane coordinates of eq 2.14

C_FACTORS = {"conveyor": (0.5, 1.0), "feeder": (1.0, 2.4), "sifter": (1.5, 4.0)}
"""Table 2: recommended ranges of c = M_sync,max / M_n (eq 4.4), from the weakest requirement up."""


# --- eq 2.14 / 2.15: steady state ------------------------------------------------------------

def plane_matrices(parameters: Parameters) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mass, stiffness and damping matrices (3 x 3) of eq 2.14 plus eq 2.10, in (x_C, y_C, Psi)."""
    c = parameters.conveyor
    coupling = -2.0 * c.m_w * c.xi10
    mass = np.array([[c.m_k_star, 0.0, coupling],
                     [0.0, c.m_k_star, 0.0],
                     [coupling, 0.0, c.J_eta_star]])
    stiffness = np.diag([c.k_x, c.k_y, c.k_psi])
    b = c.damping()
    damping = np.diag([b[0], b[1], b[3]])
    return mass, stiffness, damping


def excitation(parameters: Parameters, omega, alpha) -> np.ndarray:
    """Complex force amplitudes (F_x, F_y, M_Psi) of the right-hand side of eq 2.14 [N, N, N m].

    Shape: broadcast(omega, alpha) + (3,). Real force = Re[F exp(i phi1)].
    """
    c = parameters.conveyor
    omega, alpha = np.broadcast_arrays(np.asarray(omega, float), np.asarray(alpha, float))
    amplitude = c.m_w * c.e * omega ** 2
    z = np.exp(1j * alpha)
    return np.stack([amplitude * (1.0 + z),                              # cos phi1 + cos phi2
                     amplitude * 1j * (z - 1.0),                         # sin phi1 - sin phi2
                     -amplitude * (c.xi10 + 1j * c.zeta10) * (1.0 + z)], axis=-1)


def dynamic_stiffness(parameters: Parameters, omega, damping: bool = False) -> np.ndarray:
    """K - omega^2 M (+ i omega B with ``damping``) of eq 2.14, shape omega.shape + (3, 3)."""
    mass, stiffness, damper = plane_matrices(parameters)
    w = np.asarray(omega, float)[..., None, None]
    z = stiffness - w ** 2 * mass
    return z + 1j * w * damper if damping else z.astype(complex)


def steady_state_amplitudes(parameters: Parameters, omega, alpha=math.pi, damping: bool = False) -> np.ndarray:
    """Complex amplitudes (A_x [m], A_y [m], A_Psi [rad]) of the steady motion, eq 2.15.

    Solves eq 2.14 (with the b's of ConveyorParameters.damping() when ``damping``) directly.
    Convention: q(t) = Re[A exp(i phi1)], phi1 = omega t, phi2 = omega t + alpha.
    """
    force = excitation(parameters, omega, alpha)
    z = dynamic_stiffness(parameters, np.broadcast_to(omega, force.shape[:-1]), damping)
    return np.linalg.solve(z, force[..., None])[..., 0]


def printed_amplitudes(parameters: Parameters, omega, alpha=math.pi) -> np.ndarray:
    """Eq 2.15 exactly as printed (no damping; convention q(t) = Im[A exp(i phi1)]).

    Equal to 1j * steady_state_amplitudes(...) (test/test_analysis.py): the printed 2.15
    is intact once eq 2.16 is read as in NOTES.md.
    """
    c = parameters.conveyor
    w = np.asarray(omega, float)
    m, j, mw, L, b = c.m_k_star, c.J_eta_star, c.m_w, c.L, c.beta
    delta = _delta(parameters, w)
    scale = mw * c.e * w ** 2
    sum_phase, diff_phase = np.exp(1j * np.asarray(alpha)) + 1.0, np.exp(1j * np.asarray(alpha)) - 1.0
    a_x = scale * (mw * L ** 2 * w ** 2 * math.sin(2 * b)
                   - 1j * (2 * mw * L ** 2 * w ** 2 * math.cos(b) ** 2 - j * w ** 2 + c.k_psi)) / delta * sum_phase
    a_y = scale / (m * w ** 2 - c.k_y) * diff_phase
    a_psi = scale * L * ((m * w ** 2 - c.k_x) * math.sin(b)
                         + 1j * (2 * mw * w ** 2 + c.k_x - m * w ** 2) * math.cos(b)) / delta * sum_phase
    return np.stack(np.broadcast_arrays(a_x, a_y, a_psi), axis=-1)


def _delta(parameters: Parameters, w: np.ndarray) -> np.ndarray:
    """Delta of eqs 2.15 and 3.3 (= -det of the x-Psi block of K - omega^2 M) [N^2]."""
    c = parameters.conveyor
    return ((c.m_k_star * w ** 2 - c.k_x) * (c.k_psi - c.J_eta_star * w ** 2)
            + (2.0 * c.m_w * c.L * math.cos(c.beta)) ** 2 * w ** 4)


def natural_frequencies(parameters: Parameters) -> np.ndarray:
    """Undamped natural frequencies of the plane model (x-Psi pair and y), ascending [rad/s]."""
    mass, stiffness, _ = plane_matrices(parameters)
    eigenvalues = np.linalg.eigvals(np.linalg.solve(mass, stiffness))
    return np.sort(np.sqrt(np.abs(eigenvalues.real)))


# --- eqs 3.1-3.4: which state is stable ----------------------------------------------------

def mean_lagrangian(parameters: Parameters, omega, alpha) -> np.ndarray:
    """alpha-dependent part of the time average <T - V> of the plane model's steady motion [J].

    From eq 2.14 with the rotors' relative motion prescribed: L = 1/2 q'M q' - 1/2 qKq + q'.beta(t)
    + const with -beta' = F(t); on the steady solution <L> = 1/2 <q.F> = 1/4 Re(A^H F).
    """
    force = excitation(parameters, omega, alpha)
    amplitudes = steady_state_amplitudes(parameters, omega, alpha)
    return 0.25 * np.real(np.sum(np.conj(amplitudes) * force, axis=-1))


def synchronization_function(parameters: Parameters, omega) -> np.ndarray:
    """G of eq 3.3, corrected [J]; the desired state alpha = pi is stable where G > 0.

    Corrected form (docs/analysis.md), with Delta of eq 3.3 and the reconstructed eq 2.16:

        G = m_w^2 e^2 omega^4 [ N / Delta + 1 / (k_y - m_k* omega^2) ],
        N = k_Psi - J_eta* omega^2 + 4 m_w L^2 cos^2(beta) omega^2 + L^2 (k_x - m_k* omega^2).

    It is -2 x the cos(alpha) coefficient of ``mean_lagrangian``. The printed 3.3 has the
    same second term, but its first term is {...}/Delta where {...}/Delta^2 is meant (the
    printed one is not an energy) and {...} misses the x-Psi coupling term
    -4 m_w L cos(beta) omega^2 Re(n_x conj(n_Psi)); with both fixed it equals N/Delta.
    """
    c = parameters.conveyor
    w2 = np.asarray(omega, float) ** 2
    n = c.k_psi - c.J_eta_star * w2 + 4.0 * c.m_w * c.xi10 ** 2 * w2 + c.L ** 2 * (c.k_x - c.m_k_star * w2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (c.m_w * c.e) ** 2 * w2 ** 2 * (n / _delta(parameters, np.sqrt(w2)) + 1.0 / (c.k_y - c.m_k_star * w2))


def printed_synchronization_function(parameters: Parameters, omega) -> np.ndarray:
    """Eq 3.3 exactly as printed (kept to document the scan's error; do not use for predictions) [mixed units]."""
    c = parameters.conveyor
    w = np.asarray(omega, float)
    m, j, mw, L, b = c.m_k_star, c.J_eta_star, c.m_w, c.L, c.beta
    brace = (((-2 * L ** 2 * math.cos(b) ** 2 * mw * w ** 2 + j * w ** 2 - c.k_psi) ** 2
              + L ** 4 * math.sin(2 * b) ** 2 * mw ** 2 * w ** 4) * (m * w ** 2 - c.k_x)
             + L ** 2 * (math.cos(b) ** 2 * (2 * mw * w ** 2 - m * w ** 2 + c.k_x) ** 2
                         + math.sin(b) ** 2 * (m * w ** 2 - c.k_x) ** 2) * (j * w ** 2 - c.k_psi))
    scale = mw ** 2 * c.e ** 2 * w ** 4
    return scale * brace / _delta(parameters, w) + scale / (c.k_y - m * w ** 2)


def desired_is_stable(parameters: Parameters, omega) -> np.ndarray:
    """True where the desired state alpha = pi is the stable one (corrected G > 0; eq 3.4).

    sgn G only changes at the speeds of ``transition_speeds``; between them it is known,
    so a sign map over 10^6 speeds is a handful of comparisons (no evaluation of G).
    """
    speeds, stable_at_rest = _sign_changes(parameters.conveyor)
    w = np.abs(np.asarray(omega, float))
    stable = np.full(w.shape, stable_at_rest)
    crossed = np.empty(w.shape, bool)
    for speed in speeds:
        stable ^= np.greater(w, speed, out=crossed)
    return stable


@functools.lru_cache(maxsize=64)
def _sign_changes(conveyor: ConveyorParameters) -> tuple[tuple[float, ...], bool]:
    """Speeds where sgn G changes (ascending) and whether G > 0 below the first of them.

    G = m_w^2 e^2 omega^4 P / Q with polynomials in w2 = omega^2 (corrected eq 3.3):
    P = N a + Delta, Q = Delta a, a = k_y - m_k* w2. Zeros of P are zeros of G, zeros of Q
    the plane model's resonances (poles of G); only roots of odd multiplicity change the sign.
    """
    c, poly = conveyor, np.polynomial.polynomial
    m, j = c.m_k_star, c.J_eta_star
    delta = np.array([-c.k_x * c.k_psi, m * c.k_psi + c.k_x * j, (2.0 * c.m_w * c.xi10) ** 2 - m * j])
    n = np.array([c.k_psi + c.L ** 2 * c.k_x, 4.0 * c.m_w * c.xi10 ** 2 - j - c.L ** 2 * m])
    a = np.array([c.k_y, -m])
    product = poly.polymul(poly.polyadd(poly.polymul(n, a), delta), poly.polymul(delta, a))
    roots = poly.polyroots(np.trim_zeros(product, "b"))
    real = np.sort(roots[(np.abs(roots.imag) <= 1e-9 * np.abs(roots)) & (roots.real > 0)].real)
    changes = tuple(float(np.sqrt(r)) for r in real
                    if poly.polyval(r * (1 - 1e-7), product) * poly.polyval(r * (1 + 1e-7), product) < 0)
    below = (real[0] if real.size else 1.0) * 0.5
    return changes, bool(poly.polyval(below, product) > 0)


def predicted_state(parameters: Parameters, omega):
    """"desired" or "undesired" for a float omega; an array of those strings for an array."""
    stable = desired_is_stable(parameters, omega)
    states = np.where(stable, "desired", "undesired")
    return str(states) if states.ndim == 0 else states


def transition_speeds(parameters: Parameters, omega_max: float | None = None) -> np.ndarray:
    """Speeds in (0, omega_max] where the stable state changes: sign changes of G [rad/s].

    Both the zeros of G and the plane model's resonances (where G passes through infinity)
    change the sign. Exact roots of the polynomials behind G (``_sign_changes``); the test
    checks them against sign changes on a fine grid refined with brentq.
    ``omega_max`` defaults to the inverter's highest synchronous speed.
    """
    top = parameters.omega_max if omega_max is None else float(omega_max)
    speeds = np.array(_sign_changes(parameters.conveyor)[0])
    return speeds[speeds <= top]


# --- eqs 4.1-4.5: synchronizing moment ----------------------------------------------------

def sync_moment(parameters: Parameters, omega, alpha, damping: bool = False) -> np.ndarray:
    """M_sync of eq 4.2: the period average of M_vib2 - M_vib1 (eq 4.1) on the steady motion [N m].

    With the paper's sign of eq 4.1 (M_vib on the inertia side of each rotor equation) a
    synchronous equilibrium carries the differential load: M_sync(alpha) = dM (eq 4.5). In
    the plane model M_sync = M_sync,max sin(alpha - pi) exactly, with or without damping.
    """
    c = parameters.conveyor
    acc = -np.asarray(omega, float)[..., None] ** 2 * steady_state_amplitudes(parameters, omega, alpha, damping)
    a_x, a_y, a_psi = acc[..., X_C], acc[..., Y_C], acc[..., PSI]
    rotation = (c.zeta10 + 1j * c.xi10) * a_psi
    # <Re(Z e^{i w t}) cos(w t + p)> = Re(Z e^{-ip})/2, with sin: Re(i Z e^{-ip})/2
    torque1 = np.real(1j * a_x - a_y - rotation)                                   # -M_vib1 (x 2/(m_w e))
    torque2 = np.real(np.exp(-1j * np.asarray(alpha)) * (1j * a_x + a_y - rotation))  # -M_vib2
    return 0.5 * c.m_w * c.e * (torque1 - torque2)


def sync_moment_amplitude(parameters: Parameters, omega, damping: bool = False) -> np.ndarray:
    """Signed amplitude M_s of M_sync = M_s sin(delta), delta = alpha - pi (full form, eq 4.2) [N m].

    M_s > 0 where the desired state is stable (dM_sync/dalpha > 0 at alpha = pi), M_s < 0
    where the undesired one is; undamped, sgn M_s = sgn G (test/test_analysis.py).
    """
    return sync_moment(parameters, omega, 1.5 * math.pi, damping)


def sync_moment_max(parameters: Parameters, omega, damping: bool = False) -> np.ndarray:
    """M_sync,max(omega) = |M_s|: the largest |dM| the stable synchronous state carries (eq 4.2) [N m].

    Near the desired state (alpha = pi) where that one is stable, near alpha = 0 elsewhere
    (``desired_is_stable``). This is the full form, with the suspension through eq 2.15.
    """
    return np.abs(sync_moment_amplitude(parameters, omega, damping))


def sync_moment_max_simplified(parameters: Parameters, omega) -> np.ndarray:
    """Eq 4.3 without the suspension, corrected: M_sync,max [N m] (M_sync = this * sin(delta)).

        M = m_w^2 e^2 L^2 omega^2 (m_k*^2 + 4 m_w (m_w - m_k*) cos^2 beta)
            / (m_k* (J_eta* m_k* - 4 L^2 m_w^2 cos^2 beta))

    The printed 4.3 has m_k in front of the bracket of the denominator; the limit k -> 0 of
    eq 4.2 (sympy, docs/analysis.md) gives m_k*. Dimension: kg^2 m^4 s^-2 kg^2 / kg^3 m^2 = N m.
    """
    c = parameters.conveyor
    m, cos2 = c.m_k_star, math.cos(c.beta) ** 2
    coefficient = ((c.m_w * c.e * c.L) ** 2 * (m ** 2 + 4 * c.m_w * (c.m_w - m) * cos2)
                   / (m * (c.J_eta_star * m - 4 * c.L ** 2 * c.m_w ** 2 * cos2)))
    return coefficient * np.asarray(omega, float) ** 2


def printed_sync_moment_max_simplified(parameters: Parameters, omega) -> np.ndarray:
    """Eq 4.3 as printed (m_k in the denominator): kept to document the correction [N m]."""
    c = parameters.conveyor
    return sync_moment_max_simplified(parameters, omega) * c.m_k_star / c.m_k


def phase_lag(m_sync_max, delta_m_load):
    """Phase lag delta [rad] of the stable synchronous state under the differential load dM (eqs 4.3, 4.5).

    delta = asin(dM / M_sync,max), |delta| <= pi/2, measured from alpha = pi in the desired
    state (delta = alpha - pi) and from alpha = 0 in the undesired one; nan where
    |dM| > M_sync,max: no synchronous state exists, the vibrators slip.
    """
    m = np.abs(np.asarray(m_sync_max, float))
    ratio = np.divide(delta_m_load, m, out=np.full(np.broadcast(m, delta_m_load).shape, np.inf), where=m > 0)
    with np.errstate(invalid="ignore"):
        lag = np.where(np.abs(ratio) <= 1.0, np.arcsin(np.clip(ratio, -1.0, 1.0)), np.nan)
    return float(lag) if lag.ndim == 0 else lag


def settled_alpha(parameters: Parameters, omega, delta_m_load, damping: bool = False):
    """Phase difference alpha [rad], wrapped to (-pi, pi], that the load dM settles to (full form); nan if none.

    Desired branch: M_s sin(alpha - pi) = dM near pi; undesired (M_s < 0): |M_s| sin(alpha) = dM near 0.
    """
    m = sync_moment_amplitude(parameters, omega, damping)
    alpha = np.where(m > 0, math.pi, 0.0) + phase_lag(m, delta_m_load)
    wrapped = np.remainder(alpha + math.pi, 2 * math.pi) - math.pi
    wrapped = np.where(wrapped == -math.pi, math.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


# --- the same in general motion (eqs 2.11, 2.12): the twin's own kinematics ---------------------

@functools.lru_cache(maxsize=32)
def _general_model(parameters: Parameters) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mass M0, stiffness, damping (6 x 6) and rotor couplings C (2 x 6, complex) of the linearized full model.

    From equations.mass_matrix at body rest: M0 is its body block averaged over the rotor
    angles (as eq 2.11/2.12 drop the oscillating parts), and the coupling column of rotor i
    is M[body, phi_i](phi_i) = const + Re[C_i exp(i phi_i)], a first harmonic (eq 2.4).
    """
    packed = eq.pack(parameters)
    angles = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
    body = slice(0, eq.PHI1)
    mass = np.zeros((eq.PHI1, eq.PHI1))
    coupling = np.zeros((2, eq.PHI1), complex)
    for angle in angles:
        q = np.zeros(eq.N_DOF)
        q[eq.PHI1] = q[eq.PHI2] = angle
        matrix = eq.mass_matrix(q, packed)
        mass += matrix[body, body] / angles.size
        for rotor, index in enumerate(eq.ROTOR_INDEX):
            coupling[rotor] += 2.0 / angles.size * matrix[body, index] * np.exp(-1j * angle)
    return mass, np.diag(packed[eq.P_K]), np.diag(packed[eq.P_B]), coupling


def general_steady_state(parameters: Parameters, omega, alpha=math.pi, damping: bool = False) -> np.ndarray:
    """Complex amplitudes of (x_C, y_C, z_C, Psi, theta, phi) in general motion [m, rad].

    The linearized full model at constant rotor speed (eqs 2.11, 2.12 with the twin's J_w,
    J_xy and eta10): q(t) = Re[A exp(i phi1)], phi2 = phi1 + alpha. For eta10 = 0 it is
    eq 2.15 with J_eta* + 2 J_w (the rotors' own spin inertia turns with the body).
    """
    mass, stiffness, damper, coupling = _general_model(parameters)
    w = np.asarray(omega, float)
    z = np.exp(1j * np.asarray(alpha, float))
    w, z = np.broadcast_arrays(w, z)
    # body force of the rotors' motion: -d/dt (M[body, phi_i] omega) = -omega^2 Re[i C_i e^{i phi_i}]
    force = -1j * w[..., None] ** 2 * (coupling[0] + z[..., None] * coupling[1])
    matrix = stiffness - w[..., None, None] ** 2 * mass
    if damping:
        matrix = matrix + 1j * w[..., None, None] * damper
    return np.linalg.solve(matrix.astype(complex), force[..., None])[..., 0]


def general_sync_moment(parameters: Parameters, omega, alpha, damping: bool = False) -> np.ndarray:
    """M_sync of eq 4.2 in general motion (covers Fig. 9 cases D and E, eta10 != 0) [N m].

    The rotors' vibration moments are -M[phi_i, body] q'' (eq 4.1 in general, small orders
    dropped as in the paper); same sign convention as ``sync_moment``.
    """
    _, _, _, coupling = _general_model(parameters)
    w = np.asarray(omega, float)
    amplitudes = np.conj(general_steady_state(parameters, omega, alpha, damping))
    z = np.exp(1j * np.asarray(alpha, float))
    # <-c_i(phi_i) . q''> = (omega^2 / 2) Re[e^{i alpha_i} C_i . conj(A)]
    torque1 = np.real(np.sum(coupling[0] * amplitudes, axis=-1))
    torque2 = np.real(z * np.sum(coupling[1] * amplitudes, axis=-1))
    return 0.5 * w ** 2 * (torque1 - torque2)


def general_sync_moment_amplitude(parameters: Parameters, omega, damping: bool = False) -> np.ndarray:
    """Signed M_s of M_sync = M_s sin(delta) in general motion [N m] (> 0: desired state stable)."""
    return general_sync_moment(parameters, omega, 1.5 * math.pi, damping)


def general_transition_speeds(parameters: Parameters, omega_max: float | None = None,
                              points: int = 20_001) -> np.ndarray:
    """Speeds in (0, omega_max] where the stable state of the general model changes [rad/s].

    Sign changes of the undamped ``general_sync_moment_amplitude`` (zeros and resonances) on
    a uniform grid of ``points`` speeds, refined by bisection to 1e-9 rad/s. For eta10 = 0 these
    are the ``transition_speeds`` of eq 3.3 shifted by the rotors' spin inertia J_w (0.3 % for 0.02 kg m^2).
    """
    top = parameters.omega_max if omega_max is None else float(omega_max)
    grid = np.linspace(top / points, top, points)
    sign = np.sign(general_sync_moment_amplitude(parameters, grid))
    changes = np.nonzero(sign[1:] * sign[:-1] < 0)[0]
    return _bisect_sign_changes(lambda w: general_sync_moment_amplitude(parameters, w), grid[changes],
                                grid[changes + 1], 1e-9)


def _bisect_sign_changes(f, low: np.ndarray, high: np.ndarray, tolerance: float) -> np.ndarray:
    """Where the vectorized ``f`` changes sign in each bracket [low, high], all brackets bisected at once.

    Numpy only: scipy.optimize's brentq would cost every start-up (the estimator's tables call
    this) 0.3 s of imports.
    """
    sign_low = np.sign(f(low))
    while np.any(high - low > tolerance):
        middle = 0.5 * (low + high)
        same = np.sign(f(middle)) == sign_low
        low, high = np.where(same, middle, low), np.where(same, high, middle)
    return 0.5 * (low + high)


# --- eq 4.4, Table 2: technical stability --------------------------------------------------

def c_factor(m_sync_max, rated_torque: float):
    """c = M_sync,max / M_n of eq 4.4 (M_n: rated torque of one motor [N m])."""
    return np.asarray(m_sync_max, float) / rated_torque


def satisfied_classes(c: float) -> tuple[str, ...]:
    """Table 2 machine classes whose lower bound of c is met (eq 4.4 with the smallest recommended c)."""
    return tuple(name for name, (low, _) in C_FACTORS.items() if c >= low)


def machine_class(c: float) -> str:
    """Highest Table 2 class whose lower c bound is met: "sifter" | "feeder" | "conveyor" | "none"."""
    met = satisfied_classes(c)
    return max(met, key=lambda name: C_FACTORS[name][0]) if met else "none"
