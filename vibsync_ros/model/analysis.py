"""The paper's analysis of the plane model (eqs 2.14-4.5), vectorized over the rotor speed.

Every function takes a ``Parameters`` object and the common rotor speed omega [rad/s] as a
float or a numpy array of any shape (pure broadcasting, no loops over speeds). The plane
model is eq 2.14: the synchronization plane passes through the centre of mass (eta10 = 0),
so only x_C, y_C, Psi move, and the rotors turn at a constant speed (eq 2.13). Fig. 9 cases D
and E (eta10 != 0) excite z, theta, phi too: the ``general_*`` functions repeat eqs 2.15 and 4.2
on the linearized full model (the mass matrix of equations.py), which covers them, with the
twin's drive: the rotors' speed ripples with the body's motion as far as their slip stiffness
lets it. That decides whether the rotors' spin inertia 2 J_w turns with Psi (a stiff drive holds
the rotors to the trough, a soft one leaves their absolute spin alone) and adds second-order
terms to eq 4.2 (up to 2 %). With ``constant_speed`` they are the paper's model again: for
eta10 = 0 the plane functions with J_eta* + 2 J_w.

Phase convention (``steady_state_amplitudes``): phi1 = omega t, phi2 = omega t + alpha,
and each body coordinate is q(t) = Re[A exp(i phi1)]. The printed eq 2.15 uses
q(t) = Im[A_paper exp(i phi1)], i.e. A_paper = i A (same moduli).

What the scan garbled and how it was corrected (derivations and checks: docs/analysis.md):
  * eq 2.16 (empty): m_k* = m_k + 2 m_w, J_eta* = J_eta + 2 m_w (L^2 + e^2) (docs/model.md),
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
from typing import NamedTuple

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
    Convention: q(t) = Re[A exp(i phi1)], phi1 = omega t, phi2 = omega t + alpha. nan where eq 2.14
    has no steady state (a free body, zero stiffness, at omega = 0; undamped exactly at a resonance).
    """
    force = excitation(parameters, omega, alpha)
    z = dynamic_stiffness(parameters, np.broadcast_to(omega, force.shape[:-1]), damping)
    return solve(z, force[..., None])[..., 0]


