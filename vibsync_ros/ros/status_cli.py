"""``vibsync-status``: the twin's diagnostics and state topics on the command line, without ros2cli.

    vibsync-status                           # one snapshot: both diagnostics, rotor states, phase
    vibsync-status -n /line1 --follow        # every diagnostics update of the twin under /line1
    vibsync-status --echo rotor_states --count 5     # like `ros2 topic echo rotor_states`

The pip route (``pip install -e '.[ros]'``) has rclpy but no ``ros2`` command; this covers the
common look-ups (``ros2 topic echo /diagnostics``, ``ros2 topic echo rotor_states`` ...). It is a
thin rclpy adapter: a node ``vibsync_status`` in the twin's namespace, best-effort subscriptions
(they match the twin's reliable publishers, and best-effort ones too).

/diagnostics is shared by every node of the domain: the twin's statuses are those whose name or
hardware_id carries the twin's fully qualified name (``/line1/conveyor_twin``) as a word
(the twin's hardware_id is ``vibsync_ros twin <fully qualified name>``).

Exit codes: 0 done (snapshot printed, --count messages printed); 1 nothing from the twin within
--timeout; 2 bad option; 130 interrupted (Ctrl-C, SIGTERM).
"""
from __future__ import annotations

import argparse
import math
import re
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import AccelStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64, Float64MultiArray

from .cli import parse_own_arguments, run_in_ros

TOPICS = {
    "/diagnostics": DiagnosticArray, "rotor_states": JointState, "phase_difference": Float64,
    "trough/accel": AccelStamped, "trough/imu": Imu,
    "speed_setpoint": Float64, "load_torque": Float64, "load_torques": Float64MultiArray,
}
"""What --echo can show: the twin's outputs and the inputs it listens to (relative names: under the namespace)."""

LISTEN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
LEVELS = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN", DiagnosticStatus.ERROR: "ERROR",
          DiagnosticStatus.STALE: "STALE"}

EPILOG = """\
exit codes:
  0    done: the snapshot printed, or --count messages
  1    nothing from the twin within --timeout (the topic, ROS_DOMAIN_ID and namespace named)
  2    bad option
  130  interrupted (Ctrl-C, SIGTERM)

examples:
  vibsync-status
  vibsync-status --namespace /line1 --follow
  vibsync-status --echo phase_difference --count 10
"""


