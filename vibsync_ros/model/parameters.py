"""The twin's parameter set: one typed, frozen, validated source of truth.

Symbols follow the paper (Table 1, eqs 2.1-2.16) and docs/model.md; every
field carries its SI unit and allowed range in its metadata, which the YAML loader,
the ROS parameter descriptors and the error messages all read.

Frame (docs/model.md, Fig. 3b): x transverse to the trough, y along the trough (the
conveying direction), z along the rotor axes (vertical: the synchronization plane is
perpendicular to the trough's vertical working plane). Rotor 1 is mounted at
(+zeta10, xi10, eta10), rotor 2 at (-zeta10, xi10, eta10) relative to C, with
xi10 = L cos(beta), zeta10 = L sin(beta).
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

INF = math.inf


class ParameterError(ValueError):
    """A parameter file or value that cannot be used; the message names the field."""


ROTORS = 2
"""Per-rotor fields hold one value for rotor (vibrator, motor) 1 and one for rotor 2."""
AXES = 3
"""Per-axis fields hold one value for each sensor axis x, y, z."""


def _param(unit: str, low: float, high: float, doc: str, *, runtime: bool = False,
           low_open: bool = False, integer: bool = False, default=dataclasses.MISSING):
    """Field metadata: SI unit, allowed range [low, high] (or (low, high]), description; required unless ``default``.

    ``runtime`` marks a value that may change while the simulation runs (the node
    exposes the others read-only). ``size`` (0 here: a scalar), ``per_rotor`` (False here) and ``element``
    (int or float) let generic code tell a scalar from a per-rotor or per-axis field (``_rotor_param``,
    ``_axes_param``).
    """
    return field(default=default, metadata=dict(unit=unit, low=low, high=high, doc=doc, runtime=runtime,
                                                low_open=low_open, integer=integer, per_rotor=False, size=0,
                                                element=int if integer else float))


def _rotor_param(element: type, default: tuple, unit: str, doc: str, low: float = 0.0, high: float = 1.0, *,
                 low_open: bool = False):
    """A per-rotor field: a tuple (rotor 1, rotor 2) of ``element`` (bool or float), run-time, default ``default``.

    Metadata as ``_param`` with per_rotor=True, size=ROTORS; each float element must lie in [low, high] (or
    (low, high]).
    """
    return field(default=default, metadata=dict(unit=unit, low=low, high=high, doc=doc, runtime=True,
                                                low_open=low_open, integer=False, per_rotor=True, size=ROTORS,
                                                element=element))


def _axes_param(unit: str, low: float, high: float, doc: str):
    """A per-axis field: a tuple (x, y, z) of floats, each in [low, high], default zero, start-up only (size=AXES)."""
    return field(default=(0.0,) * AXES, metadata=dict(unit=unit, low=low, high=high, doc=doc, runtime=False,
                                                      low_open=False, integer=False, per_rotor=False, size=AXES,
                                                      element=float))


@dataclass(frozen=True)
class ConveyorParameters:
    """Body, vibrators and diagonal suspension (Table 1, eq 2.5, eq 2.10)."""

    m_k: float = _param("kg", 0.0, 1e6, "mass of the trough body", low_open=True)
    m_w: float = _param("kg", 0.0, 1e4, "mass of one vibrator (rotating unbalance)", low_open=True)
    J_xi: float = _param("kg m^2", 0.0, 1e6, "body moment of inertia about xi (body y axis, theta)", low_open=True)
    J_eta: float = _param("kg m^2", 0.0, 1e6, "body moment of inertia about eta (body z axis, Psi)", low_open=True)
    J_zeta: float = _param("kg m^2", 0.0, 1e6, "body moment of inertia about zeta (body x axis, phi)", low_open=True)
    J_w: float = _param("kg m^2", 0.0, 1e3, "vibrator moment of inertia about its own axis, about its centre of mass")
    J_xy: float = _param("kg m^2", 0.0, 1e3, "vibrator moment of inertia about a transverse axis")
    e: float = _param("m", 0.0, 1.0, "eccentricity of the vibrator mass", low_open=True)
    L: float = _param("m", 0.0, 10.0, "distance of the rotor axes from C in the synchronization plane")
    beta: float = _param("rad", 0.0, math.pi / 2,
                         "angle of the mounting point: xi10 = L cos(beta), zeta10 = L sin(beta)")
    eta10: float = _param("m", -10.0, 10.0, "offset of the synchronization plane along z (negative: below C)")
    k_x: float = _param("N/m", 0.0, 1e10, "suspension stiffness along x", runtime=True)
    k_y: float = _param("N/m", 0.0, 1e10, "suspension stiffness along y", runtime=True)
    k_z: float = _param("N/m", 0.0, 1e10, "suspension stiffness along z", runtime=True)
    k_psi: float = _param("N m/rad", 0.0, 1e10, "suspension stiffness in Psi (about z)", runtime=True)
    k_theta: float = _param("N m/rad", 0.0, 1e10, "suspension stiffness in theta (about y)", runtime=True)
    k_phi: float = _param("N m/rad", 0.0, 1e10, "suspension stiffness in phi (about x)", runtime=True)
    damping_ratio_x: float = _param("1", 0.0, 2.0, "relative damping of x: b_x = 2 ratio sqrt(k_x m_k*)", runtime=True)
    damping_ratio_y: float = _param("1", 0.0, 2.0, "relative damping of y: b_y = 2 ratio sqrt(k_y m_k*)", runtime=True)
    damping_ratio_z: float = _param("1", 0.0, 2.0, "relative damping of z: b_z = 2 ratio sqrt(k_z m_k*)", runtime=True)
    damping_ratio_psi: float = _param("1", 0.0, 2.0, "relative damping of Psi: b = 2 ratio sqrt(k_psi J_eta*)",
                                      runtime=True)
    damping_ratio_theta: float = _param("1", 0.0, 2.0, "relative damping of theta: b = 2 ratio sqrt(k_theta J_theta*)",
                                        runtime=True)
    damping_ratio_phi: float = _param("1", 0.0, 2.0, "relative damping of phi: b = 2 ratio sqrt(k_phi J_phi*)",
                                      runtime=True)

    @property
    def xi10(self) -> float:
        """Mounting coordinate along y (docs/model.md: xi10 = L cos beta) [m]."""
        return self.L * math.cos(self.beta)

    @property
    def zeta10(self) -> float:
        """Mounting coordinate along x (docs/model.md: zeta10 = L sin beta) [m]."""
        return self.L * math.sin(self.beta)

    @property
    def m_k_star(self) -> float:
        """m_k* = m_k + 2 m_w (eq 2.16 as reconstructed in docs/model.md) [kg]."""
        return self.m_k + 2.0 * self.m_w

    @property
    def J_eta_star(self) -> float:
        """J_eta* = J_eta + 2 m_w (L^2 + e^2) (eq 2.16, docs/model.md) [kg m^2]."""
        return self.J_eta + 2.0 * self.m_w * (self.L ** 2 + self.e ** 2)

    @property
    def J_theta_star(self) -> float:
        """Mean inertia of the theta coordinate: J_xi + 2 J_xy + 2 m_w (eta10^2 + zeta10^2 + e^2/2) [kg m^2]."""
        return self.J_xi + 2.0 * self.J_xy + 2.0 * self.m_w * (self.eta10 ** 2 + self.zeta10 ** 2 + self.e ** 2 / 2)

    @property
    def J_phi_star(self) -> float:
        """Mean inertia of the phi coordinate: J_zeta + 2 J_xy + 2 m_w (eta10^2 + xi10^2 + e^2/2) [kg m^2]."""
        return self.J_zeta + 2.0 * self.J_xy + 2.0 * self.m_w * (self.eta10 ** 2 + self.xi10 ** 2 + self.e ** 2 / 2)

    def stiffness(self) -> tuple[float, ...]:
        """Diagonal suspension stiffness (k_x, k_y, k_z, k_psi, k_theta, k_phi) of eq 2.5."""
        return (self.k_x, self.k_y, self.k_z, self.k_psi, self.k_theta, self.k_phi)

    def damping(self) -> tuple[float, ...]:
        """Damping coefficients b of eq 2.10 from the relative damping: b = 2 ratio sqrt(k m*)."""
        inertia = (self.m_k_star, self.m_k_star, self.m_k_star,
                   self.J_eta_star, self.J_theta_star, self.J_phi_star)
        ratios = (self.damping_ratio_x, self.damping_ratio_y, self.damping_ratio_z,
                  self.damping_ratio_psi, self.damping_ratio_theta, self.damping_ratio_phi)
        return tuple(2.0 * r * math.sqrt(k * m) for r, k, m in zip(ratios, self.stiffness(), inertia))


@dataclass(frozen=True)
class MotorParameters:
    """One induction vibromotor, static Kloss characteristic (docs/model.md); both motors are alike."""

    pole_pairs: int = _param("1", 1, 12, "pole pairs p: synchronous speed omega_s = 2 pi f / p", integer=True)
    rated_torque: float = _param("N m", 0.0, 1e4, "rated torque M_n (eq 4.4)", low_open=True, runtime=True)
    rated_slip: float = _param("1", 0.0, 0.5, "rated slip s_n at base frequency", low_open=True, runtime=True)
    breakdown_torque_ratio: float = _param("1", 1.0, 10.0, "breakdown torque M_k / M_n", low_open=True, runtime=True)
    friction: float = _param("N m s/rad", 0.0, 10.0, "viscous bearing loss of one rotor relative to the trough",
                             runtime=True)

    @property
    def breakdown_torque(self) -> float:
        """M_k = ratio M_n [N m] (constant below the base frequency under V/f control)."""
        return self.breakdown_torque_ratio * self.rated_torque

    @property
    def breakdown_slip(self) -> float:
        """Kloss breakdown slip s_k at base frequency, from M_n = 2 M_k/(s_n/s_k + s_k/s_n)."""
        ratio = self.breakdown_torque_ratio
        return self.rated_slip * (ratio + math.sqrt(ratio ** 2 - 1.0))


@dataclass(frozen=True)
class InverterParameters:
    """The frequency inverter that feeds both motors (V/f below base frequency)."""

    base_frequency: float = _param("Hz", 0.0, 400.0, "base (rated) frequency f_n", low_open=True)
    max_frequency: float = _param("Hz", 0.0, 800.0, "highest frequency the inverter accepts", low_open=True)
    ramp_up: float = _param("rad/s^2", 0.0, 1e5, "limit on the rise of the synchronous speed omega_s", low_open=True,
                            runtime=True)
    ramp_down: float = _param("rad/s^2", 0.0, 1e5, "limit on the fall of the synchronous speed omega_s",
                              low_open=True, runtime=True)
    omega_setpoint: float = _param("rad/s", 0.0, 1e4, "initial setpoint as synchronous speed omega_s = 2 pi f / p",
                                   runtime=True)


@dataclass(frozen=True)
class LoadParameters:
    """Load torques on the rotor shafts (eq 4.5): M_load_i = common +- dM/2 on rotor 1, 2.

    A positive M_load_i resists rotor i like dry friction: it opposes its rotation relative to the trough,
    cannot accelerate it, and at standstill holds it against up to M_load_i. A negative one aids the rotor
    in its forward direction and acts as it is (eq 4.5 gives rotor 2 the aiding -dM/2). drive.py.
    """

    delta_m_load: float = _param("N m", -1e3, 1e3, "differential load: M_load1 = +dM/2, M_load2 = -dM/2 (eq 4.5); "
                                 "positive M_load_i resists rotor i (dry friction), negative aids it", runtime=True)
    m_load_common: float = _param("N m", -1e3, 1e3, "common-mode load added to both rotors (positive: resisting)",
                                  runtime=True)


@dataclass(frozen=True)
class FaultParameters:
    """What goes wrong on a real conveyor (issue 14), per rotor (1, 2); healthy by default, all run-time.

    The model reads them through ``equations.pack``: motor i's torque is 0 while it has no supply
    (the rotor coasts on its bearing loss; with the supply back it runs on the inverter's present
    frequency again); vibrator i's mass m_w at radius e is scaled by its unbalance factor (its
    unbalance m_w e and its inertia m_w e^2 with it; J_w, J_xy and the suspension's dampers stay);
    the factors of motor i scale its rated torque M_n (hence M_k) and its rated slip s_n (hence s_k).
    """

    motor_supply: tuple[bool, bool] = _rotor_param(
        bool, (True, True), "1", "motor i has its supply (false: no torque, the rotor coasts)")
    bearing_loss: tuple[float, float] = _rotor_param(
        float, (0.0, 0.0), "N m s/rad", "additional viscous bearing loss of rotor i, on top of motor.friction",
        0.0, 10.0)
    unbalance_factor: tuple[float, float] = _rotor_param(
        float, (1.0, 1.0), "1",
        "scales vibrator i's mass m_w at radius e, so its unbalance m_w e (material build-up > 1, a lost weight < 1)",
        0.0, 5.0, low_open=True)
    rated_torque_factor: tuple[float, float] = _rotor_param(
        float, (1.0, 1.0), "1", "scales motor i's rated torque M_n and with it its breakdown torque M_k", 0.1, 10.0)
    rated_slip_factor: tuple[float, float] = _rotor_param(
        float, (1.0, 1.0), "1", "scales motor i's rated slip s_n and with it its breakdown slip s_k", 0.1, 10.0)

    def active(self) -> tuple[str, ...]:
        """The faults that differ from healthy, e.g. ('motor_supply[2] = false', 'bearing_loss[1] = 0.01 N m s/rad')."""
        healthy = FaultParameters()
        found = []
        for f in dataclasses.fields(self):
            for rotor, (value, normal) in enumerate(zip(getattr(self, f.name), getattr(healthy, f.name)), start=1):
                if value != normal:
                    text = str(value).lower() if f.metadata["element"] is bool else f"{value:g} {f.metadata['unit']}"
                    found.append(f"{f.name}[{rotor}] = {text}")
        return tuple(found)


@dataclass(frozen=True)
class ImuParameters:
    """The trough IMU at point P as a real sensor (model/imu.py): its own rate and its errors; ideal by default.

    Per sample and axis the reading is quantize(saturate(true + bias + noise)): white noise of standard
    deviation density sqrt(rate / 2) (the density is one-sided, as data sheets give it, over the band up to
    the Nyquist frequency rate / 2), clipped to +-range (full scale), rounded to a multiple of the resolution
    (one LSB; 0: not rounded). A sample is lost with dropout_probability. The defaults are an ideal sensor at
    the state topics' rate: no noise, no bias, a full scale no conveyor reaches, no rounding; its readings are
    the model's specific force and angular velocity bit for bit, with the state samples.
    """

    rate: float = _param("Hz", 0.0, 10000.0, "sample rate; 0: the rate of the state topics (publish_rate, "
                         "vibsync-sim's output rate); its period is rounded to whole model steps (at most 1 / dt: a "
                         "2 kHz IMU needs dt <= 0.5 ms)", default=0.0)
    accel_noise_density: float = _param("m/s^2/sqrt(Hz)", 0.0, 10.0, "white-noise density of the accelerometer "
                                        "(one-sided)", default=0.0)
    gyro_noise_density: float = _param("rad/s/sqrt(Hz)", 0.0, 10.0, "white-noise density of the gyroscope "
                                       "(one-sided)", default=0.0)
    accel_bias: tuple[float, float, float] = _axes_param("m/s^2", -1e3, 1e3, "constant bias of the accelerometer")
    gyro_bias: tuple[float, float, float] = _axes_param("rad/s", -100.0, 100.0, "constant bias of the gyroscope")
    accel_range: float = _param("m/s^2", 0.0, 1e6, "accelerometer full scale: readings saturate at +-range",
                                low_open=True, default=1e6)
    gyro_range: float = _param("rad/s", 0.0, 1e4, "gyroscope full scale: readings saturate at +-range",
                               low_open=True, default=1e4)
    accel_resolution: float = _param("m/s^2", 0.0, 100.0, "accelerometer quantization step (one LSB); 0: none",
                                     default=0.0)
    gyro_resolution: float = _param("rad/s", 0.0, 10.0, "gyroscope quantization step (one LSB); 0: none",
                                    default=0.0)
    dropout_probability: float = _param("1", 0.0, 0.99, "probability that a sample is lost (not published)",
                                        default=0.0)
    seed: int = _param("1", 0, 2 ** 31 - 1, "seed of the noise and the dropouts (the same seed, the same errors)",
                       integer=True, default=0)


@dataclass(frozen=True)
class Parameters:
    """The complete parameter set of one conveyor twin (``faults`` healthy, ``imu`` ideal unless given)."""

    conveyor: ConveyorParameters
    motor: MotorParameters
    inverter: InverterParameters
    loads: LoadParameters
    faults: FaultParameters = FaultParameters()
    imu: ImuParameters = ImuParameters()

    @property
    def omega_base(self) -> float:
        """Synchronous speed at base frequency, 2 pi f_n / p [rad/s]."""
        return 2.0 * math.pi * self.inverter.base_frequency / self.motor.pole_pairs

    @property
    def omega_max(self) -> float:
        """Highest synchronous speed the inverter accepts [rad/s]."""
        return 2.0 * math.pi * self.inverter.max_frequency / self.motor.pole_pairs

    def replace(self, section: str, **changes: Any) -> "Parameters":
        """A copy with ``changes`` applied to ``section``, validated."""
        current = dataclasses.asdict(getattr(self, section))
        current.update(changes)
        return dataclasses.replace(self, **{section: _build_section(section, current)})


SECTIONS: dict[str, type] = {
    "conveyor": ConveyorParameters,
    "motor": MotorParameters,
    "inverter": InverterParameters,
    "loads": LoadParameters,
    "faults": FaultParameters,
    "imu": ImuParameters,
}
OPTIONAL_SECTIONS = ("faults", "imu")
"""Sections a parameter file may leave out (every field has a default: healthy)."""


def describe(section: str, name: str) -> dict:
    """Unit, range, description, run-time flag, per_rotor flag and element type of one field (UIs, ROS descriptors)."""
    for f in dataclasses.fields(SECTIONS[section]):
        if f.name == name:
            return dict(f.metadata)
    raise ParameterError(f"unknown parameter '{section}.{name}'")


def _range_text(meta: Mapping) -> str:
    if meta["element"] is bool:
        return "true or false"
    left = "(" if meta["low_open"] else "["
    return f"{left}{meta['low']:g}, {meta['high']:g}] {meta['unit']}"


def check_value(section: str, name: str, value: Any) -> float | int | tuple:
    """The value as float, int or (per-rotor) tuple, or ParameterError naming the field and allowed range."""
    meta = describe(section, name)
    key = f"{section}.{name}"
    size = meta["size"]
    if not size:
        return _check_number(key, meta, value)
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) != size:
        items = "rotor 1, rotor 2" if meta["per_rotor"] else "x, y, z"
        raise ParameterError(f"{key} = {value!r}: expected {size} values ({items}), each "
                             f"{'true or false' if meta['element'] is bool else 'in ' + _range_text(meta)}")
    if meta["element"] is bool:
        for i, v in enumerate(value, start=1):
            if not isinstance(v, bool):
                raise ParameterError(f"{key}[{i}] = {v!r}: expected true or false")
        return tuple(value)
    return tuple(_check_number(f"{key}[{i}]", meta, v) for i, v in enumerate(value, start=1))


def _check_number(key: str, meta: Mapping, value: Any) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key} = {value!r}: expected a number in {_range_text(meta)}")
    if meta["integer"]:
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f"{key} = {value!r}: expected an integer in {_range_text(meta)}")
        value = int(value)
    else:
        value = float(value)
    low_ok = value > meta["low"] if meta["low_open"] else value >= meta["low"]
    if not (math.isfinite(value) and low_ok and value <= meta["high"]):
        raise ParameterError(f"{key} = {value!r} is out of range: allowed {_range_text(meta)}")
    return value


def _build_section(section: str, values: Mapping[str, Any]):
    cls = SECTIONS[section]
    fields = dataclasses.fields(cls)
    names = [f.name for f in fields]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(section + '.' + u for u in unknown)}"
                             f"{did_you_mean(unknown[0], names, section)}; known in '{section}': {', '.join(names)}")
    missing = [f.name for f in fields if f.name not in values and f.default is dataclasses.MISSING]
    if missing:
        raise ParameterError(f"missing parameter(s) {', '.join(section + '.' + m for m in missing)}")
    instance = cls(**{n: check_value(section, n, values[n]) for n in names if n in values})
    _check_consistency(section, instance)
    return instance


def did_you_mean(name: str, known, prefix: str = "") -> str:
    """" (did you mean SECTION.NAME?)" for the known name closest to a mistyped one, or "" if none is close."""
    import difflib

    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {prefix + '.' if prefix else ''}{close[0]}?)" if close else ""


def _check_consistency(section: str, instance) -> None:
    """Cross-field rules that a single range cannot express."""
    if section == "inverter" and instance.max_frequency < instance.base_frequency:
        raise ParameterError(f"inverter.max_frequency = {instance.max_frequency:g} Hz must be at least "
                             f"inverter.base_frequency = {instance.base_frequency:g} Hz")


def from_dict(data: Mapping[str, Any], source: str = "parameters") -> Parameters:
    """Validate a nested mapping {section: {name: value}} into Parameters."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: expected a mapping of sections {', '.join(SECTIONS)}")
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ParameterError(f"{source}: unknown section(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    built = {}
    for section in SECTIONS:
        values = data.get(section)
        if values is None and section in OPTIONAL_SECTIONS:
            values = {}
        if not isinstance(values, Mapping):
            raise ParameterError(f"{source}: section '{section}' is missing or not a mapping")
        try:
            built[section] = _build_section(section, values)
        except ParameterError as error:
            raise ParameterError(f"{source}: {error}") from None
    parameters = Parameters(**built)
    if parameters.inverter.omega_setpoint > parameters.omega_max:
        raise ParameterError(f"{source}: inverter.omega_setpoint = {parameters.inverter.omega_setpoint:g} rad/s "
                             f"is out of range: allowed [0, {parameters.omega_max:g}] rad/s (max_frequency)")
    return parameters


def to_dict(parameters: Parameters) -> dict[str, dict[str, Any]]:
    """The nested mapping that ``from_dict`` reads back (per-rotor values as lists, as YAML and ROS write them)."""
    return {section: {name: list(value) if isinstance(value, tuple) else value
                      for name, value in dataclasses.asdict(getattr(parameters, section)).items()}
            for section in SECTIONS}


# --- YAML presets -------------------------------------------------------------------------

def config_dir() -> Path:
    """config/ that belongs to this copy of the package.

    In order: the source tree's (editable install, PYTHONPATH), the install prefix's
    share/vibsync_ros/config (pip into a venv or prefix, colcon's install/vibsync_ros,
    a Debian-style /opt/ros/<distro>), then the ament index (AMENT_PREFIX_PATH).
    """
    here = Path(__file__).resolve()
    source_root = here.parents[2]
    if (source_root / "package.xml").is_file() and (source_root / "config" / "presets").is_dir():
        return source_root / "config"
    for prefix in here.parents[2:]:  # <prefix>/lib/python3.X/site-packages/vibsync_ros/model/
        candidate = prefix / "share" / "vibsync_ros" / "config"
        if candidate.is_dir():
            return candidate
    try:
        from ament_index_python.packages import get_package_share_directory  # optional

        share = Path(get_package_share_directory("vibsync_ros")) / "config"
        if share.is_dir():
            return share
    except Exception:  # not in an ament environment (ImportError, PackageNotFoundError, ...)
        pass
    raise ParameterError("cannot find the vibsync_ros config/ directory: neither beside the source tree, "
                         "nor in <prefix>/share/vibsync_ros/config, nor in the ament index (AMENT_PREFIX_PATH)")


def preset_names() -> list[str]:
    """Names of the shipped presets (config/presets/*.yaml)."""
    return sorted(p.stem for p in (config_dir() / "presets").glob("*.yaml") if not p.stem.startswith("_"))


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e5 and 1.68e5 as floats (YAML 1.2), as engineers write them."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def yaml_error(path, error: yaml.YAMLError) -> str:
    """One line for a YAML syntax error: ``FILE:LINE:COLUMN: malformed YAML: problem (context at line N)``."""
    mark = getattr(error, "problem_mark", None)
    where = f"{path}:{mark.line + 1}:{mark.column + 1}" if mark is not None else str(path)
    problem = getattr(error, "problem", None) or str(error).splitlines()[0]
    context, context_mark = getattr(error, "context", None), getattr(error, "context_mark", None)
    if context and context_mark is not None:
        problem += f" ({context} at line {context_mark.line + 1})"
    return f"{where}: malformed YAML: {problem}"


def read_yaml(path: Path) -> dict:
    """The mapping in a YAML file (1e5 read as a float); ParameterError naming the file if it is malformed,
    unreadable or not a mapping."""
    try:
        data = yaml.load(path.read_text(), Loader=_Loader)
    except yaml.YAMLError as error:
        raise ParameterError(yaml_error(path, error)) from None
    except OSError as error:
        raise ParameterError(f"{path}: cannot read: {error.strerror}") from None
    if not isinstance(data, dict):
        raise ParameterError(f"{path}: expected a mapping at the top level")
    return data


_KEY_PATH = re.compile(r"[A-Za-z_]\w*(?:\[\d+\])*(?:\.[A-Za-z_]\w*(?:\[\d+\])*)*")


def key_lines(text: str) -> dict[str, int]:
    """The line (from 1) of every key in a YAML document, by its path: ``conveyor.k_x``, ``setpoint[0].omega_s``."""
    lines: dict[str, int] = {}

    def walk(node, prefix: str) -> None:
        if isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                if isinstance(key, yaml.ScalarNode):
                    path = f"{prefix}.{key.value}" if prefix else str(key.value)
                    lines.setdefault(path, key.start_mark.line + 1)
                    walk(value, path)
        elif isinstance(node, yaml.SequenceNode):
            for index, item in enumerate(node.value):
                lines.setdefault(f"{prefix}[{index}]", item.start_mark.line + 1)
                walk(item, f"{prefix}[{index}]")

    try:
        walk(yaml.compose(text, Loader=_Loader), "")
    except yaml.YAMLError:
        pass
    return lines


def located(path: Path, error: ParameterError) -> ParameterError:
    """``error`` ("PATH: message") as "PATH:LINE: message", LINE that of the first key the message names.

    A key named in the message matches the file's key of the same path or one that ends with it
    (``conveyor.kx`` is ``overrides.conveyor.kx`` in a scenario). Unchanged where none matches.
    """
    message = str(error)
    prefix = f"{path}: "
    if not message.startswith(prefix):
        return error
    try:
        lines = key_lines(Path(path).read_text())
    except OSError:
        return error
    rest = message[len(prefix):]
    candidates = sorted(_KEY_PATH.findall(rest), key=lambda key: -key.count("."))   # the most specific first
    for candidate in candidates:
        found = [line for key, line in lines.items() if key == candidate or key.endswith("." + candidate)]
        if found:
            return type(error)(f"{path}:{min(found)}: {rest}")
    return error
def check_keys(data: Mapping, path: str, allowed, required=(), error: type[ParameterError] = ParameterError) -> None:
    """Raise ``error`` naming the unknown keys of the mapping at ``path`` (with the allowed ones) or the missing
    required ones, e.g. "unknown key(s) initial.omega3; allowed: phi1, phi2, ...". path "" is the top level."""
    prefix = f"{path}." if path else ""
    unknown = sorted(str(k) for k in data if k not in allowed)
    if unknown:
        raise error(f"unknown key(s) {', '.join(prefix + k for k in unknown)}; allowed: {', '.join(allowed)}")
    missing = [k for k in required if k not in data]
    if missing:
        raise error(f"missing key(s) {', '.join(prefix + k for k in missing)}")


def _merge(base: dict, override: Mapping) -> dict:
    merged = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = value
    return merged


def _resolve(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """A parameter file with its ``inherits:`` chain merged in (parents are shipped presets, by name)."""
    if path in chain:
        raise ParameterError(f"{path}: 'inherits' forms a cycle")
    data = read_yaml(path)
    parent = data.pop("inherits", None)
    if parent is None:
        return data
    if not isinstance(parent, str):
        raise ParameterError(f"{path}: 'inherits' must name a preset, got {parent!r}")
    parent_path = _preset_path(parent, config_dir() / "presets")
    return _merge(_resolve(parent_path, chain + (path,)), data)


def _preset_path(name: str, folder: Path) -> Path:
    path = folder / f"{name}.yaml"
    if not path.is_file():
        available = ", ".join(sorted(p.stem for p in folder.glob("*.yaml")))
        raise ParameterError(f"unknown preset '{name}'; available: {available}")
    return path


def load_file(path: str | Path) -> Parameters:
    """Parameters from a YAML file (it may inherit a shipped preset by name); an error names the file and line."""
    try:
        return from_dict(_resolve(Path(path)), source=str(path))
    except ParameterError as error:
        raise located(Path(path), error) from None


def load_preset(name: str) -> Parameters:
    """Parameters of a shipped preset, e.g. ``load_preset("table1_5b_7c")`` (``_common`` is no preset: they
    inherit it)."""
    if name not in preset_names():
        raise ParameterError(f"unknown preset '{name}'; available: {', '.join(preset_names())}")
    path = _preset_path(name, config_dir() / "presets")
    return from_dict(_resolve(path), source=f"preset '{name}'")


DEFAULT_PRESET = "table1_5b_7c"