def printed_amplitudes(parameters: Parameters, omega, alpha=math.pi) -> np.ndarray:
    """Eq 2.15 exactly as printed (no damping; convention q(t) = Im[A exp(i phi1)]).

    Equal to 1j * steady_state_amplitudes(...) (test/test_analysis.py): the printed 2.15
    is intact once eq 2.16 is read as in docs/model.md.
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


# --- the same in general motion (eqs 2.11, 2.12) with the twin's drive ---------------------------
#
# The paper's eqs 2.13-2.15 hold the rotor speeds constant relative to the trough. The twin's rotors
# are driven through the motors' slip stiffness D (a Kloss curve, drive.py), so their speed ripples
# with the body's motion: at omega they follow the trough's rotation Psi' only as far as D holds them
# (rotor inertia J_r against D: a soft drive leaves a rotor's absolute spin alone, and then its spin
# inertia is not carried by Psi), and at 2 omega the vibration moments (eq 4.1) shake them. Both
# change eq 4.2 by up to 2 % (docs/analysis.md, "The drive in the synchronous motion").

class GeneralModel(NamedTuple):
    """The full model linearized about synchronous rotation at body rest (from equations.mass_matrix).

    M[body, phi_i](phi_i) = spin_i + Re[C_i exp(i phi_i)] exactly (eq 2.4: a first harmonic plus the
    constant +-J_r on Psi of the rotor turning with the body); M[phi_i, phi_i] = J_r. Only the body
    coordinates that the rotors move are kept (``coupled``; x_C, y_C, Psi for eta10 = 0).
    """

    mass: np.ndarray          # M0: body block averaged over the rotor angles, as eqs 2.11/2.12
    stiffness: np.ndarray     # diag k of eq 2.5
    damping: np.ndarray       # diag b of eq 2.10
    coupling: np.ndarray      # C_i (2 x n, complex)
    spin: np.ndarray          # spin_i (2 x n)
    rotor_inertia: float      # J_r = J_w + m_w e^2 [kg m^2]
    coupled: tuple            # indices of the kept coordinates in (x_C, y_C, z_C, Psi, theta, phi)


@functools.lru_cache(maxsize=32)
def general_model(parameters: Parameters) -> GeneralModel:
    """The linearized full model of ``parameters`` (see GeneralModel); cached per parameter set."""
    packed = eq.pack(parameters)
    angles = np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False)
    body = slice(0, eq.PHI1)
    mass = np.zeros((eq.PHI1, eq.PHI1))
    coupling = np.zeros((2, eq.PHI1), complex)
    spin = np.zeros((2, eq.PHI1))
    for angle in angles:
        q = np.zeros(eq.N_DOF)
        q[eq.PHI1] = q[eq.PHI2] = angle
        matrix = eq.mass_matrix(q, packed)
        mass += matrix[body, body] / angles.size
        for rotor, index in enumerate(eq.ROTOR_INDEX):
            coupling[rotor] += 2.0 / angles.size * matrix[body, index] * np.exp(-1j * angle)
            spin[rotor] += matrix[body, index] / angles.size
    rotor_inertia = float(eq.mass_matrix(np.zeros(eq.N_DOF), packed)[eq.PHI1, eq.PHI1])
    stiffness, damping = np.diag(packed[eq.P_K]), np.diag(packed[eq.P_B])
    kept = _coupled_coordinates(mass, np.abs(coupling) + np.abs(spin))
    block = np.ix_(kept, kept)
    return GeneralModel(mass[block], stiffness[block], damping[block], coupling[:, kept], spin[:, kept],
                        rotor_inertia, kept)


def _coupled_coordinates(mass: np.ndarray, rotor_rows: np.ndarray) -> tuple:
    """Body coordinates reached from the rotors through the mass couplings (the suspension is diagonal)."""
    reached = set(np.flatnonzero(rotor_rows.max(axis=0) > 1e-15 * rotor_rows.max()))
    frontier = list(reached)
    while frontier:
        new = set(np.flatnonzero((np.abs(mass[frontier]) > 0.0).any(axis=0))) - reached
        reached |= new
        frontier = list(new)
    return tuple(sorted(int(i) for i in reached))


def drive_slopes(parameters: Parameters, omega) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Derivatives of one rotor's drive torque at the synchronous speed omega [rad/s].

    Returns (D, M2, M3): the slip stiffness D = -dM_el/d omega + bearing loss [N m s/rad] and
    d^2 M_el/d omega^2 [N m s^2/rad^2], d^3 M_el/d omega^3 [N m s^3/rad^3] of the Kloss curve of
    drive.py at the operating point where the motor supplies the bearing loss and the common load
    (the mean power into the suspension, ~1 % of that, is left out). Under V/f control the slip
    speed s_k omega_base is fixed and M_k falls as (omega_base/omega)^2 above the base speed.
    nan where the motors cannot supply that torque (above the breakdown torque).
    """
    motor = parameters.motor
    w = np.abs(np.asarray(omega, float))
    torque = motor.friction * w + parameters.loads.m_load_common
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        breakdown = motor.breakdown_torque * np.minimum(1.0, (parameters.omega_base / w) ** 2)
        x = torque / (breakdown + np.sqrt(breakdown ** 2 - torque ** 2))  # stable root of 2 M_k x/(1+x^2) = torque
    return kloss_slopes(parameters, x, breakdown)


