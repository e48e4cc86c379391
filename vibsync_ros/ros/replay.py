"""``vibsync-replay``: publish a ROS 2 MCAP recording over DDS with its timing and /clock (issue 19 §3).

    vibsync-replay run.mcap                               # every topic, at the recorded pace
    vibsync-replay run.mcap --rate 5 --topics /trough/imu # only the IMU, five times as fast
    vibsync-replay plant.mcap --loop                      # again and again (time starts over each pass)

Each message goes out as the CDR bytes recorded (no decoding), on its topic with its type (the schema name,
pkg/msg/Type, imported from the installed message packages), when its log time is due: wall time since the
start = (log time - first log time) / rate. /clock carries the log time of the messages (rosgraph_msgs/Clock,
at most ``--clock-rate`` times per second of recorded time, and before the first message), so nodes with
use_sim_time follow the recording; a recording's own /clock is not replayed. QoS: reliable, volatile, depth
1000, as the twin's state topics (both reliable and best-effort subscriptions match). ``--wait-for TOPIC``
holds the start until TOPIC has a subscriber (a test's monitor, discovered). Recordings of ``vibsync-sim
--mcap`` and of the twin's ``record`` parameter, and any rosbag2 MCAP with CDR messages, replay.
Exit codes: 0 at the end (or on Ctrl-C), 2 for a file that cannot be read, an unknown topic or type.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ..messages import CLOCK_TOPIC, nanoseconds
from .interface import CLOCK_QOS

REPLAY_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
LONGEST_SLEEP = 0.05
"""[s] of wall time slept at once while waiting for a message's time (so Ctrl-C ends the replay at once)."""
DISCOVERY_SETTLE = 0.5
"""[s] of wall time --wait-for waits after the subscriber has matched (0.2-0.5 s of discovery seen here)."""
FLUSH_TIMEOUT = 5.0
"""[s] of wall time the end waits for reliable subscribers to acknowledge the last messages."""


class ReplayError(Exception):
    """A recording or option that cannot be replayed (exit code 2)."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vibsync-replay", description=__doc__.replace("``", ""),
                                     epilog="See docs/recording.md.",
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", metavar="FILE.mcap", type=Path, help="a ROS 2 MCAP recording (CDR messages)")
    parser.add_argument("--rate", metavar="R", type=float, default=1.0,
                        help="replay speed: recorded seconds per wall second (default 1)")
    parser.add_argument("--topics", metavar="TOPIC", nargs="+",
                        help="replay only these topics (fully qualified names, e.g. /trough/imu); default all")
    parser.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    parser.add_argument("--clock-rate", metavar="HZ", type=float, default=100.0,
                        help="most /clock messages per recorded second (default 100); 0: no /clock")
    parser.add_argument("--wait-for", metavar="TOPIC", help="start once TOPIC (a replayed topic) has a subscriber")
    return parser


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Type``; ReplayError when its package is not installed."""
    package, kind, name = (type_name.split("/") + ["", ""])[:3]
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError, ValueError):
        raise ReplayError(f"message type {type_name!r} is not installed (its package {package!r})") from None


class Replay:
    """The publishers of a recording's channels and the loop that publishes its messages on time."""

    def __init__(self, node, path: Path, topics: list[str] | None, rate: float, clock_rate: float):
        from mcap.reader import make_reader  # extra 'record'

        if not rate > 0.0:
            raise ReplayError(f"--rate {rate:g}: must be > 0")
        self.node, self.path, self.rate = node, path, rate
        self.clock_period = nanoseconds(1.0 / clock_rate) if clock_rate > 0.0 else None
        try:
            with open(path, "rb") as handle:
                summary = make_reader(handle).get_summary()
        except Exception as error:  # noqa: BLE001 - any unreadable file: say so
            raise ReplayError(f"{path}: cannot read it as MCAP: {error}") from None
        if summary is None:
            raise ReplayError(f"{path}: no summary (an unfinished recording?)")
        channels = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()
                    if c.topic != CLOCK_TOPIC and c.message_encoding == "cdr"}
        unknown = sorted(set(topics or ()) - set(channels))
        if unknown:
            raise ReplayError(f"{path}: no topic {', '.join(unknown)}; it has {', '.join(sorted(channels))}")
        self.topics = sorted(topics or channels)
        self.publishers = {topic: node.create_publisher(message_class(channels[topic]), topic, REPLAY_QOS)
                           for topic in self.topics}
        self.clock = node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS) if self.clock_period else None
        self.published = 0

    def wait_for(self, topic: str, stop) -> None:
        """Until ``topic`` (replayed here) has a subscriber, and then DISCOVERY_SETTLE (the subscriber's side of the
        match follows this side's; what is sent before it is not delivered)."""
        if topic not in self.publishers:
            raise ReplayError(f"--wait-for {topic}: not a replayed topic ({', '.join(self.topics)})")
        while self.publishers[topic].get_subscription_count() == 0 and not stop():
            time.sleep(0.02)
        time.sleep(DISCOVERY_SETTLE)

    def play(self, stop) -> bool:
        """One pass through the recording; False when ``stop()`` ended it early."""
        from mcap.reader import make_reader

        started, first, next_clock = time.monotonic(), None, None
        with open(self.path, "rb") as handle:
            reader = make_reader(handle)
            for _, channel, message in reader.iter_messages(topics=self.topics, log_time_order=True):
                if first is None:
                    first = message.log_time
                due = started + (message.log_time - first) * 1e-9 / self.rate
                while (wait := due - time.monotonic()) > 0.0:
                    if stop():
                        return False
                    time.sleep(min(wait, LONGEST_SLEEP))
                if stop():
                    return False
                if self.clock is not None and (next_clock is None or message.log_time >= next_clock):
                    next_clock = message.log_time + self.clock_period
                    self._publish_clock(message.log_time)
                self.publishers[channel.topic].publish(message.data)
                self.published += 1
        return True

    def flush(self, timeout: float = FLUSH_TIMEOUT) -> None:
        """Wait until every reliable subscriber has acknowledged what was published (at most ``timeout`` [s])."""
        for publisher in [*self.publishers.values(), *([self.clock] if self.clock else [])]:
            publisher.wait_for_all_acked(Duration(nanoseconds=nanoseconds(timeout)))

    def _publish_clock(self, log_time: int) -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(log_time, 1_000_000_000)
        self.clock.publish(clock)


def main(args=None) -> int:
    """Entry point ``vibsync-replay``: exit code 0 at the end of the recording or on SIGINT/SIGTERM, 2 on errors."""
    argv = sys.argv if args is None else args
    options = build_parser().parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    stopped = []
    signal.signal(signal.SIGTERM, lambda number, frame: stopped.append(number))
    signal.signal(signal.SIGINT, lambda number, frame: stopped.append(number))
    node = rclpy.create_node("vibsync_replay")
    try:
        replay = Replay(node, options.file, options.topics, options.rate, options.clock_rate)
        node.get_logger().info(f"replaying {options.file} at {options.rate:g}x: {', '.join(replay.topics)}")
        if options.wait_for:
            replay.wait_for(options.wait_for, lambda: bool(stopped))
        while replay.play(lambda: bool(stopped)) and options.loop:
            pass
        replay.flush()
        node.get_logger().info(f"published {replay.published} messages")
    except (ReplayError, ImportError) as error:
        print(f"vibsync-replay: error: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
