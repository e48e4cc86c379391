"""Dynamic stability of the synchronous motion (issue 11 §3): an averaged linear model of the full model.

The static criterion (eq 3.4; ``analysis.general_sync_stiffness``) asks whether the mean vibration
moments pull a displaced phase back. It cannot see that the body answers a *moving* phase with its
own dynamics: a phase oscillating at Omega forces the body at omega +- Omega, and near a suspension
resonance that response lags enough to feed the oscillation (row 5b with a soft drive at 155 rad/s:
G > 0, yet the desired state is lost). This module linearizes the full model about its synchronous
periodic orbit, with the rotors' inertia J_r, the motors' slip stiffness D and the suspension's damping.

Model (derivation: docs/analysis.md, "Dynamic stability"). Rotor i turns at theta_i + psi_i(t),
theta_i = omega t + alpha_i, with a small slow perturbation psi_i = c_i e^{lambda t}. Its forcing
Re[C_i e^{i phi_i}] (analysis.GeneralModel) then has side bands at s+- = lambda +- i omega; the body
and the rotors' fast speed ripple answer them through Z(s+-) (analysis.impedance), and the slow
part of the vibration moments acts back on the rotors:

    (J_r lambda^2 + D lambda) c_i + beta_i c_i + 1/2 s+^2 conj(p_i C_i).P + 1/2 s-^2 (p_i C_i).Q = 0
    Z(s+) P = -1/2 s+^2 sum_j p_j C_j c_j,   Z(s-) Q = -1/2 s-^2 sum_j conj(p_j C_j) c_j

with p_i = e^{i alpha_i} and beta_i the derivative of rotor i's own mean moment along its phase.
For lambda -> 0 it is the static stiffness of eq 4.2; the roots lambda are the Floquet exponents of
the full model's orbit (modulo i omega), checked against the full model in test/test_stability.py.
One root is 0 (shifting both phases is a shift in time); the others decide: the state is
dynamically stable where all have Re lambda < 0. The phase mode is the least stable of the roots in
which the rotors' phase difference takes (nearly) the largest share of the energy; the common mode
(both rotors' speed) can go unstable too (a rotor pulled into a resonance, the Sommerfeld effect).

The roots are the eigenvalues of the model written as a first-order system (``envelope_matrix``),
vectorized over the speed: ``synchronous_roots`` with the eigenvectors (to find the phase mode),
``growth_rates`` without (the estimator's tables). No ROS, no Rerun. Parameters at zero differential load
(alpha = pi or 0).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import analysis, drivability
from . import equations as eq
from .parameters import Parameters

STATES = {"desired": math.pi, "undesired": 0.0}
"""The two synchronous states and their phase difference alpha = phi2 - phi1 [rad]."""

PHASE_SHARE = 0.25
"""Roots whose phase-difference share of the energy is at least this fraction of the largest share
are phase modes; the least stable of them is reported as *the* phase mode."""

NEUTRAL_TOLERANCE = 1e-7
"""|Re lambda| / max(1, omega) below which a root counts as neutral (time shift, a free body) [1]."""


def _orbit_parts(parameters: Parameters, omega: np.ndarray, alpha: float):
    """(model, D, Gamma+ (S, 2, n), beta (S, 2)): what the averaged model needs at each speed."""
    model = analysis.general_model(parameters)
    slope = analysis.drive_slopes(parameters, omega)[0]
    orbit = analysis.synchronous_orbit(parameters, omega, True, False)
    phases = np.array([1.0, np.exp(1j * alpha)])
    gamma = phases[:, None] * model.coupling                                   # p_i C_i
    amplitudes = orbit.amplitudes[..., 0, :] + phases[1] * orbit.amplitudes[..., 1, :]
    acceleration = -omega[..., None] ** 2 * amplitudes
    beta = 0.5 * np.real(np.einsum("in,...n->...i", 1j * gamma, np.conj(acceleration)))
    return model, slope, gamma, beta


def envelope_matrix(parameters: Parameters, omega, alpha: float = math.pi) -> np.ndarray:
    """The averaged model as a first-order system y' = A y, shape omega.shape + (N, N), N = 4 + 2 (2 n + 2).

    y = (c, c', P, P', u, Q, Q', u_Q): the rotors' slow phases and rates, then for each side band
    (s+ = lambda + i omega, s- = lambda - i omega) the body's envelope, its rate and the rotors' fast
    speed ripple (analysis.impedance with the ripple kept as a coordinate).
    """
    w = np.atleast_1d(np.asarray(omega, float))
    model, slope, gamma, beta = _orbit_parts(parameters, w, alpha)
    n, j = model.mass.shape[0], model.rotor_inertia
    size = 4 + 2 * (2 * n + 2)
    e = np.zeros(w.shape + (size, size), complex)
    a = np.zeros(w.shape + (size, size), complex)
    d = slope[..., None, None]
    eye2 = np.eye(2)
    c, cd = slice(0, 2), slice(2, 4)
    e[..., c, c] = eye2
    a[..., c, cd] = eye2
    e[..., cd, cd] = j * eye2
    a[..., cd, cd] = -d * eye2
    a[..., cd, c] = -beta[..., :, None] * eye2
    spin = model.spin.T                                                           # n x 2
    start = 4
    for sign, band in ((1.0, gamma), (-1.0, np.conj(gamma))):
        p, pd, u = (slice(start, start + n), slice(start + n, start + 2 * n),
                    slice(start + 2 * n, start + 2 * n + 2))
        start += 2 * n + 2
        iw = sign * 1j * w[..., None, None]
        partner = 0.5 * np.conj(band)                                             # rotor rows, 2 x n
        # rotor slow rows: + 1/2 partner . s^2 P, with s^2 P = lambda P' + 2 i w P' - w^2 P
        e[..., cd, pd] += partner
        a[..., cd, pd] -= 2.0 * iw * partner
        a[..., cd, p] -= iw ** 2 * partner
        # body rows: Z(s) P + s spin u = -1/2 s^2 band c
        e[..., p, p] = np.eye(n)
        a[..., p, pd] = np.eye(n)
        e[..., pd, pd] = model.mass
        e[..., pd, u] = spin
        e[..., pd, cd] = 0.5 * band.T
        a[..., pd, p] = -(model.stiffness + iw * model.damping + iw ** 2 * model.mass)
        a[..., pd, pd] = -(model.damping + 2.0 * iw * model.mass)
        a[..., pd, u] = -iw * spin
        a[..., pd, cd] += -iw * band.T
        a[..., pd, c] += -0.5 * iw ** 2 * band.T
        # rotors' fast speed ripple: (J_r s + D) u = -spin . s^2 P
        e[..., u, u] = j * eye2
        e[..., u, pd] = spin.T
        a[..., u, u] = -(iw * j + d) * eye2
        a[..., u, pd] += -2.0 * iw * spin.T
        a[..., u, p] += -iw ** 2 * spin.T
    matrix = analysis.solve(e, a)
    return matrix.reshape(np.shape(omega) + (size, size))


@dataclass(frozen=True)
class StateStability:
    """Dynamic stability of one synchronous state at each speed (arrays over the speeds)."""

    stable: np.ndarray            # every non-neutral root has Re lambda < 0 (bool)
    growth_rate: np.ndarray       # max Re lambda over the non-neutral roots [1/s] (< 0: stable)
    phase_growth_rate: np.ndarray  # Re lambda of the phase mode [1/s] (< 0: it decays at that rate)
    phase_frequency: np.ndarray   # |Im lambda| of the phase mode [rad/s] (0: overdamped)

    @property
    def margin(self) -> np.ndarray:
        """Decay rate of the slowest perturbation, -growth_rate [1/s]: > 0 stable (often a body mode's own
        damping, zeta omega_n), < 0 the growth rate of what is lost."""
        return -self.growth_rate


def _classify(roots: np.ndarray, phase: np.ndarray, omega: np.ndarray) -> StateStability:
    """StateStability from the non-neutral roots (last axis) and the index of the phase mode among them."""
    growth = np.max(roots.real, axis=-1)
    tolerance = NEUTRAL_TOLERANCE * np.maximum(1.0, np.abs(omega))
    mode = np.take_along_axis(roots, phase[..., None], axis=-1)[..., 0]
    finite = np.isfinite(roots).all(axis=-1)
    return StateStability(stable=finite & (growth <= tolerance), growth_rate=np.where(finite, growth, np.nan),
                          phase_growth_rate=np.where(finite, mode.real, np.nan),
                          phase_frequency=np.where(finite, np.abs(mode.imag), np.nan))


def _flat_matrices(parameters: Parameters, omega: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """``envelope_matrix`` flattened over the speeds, non-finite ones replaced by 0, and which were finite."""
    matrix = envelope_matrix(parameters, omega, alpha).reshape((-1,) + envelope_matrix_shape(parameters))
    finite = np.isfinite(matrix).all(axis=(-1, -2))
    return np.where(finite[:, None, None], matrix, 0.0), finite


def _non_neutral(roots: np.ndarray) -> np.ndarray:
    """Mask (S, N) leaving out each row's root nearest to 0: the shift in time."""
    keep = np.ones(roots.shape, bool)
    keep[np.arange(len(roots)), np.argmin(np.abs(roots), axis=-1)] = False
    return keep


def synchronous_roots(parameters: Parameters, omega, alpha: float = math.pi):
    """All roots of the averaged model but the neutral one, and the phase mode's index among them.

    Returns (roots, phase_index): roots of shape omega.shape + (N - 1,) [1/s], sorted by descending
    real part; nan where the orbit cannot be computed (e.g. a free body at omega = 0).
    """
    w = np.asarray(omega, float)
    matrix, finite = _flat_matrices(parameters, w, alpha)
    roots, vectors = np.linalg.eig(matrix)
    keep = _non_neutral(roots)
    share = _phase_share(parameters, w.reshape(-1), vectors, len(analysis.general_model(parameters).coupled))
    roots, share = roots[keep].reshape(len(roots), -1), share[keep].reshape(len(roots), -1)
    order = np.argsort(-roots.real, axis=-1)
    roots, share = np.take_along_axis(roots, order, -1), np.take_along_axis(share, order, -1)
    roots = np.where(finite[:, None], roots, np.nan)
    phase = np.argmax(share >= PHASE_SHARE * share.max(axis=-1, keepdims=True), axis=-1)  # least stable of them
    return roots.reshape(w.shape + roots.shape[-1:]), phase.reshape(w.shape)


def envelope_matrix_shape(parameters: Parameters) -> tuple[int, int]:
    """(N, N) of ``envelope_matrix`` for this parameter set."""
    size = 4 + 2 * (2 * len(analysis.general_model(parameters).coupled) + 2)
    return size, size


def _phase_share(parameters: Parameters, omega: np.ndarray, vectors: np.ndarray, n: int) -> np.ndarray:
    """Share of the rotors' slow phase difference in each eigenvector's energy at omega (S, N)."""
    model = analysis.general_model(parameters)
    j, w2 = model.rotor_inertia, omega[:, None] ** 2
    c = vectors[:, 0:2, :]
    difference = 0.5 * j * w2 * np.abs(c[:, 1] - c[:, 0]) ** 2
    total = j * w2 * np.sum(np.abs(c) ** 2, axis=1)
    start = 4
    for _ in range(2):
        p, u = vectors[:, start:start + n, :], vectors[:, start + 2 * n:start + 2 * n + 2, :]
        total = total + w2 * np.real(np.einsum("sik,ij,sjk->sk", np.conj(p), model.mass, p))
        total = total + j * np.sum(np.abs(u) ** 2, axis=1)
        start += 2 * n + 2
    with np.errstate(all="ignore"):
        return np.nan_to_num(difference / total)


def state_stability(parameters: Parameters, omega, state: str = "desired") -> StateStability:
    """Dynamic stability of ``state`` ("desired" or "undesired") at the speeds omega [rad/s] (all roots)."""
    roots, phase = synchronous_roots(parameters, omega, STATES[state])
    return _classify(roots, phase, np.asarray(omega, float))


@dataclass(frozen=True)
class StabilityMap:
    """Static and dynamic stability of both synchronous states over the speeds ``omega``, with what the motors
    can hold (drivability.py) and the Floquet exponents of the full model's orbit where averaging can miss a
    resonance (``floquet_growth_table``)."""

    omega: np.ndarray             # [rad/s]
    static_sign: np.ndarray       # +1 where the desired state is statically stable (eq 3.4), -1 the undesired, 0
    desired: StateStability
    undesired: StateStability
    holding_torque: dict          # state -> M_hold of each motor at the breakdown point [N m] (drivability.py)
    drivable: dict                # state -> a setpoint holds the pair there (M_hold <= M_k)
    floquet_growth: dict          # state -> max log|mu| / T [1/s], -inf where not computed

    @property
    def held(self) -> dict:
        """state -> dynamically stable, drivable and without a growing Floquet multiplier (bool arrays)."""
        return {state: getattr(self, state).stable & self.drivable[state] & ~(self.floquet_growth[state] > 0.0)
                for state in STATES}

    @property
    def predicted_state(self) -> np.ndarray:
        """"desired" or "undesired" where that state is held (statically and dynamically stable, drivable, no
        parametric resonance), else "unsynchronized"."""
        held = self.held
        return predicted_states(self.static_sign, held["desired"], held["undesired"])


def predicted_states(static_sign, desired_stable, undesired_stable) -> np.ndarray:
    """The state a synchronous pair settles in: the statically stable one if it is held there too."""
    return np.where((static_sign > 0) & desired_stable, "desired",
                    np.where((static_sign < 0) & undesired_stable, "undesired", "unsynchronized"))


def stability_map(parameters: Parameters, omega) -> StabilityMap:
    """Static sign, dynamic stability, drivability and Floquet growth of both states at each speed.

    The static sign is that of analysis.general_sync_stiffness (damped); the dynamic part uses all roots of
    the averaged model (``synchronous_roots``); the Floquet exponents are computed only near combination
    speeds where the averaged model finds the statically stable state stable. A 200-speed map costs about
    a second (bench/bench_stability_map.py).
    """
    w = np.asarray(omega, float)
    static = np.sign(np.nan_to_num(analysis.general_sync_stiffness(parameters, w, damping=True)))
    states = {state: state_stability(parameters, w, state) for state in STATES}
    top = w + parameters.motor.breakdown_slip * parameters.omega_base
    holding = {state: drivability.holding_torque(parameters, w, state, top) for state in STATES}
    with np.errstate(invalid="ignore"):
        drivable = {state: holding[state] <= drivability.breakdown_torque(parameters, top) for state in STATES}
    floquet = {}
    for state, sign in (("desired", 1.0), ("undesired", -1.0)):
        candidate = np.where((sign * static > 0) & drivable[state], states[state].growth_rate, np.inf)
        floquet[state] = floquet_growth_table(parameters, w, state, candidate)
    return StabilityMap(w, static, states["desired"], states["undesired"], holding, drivable, floquet)


def synchronous_eigenvalues(parameters: Parameters, omega, alpha: float = math.pi) -> np.ndarray:
    """The roots of ``synchronous_roots`` without the eigenvectors (unsorted; ~2x cheaper), omega.shape + (N - 1,)."""
    w = np.asarray(omega, float)
    matrix, finite = _flat_matrices(parameters, w, alpha)
    roots = np.linalg.eigvals(matrix)
    roots = np.where(finite[:, None], roots[_non_neutral(roots)].reshape(len(roots), -1), np.nan)
    return roots.reshape(w.shape + roots.shape[-1:])


def dynamic_growth_rates(roots: np.ndarray, statically_stable: np.ndarray) -> np.ndarray:
    """max Re lambda of ``roots`` leaving out, where the state is statically unstable, its largest real root.

    That root is the static instability itself (it passes lambda = 0 where the static stiffness changes
    sign); without it the growth rate tells what the static criterion cannot, and stays continuous across
    the static transitions (the estimator interpolates it). [1/s]
    """
    real = np.where(np.abs(roots.imag) <= NEUTRAL_TOLERANCE * np.maximum(1.0, np.abs(roots)), roots.real, -np.inf)
    static_root = np.argmax(real, axis=-1)
    growth = roots.real.copy()
    drop = ~np.asarray(statically_stable, bool) & np.isfinite(np.max(real, axis=-1))
    np.put_along_axis(growth, static_root[..., None], np.where(drop[..., None], -np.inf,
                                                                 np.take_along_axis(growth, static_root[..., None],
                                                                                    -1)), -1)
    return growth.max(axis=-1)


# --- Floquet multipliers of the full model's periodic orbit (issue 18 §2) --------------------------

FLOQUET_BAND = 0.04
"""Relative half-width of the speed bands around the combination speeds omega_i + omega_j of the body modes
(i <= j) in which ``floquet_growth_table`` computes the Floquet exponents [1]."""

FLOQUET_STEP = 4e-3
"""Largest model step over the revolution of ``floquet_growth`` [s]: the exponents move by < 1e-3 1/s from
1e-3 s (fig9_d, row 5b)."""

FLOQUET_PERTURBATION = 1e-7
"""Forward-difference step of ``floquet_growth``: [m] or [rad] on the coordinates, times omega on the speeds."""

FLOQUET_GRID = 1.0
"""[rad/s] spacing of the speeds at which ``floquet_growth_table`` evaluates ``floquet_growth``."""


def body_frequencies(parameters: Parameters) -> np.ndarray:
    """Undamped natural frequencies of the suspended body with the vibrators' masses, all six coordinates
    (x_C .. phi), the mass matrix averaged over the rotor angles as in analysis.general_model [rad/s], ascending."""
    packed = eq.pack(parameters)
    mass = np.zeros((eq.PHI1, eq.PHI1))
    for angle in np.linspace(0.0, 2.0 * math.pi, 8, endpoint=False):
        q = np.zeros(eq.N_DOF)
        q[eq.PHI1] = q[eq.PHI2] = angle
        mass += eq.mass_matrix(q, packed)[:eq.PHI1, :eq.PHI1] / 8.0
    squared = np.linalg.eigvals(np.linalg.solve(mass, np.diag(packed[eq.P_K])))
    return np.sort(np.sqrt(np.abs(squared.real)))


def combination_speeds(parameters: Parameters) -> np.ndarray:
    """omega_i + omega_j (i <= j) of ``body_frequencies``: where the rotors can pump two body modes at once
    through the rotor angles' modulation of the mass matrix (parametric, combination resonance) [rad/s]."""
    frequencies = body_frequencies(parameters)
    return np.unique(np.add.outer(frequencies, frequencies)[np.triu_indices(len(frequencies))])


def near_combination(parameters: Parameters, omega) -> np.ndarray:
    """True where omega lies within FLOQUET_BAND of a combination speed (where averaging can miss a resonance)."""
    centres = combination_speeds(parameters)
    w = np.abs(np.asarray(omega, float))[..., None]
    return np.any(np.abs(w - centres) <= FLOQUET_BAND * centres, axis=-1)


def orbit_state(parameters: Parameters, omega, state: str = "desired") -> np.ndarray:
    """Full-model state (q, q') at phi1 = 0 on the synchronous orbit of ``state`` at omega: the rotors at omega,
    alpha of the state, the body on analysis.general_steady_state (damped, with the drive); omega.shape + (24,)."""
    w = np.asarray(omega, float)
    y = np.zeros(w.shape + (2 * eq.N_DOF,))
    y[..., eq.PHI2] = STATES[state]
    y[..., eq.N_DOF + eq.PHI1] = y[..., eq.N_DOF + eq.PHI2] = w
    amplitudes = analysis.general_steady_state(parameters, w, STATES[state], damping=True)
    y[..., :eq.PHI1] = np.real(amplitudes)
    y[..., eq.N_DOF:eq.N_DOF + eq.PHI1] = np.real(1j * w[..., None] * amplitudes)
    return y


def floquet_growth(parameters: Parameters, omega: float, state: str = "desired") -> float:
    """Largest Floquet exponent max log|mu| / T of the full model's synchronous orbit of ``state`` at omega [1/s],
    the neutral multiplier (a shift in time) left out: > 0 the state is not held (a perturbation grows at that
    rate), nan where the orbit cannot be computed or no setpoint holds it (drivability.holding_setpoint).

    The monodromy matrix over one revolution T = 2 pi / omega by forward differences of the compiled model
    (fast.rk4_steps) about ``orbit_state``, the inverter at the setpoint that holds the pair at omega. It sees
    what the averaged model (``synchronous_roots``) averages out: the rotor angles' periodic modulation of the
    mass matrix, which pumps two body modes i, j where omega ~ omega_i + omega_j (``combination_speeds``).
    """
    setpoint = float(drivability.holding_setpoint(parameters, omega, state))
    return _monodromy_growth(parameters, omega, orbit_state(parameters, omega, state), setpoint)


def _monodromy_growth(parameters: Parameters, omega: float, y0: np.ndarray, setpoint: float) -> float:
    """``floquet_growth`` from the orbit's state y0 at phi1 = 0 and the holding setpoint [1/s]."""
    from . import fast

    if not (np.isfinite(y0).all() and math.isfinite(setpoint)):
        return math.nan
    packed, work = eq.pack(parameters), fast.new_work()
    loads = np.full(2, parameters.loads.m_load_common) + np.array([0.5, -0.5]) * parameters.loads.delta_m_load
    steps = max(1, math.ceil(2.0 * math.pi / omega / FLOQUET_STEP))
    dt = 2.0 * math.pi / omega / steps
    scale = FLOQUET_PERTURBATION * np.repeat([1.0, omega], eq.N_DOF)
    reference = y0.copy()
    fast.rk4_steps(reference, setpoint, setpoint, loads, packed, dt, steps, work)
    monodromy = np.empty((y0.size, y0.size))
    for j in range(y0.size):
        y = y0.copy()
        y[j] += scale[j]
        fast.rk4_steps(y, setpoint, setpoint, loads, packed, dt, steps, work)
        monodromy[:, j] = (y - reference) / scale[j]
    if not np.isfinite(monodromy).all():
        return math.nan
    multipliers = np.linalg.eigvals(monodromy)
    multipliers = np.delete(multipliers, np.argmin(np.abs(multipliers - 1.0)))
    return float(np.max(np.log(np.abs(multipliers))) * omega / (2.0 * math.pi))


def floquet_growth_table(parameters: Parameters, omega, state: str, averaged_growth=None) -> np.ndarray:
    """``floquet_growth`` of ``state`` at the speeds omega [1/s], -inf where it is not computed: outside the bands
    of ``near_combination`` and where the averaged model already finds the state unstable (``averaged_growth``,
    max Re lambda at omega; None: computed here). Evaluated FLOQUET_GRID apart in each band, interpolated."""
    w = np.asarray(omega, float)
    if averaged_growth is None:
        averaged_growth = np.max(synchronous_eigenvalues(parameters, w, STATES[state]).real, axis=-1)
    wanted = near_combination(parameters, w) & (np.asarray(averaged_growth) <= 0.0) & (w > 0.0)
    out = np.full(w.shape, -np.inf)
    if not wanted.any():
        return out
    nodes = np.unique(np.round(w[wanted] / FLOQUET_GRID) * FLOQUET_GRID)
    nodes = nodes[nodes > 0.0]
    setpoints = drivability.holding_setpoint(parameters, nodes, state)
    states = orbit_state(parameters, nodes, state)
    growth = np.array([_monodromy_growth(parameters, float(node), y0, float(setpoint))
                       for node, y0, setpoint in zip(nodes, states, setpoints)])
    growth = np.where(np.isfinite(growth), growth, -np.inf)
    if nodes.size == 1:
        out[wanted] = growth[0]
    else:
        out[wanted] = np.interp(w[wanted], nodes, growth)
    return out