def kloss_slopes(parameters: Parameters, x, breakdown) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(D, M2, M3) of ``drive_slopes`` at the normalized slip x = (omega_s - omega) / (s_k omega_base) of a
    motor whose breakdown torque is ``breakdown`` [N m] (any operating point of the Kloss curve)."""
    slip_speed = parameters.motor.breakdown_slip * parameters.omega_base
    x2, q = x * x, 1.0 + x * x
    slope = 2.0 * breakdown * (1.0 - x2) / q ** 2 / slip_speed + parameters.motor.friction
    second = 2.0 * breakdown * (2.0 * x2 - 6.0) * x / q ** 3 / slip_speed ** 2
    third = 2.0 * breakdown * (6.0 * x2 ** 2 - 36.0 * x2 + 6.0) / q ** 4 / slip_speed ** 3
    return slope, second, third


def impedance(model: GeneralModel, s, slope, damping: bool = True) -> np.ndarray:
    """Dynamic stiffness of the body at the complex frequency s [1/s], shape s.shape + (n, n) [N/m, N, N m].

        Z(s) = K + s B + s^2 M0 - s^3 / (J_r s + D) sum_i spin_i spin_i^T

    The last term is the rotors' spin following the body as far as their drive holds them: a
    rotor driven with slip stiffness D (``slope``, broadcast with s; inf for a rotor held at a
    constant speed relative to the trough, eq 2.13) answers the trough's rotation with a speed
    ripple -s spin_i.q / (J_r s + D) relative to it.
    """
    s, d = np.broadcast_arrays(np.asarray(s, complex), np.asarray(slope, float))
    driven = np.isfinite(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        follow = np.where(driven, s ** 3 / (model.rotor_inertia * s + np.where(driven, d, 1.0)), 0.0)
    follow = np.where(np.isnan(d), np.nan, follow)
    matrix = model.stiffness - follow[..., None, None] * np.einsum("ri,rj->ij", model.spin, model.spin)
    matrix = matrix + (s ** 2)[..., None, None] * model.mass
    return matrix + s[..., None, None] * model.damping if damping else matrix


def solve(matrix: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """np.linalg.solve over a batch, nan where a matrix is singular (e.g. a free body at omega = 0)."""
    shape = np.broadcast_shapes(matrix.shape[:-2], rhs.shape[:-2])
    matrix = np.broadcast_to(matrix, shape + matrix.shape[-2:])
    rhs = np.broadcast_to(rhs, shape + rhs.shape[-2:])
    try:
        with np.errstate(all="ignore"):
            return np.linalg.solve(matrix, rhs)
    except np.linalg.LinAlgError:
        out = np.full(np.broadcast_shapes(matrix.shape[:-1], rhs.shape[:-2] + (matrix.shape[-1],)) + rhs.shape[-1:],
                      np.nan, complex)
        for index in np.ndindex(*shape):
            try:
                out[index] = np.linalg.solve(matrix[index], rhs[index])
            except np.linalg.LinAlgError:
                pass
        return out


class Orbit(NamedTuple):
    """Per speed, what the synchronous motion's first and second harmonics need (``synchronous_orbit``)."""

    omega: np.ndarray        # [rad/s], shape S
    amplitudes: np.ndarray   # (A_1, A_2): body amplitudes of each rotor's unit-phase forcing, S + (2, 6)
    ripple: np.ndarray       # Z^-1 conj(C_j) (second-harmonic feedback), S + (2, 6)
    slope: np.ndarray        # D, M2, M3 of drive_slopes, each S (D = inf, M2 = M3 = 0 at constant speed)
    model: GeneralModel


def synchronous_orbit(parameters: Parameters, omega, damping: bool, constant_speed: bool, slope=None) -> Orbit:
    """The body's response to each rotor's unit-phase forcing at omega [rad/s] on the linearized full model
    (eq 2.14 generalized, impedance with the drive's slopes unless ``constant_speed``), any shape of omega;
    ``slope``: (D, M2, M3) of the drives at their operating point, by default ``drive_slopes``."""
    model = general_model(parameters)
    w = np.asarray(omega, float)
    if constant_speed:
        slope = (np.full(w.shape, np.inf), np.zeros(w.shape), np.zeros(w.shape))
    elif slope is None:
        slope = drive_slopes(parameters, w)
    z = impedance(model, 1j * w, slope[0], damping)
    forces = -1j * w[..., None, None] ** 2 * model.coupling            # rotor j at unit phase, eq 2.11
    rhs = np.concatenate([forces, np.broadcast_to(np.conj(model.coupling), forces.shape)], axis=-2)
    solved = np.swapaxes(solve(z, np.swapaxes(rhs, -1, -2)), -1, -2)
    return Orbit(w, solved[..., :2, :], solved[..., 2:, :], slope, model)


