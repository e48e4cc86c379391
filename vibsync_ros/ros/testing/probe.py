"""An in-process ROS node on its own Context and domain that records topics, publishes and calls services.

By default it spins in a thread of its own, so that what it received is there whenever a test looks
(``wait_until``); with ``spin=False`` the caller spins it (``wait``, or its executor), as a test that adds
nodes of its own to that executor does.
"""
from __future__ import annotations

import math
import os
import threading
import time
from collections import defaultdict

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, GetParameterTypes, SetParameters
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter as RclpyParameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64, Float64MultiArray

from ..interface import COMMANDER_QOS
from .values import as_declared
from .waiting import wait_until

RECORD_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
"""Reliable, depth 1000: every sample of a reliable publisher, a best-effort one's too while the reader keeps up."""


def stamp_seconds(message) -> float:
    """The header stamp of ``message`` [s]."""
    return message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec


def double(name: str, value: float) -> Parameter:
    """An rcl_interfaces/Parameter of type double."""
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


class Probe:
    """A node (own Context, ``domain_id``) that records ``topics`` ({name: message type}) and /diagnostics (by
    status name), publishes commands and calls services. ``qos``: of the topic subscriptions (RECORD_QOS; the
    diagnostics are always recorded with RECORD_QOS: every status counts);
    ``spin``: in a thread of its own (True) or by the caller (False: ``wait`` spins while it waits)."""

    def __init__(self, domain_id: int, topics: dict | None = None, name: str = "probe",
                 qos: QoSProfile | None = None, spin: bool = True):
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")   # as the subprocesses
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.statuses_by_name = defaultdict(list)   # name -> [(wall time, stamp [s], DiagnosticStatus)]
        topics = dict(topics or {})
        topics.setdefault("/diagnostics", DiagnosticArray)
        self.messages = defaultdict(list)   # topic -> [(wall time, message)]
        for topic, kind in topics.items():
            self.node.create_subscription(kind, topic, self._recorder(topic),
                                          RECORD_QOS if topic.endswith("diagnostics") else qos or RECORD_QOS)
        self.publishers: dict[str, object] = {}
        self._clients: dict[tuple, object] = {}
        self._spinner = None
        if spin:
            self._spinner = threading.Thread(target=self._spin, name=f"probe_{name}_{domain_id}", daemon=True)
            self._spinner.start()

    def wait(self, condition, timeout: float, what: str = "the condition"):
        """``wait_until(condition, timeout, what)``; a probe spun by its caller takes one executor callback
        between two looks."""
        step = None if self._spinner else (lambda: self.executor.spin_once(timeout_sec=0.05))
        return wait_until(condition, timeout, what, step=step)

    # --- receiving ------------------------------------------------------------------------------------
    def _spin(self) -> None:
        try:
            self.executor.spin()
        except (ExternalShutdownException, rclpy.executors.ShutdownException):
            pass

    def _recorder(self, topic: str):
        diagnostics = topic.endswith("diagnostics")

        def record(message):
            now = time.monotonic()
            self.messages[topic].append((now, message))
            if diagnostics:
                stamp = stamp_seconds(message)
                for status in message.status:
                    self.statuses_by_name[status.name].append((now, stamp, status))
        return record

    def latest(self, topic: str):
        """The newest message received on ``topic``, None before the first."""
        records = self.messages[topic]
        return records[-1][1] if records else None

    def newest_status(self, name: str, since: float = -math.inf):
        """(stamp [s], DiagnosticStatus) of the newest status called ``name`` received after ``since``, or None."""
        records = self.statuses_by_name.get(name)
        if records and records[-1][0] > since:
            return records[-1][1:]
        return None

    # --- sending ----------------------------------------------------------------------------------------
    def publisher(self, kind, topic: str, qos):
        """The (one) publisher of ``kind`` on ``topic``."""
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(kind, topic, qos)
        return self.publishers[topic]

    def command_publisher(self, topic: str):
        """The publisher of a twin command topic (``[ns/]speed_setpoint``, ``load_torque``: Float64;
        ``load_torques``: Float64MultiArray), reliable as scenario_player's."""
        kind = Float64MultiArray if topic.endswith("load_torques") else Float64
        return self.publisher(kind, topic, COMMANDER_QOS)

    def wait_for_subscribers(self, topic: str, timeout: float = 30.0) -> None:
        publisher = self.publishers.get(topic) or self.command_publisher(topic)
        self.wait(lambda: publisher.get_subscription_count() > 0, timeout, f"a subscriber on {topic}")

    def publish(self, topic: str, value) -> None:
        """A command: a number on speed_setpoint / load_torque, a sequence on load_torques."""
        publisher = self.command_publisher(topic)
        message = Float64MultiArray(data=[float(v) for v in value]) if topic.endswith("load_torques") \
            else Float64(data=float(value))
        publisher.publish(message)

    def call(self, service_type, name: str, request, timeout: float = 30.0):
        """The response of service ``name``; AssertionError when it is not there or does not answer in time."""
        key = (service_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(service_type, name)
        client = self._clients[key]
        self.wait(client.service_is_ready, timeout, f"service {name}")
        future = client.call_async(request)
        self.wait(future.done, timeout, f"the reply of {name}")
        return future.result()

    def set_parameters(self, *parameters: Parameter, node: str = "/conveyor_twin"):
        """SetParameters results of rcl_interfaces/Parameter messages on ``node``."""
        request = SetParameters.Request(parameters=list(parameters))
        return self.call(SetParameters, f"{node}/set_parameters", request).results

    def get_parameters(self, node: str, *names: str) -> list:
        """The values of ``names`` on ``node`` as Python values."""
        values = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=list(names))).values
        return [RclpyParameter.from_parameter_msg(Parameter(name=n, value=v)).value for n, v in zip(names, values)]

    def typed_parameters(self, node: str, values: dict) -> list[Parameter]:
        """rcl_interfaces/Parameter messages of ``values`` ({dotted name: value}) in the types ``node`` declares
        (an int for a double is sent as a float); ValueError for a name the node does not have."""
        names = list(values)
        request = GetParameterTypes.Request(names=names)
        types = self.call(GetParameterTypes, f"{node}/get_parameter_types", request).types
        unknown = [name for name, kind in zip(names, types) if kind == ParameterType.PARAMETER_NOT_SET]
        if unknown:
            raise ValueError(f"not a parameter of {node}: {', '.join(unknown)}")
        messages = []
        for name, kind in zip(names, types):
            value = values[name]
            if kind == ParameterType.PARAMETER_DOUBLE:
                value = as_declared(name, value, 0.0)
            elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
                value = as_declared(name, value, [0.0])
            messages.append(RclpyParameter(name, RclpyParameter.Type(kind), value).to_parameter_msg())
        return messages

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        if self._spinner:
            self._spinner.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _finite_fields(message) -> bool:
    """Every float field of a ROS message (nested, arrays included) is finite."""
    for field in message.get_fields_and_field_types():
        value = getattr(message, field)
        if isinstance(value, float):
            if not math.isfinite(value):
                return False
        elif hasattr(value, "get_fields_and_field_types"):
            if not _finite_fields(value):
                return False
        elif hasattr(value, "__len__") and not isinstance(value, (str, bytes)) and len(value) and \
                isinstance(value[0], float) and not all(math.isfinite(v) for v in value):
            return False
    return True


def assert_all_finite(probe: Probe) -> int:
    """Nothing non-finite was received: every float of every recorded message, and no diagnostic value reads
    nan or inf. Returns the number of messages checked."""
    checked = 0
    for topic, records in probe.messages.items():
        if topic in ("/rosout", "/clock"):
            continue
        for _, message in list(records):
            checked += 1
            if topic.endswith("diagnostics"):
                for status in message.status:
                    texts = [kv.value.lower() for kv in status.values]
                    assert not any(t in ("nan", "inf", "-inf") for t in texts), (topic, status)
            else:
                assert _finite_fields(message), (topic, message)
    return checked
