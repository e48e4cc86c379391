"""A running conveyor: state, inputs (inverter setpoint, loads) and per-step outputs.

This is the one object the node, the scenario runner and the tests drive. Inputs are
validated here (a bad value raises InputError naming the input and its allowed range,
and the state is left as it was); the integration itself is ``fast.rk4_steps`` (compiled,
the default) or ``integrator.rk4_step`` (the readable reference path): the same equations
and the same RK4 step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import equations as eq
from . import fast, kinematics
from .integrator import N_STATE, derivative, motor_torques, rk4_step
from .parameters import ParameterError, Parameters

DEFAULT_DT = 1e-3
"""Default model step [s]; chosen from the convergence study (bench/bench_convergence.py, bench/README.md):
RK4 error 1e-6 rad in alpha and 0.02 % in the default preset's x_C amplitude at 1 ms (0.3 % at 2 ms)."""

GRAVITY = (0.0, 0.0, -9.80665)
"""Default gravity in the world frame for the IMU's specific force [m/s^2] (the equations of motion have none,
eq 2.5)."""

PATHS = ("fast", "reference")
"""Integration paths of ConveyorSimulation: compiled (fast.py) or readable (integrator.py)."""


class InputError(ValueError):
    """A command (setpoint, load) that cannot be applied; the message names it and its range."""