def general_steady_state(parameters: Parameters, omega, alpha=math.pi, damping: bool = False,
                         constant_speed: bool = False) -> np.ndarray:
    """Complex amplitudes of (x_C, y_C, z_C, Psi, theta, phi) in general motion [m, rad].

    The linearized full model (eqs 2.11, 2.12 with the twin's J_w, J_xy and eta10) driven by the
    rotors at speed omega: q(t) = Re[A exp(i phi1)], phi2 = phi1 + alpha. The rotors' spin follows
    the body's rotation as far as their drive holds them (``impedance``). With ``constant_speed``
    the rotors are held at omega relative to the trough (eq 2.13): for eta10 = 0 that is eq 2.15
    with J_eta* + 2 J_w. nan where the suspension cannot hold the body (zero stiffness at omega = 0).
    """
    w, a = np.broadcast_arrays(np.asarray(omega, float), np.asarray(alpha, float))
    orbit = synchronous_orbit(parameters, w, damping, constant_speed)
    amplitudes = np.zeros(w.shape + (eq.PHI1,), complex)
    amplitudes[..., list(orbit.model.coupled)] = (orbit.amplitudes[..., 0, :]
                                                   + np.exp(1j * a)[..., None] * orbit.amplitudes[..., 1, :])
    return amplitudes


def _rotor_means(orbit: Orbit, z: np.ndarray) -> list:
    """Per rotor i, (<M_vib,i>, the mean change of M_el,i over the speed ripple) [N m] at the orbit's speeds
    (shape S) and phases z = exp(i alpha) (shape S + (K,)).

    Rotor i at phase p_i (p_1 = 1, p_2 = z) feels the vibration moment Re[C_i e^{i phi_i}].q'' (eq 4.1
    in general). To first order its mean is Re[p_i C_i.conj(A'')]/2. To second order the rotors' speed
    ripple adds three terms (docs/analysis.md): the angle's 2 omega ripple E_i modulates the moment
    (``modulation``) and the forcing of the body (``feedback``), and the motor torque is curved over
    the speed ripple (``motor``). M_sync = <M_vib2> - <M_vib1> + <M_el1> - <M_el2>: the differential
    load dM that a synchronous state at alpha carries.
    """
    w = orbit.omega[..., None]
    w2 = w ** 2
    d, second, third = (np.asarray(x, float)[..., None] for x in orbit.slope)
    driven = np.isfinite(d)                     # False: rotors held at a constant speed (eq 2.13)
    d = np.where(driven, d, 0.0)
    model, amp, rip = orbit.model, orbit.amplitudes, orbit.ripple
    phases = (np.ones_like(z), z)

    def dot(u, k):       # u . A_k for each speed, as S + (1,)
        return np.sum(u * amp[..., k, :], axis=-1)[..., None]

    def safe_ratio(num, den):
        with np.errstate(all="ignore"):
            return np.where(driven & (den != 0.0), num / np.where(den != 0.0, den, 1.0), 0.0)

    moment = [dot(c, 0) + z * dot(c, 1) for c in model.coupling]                       # C_i.A
    s = [-w2 * p * m for p, m in zip(phases, moment)]                                  # p_i C_i.A''
    first = [-0.5 * w2 * np.real(p * (np.sum(c * np.conj(amp[..., 0, :]), axis=-1)[..., None]
                                      + np.conj(z) * np.sum(c * np.conj(amp[..., 1, :]), axis=-1)[..., None]))
             for p, c in zip(phases, model.coupling)]
    speed1 = [safe_ratio(w2 * (dot(k, 0) + z * dot(k, 1)), 1j * w * model.rotor_inertia + d) for k in model.spin]
    angle2 = [safe_ratio(si, 8.0 * w2 * model.rotor_inertia - 4j * w * d) for si in s]   # E_i
    mean = []
    for i, c in enumerate(model.coupling):
        crossed = sum(phases[k] * np.conj(angle2[k]) * np.sum(c * np.conj(rip[..., k, :]), axis=-1)[..., None]
                      for k in range(2))
        modulation = 0.25 * np.real(1j * s[i] * np.conj(angle2[i]))
        feedback = -0.25 * w2 ** 2 * np.real(phases[i] * crossed)
        speed2 = 2j * w * angle2[i]
        motor = np.where(driven, 0.25 * second * (np.abs(speed1[i]) ** 2 + np.abs(speed2) ** 2)
                         + 0.125 * third * np.real(speed1[i] ** 2 * np.conj(speed2)), 0.0)
        mean.append((first[i] + modulation + feedback, motor))
    return mean


def _sync_moment(orbit: Orbit, z: np.ndarray) -> np.ndarray:
    """M_sync of eq 4.2 [N m] at the orbit's speeds (shape S) and phases z = exp(i alpha) (shape S + (K,)):
    M_sync = <M_vib2> - <M_vib1> + <M_el1> - <M_el2> of ``_rotor_means``, the differential load dM that a
    synchronous state at alpha carries."""
    mean = _rotor_means(orbit, z)
    return mean[1][0] - mean[0][0] + mean[0][1] - mean[1][1]


