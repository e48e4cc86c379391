"""What the ROS executables (conveyor_twin, sync_monitor, scenario_player, vibsync-status) share: their own
arguments, and a run in an rclpy context that always ends with an exit code and a clean shutdown."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException

INTERRUPTED = 130
SIGNALLED = threading.Event()
"""Set by the first SIGINT or SIGTERM of a ``run_in_ros``."""


def parse_own_arguments(parser: argparse.ArgumentParser, argv: list[str]) -> argparse.Namespace:
    """``parser`` on ``argv`` without its ROS arguments; --help and bad options exit here, before any ROS."""
    try:
        own = rclpy.utilities.remove_ros_args(argv)[1:]
    except RuntimeError as error:    # rclpy's UnknownROSArgsError: options after --ros-args without a closing --
        parser.error(f"not ROS arguments: {error}; put the options before --ros-args (or end them with --)")
    return parser.parse_args(own)


def run_in_ros(prog: str, argv: list[str], work: Callable[[list], None], failures: dict[type, int],
               interrupted: int = INTERRUPTED) -> int:
    """rclpy.init, then ``work(nodes)``; the nodes it appends are destroyed and rclpy shut down afterwards.

    The one ``main`` of the package's ROS executables. Exit code: 0 when ``work`` returns; ``interrupted``
    on SIGINT or SIGTERM (130 for a program with an end, 0 for a node that runs until it is stopped); else
    the code ``failures`` gives for the first exception class the error is an instance of (its message
    printed as 'prog: message'). Any other error is raised, unless a signal came first (then it is the end
    of the run: a KeyboardInterrupt raised inside rclpy's conversion of a message reaches here as a
    RuntimeError). While the nodes are destroyed a second signal is ignored (``ros2 launch`` forwards
    Ctrl-C to the whole process group). The Python handlers are set before rclpy.init, so that rclpy's
    own (which shut the context down) run first and then hand the signal on to them.
    """
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init(args=argv)
    nodes: list = []
    try:
        work(nodes)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return interrupted
    except tuple(failures) as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return next(code for kind, code in failures.items() if isinstance(error, kind))
    except Exception:
        if SIGNALLED.is_set() or not rclpy.ok():
            return interrupted
        raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


def _interrupt(signum, frame):
    SIGNALLED.set()
    raise KeyboardInterrupt
