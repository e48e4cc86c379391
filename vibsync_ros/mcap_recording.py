"""ROS 2 MCAP files of the twin's topics, written without ROS (``pip install 'vibsync_ros[record]'``).

What rosbag2's MCAP storage plugin (``ros2 bag info``/``play``) and Foxglove read: the header's profile
"ros2"; per type a schema named by its resource name (``sensor_msgs/msg/Imu``) in encoding "ros2msg", holding
its complete definition (the .msg text, then each type it uses after a line of 80 '=' and ``MSG: pkg/Type``,
the name as the fields write it, which is what rosbag2's recorder writes (local_message_definition_source.cpp)
and what Foxglove's parser looks the fields' types up by); per topic a channel with message encoding "cdr"; each message
logged and published at its stamp (simulated time [ns]); chunks compressed with zstd, with the summary and
index records a reader seeks with. The .msg texts are Jazzy's, shipped in msg_definitions/.

``McapRecorder.write`` takes CDR bytes (what the twin publishes); ``write_message`` takes a mapping of the
message's fields (messages.py) and encodes it with mcap_ros2's encoder for the schema.
"""
from __future__ import annotations

import re
from pathlib import Path

DEFINITIONS = Path(__file__).with_name("msg_definitions")
"""One .msg per type the twin publishes or reads, and each type these use: <package>/msg/<Type>.msg (Jazzy)."""
SEPARATOR = "=" * 80
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}


def definition(type_name: str, folder: Path = DEFINITIONS) -> str:
    """The .msg text of ``type_name`` (``pkg/msg/Type``) in ``folder`` (``<folder>/pkg/msg/Type.msg``)."""
    package, _, name = type_name.split("/")
    return (folder / package / "msg" / f"{name}.msg").read_text()


def field_types(package: str, text: str) -> list[str]:
    """The message types (``pkg/msg/Type``) of the fields of a .msg text, in order, once each."""
    found = []
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2 or "=" in tokens[1]:   # not a field, or a constant
            continue
        base = re.sub(r"(<=\d+)?(\[.*\])?$", "", tokens[0])
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        owner, _, name = base.rpartition("/")
        resource = f"{owner or package}/msg/{name}"
        if resource not in found:
            found.append(resource)
    return found


def complete_definition(type_name: str, folder: Path = DEFINITIONS) -> str:
    """The ros2msg schema of ``type_name``: its .msg text, then every type it uses (depth first, once each)."""
    order, pending = [], [type_name]
    while pending:
        current = pending.pop(0)
        if current in order:
            continue
        order.append(current)
        pending[:0] = [t for t in field_types(current.split("/")[0], definition(current, folder)) if t not in order]
    parts = [definition(type_name, folder).rstrip("\n")]
    parts += [f"{SEPARATOR}\nMSG: {t.replace('/msg/', '/')}\n{definition(t, folder).rstrip(chr(10))}"
              for t in order[1:]]
    return "\n".join(parts) + "\n"


class McapRecorder:
    """An MCAP file being written: ``channel`` per topic, ``write`` / ``write_message`` per message, ``close``."""

    def __init__(self, path: str | Path):
        try:
            from mcap.well_known import MessageEncoding, Profile, SchemaEncoding
            from mcap.writer import CompressionType, Writer
        except ImportError as error:
            raise ImportError(f"recording to MCAP needs the mcap packages (pip install 'vibsync_ros[record]'): "
                              f"{error}") from None
        self._encodings = (SchemaEncoding.ROS2, MessageEncoding.CDR)
        self.path = Path(path)
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile=Profile.ROS2, library="vibsync_ros")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._encoders: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        """Messages written per topic."""

    def channel(self, topic: str, type_name: str) -> int:
        """The channel of ``topic`` (a fully qualified name) of type ``type_name``, registered on first use."""
        if topic in self._channels:
            return self._channels[topic][0]
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                type_name, self._encodings[0], complete_definition(type_name).encode())
        channel = self._writer.register_channel(topic, self._encodings[1], self._schemas[type_name])
        self._channels[topic] = (channel, type_name)
        self.counts[topic] = 0
        return channel

    def write(self, topic: str, time_ns: int, data: bytes) -> None:
        """One CDR-serialized message on a registered ``topic``, logged and published at ``time_ns``."""
        channel = self._channels[topic][0]
        self._writer.add_message(channel, log_time=time_ns, data=data, publish_time=time_ns,
                                 sequence=self.counts[topic])
        self.counts[topic] += 1

    def write_message(self, topic: str, time_ns: int, message) -> None:
        """One message given as a mapping of its fields (messages.py) on a registered ``topic``."""
        type_name = self._channels[topic][1]
        encoder = self._encoders.get(type_name)
        if encoder is None:
            from mcap_ros2._dynamic import serialize_dynamic  # the encoder mcap_ros2.writer uses

            encoder = self._encoders[type_name] = serialize_dynamic(type_name, complete_definition(type_name))[
                type_name]
        self.write(topic, time_ns, encoder(message))

    def close(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if not self._file.closed:
            self._writer.finish()
            self._file.close()