def general_sync_moment(parameters: Parameters, omega, alpha, damping: bool = False,
                        constant_speed: bool = False) -> np.ndarray:
    """M_sync of eq 4.2 in general motion (covers Fig. 9 cases D and E, eta10 != 0) [N m].

    The load dM (eq 4.5) that a synchronous state at phase difference alpha carries, with the
    rotors' speed ripple to second order (``_sync_moment``); with ``constant_speed`` only eq 4.2's
    first-order term of rotors held at omega (the paper's assumption, eq 2.13). Same sign convention
    as ``sync_moment``. 0 at omega = 0; nan where not computable (see ``general_steady_state``).
    """
    w, a = np.broadcast_arrays(np.asarray(omega, float), np.asarray(alpha, float))
    moment = _sync_moment(synchronous_orbit(parameters, w, damping, constant_speed), np.exp(1j * a)[..., None])[..., 0]
    return np.where(w == 0.0, 0.0, moment)


PHASE_SAMPLES = 8
"""Phases at which M_sync is sampled to get its Fourier series in alpha: it is a trigonometric
polynomial of degree <= 2 (docs/analysis.md), so 8 samples recover it exactly (test_analysis.py)."""
PHASE_POINTS = 32
"""Phase lags delta in [0, pi] on which the extrema of M_sync(delta) are searched (then refined)."""


def _sync_moment_series(orbit: Orbit) -> np.ndarray:
    """c_n of M_sync(alpha) = Re sum_n c_n exp(i n alpha), n = 0 .. PHASE_SAMPLES/2, shape S + (5,) [N m]."""
    alpha = 2.0 * math.pi * np.arange(PHASE_SAMPLES) / PHASE_SAMPLES
    coefficients = np.fft.rfft(_sync_moment(orbit, np.exp(1j * alpha)), axis=-1) / PHASE_SAMPLES
    coefficients[..., 1:-1] *= 2.0
    return coefficients


def _series_at(coefficients: np.ndarray, alpha: np.ndarray, derivative: int = 0) -> np.ndarray:
    """The series (or its ``derivative``-th alpha derivative) at the phases ``alpha`` (1-D), shape S + alpha.shape."""
    n = np.arange(coefficients.shape[-1])
    basis = (1j * n[:, None]) ** derivative * np.exp(1j * n[:, None] * np.asarray(alpha, float)[None, :])
    return np.real(coefficients @ basis)


class SyncMomentBranches(NamedTuple):
    """What eq 4.2 says of both synchronous states at each speed (``general_sync_moment_branches``)."""

    stiffness: np.ndarray     # dM_sync/d alpha at alpha = pi [N m/rad]: > 0 desired statically stable (eq 3.4)
    desired_max: np.ndarray   # largest dM the desired state carries: max of M_sync(pi + delta), delta in [0, pi] [N m]
    undesired_max: np.ndarray  # largest dM the undesired state carries: max of M_sync(delta), delta in [0, pi] [N m]

    @property
    def amplitude(self) -> np.ndarray:
        """Signed M_sync,max [N m]: the desired state's where it is statically stable, minus the undesired's
        elsewhere."""
        return np.where(self.stiffness > 0.0, self.desired_max,
                        np.where(self.stiffness < 0.0, -self.undesired_max, np.where(np.isnan(self.stiffness),
                                                                                     np.nan, 0.0)))


def general_sync_moment_branches(parameters: Parameters, omega, damping: bool = False,
                                 constant_speed: bool = False) -> SyncMomentBranches:
    """Static stiffness and carrying capacity of the desired and undesired state (see SyncMomentBranches).

    For a pure sine M_s sin delta (the plane model at constant speed) they are M_s, max(M_s, 0) and
    max(-M_s, 0); with the drive's second-order terms M_sync is no pure sine and the maxima come from
    the best of PHASE_POINTS phases, refined by Newton steps on the series. The undesired state alpha = 0 is
    statically stable where
    the stiffness is < 0 (M_sync is odd about both states). 0 at omega = 0, nan where not computable.
    """
    w = np.asarray(omega, float)
    coefficients = _sync_moment_series(synchronous_orbit(parameters, w, damping, constant_speed))
    stiffness = np.where(w == 0.0, 0.0, _series_at(coefficients, np.array([math.pi]), derivative=1)[..., 0])
    extrema = [np.where(w == 0.0, 0.0, _series_max(coefficients, start)) for start in (math.pi, 0.0)]
    return SyncMomentBranches(stiffness, extrema[0], extrema[1])


