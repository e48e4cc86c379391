"""The twin's four state messages kept serialized (CDR) and refilled in place at every publication.

Publishing a message object makes rclpy convert it field by field, after the Python code that filled
it; publishing bytes skips both. So each message is serialized once from the builders of interface.py,
the byte offsets of its changing numbers (the stamp, the FIELDS of messages.py) are found by writing sentinels
into it, and a publication writes the numbers of messages.py's value functions there with struct and publishes
a copy of the bytes.
test_state_messages.py holds the bytes equal to serialize_message of the builders' messages.
"""
from __future__ import annotations

import struct

from rclpy.serialization import serialize_message
from std_msgs.msg import Float64

from .. import messages as m
from ..model.simulation import Sample
from . import interface as ri


def array(path: str, size: int) -> list[str]:
    """The paths of the items of a float array field."""
    return [f"{path}[{i}]" for i in range(size)]


def vector(path: str, axes: str = "xyz") -> list[str]:
    """The paths of the axes of a Vector3 or Quaternion field."""
    return [f"{path}.{axis}" for axis in axes]


def _set(message, path: str, value) -> None:
    """Set the field at ``path`` (``a.b.c`` or ``a.b[i]``) of a message."""
    *parents, last = path.split(".")
    for name in parents:
        message = getattr(message, name)
    if last.endswith("]"):
        name, index = last[:-1].split("[")
        getattr(message, name)[int(index)] = value
    else:
        setattr(message, last, value)


class SerializedMessage:
    """One message as bytes, with the places of its stamp and of ``fields``: each a list of paths of floats that
    lie side by side in the serialized message (an array, a vector), written with one ``struct`` call."""

    STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: int32 sec, uint32 nanosec

    def __init__(self, message, fields: list[list[str]], stamped: bool = True):
        self.buffer = bytearray(serialize_message(message))
        self.places = [self._locate(message, paths) for paths in fields]
        self.stamp = self._locate_stamp(message) if stamped else None

    @staticmethod
    def _offset(message, path: str, sentinel: bytes, value) -> int:
        _set(message, path, value)
        offset = serialize_message(message).find(sentinel)
        _set(message, path, 0 if isinstance(value, int) else 0.0)
        if offset < 0:
            raise RuntimeError(f"cannot locate {path} in the serialized {type(message).__name__}")
        return offset

    def _locate(self, message, paths: list[str]) -> tuple[int, struct.Struct]:
        """(offset, struct) of the doubles at ``paths``, which must lie side by side."""
        offsets = [self._offset(message, path, struct.pack("<d", value), value)
                   for path, value in ((path, 1.2345678901234567e-300 * (n + 1)) for n, path in enumerate(paths))]
        if offsets != list(range(offsets[0], offsets[0] + 8 * len(offsets), 8)):
            raise RuntimeError(f"{paths}: not side by side in the serialized message")
        return offsets[0], struct.Struct(f"<{len(offsets)}d")

    def _locate_stamp(self, message) -> int:
        sec = self._offset(message, "header.stamp.sec", struct.pack("<i", 0x5A5A5A5A), 0x5A5A5A5A)
        if self._offset(message, "header.stamp.nanosec", struct.pack("<I", 0x5A5A5A5B), 0x5A5A5A5B) != sec + 4:
            raise RuntimeError("header.stamp: sec and nanosec not side by side in the serialized message")
        return sec

    def fill(self, stamp: tuple[int, int], *values) -> bytes:
        """The serialized message stamped ``stamp`` (sec, nanosec: messages.stamp_parts) and the ``fields`` set to
        ``values`` (sequences)."""
        buffer = self.buffer
        if self.stamp is not None:
            self.STAMP.pack_into(buffer, self.stamp, *stamp)
        for (offset, packer), numbers in zip(self.places, values):
            packer.pack_into(buffer, offset, *numbers)
        return bytes(buffer)


class StateMessages:
    """Serialized rotor_states, phase_difference, trough/accel and trough/imu of a twin (frames fixed)."""

    def __init__(self, sample: Sample, trough_frame_id: str, imu_frame_id: str,
                 imu_variances: tuple[float, float] = (ri.IMU_COVARIANCE, ri.IMU_COVARIANCE)):
        """``imu_variances``: the diagonals of trough/imu's linear_acceleration and angular_velocity covariances
        (the sensor's variances, model/imu.py; an ideal sensor's IMU_COVARIANCE)."""
        zero = ri.stamp(0.0)
        self.rotors = serialized(ri.rotor_states(sample, zero), m.ROTOR_FIELDS, m.rotor_values(sample))
        self.alpha = serialized(Float64(), m.PHASE_FIELDS, m.phase_values(sample), stamped=False)
        self.accel = serialized(ri.trough_accel(sample, zero, trough_frame_id), m.ACCEL_FIELDS, m.accel_values(sample))
        self.imu = serialized(ri.trough_imu(sample, zero, imu_frame_id, imu_variances), m.IMU_FIELDS,
                              m.imu_values(sample.imu_specific_force, sample.imu_angular_velocity,
                                           sample.imu_orientation))

    def serialize(self, sample: Sample, stamp: tuple[int, int]) -> tuple[bytes, bytes, bytes]:
        """(rotor_states, phase_difference, trough/accel) of ``sample`` stamped ``stamp`` (messages.stamp_parts);
        trough/imu is ``imu.fill(stamp, *messages.imu_values(...))`` of an IMU reading."""
        return (self.rotors.fill(stamp, *m.rotor_values(sample)), self.alpha.fill(stamp, *m.phase_values(sample)),
                self.accel.fill(stamp, *m.accel_values(sample)))


def serialized(message, fields, values, stamped: bool = True) -> SerializedMessage:
    """``message`` serialized, with the places of its ``fields`` (messages.py's (path, kind) pairs; ``values``:
    an example of their numbers, for the sizes of the arrays)."""
    return SerializedMessage(message, [array(path, len(numbers)) if kind == "array" else [path] if kind == "scalar"
                                       else vector(path, kind) for (path, kind), numbers in zip(fields, values)],
                             stamped)