def wrap_angle(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


@dataclass(frozen=True)
class Sample:
    """Outputs of the model at one instant (SI units, frame of parameters.py)."""

    t: float                    # simulated time [s]
    phi: np.ndarray             # rotor angles (phi1, phi2), unwrapped [rad]
    omega: np.ndarray           # rotor speeds relative to the trough [rad/s]
    m_el: np.ndarray            # electromagnetic torques (M_el1, M_el2) [N m]
    rotor_loads: np.ndarray     # (M_load1, M_load2) opposing rotation [N m]
    alpha: float                # phi2 - phi1 wrapped to (-pi, pi] [rad]
    omega_s: float              # inverter output as synchronous speed [rad/s]
    setpoint: float             # inverter setpoint as synchronous speed [rad/s]
    body: np.ndarray            # (x_C, y_C, z_C, Psi, theta, phi) [m, rad]
    body_velocity: np.ndarray   # time derivative of ``body``
    body_acceleration: np.ndarray
    point_position: np.ndarray  # point P [m] (absolute, fixed-frame axes, origin at C's rest position)
    point_velocity: np.ndarray
    point_acceleration: np.ndarray
    finite: bool = True         # every output is finite (a consumer publishes nothing else)
    # The virtual IMU at P (REP-145), kinematics.body_point; defaults only for hand-made samples.
    imu_specific_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """a_P - g in body axes [m/s^2] (at rest: -g, e.g. (0, 0, +9.80665))"""
    imu_angular_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """body angular velocity omega in body axes (eq 2.6) [rad/s]"""
    imu_orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    """quaternion (x, y, z, w) of the body axes in the world frame, R = Rz(Psi) Ry(theta) Rx(phi)"""

    @property
    def delta_m_load(self) -> float:
        """Differential load dM = M_load1 - M_load2 (eq 4.5) [N m]."""
        return float(self.rotor_loads[0] - self.rotor_loads[1])


@dataclass(frozen=True, eq=False)
class SimulationState:
    """Everything the integrator carries from one step to the next (``ConveyorSimulation.state``).

    The arrays are the state's own copies; ``set_state`` copies them again, so a state taken once
    can be restored any number of times, and a run from it repeats the run after it bit for bit.
    """

    t: float                    # simulated time [s]
    y: np.ndarray               # (q, u) of equations.py, N_STATE values [m, rad, m/s, rad/s]
    omega_s: float              # inverter output as synchronous speed [rad/s]
    setpoint: float             # inverter setpoint as synchronous speed [rad/s]
    rotor_loads: np.ndarray     # (M_load1, M_load2) opposing rotation [N m]


class ConveyorSimulation:
    """The full 8-DOF conveyor with its drive, stepped at a fixed dt."""

    def __init__(self, parameters: Parameters, dt: float = DEFAULT_DT, point_p=(0.0, 0.0, 0.0),
                 path: str = "fast", gravity=GRAVITY):
        if not (math.isfinite(dt) and 1e-6 <= dt <= 1e-2):
            raise InputError(f"dt = {dt!r} s is out of range: allowed [1e-06, 0.01] s")
        if path not in PATHS:
            raise InputError(f"path = {path!r} is not allowed: choose one of {', '.join(PATHS)}")
        self.dt = float(dt)
        self.path = path
        self.point_p = _finite_vector("point_p", point_p, 3)
        self.gravity = _finite_vector("gravity", gravity, 3, "m/s^2")
        self.set_parameters(parameters)
        self.reset()
        if path == "fast":
            self._work = fast.new_work()
            fast.check_against_reference(self.packed)

    # --- configuration --------------------------------------------------------------
    def set_parameters(self, parameters: Parameters) -> None:
        """Use a new (validated) parameter set from the next step on; the state is kept."""
        self.parameters = parameters
        self.packed = eq.pack(parameters)

    def reset(self) -> None:
        """Rotors at rest, body at equilibrium, inverter at 0 Hz; setpoint and loads from the parameters."""
        self.t = 0.0
        self.y = np.zeros(N_STATE)
        self.omega_s = 0.0
        self.setpoint = self.parameters.inverter.omega_setpoint
        loads = self.parameters.loads
        self.rotor_loads = _split_loads(loads.delta_m_load, loads.m_load_common)

    def state(self) -> SimulationState:
        """A copy of the state: restored by ``set_state``, the next steps repeat these steps bit for bit."""
        return SimulationState(self.t, self.y.copy(), self.omega_s, self.setpoint, self.rotor_loads.copy())

    def set_state(self, state: SimulationState) -> None:
        """Continue from ``state`` (from ``state()``, or made: e.g. scenario.InitialState); the parameters are kept.

        Raises InputError naming the field and its allowed range (the state is left as it was): t and
        y finite, y of N_STATE values, omega_s and the setpoint in [0, omega_max], the loads as set_rotor_loads.
        """
        y = np.array(state.y, dtype=float)
        if y.shape != (N_STATE,) or not np.all(np.isfinite(y)):
            bad = np.flatnonzero(~np.isfinite(y))[:1].tolist() if y.shape == (N_STATE,) else []
            found = f"y[{bad[0]}] = {y[bad[0]]}" if bad else f"shape {y.shape}"
            raise InputError(f"state y: expected {N_STATE} finite numbers (q, u of equations.py), got {found}")
        if not (isinstance(state.t, (int, float)) and math.isfinite(state.t)):
            raise InputError(f"state t = {state.t!r} s is out of range: expected a finite time")
        omega_max = self.parameters.omega_max
        if not (isinstance(state.omega_s, (int, float)) and math.isfinite(state.omega_s)
                and 0.0 <= state.omega_s <= omega_max):
            raise InputError(f"state omega_s = {state.omega_s!r} rad/s is out of range: "
                             f"allowed [0, {omega_max:.6g}] rad/s")
        loads = np.array(state.rotor_loads, dtype=float).reshape(-1)
        if loads.shape != (2,):
            raise InputError(f"state rotor_loads = {state.rotor_loads!r}: expected 2 values (M_load1, M_load2) [N m]")
        previous = self.setpoint, self.rotor_loads
        try:
            self.set_speed_setpoint(state.setpoint)
            self.set_rotor_loads(*loads.tolist())
        except InputError:
            self.setpoint, self.rotor_loads = previous
            raise
        self.t, self.y, self.omega_s = float(state.t), y, float(state.omega_s)

    # --- inputs -------------------------------------------------------------------------
    def set_speed_setpoint(self, omega_s: float) -> None:
        """Inverter setpoint as synchronous speed omega_s = 2 pi f / p [rad/s]."""
        omega_max = self.parameters.omega_max
        if not (isinstance(omega_s, (int, float)) and math.isfinite(omega_s) and 0.0 <= omega_s <= omega_max):
            raise InputError(f"speed_setpoint = {omega_s!r} rad/s is out of range: allowed [0, {omega_max:.6g}] rad/s")
        self.setpoint = float(omega_s)

    def set_loads(self, delta_m_load: float, m_load_common: float | None = None) -> None:
        """Differential load dM (eq 4.5) and, optionally, a new common-mode load [N m]."""
        common = self.common_load if m_load_common is None else m_load_common
        _check_load("delta_m_load", delta_m_load)
        _check_load("m_load_common", common)
        self.rotor_loads = _split_loads(delta_m_load, common)

    def set_rotor_loads(self, m_load1: float, m_load2: float) -> None:
        """Per-rotor load torques opposing rotation [N m]."""
        _check_load("m_load1", m_load1)
        _check_load("m_load2", m_load2)
        self.rotor_loads = np.array([float(m_load1), float(m_load2)])

    @property
    def rotor_speeds(self) -> np.ndarray:
        """(omega_1, omega_2): the rotor speeds relative to the trough [rad/s] (a copy)."""
        return self.y[eq.N_DOF + eq.PHI1:eq.N_DOF + eq.PHI2 + 1].copy()

    @property
    def common_load(self) -> float:
        return float(0.5 * (self.rotor_loads[0] + self.rotor_loads[1]))

    # --- stepping -----------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance n fixed steps of dt."""
        y, omega_s, p, dt = self.y, self.omega_s, self.packed, self.dt
        if self.path == "fast":
            y = y.copy()
            omega_s, finite = fast.rk4_steps(y, omega_s, self.setpoint, self.rotor_loads, p, dt, int(n), self._work)
        else:
            for _ in range(n):
                y, omega_s = rk4_step(y, omega_s, self.setpoint, self.rotor_loads, p, dt)
            finite = np.all(np.isfinite(y))
        if not finite:
            raise FloatingPointError(f"the model diverged at t = {self.t:.6g} s; state kept at the last finite step")
        self.y, self.omega_s = y, omega_s
        self.t += n * dt

    def step_sampled(self, n: int, first: int, every: int) -> np.ndarray:
        """Advance n steps as ``step`` and return point P's IMU after steps first, first + every, ... <= n (counted
        from 1): rows (Sample.imu_specific_force, imu_angular_velocity, imu_orientation), 10 numbers each."""
        count = max(0, (n - first) // every + 1)
        truth = np.empty((count, 10))
        if self.path == "reference":
            t, done = self.t, 0
            for row, due in enumerate(range(first, n + 1, every)):
                self.step(due - done)
                sample, done = self.sample(), due
                truth[row] = (*sample.imu_specific_force, *sample.imu_angular_velocity, *sample.imu_orientation)
            self.step(n - done)
            self.t = t + n * self.dt   # as one call of step
            return truth
        y = self.y.copy()
        omega_s, finite, _ = fast.rk4_steps_sampled(y, self.omega_s, self.setpoint, self.rotor_loads, self.packed,
                                                    self.dt, int(n), self._work, int(first), int(every),
                                                    self.point_p, self.gravity, np.empty(fast.OUTPUT_SIZE), truth)
        if not finite:
            raise FloatingPointError(f"the model diverged at t = {self.t:.6g} s; state kept at the last finite step")
        self.y, self.omega_s = y, omega_s
        self.t += n * self.dt
        return truth

    # --- outputs ------------------------------------------------------------------------
    def sample(self) -> Sample:
        """Outputs at the current instant (accelerations from the equations of motion, on this path)."""
        state = self.y.copy()  # the fast path advances self.y in place: the sample keeps its own copy
        q, u = state[:eq.N_DOF], state[eq.N_DOF:]
        if self.path == "fast":  # one compiled call (the node samples 100 times a second)
            out = np.empty(fast.OUTPUT_SIZE)
            finite = fast.outputs_into(state, self.omega_s, self.rotor_loads, self.packed, self.point_p,
                                       self.gravity, out)
            u_dot, point, m_el = out[eq.N_DOF:N_STATE], out[N_STATE:fast.OUTPUT_M_EL], out[fast.OUTPUT_M_EL:]
        else:
            y_dot = derivative(state, self.omega_s, self.rotor_loads, self.packed)
            u_dot, m_el = y_dot[eq.N_DOF:], motor_torques(u, self.omega_s, self.packed)
            point = np.empty(19)
            kinematics.body_point(self.point_p, self.gravity, q[:6], u[:6], u_dot[:6], point)
            finite = bool(np.isfinite(y_dot).all() and np.isfinite(q).all() and np.isfinite(point).all())
        phi = q[6:]
        return Sample(
            t=self.t, phi=phi, omega=u[6:], m_el=m_el,
            rotor_loads=self.rotor_loads.copy(), alpha=wrap_angle(phi[1] - phi[0]),
            omega_s=self.omega_s, setpoint=self.setpoint,
            body=q[:6], body_velocity=u[:6], body_acceleration=u_dot[:6],
            point_position=point[0:3], point_velocity=point[3:6], point_acceleration=point[6:9],
            imu_specific_force=point[9:12], imu_angular_velocity=point[12:15], imu_orientation=point[15:19],
            finite=bool(finite))


def _split_loads(delta_m_load: float, m_load_common: float) -> np.ndarray:
    """eq 4.5: M_load1 = common + dM/2, M_load2 = common - dM/2."""
    return np.array([m_load_common + 0.5 * delta_m_load, m_load_common - 0.5 * delta_m_load])


LOAD_LIMIT = 1e3  # [N m], as parameters.LoadParameters


def _check_load(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and abs(value) <= LOAD_LIMIT):
        raise InputError(f"{name} = {value!r} N m is out of range: allowed [-{LOAD_LIMIT:g}, {LOAD_LIMIT:g}] N m")


def _finite_vector(name: str, values, size: int, unit: str = "m") -> np.ndarray:
    try:
        array = np.asarray(values, dtype=float).reshape(size)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} = {values!r}: expected {size} numbers [{unit}]") from None
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"{name} = {values!r}: expected {size} finite numbers [{unit}]")
    return array