def _series_max(coefficients: np.ndarray, start: float, direction: float = 1.0) -> np.ndarray:
    """max(0, max of the series over alpha = start + direction delta, delta in [0, pi]), per speed: the best of
    PHASE_POINTS phases refined by Newton steps on the series' derivative; nan where it is not finite."""
    n = np.arange(coefficients.shape[-1])
    values = _series_at(coefficients, start + direction * np.linspace(0.0, math.pi, PHASE_POINTS))
    best = np.argmax(np.where(np.isnan(values), -np.inf, values), axis=-1)
    alpha = start + direction * math.pi * best / (PHASE_POINTS - 1)
    low, high = min(start, start + direction * math.pi), max(start, start + direction * math.pi)
    for _ in range(3):
        turn = np.exp(1j * n * alpha[..., None]) * coefficients
        slope, curvature = np.real(np.sum(1j * n * turn, -1)), np.real(np.sum(-(n ** 2) * turn, -1))
        with np.errstate(all="ignore"):
            alpha = np.where(curvature < 0.0, np.clip(alpha - slope / curvature, low, high), alpha)
    peak = np.real(np.sum(np.exp(1j * n * alpha[..., None]) * coefficients, -1))
    return np.where(np.isfinite(values).all(axis=-1), np.maximum(np.maximum(peak, values.max(axis=-1)), 0.0), np.nan)


def general_sync_stiffness(parameters: Parameters, omega, damping: bool = False,
                           constant_speed: bool = False) -> np.ndarray:
    """dM_sync/d alpha at alpha = pi [N m/rad]: > 0 where the desired state is statically stable (eq 3.4)."""
    return general_sync_moment_branches(parameters, omega, damping, constant_speed).stiffness


def general_sync_moment_amplitude(parameters: Parameters, omega, damping: bool = False,
                                  constant_speed: bool = False) -> np.ndarray:
    """Signed M_sync,max in general motion [N m] (> 0: the desired state is the statically stable one)."""
    return general_sync_moment_branches(parameters, omega, damping, constant_speed).amplitude


def general_transition_speeds(parameters: Parameters, omega_max: float | None = None, points: int = 20_001,
                              damping: bool = False, constant_speed: bool = False) -> np.ndarray:
    """Speeds in (0, omega_max] where the statically stable state of the general model changes [rad/s].

    Sign changes of ``general_sync_stiffness`` (its zeros and, undamped, the resonances) on a uniform
    grid of ``points`` speeds, refined by bisection to 1e-9 rad/s. With ``constant_speed`` and eta10 = 0 these are the
    ``transition_speeds`` of eq 3.3 with the rotors' spin inertia J_w added to J_eta*.
    """
    top = parameters.omega_max if omega_max is None else float(omega_max)
    grid = np.linspace(top / points, top, points)
    stiffness = general_sync_stiffness(parameters, grid, damping, constant_speed)
    sign = np.sign(np.where(np.isfinite(stiffness), stiffness, 0.0))
    changes = np.nonzero(sign[1:] * sign[:-1] < 0)[0]
    return _bisect_sign_changes(lambda w: general_sync_stiffness(parameters, w, damping, constant_speed),
                                grid[changes], grid[changes + 1], 1e-9)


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


def general_settled_alpha(parameters: Parameters, omega: float, delta_m_load: float, damping: bool = True,
                          constant_speed: bool = False) -> float:
    """alpha [rad], wrapped to (-pi, pi], at which the statically stable state carries dM (general form); nan if none.

    The root of M_sync = dM on the stable branch between the state (alpha = pi desired, 0 undesired)
    and the largest M_sync of that branch.
    """
    stiffness = float(general_sync_stiffness(parameters, omega, damping, constant_speed))
    if not math.isfinite(stiffness) or stiffness == 0.0:
        return math.nan
    start = math.pi if stiffness > 0 else 0.0
    direction = math.copysign(1.0, delta_m_load)
    delta = direction * np.linspace(0.0, math.pi, PHASE_POINTS)
    values = general_sync_moment(parameters, omega, start + delta, damping, constant_speed) * direction
    peak = int(np.argmax(values))
    if values[peak] < abs(delta_m_load):
        return math.nan

    def excess(lag: float) -> float:
        return direction * float(general_sync_moment(parameters, omega, start + lag, damping, constant_speed)) \
            - abs(delta_m_load)

    from scipy.optimize import brentq  # here only: scipy costs every start-up 0.3 s of imports

    lag = 0.0 if delta_m_load == 0.0 else brentq(excess, 0.0, float(delta[peak]), xtol=1e-12) \
        if peak > 0 else math.nan
    return float(np.remainder(start + lag + math.pi, 2 * math.pi) - math.pi) if math.isfinite(lag) else math.nan