class NoAnswer(Exception):
    """Nothing came from the twin within the timeout."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vibsync-status", formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
        description="The conveyor twin's diagnostics and state topics, for the pip route (no ros2 command).\n"
                    "Without options: one snapshot of the twin's diagnostics statuses, its rotor states and\n"
                    "its phase difference.")
    parser.add_argument("-n", "--namespace", default="/", metavar="NS",
                        help="the twin's namespace, e.g. /line1 (default /; --ros-args -r __ns:=NS works too)")
    parser.add_argument("--twin", default="conveyor_twin", metavar="NAME", help="the twin's node name "
                        "(default conveyor_twin)")
    parser.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                        help="wall time to wait for the twin's first message [s] (default 10)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--follow", action="store_true", help="print every diagnostics update until Ctrl-C")
    mode.add_argument("--echo", choices=list(TOPICS), metavar="TOPIC",
                      help=f"print each message of TOPIC, one of: {', '.join(TOPICS)}")
    parser.add_argument("--count", type=int, default=0, metavar="N",
                        help="with --echo or --follow: stop after N messages (default: until Ctrl-C)")
    return parser


def _positive(text: str) -> float:
    value = float(text)
    if not (0.0 < value <= 3600.0):
        raise argparse.ArgumentTypeError(f"{text} s is out of range: allowed (0, 3600] s")
    return value


# --- formatting (no ROS node involved) -------------------------------------------------------

def twin_statuses(array: DiagnosticArray, twin_name: str) -> list[DiagnosticStatus]:
    """The statuses of ``array`` that belong to the twin ``twin_name`` (fully qualified, e.g. /line1/conveyor_twin)."""
    return [status for status in array.status
            if twin_name in re.split(r"[\s:]+", f"{status.name} {status.hardware_id}")]


KEY_NOTES = {"c_factor": "M_sync,max / M_n (eq 4.4, Table 2): the value of m_sync_max_nm where M_n = 1 N m",
             "omega_rad_s": "mean of both rotors, low-passed",
             "maintenance_margin_nm": "a motor without supply: > 0 the trough keeps its rotor in step"}
"""What a reader needs beside a value to tell it from its neighbour."""


def status_text(status: DiagnosticStatus) -> str:
    """One status: '<name> [LEVEL] message', then its key: value lines, numbers rounded (``readout``)."""
    level = LEVELS.get(status.level, repr(status.level))
    lines = [f"{status.name} [{level}] {status.message}"]
    width = max((len(kv.key) for kv in status.values), default=0)
    for kv in status.values:
        note = f"  ({KEY_NOTES[kv.key]})" if kv.key in KEY_NOTES and kv.value != "none" else ""
        lines.append(f"  {kv.key:{width}s}  {readout(kv.value)}{note}")
    return "\n".join(lines)


def readout(value: str) -> str:
    """A diagnostic value as a person reads it: a number to 4 significant digits (one decimal from 100 on),
    a number within 1e-9 of zero as 0 (the noise of a steady state); any other text as it is."""
    try:
        number = float(value)
    except ValueError:
        return value
    if not math.isfinite(number) or value.strip().lstrip("-").isdigit():
        return value
    if abs(number) < 1e-9:
        return "0"
    return f"{number:.1f}" if abs(number) >= 100.0 else f"{number:.4g}"


def message_text(message, indent: str = "") -> str:
    """A message as YAML-like lines, fields in their declared order (as `ros2 topic echo` prints it)."""
    lines = []
    for field in message.get_fields_and_field_types():
        value = getattr(message, field)
        if hasattr(value, "get_fields_and_field_types"):
            lines.append(f"{indent}{field}:")
            lines.append(message_text(value, indent + "  "))
        elif isinstance(value, (list, tuple)) and value and hasattr(value[0], "get_fields_and_field_types"):
            lines.append(f"{indent}{field}:")
            for item in value:                          # a YAML list of mappings: "- " in place of the indent
                item_text = message_text(item, indent + "  ")
                lines.append(f"{indent}- {item_text[len(indent) + 2:]}")
        else:
            lines.append(f"{indent}{field}: {_scalar_text(value)}")
    return "\n".join(lines)


def _scalar_text(value) -> str:
    if isinstance(value, str):
        return repr(value) if value == "" or value.strip() != value else value
    if isinstance(value, bytes):
        return str(int.from_bytes(value, "little")) if len(value) == 1 else repr(value)
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_scalar_text(v) for v in value) + "]"
    return repr(value) if isinstance(value, float) else str(value)


# --- the ROS side -------------------------------------------------------------------------------

class StatusReader:
    """A node in the twin's namespace that keeps the latest message of each subscribed topic."""

    def __init__(self, namespace: str, twin: str, topics):
        self.node = rclpy.create_node("vibsync_status", namespace=namespace)
        self.twin = f"{self.node.get_namespace().rstrip('/')}/{twin}"
        self.latest: dict[str, object] = {}
        self.received: list[tuple[str, object]] = []
        for topic in topics:
            self.node.create_subscription(TOPICS[topic], topic, self._keeper(topic), LISTEN_QOS)

    def _keeper(self, topic: str):
        def keep(message):
            if topic == "/diagnostics":
                statuses = twin_statuses(message, self.twin)
                if not statuses:
                    return                              # another node's diagnostics
                message = DiagnosticArray(header=message.header, status=statuses)
            self.latest[topic] = message
            self.received.append((topic, message))
        return keep

    def where(self) -> str:
        return (f"ROS_DOMAIN_ID {self.node.context.get_domain_id()}, namespace {self.node.get_namespace()}, "
                f"twin {self.twin}")

    def spin_until(self, condition, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise NoAnswer(f"nothing on {what} within {timeout:g} s ({self.where()}): is the twin running there?")
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def take(self) -> list[tuple[str, object]]:
        taken, self.received = self.received, []
        return taken


def snapshot(reader: StatusReader, timeout: float) -> str:
    """Both diagnostics statuses, then the latest rotor states and phase difference (waits a little for them)."""
    reader.spin_until(lambda: "/diagnostics" in reader.latest, timeout, "/diagnostics from the twin")
    deadline = time.monotonic() + min(timeout, 2.0)     # state topics come at 100 Hz: they are there by now
    while time.monotonic() < deadline and not {"rotor_states", "phase_difference"} <= reader.latest.keys():
        rclpy.spin_once(reader.node, timeout_sec=0.05)
    parts = [f"{reader.twin} ({reader.where()})"]
    parts += [status_text(status) for status in reader.latest["/diagnostics"].status]
    for topic in ("rotor_states", "phase_difference"):
        message = reader.latest.get(topic)
        parts.append(f"{topic}:\n" + (message_text(message, "  ") if message is not None else "  (no message)"))
    return "\n".join(parts)


def stream(reader: StatusReader, topic: str, count: int, timeout: float) -> None:
    """Print each message of ``topic`` (diagnostics as status blocks) until ``count`` (0: until interrupted)."""
    reader.spin_until(lambda: reader.received, timeout, topic if topic != "/diagnostics" else
                      "/diagnostics from the twin")
    printed = 0
    while not count or printed < count:
        for _, message in reader.take():
            if topic == "/diagnostics":
                print("\n".join(status_text(status) for status in message.status))
            else:
                print(message_text(message))
            print("---", flush=True)
            printed += 1
            if count and printed >= count:
                return
        rclpy.spin_once(reader.node, timeout_sec=0.1)


def main(args=None) -> int:
    """Entry point ``vibsync-status``; see the module docstring for the exit codes."""
    argv = sys.argv if args is None else args
    parser = build_parser()
    options = parse_own_arguments(parser, argv)
    if options.count < 0 or (options.count and not (options.echo or options.follow)):
        parser.error(f"--count {options.count}: give a count >= 1 together with --echo or --follow")
    topic = options.echo or "/diagnostics"

    def look(nodes: list) -> None:
        topics = [topic] if options.echo or options.follow else ["/diagnostics", "rotor_states", "phase_difference"]
        reader = StatusReader(options.namespace, options.twin, topics)
        nodes.append(reader.node)
        if options.echo or options.follow:
            stream(reader, topic, options.count, options.timeout)
        else:
            print(snapshot(reader, options.timeout), flush=True)

    return run_in_ros("vibsync-status", argv, look, {NoAnswer: 1})


if __name__ == "__main__":
    sys.exit(main())