# --- vibrational maintenance: one motor without supply (issue 14) -------------------------------

def maintenance_margin(parameters: Parameters, omega, resistance, rotor: int = 2, damping: bool = True) -> np.ndarray:
    """Margin [N m] of a vibrator whose motor lost its supply at speed omega: > 0 it keeps turning in step,
    driven through the trough alone (vibrational maintenance); < 0 it runs down.

    ``resistance`` [N m] is what the tripped rotor needs at omega: its bearing loss (motor.friction omega plus
    any extra loss) and its load. From eqs 4.1/4.2 with unequal torques (docs/analysis.md): rotor i needs
    <M_vib_i> = M_el_i - R_i, so M_sync = <M_vib2> - <M_vib1> = R_1 - R_2 - (M_el1 - M_el2) and
    <M_vib1> + <M_vib2> = P_s / omega, P_s the power the suspension dampers take. With M_el of the tripped
    rotor 0 a synchronous state needs |M_sync(alpha)| = 2 R + P_s(alpha) / omega on the branch where the
    tripped rotor lags, so

        margin = max over that branch of (|M_sync(alpha)| - P_s(alpha) / omega) / 2 - R:

    half the synchronizing moment is what the trough can hand one rotor, less its share of the suspension's
    losses. The state is the statically stable one at omega; ``rotor`` (1 or 2) is the tripped one. Both
    rotors are taken with the running motor's slip stiffness and operating point (the tripped one has only
    its bearing loss; the full model agrees to 1 %, test_analysis.py). omega is the speed the pair keeps
    after the trip (lower than before: the running motor supplies both). nan where not computable.
    """
    if rotor not in (1, 2):
        raise ValueError(f"rotor = {rotor!r}: expected 1 or 2")
    w = np.asarray(omega, float)
    orbit = synchronous_orbit(parameters, w, damping, False)
    direction = 1.0 if rotor == 1 else -1.0                    # rotor 1 lags: delta > 0 (eq 4.5)
    moment = _sync_moment_series(orbit)
    # P_s(alpha) = omega^2/2 sum_k b_k |A1_k + e^{i alpha} A2_k|^2, a first-degree series in alpha
    b = np.diag(orbit.model.damping) if damping else np.zeros(len(orbit.model.coupled))
    a1, a2 = orbit.amplitudes[..., 0, :], orbit.amplitudes[..., 1, :]
    losses = np.zeros_like(moment)
    losses[..., 0] = 0.5 * w ** 2 * np.sum(b * (np.abs(a1) ** 2 + np.abs(a2) ** 2), axis=-1)
    losses[..., 1] = w ** 2 * np.sum(b * np.conj(a1) * a2, axis=-1)
    with np.errstate(all="ignore"):
        spare = direction * moment - losses / w[..., None]
    stiffness = _series_at(moment, np.array([math.pi]), derivative=1)[..., 0]
    start = np.where(stiffness >= 0.0, math.pi, 0.0)
    best = np.where(start == math.pi, _series_max(spare, math.pi, direction), _series_max(spare, 0.0, direction))
    return np.where(w > 0.0, 0.5 * best, np.nan) - np.asarray(resistance, float)


def rotor_resistance(parameters: Parameters, omega: float, rotor_loads) -> np.ndarray:
    """(R_1, R_2) [N m]: what each rotor needs at omega, its bearing loss (motor.friction + faults.bearing_loss_i)
    omega plus its load M_load_i (positive: resisting, eq 4.5)."""
    return np.add(parameters.motor.friction, parameters.faults.bearing_loss) * omega + np.asarray(rotor_loads, float)


def tripped_rotors(parameters: Parameters) -> tuple[int, ...]:
    """The rotors (1, 2) whose motor has no supply (faults.motor_supply false)."""
    return tuple(rotor for rotor, supplied in enumerate(parameters.faults.motor_supply, start=1) if not supplied)


MAINTENANCE_SPEEDS = 513
"""Speeds in [0, 1.05 omega_max] of a MaintenanceTable."""


class MaintenanceTable:
    """The maintenance margin [N m] of the rotor whose motor has no supply, for a twin asked at every diagnostic.

    ``margin`` is ``fault_margin``'s maintenance margin at the speed of the rotor whose motor runs
    (the pair's speed while it is in step, the speed the tripped rotor would have to keep once it
    is not), less the tripped rotor's rotor_resistance. maintenance_margin is linear in the
    resistance, so a table at no resistance over MAINTENANCE_SPEEDS speeds, built once per
    parameter set (~4 ms), is interpolated and the resistance subtracted; nan outside the table.
    """

    def __init__(self):
        self._table: tuple[Parameters, int, np.ndarray, np.ndarray] | None = None

    def margin(self, parameters: Parameters, rotor_speeds, rotor_loads) -> float:
        """The margin [N m] with rotor speeds (omega_1, omega_2) [rad/s] and loads (M_load1, M_load2) [N m];
        nan unless exactly one motor is without supply."""
        tripped = tripped_rotors(parameters)
        if len(tripped) != 1:
            return math.nan
        rotor = tripped[0]
        if self._table is None or self._table[0] is not parameters or self._table[1] != rotor:
            speeds = np.linspace(0.0, 1.05 * parameters.omega_max, MAINTENANCE_SPEEDS)
            self._table = (parameters, rotor, speeds, maintenance_margin(parameters, speeds, 0.0, rotor=rotor))
        _, _, speeds, margins = self._table
        omega = float(rotor_speeds[2 - rotor])                    # the running rotor's speed
        resistance = rotor_resistance(parameters, omega, rotor_loads)[rotor - 1]
        return float(np.interp(omega, speeds, margins, left=math.nan)) - float(resistance)


def synchronization_need(parameters: Parameters, omega: float, rotor_loads) -> float:
    """The synchronizing moment [N m] that holds two supplied rotors in step at omega: eq 4.2 with unequal
    rotors, M_sync = (R_1 - R_2) - (M_el1 - M_el2) (docs/analysis.md, "Vibrational maintenance").

    At one common speed the motors share R_1 + R_2 in proportion to their slip stiffness 2 M_k,i / (s_k,i
    omega_base) (the linear part of the Kloss curve; faults.rated_torque_factor, rated_slip_factor); equal
    motors give eq 4.5's dM plus the bearing losses' difference.
    """
    packed = eq.pack(parameters)
    resistance = rotor_resistance(parameters, omega, rotor_loads)
    stiffness = packed[eq.P_BREAKDOWN_TORQUE] / packed[eq.P_BREAKDOWN_SLIP_SPEED]
    torques = stiffness / stiffness.sum() * resistance.sum()
    return float((resistance[0] - resistance[1]) - (torques[0] - torques[1]))


def fault_margin(parameters: Parameters, omega: float, rotor_loads, state: str = "desired") -> tuple[str, float]:
    """What the analysis predicts for a pair held in ``state`` ("desired" or "undesired") at omega [rad/s] with
    the faults of ``parameters`` and the loads (M_load1, M_load2) [N m]: (kind, margin [N m]), > 0: it stays in step.

    Both motors supplied: ("synchronization", M_sync,max of the state - |synchronization_need|), eq 4.2. One without
    supply: ("maintenance", maintenance_margin of that rotor with its rotor_resistance). Both without: ("none", nan).
    """
    tripped = tripped_rotors(parameters)
    if len(tripped) == 2:
        return "none", math.nan
    if tripped:
        resistance = rotor_resistance(parameters, omega, rotor_loads)[tripped[0] - 1]
        return "maintenance", float(maintenance_margin(parameters, omega, resistance, rotor=tripped[0]))
    branches = general_sync_moment_branches(parameters, omega, damping=True)
    capacity = branches.desired_max if state == "desired" else branches.undesired_max
    return "synchronization", float(capacity) - abs(synchronization_need(parameters, omega, rotor_loads))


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
